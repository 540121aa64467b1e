"""The thrust drop (fdid.thrust) and the trigger on it (fdid.decision, fdid.scoring): a loss takes
the thrust the commands still ask for, a commanded manoeuvre does not."""

import numpy as np
import pytest

from fdid.classes import DEFAULT_CLASSES, parse_class
from fdid.decision import Decider, DecisionConfig
from fdid.scoring import choose_trigger_thresholds, thrust_scores
from fdid.thrust import ACCEL_Z, OUTPUTS, ThrustDrop, WindowDrop

CH = [0, 1, 2, 3, 4, 5, *OUTPUTS]  # the outputs bundle's channels: accel, gyro, outputs
W, RATE = 25, 100.0
G = 9.80665


def _actuator(thrust_share: float, d: ThrustDrop) -> float:
    """ArduPilot's thrust → actuator curve (AP_MotorsMulticopter::thrust_to_actuator)."""
    e = d.expo
    x = ((e - 1.0) + np.sqrt((1.0 - e) ** 2 + 4.0 * e * thrust_share)) / (2.0 * e)
    return d.spin_min + (d.spin_max - d.spin_min) * x


def _windows(az: np.ndarray, cmd: np.ndarray) -> np.ndarray:
    """(N, W) accel z and (N, W, 4) commands → (N, W, C) raw windows in CH's order."""
    x = np.zeros((*az.shape, len(CH)))
    x[:, :, CH.index(ACCEL_Z)] = az
    x[:, :, [CH.index(c) for c in OUTPUTS]] = cmd
    return x


def test_the_thrust_curve_inverts_ardupilots():
    d = ThrustDrop()
    for share in (0.1, 0.3, 0.5, 0.9):
        cmd = np.full(4, _actuator(share, d))
        assert d.thrust(cmd) == pytest.approx(4 * share, rel=1e-9)
    assert d.thrust(np.zeros(4)) == 0.0  # below spin-min: no thrust on the curve


def test_the_lag_weights_are_the_first_order_lag():
    d = ThrustDrop(tau_s=0.05)
    w = d.lag_weights(W, RATE)
    u = np.random.default_rng(1).uniform(0.5, 2.0, W)
    a = 1.0 - np.exp(-1.0 / (RATE * d.tau_s))
    y = [u[0]]
    for k in range(1, W):
        y.append(y[-1] + a * (u[k] - y[-1]))
    assert np.allclose(w @ u, y)


def test_a_loss_drops_and_a_commanded_manoeuvre_does_not():
    d = ThrustDrop()
    drop = WindowDrop(d, CH, W, RATE)
    hover = _actuator(0.3, d)
    # a diagonal pair lost in the last two rows: the force halves, the commands have not moved
    az = np.full((1, W), -G)
    az[0, -2:] = -G / 2
    loss = drop(_windows(az, np.full((1, W, 4), hover)))[0]
    assert loss == pytest.approx(np.log(2.0), abs=1e-6)
    # a commanded climb: the commands step up at row 5, the force follows through the rotor lag
    cmd = np.full((1, W, 4), hover)
    cmd[0, 5:] = _actuator(0.45, d)
    thrust = d.thrust(cmd[0]) @ d.lag_weights(W, RATE).T
    az_follow = -G * thrust / thrust[0]
    climb = drop(_windows(az_follow[None], cmd))[0]
    assert abs(climb) < 1e-9
    # and a commanded descent the same
    cmd[0, 5:] = _actuator(0.15, d)
    thrust = d.thrust(cmd[0]) @ d.lag_weights(W, RATE).T
    assert abs(drop(_windows((-G * thrust / thrust[0])[None], cmd))[0]) < 1e-9


def test_a_window_drop_needs_accel_z_and_the_outputs():
    with pytest.raises(ValueError, match="motor outputs"):
        WindowDrop(ThrustDrop(), [0, 1, 2, 3, 4, 5], W, RATE)
    with pytest.raises(ValueError, match="rows"):
        WindowDrop(ThrustDrop(ref_rows=24, last_rows=2), CH, W, RATE)


def _probs(evidence: float) -> np.ndarray:
    p = 1.0 / (1.0 + np.exp(-evidence))
    out = np.full(len(DEFAULT_CLASSES), 1e-300)
    out[0] = 1.0 - p
    out[DEFAULT_CLASSES.index(parse_class("M1+2"))] = p
    return np.log(out)


def _run(evidence, drops, thrust_threshold, **kw):
    cfg = DecisionConfig(fault_debounce_n=1, fault_debounce_m=1, slow_debounce_n=3,
                         slow_debounce_m=4, thrust_trigger=True, thrust_evidence=2.0,
                         **kw)  # fmt: skip
    dec = Decider(3.0, DEFAULT_CLASSES, cfg, 10.0, 7.0, thrust_threshold=thrust_threshold)
    asked = []
    out = []
    for i, (e, r) in enumerate(zip(evidence, drops, strict=True)):

        def drop(i=i, r=r):
            asked.append(i)
            return r

        lp = _probs(e)
        for ev in dec.step(1_000_000 + i * 20_000, 1.0, lambda lp=lp: lp, None, False, False, drop):
            out.append((i, ev.event, ev.motors))
    return out, asked


def test_the_thrust_trigger_fires_on_a_drop_while_the_evidence_leans_to_a_fault():
    # evidence 4 (under the fast 10 and the slow 7) from window 10; the drop 0.6 from window 10
    ev = np.full(30, -5.0)
    ev[10:] = 4.0
    dr = np.zeros(30)
    dr[10:] = 0.6
    got, asked = _run(ev, dr, 0.4)
    assert got == [(10, "fault", (1, 2))]
    assert asked and min(asked) == 10  # the drop is asked only where the evidence is above 2
    assert _run(ev, dr, None)[0] == []  # without the trigger: nothing
    # the same drop with the evidence under thrust_evidence: a manoeuvre's dip, not a loss
    low = np.full(30, 1.0)
    assert _run(low, dr, 0.4)[0] == []
    # two of two windows needed: one window of the drop is not enough
    one = np.zeros(30)
    one[10] = 0.6
    assert _run(ev * 0 + 4.0, one, 0.4, thrust_debounce_n=2, thrust_debounce_m=2)[0] == []
    got, _ = _run(ev, dr, 0.4, thrust_debounce_n=2, thrust_debounce_m=2)
    assert got == [(11, "fault", (1, 2))]


def test_a_thrust_trigger_needs_the_fast_one_and_a_valid_debounce():
    cfg = DecisionConfig(thrust_trigger=True, thrust_debounce_n=3, thrust_debounce_m=2)
    with pytest.raises(ValueError, match="thrust trigger"):
        Decider(3.0, DEFAULT_CLASSES, cfg, 10.0, None, thrust_threshold=0.5)
    with pytest.raises(ValueError, match="thrust trigger"):
        Decider(3.0, DEFAULT_CLASSES, DecisionConfig(), None, None, thrust_threshold=0.5)


def test_the_thrust_threshold_is_the_highest_normal_drop_where_the_evidence_leans_to_a_fault():
    rng = np.random.default_rng(3)
    ev = [rng.normal(-8, 2, 500) for _ in range(4)]
    dr = [rng.normal(0.0, 0.1, 500) for _ in range(4)]
    ev[2][100] = 3.0  # a hard manoeuvre's moment: the classifier leans to a fault, a dip of 0.35
    dr[2][100] = 0.35
    dr[1][50] = 0.9  # a larger dip where the classifier is sure it is normal: not counted
    cfg = DecisionConfig(fault_debounce_n=1, fault_debounce_m=1, thrust_trigger=True,
                         thrust_evidence=2.0, threshold_rule="empirical")  # fmt: skip
    det = [rng.normal(0, 1, 125) for _ in range(4)]
    out = choose_trigger_thresholds(det, ev, 2.0, cfg, drops=dr)
    mask = [thrust_scores(r, e, 2.0) for r, e in zip(dr, ev, strict=True)]
    highest = max(float(m.max()) for m in mask)
    assert out["thrust_threshold"] == pytest.approx(highest) == pytest.approx(0.35)
    assert out["thrust_threshold_choice"]["alarms_at_threshold"] == 0
    # without drops (or the setting off) there is no such threshold
    assert choose_trigger_thresholds(det, ev, 2.0, cfg)["thrust_threshold"] is None
