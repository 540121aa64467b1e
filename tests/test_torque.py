"""The unexplained torque (fdid.torque): streaming against batch, and a weak motor found where it
was injected in a synthetic vehicle whose angular acceleration follows its commands."""

from __future__ import annotations

import numpy as np
import pytest

from fdid.torque import (
    TorqueModel,
    TorqueObserver,
    _curve,
    _lfilter,
    at_windows,
    fit,
    residual_series,
    torque_series,
    warmup_samples,
)

RATE = 200.0
# roll, pitch, yaw angular acceleration per unit of each motor's thrust (quad X, SPEC numbering)
PATTERN = np.array([[-80.0, 80.0, 80.0, -80.0], [85.0, -85.0, 85.0, -85.0], [8.0, 8.0, -8.0, -8.0]])


def _vehicle(seed: int, n: int, weak: int | None = None, left: float = 1.0, at: int = 0):
    """A synthetic vehicle: commands that wander about hover, thrust through the curve and the
    rotors' lag, angular acceleration = PATTERN · thrust (less a weak motor's lost share from
    row ``at``) + noise, integrated to the gyro. Returns accel, gyro, commands, thrust."""
    rng = np.random.default_rng(seed)
    m = TorqueModel(np.zeros((16, 3)), np.ones(3), np.zeros((3, 4)))
    cmd = 0.45 + 0.08 * _lfilter(rng.normal(size=(n, 4)), 0.05)
    t = _lfilter(_curve(m, cmd), 1.0 - np.exp(-1.0 / (RATE * m.rotor_tau_s)))
    health = np.ones((n, 4))
    if weak is not None:
        health[at:, weak - 1] = left
    thrust_hover = (PATTERN @ np.full(4, t.mean())).reshape(1, 3)  # a balanced hover: no turn
    acc = (t * health) @ PATTERN.T - thrust_hover + rng.normal(0, 0.5, (n, 3))
    gyro = np.cumsum(acc, axis=0) / RATE
    accel = np.column_stack([rng.normal(0, 0.1, n), rng.normal(0, 0.1, n), np.full(n, -9.8)])
    return accel, gyro, cmd, t


def _model() -> TorqueModel:
    flights = [_vehicle(s, 4000) for s in range(3)]
    return fit([(a, g, c, np.ones(len(c), bool)) for a, g, c, _ in flights], res_tau_s=0.1)


def test_fit_recovers_the_patterns():
    m = _model()
    assert m.rows == 12000
    np.testing.assert_allclose(m.pattern, PATTERN, rtol=0.1, atol=2.0)


def _times(n: int, gaps: dict[int, int] | None = None) -> np.ndarray:
    step = np.full(n, 5000, np.int64)
    for i, us in (gaps or {}).items():
        step[i] = us
    return 1_000_000 + np.cumsum(step)


@pytest.mark.parametrize("gaps", [None, {600: 40_000}, {900: 1000}])
def test_streaming_matches_batch(gaps):
    """Sample by sample as the daemon feeds it, against the batch series, across a gap (a new
    stretch: a fresh start, warm-up included) and a step too short for the model's rate."""
    m = _model()
    accel, gyro, cmd, _ = _vehicle(7, 1500, weak=3, left=0.5, at=700)
    cmd[100:103, 1] = np.nan  # missing commands: skipped, a fresh start after them, in both
    t = _times(1500, gaps)
    s, k, e = torque_series(m, accel, gyro, cmd, t)
    obs = TorqueObserver(m)
    got, resid = [], []
    for a in range(0, 1500, 4):  # a window's new samples at a time
        obs.update(t[a : a + 4], accel[a : a + 4], gyro[a : a + 4], cmd[a : a + 4])
        got.append(obs.read())
        resid.append(obs.reading()[3] or (0.0, 0.0, 0.0))
    s4, k4, e4 = s[3::4], k[3::4], e[3::4]
    r, _ = residual_series(m, accel, gyro, cmd, t)  # the residual the naming weighs with
    np.testing.assert_allclose(resid, r[3::4], atol=1e-9)
    np.testing.assert_allclose([g[0] for g in got], s4, atol=1e-9)
    assert [g[1] for g in got] == k4.tolist()
    np.testing.assert_allclose([g[2] for g in got], e4, atol=1e-9)
    assert obs.samples == 1497
    assert obs.restarts == (1 if gaps is None else 2)
    assert (s[100 : 103 + warmup_samples(m)] == 0).all()


def test_outputs_slower_than_the_imu_read_nothing():
    """Commands held for two IMU samples (outputs at half the IMU rate) are no input for the
    model: the score reads 0, in both forms."""
    m = _model()
    accel, gyro, cmd, _ = _vehicle(11, 1200, weak=2, left=0.3, at=600)
    held = cmd.copy()
    held[1::2] = held[0::2]
    s, k, _ = torque_series(m, accel, gyro, held)
    assert (s == 0).all() and (k == 0).all()
    obs = TorqueObserver(m)
    obs.update(_times(1200), accel, gyro, held)
    assert obs.read() == (0.0, 0, 0.0)
    assert torque_series(m, accel, gyro, cmd)[0][900:].min() > 0  # the same flight, not held


def test_duplicates_and_late_samples_are_skipped():
    m = _model()
    accel, gyro, cmd, _ = _vehicle(8, 400)
    t = _times(400)
    clean = TorqueObserver(m)
    clean.update(t, accel, gyro, cmd)
    noisy = TorqueObserver(m)
    for i in range(400):
        noisy.push(int(t[i]), accel[i], gyro[i], cmd[i])
        if i % 50 == 10:
            noisy.push(int(t[i]), accel[i] + 5, gyro[i] + 1, cmd[i])  # a duplicate
            noisy.push(int(t[i - 3]), accel[i - 3], gyro[i - 3], cmd[i - 3])  # a late one
    assert noisy.read() == pytest.approx(clean.read())
    assert noisy.restarts == 0


def test_a_start_mid_manoeuvre_reads_no_step():
    """A (re)start while the vehicle turns: the filters start at the first sample's steady
    state, and the score reads 0 while they settle."""
    m = _model()
    accel, gyro, cmd, _ = _vehicle(9, 800)
    gyro = gyro + np.array([1.5, -1.0, 0.8])  # turning at the start
    s, _, _ = torque_series(m, accel, gyro, cmd)
    assert (s[: warmup_samples(m)] == 0).all()
    normal = torque_series(m, *_vehicle(9, 800)[:3])[0]
    assert s.max() < 2 * normal.max() + 0.01


def test_windows_read_the_sample_that_completes_them():
    t = np.array([10, 20, 30, 40])
    v = np.array([1.0, 2.0, 3.0, 4.0])
    np.testing.assert_array_equal(at_windows(t, v, np.array([20, 25, 40, 50])), [2, 3, 4, 0])


@pytest.mark.parametrize("weak", [1, 2, 3, 4])
def test_a_weak_motor_is_found_where_it_was_injected(weak):
    m = _model()
    accel, gyro, cmd, t = _vehicle(10 + weak, 3000, weak=weak, left=0.6, at=2000)
    s, k, _ = torque_series(m, accel, gyro, cmd)
    before = s[200:2000].max()
    after = s[2000 + int(0.5 * RATE) :]  # 500 ms on
    lost = 0.4 * t[2000:, weak - 1].mean()
    assert after.min() > 2 * before  # clearly above anything before the loss
    assert set(k[2000 + int(0.5 * RATE) :]) == {weak}
    assert after.mean() == pytest.approx(lost, rel=0.25)  # it reads the lost thrust


def test_models_round_trip_and_bad_ones_are_refused():
    m = _model()
    again = TorqueModel.from_dict(m.to_dict())
    np.testing.assert_allclose(again.coef, m.coef, atol=1e-6)
    assert again.res_tau_s == m.res_tau_s
    with pytest.raises(ValueError, match="coef"):
        TorqueModel(np.zeros((3, 3)), np.ones(3), np.zeros((3, 4)))
    with pytest.raises(ValueError, match="positive sd"):
        TorqueModel(np.zeros((16, 3)), np.zeros(3), np.zeros((3, 4)))
    with pytest.raises(ValueError, match="unknown"):
        TorqueModel.from_dict({**m.to_dict(), "gain": 2})


def _none_logp() -> np.ndarray:
    from fdid.classes import DEFAULT_CLASSES

    p = np.full(len(DEFAULT_CLASSES), 0.001)
    none = next(i for i, c in enumerate(DEFAULT_CLASSES) if c.kind == "none")
    p[none] = 1.0 - p.sum() + p[none]
    return np.log(p)


@pytest.mark.parametrize("debounce", [(1, 1), (3, 3)])
def test_the_decision_names_a_partial_loss_by_the_torques_motor(debounce):
    """The classifier calls every window normal; the torque's score passes its threshold from
    window 100 on with motor 4: a partial loss of motor 4 is named once debounced. A jolt of
    two windows (a touchdown) is named only without the debounce."""
    from fdid.classes import DEFAULT_CLASSES
    from fdid.decision import Decider, DecisionConfig

    n, m = debounce
    cfg = DecisionConfig(torque_debounce_n=n, torque_debounce_m=m)

    def run(reads):
        dec = Decider(1e9, DEFAULT_CLASSES, cfg, fault_threshold=1e9, torque_threshold=0.1)
        events = []
        for i, r in enumerate(reads):
            events += dec.step(i * 20_000, 0.0, _none_logp, torque=lambda r=r: r)
        return [e for e in events if e.event == "fault"]

    quiet, loss = (0.02, 0, 0.0), (0.15, 4, 0.9)
    faults = run([quiet] * 100 + [loss] * 50)
    assert len(faults) == 1 and faults[0].kind == "partial" and faults[0].motors == (4,)
    assert faults[0].time_usec == (100 + n - 1) * 20_000
    assert faults[0].confidence == pytest.approx(0.9)
    jolt = run([quiet] * 100 + [loss] * 2 + [quiet] * 50)
    assert len(jolt) == (1 if n == 1 else 0)
    nomotor = run([quiet] * 100 + [(0.15, 0, 0.0)] * 50)  # no single motor's pattern: nothing
    assert nomotor == []
    with pytest.raises(ValueError, match="torque_debounce"):
        Decider(1.0, DEFAULT_CLASSES, DecisionConfig(torque_debounce_n=2, torque_debounce_m=1))


def _pattern_model() -> TorqueModel:
    return TorqueModel(np.zeros((16, 3)), np.ones(3), PATTERN)


def test_each_class_explains_the_residual_its_own_loss_leaves():
    """A residual left by a loss of a set of motors (δ of their thrust) is explained fully by
    that set's class and by no class of another direction; "none" leaves all of it."""
    from fdid.classes import DEFAULT_CLASSES
    from fdid.torque import class_directions, class_misfit

    d = class_directions(_pattern_model(), [c.motors for c in DEFAULT_CLASSES])
    names = [c.name for c in DEFAULT_CLASSES]
    np.testing.assert_allclose(d[names.index("none")], 0.0)
    np.testing.assert_allclose(d[names.index("P3")], d[names.index("M3")])
    for label in ("M1", "M2+4", "M1+2", "M2+3+4"):
        r = 0.6 * d[names.index(label)]
        mis = class_misfit(r, d)
        assert mis[names.index(label)] == pytest.approx(0.0, abs=1e-9)
        assert mis[names.index("none")] == pytest.approx(float(r @ r))
        others = [i for i, n in enumerate(names) if not np.allclose(d[i], d[names.index(label)])]
        assert mis[others].min() > 0.01 * float(r @ r)
    # beyond a full loss (δ ≤ 1) the class no longer explains all of it
    r = 2.0 * d[names.index("M1")]
    assert class_misfit(r, d)[names.index("M1")] == pytest.approx(float(d[1] @ d[1]))


def test_the_residual_reweighs_the_faults_and_leaves_none_alone():
    from fdid.classes import DEFAULT_CLASSES
    from fdid.torque import class_directions, weigh_faults

    d = class_directions(_pattern_model(), [c.motors for c in DEFAULT_CLASSES])
    names = [c.name for c in DEFAULT_CLASSES]
    none = names.index("none")
    p = np.full(len(names), 0.01)
    p[none], p[names.index("M1+2")], p[names.index("M1")] = 0.2, 0.4, 0.22
    p /= p.sum()
    r = 0.3 * d[names.index("M1")]
    q = weigh_faults(p, r, d, 0.05, none)
    assert q[none] == pytest.approx(p[none]) and q.sum() == pytest.approx(1.0)
    assert q.argmax() == names.index("M1")  # the pair explains little of motor 1's residual
    np.testing.assert_allclose(weigh_faults(p, r, d, 0.0, none), p)  # no weight: as it was
    np.testing.assert_allclose(weigh_faults(p, np.zeros(3), d, 0.05, none), p)  # no residual


def _leaning_to_the_pair():
    """The classes' directions, log-probabilities leaning to M1+2 (0.6) over M1 (0.3), and the
    residual a loss of motor 1 leaves."""
    from fdid.classes import DEFAULT_CLASSES
    from fdid.torque import class_directions

    names = [c.name for c in DEFAULT_CLASSES]
    d = class_directions(_pattern_model(), [c.motors for c in DEFAULT_CLASSES])
    p = np.full(len(names), 0.005)
    p[names.index("M1+2")], p[names.index("M1")] = 0.6, 0.3
    p[names.index("none")] = 1.0 - p.sum() + p[names.index("none")]
    return d, np.log(p), tuple(0.3 * d[names.index("M1")])


def test_the_decision_names_with_the_residual_when_asked():
    """The classifier leans to M1+2 over M1 on every window after a trigger; the torque's
    residual is motor 1's: with torque_naming the alert names M1, without it M1+2."""
    from fdid.classes import DEFAULT_CLASSES
    from fdid.decision import Decider, DecisionConfig

    d, loss, motor1 = _leaning_to_the_pair()
    r = motor1

    def first_fault(weight):
        cfg = DecisionConfig(torque_naming=weight, min_confidence=0.5)
        dec = Decider(1e9, DEFAULT_CLASSES, cfg, fault_threshold=1.0, torque_threshold=1e9,
                      torque_directions=d)  # fmt: skip
        for i in range(20):
            logp = _none_logp() if i < 10 else loss
            for e in dec.step(i * 20_000, 0.0, lambda lp=logp: lp, torque=lambda: (0, 0, 0, r)):
                if e.event == "fault":
                    return e.motors
        return None

    assert first_fault(0.0) == (1, 2)
    assert first_fault(0.05) == (1,)
    with pytest.raises(ValueError, match="torque_naming"):
        Decider(1.0, DEFAULT_CLASSES, DecisionConfig(torque_naming=-1.0))
    with pytest.raises(ValueError, match="torque_naming_s"):
        Decider(1.0, DEFAULT_CLASSES, DecisionConfig(torque_naming_s=-0.1))


def test_the_observer_gives_the_residual_it_read():
    m = _model()
    obs = TorqueObserver(m)
    accel, gyro, cmd, _ = _vehicle(5, 400, weak=2, left=0.5, at=200)
    assert obs.reading()[3] is None  # nothing read yet
    obs.update(_times(400), accel, gyro, cmd)
    score, motor, share, r = obs.reading()
    assert (score, motor, share) == obs.read()
    np.testing.assert_allclose(r, obs.residual)


@pytest.mark.parametrize(("naming_s", "revised"), [(None, True), (0.2, True), (0.05, False)])
def test_the_residual_weighs_the_naming_only_within_torque_naming_s(naming_s, revised):
    """The classifier names M1+2 at the trigger; motor 1's residual comes 100 ms later: it
    revises the name to M1 within ``torque_naming_s`` of the trigger, not after."""
    from fdid.classes import DEFAULT_CLASSES
    from fdid.decision import Decider, DecisionConfig

    d, loss, motor1 = _leaning_to_the_pair()
    r1 = motor1
    cfg = DecisionConfig(torque_naming=0.05, torque_naming_s=naming_s, min_confidence=0.5,
                         revise_confidence=0.5)  # fmt: skip
    dec = Decider(1e9, DEFAULT_CLASSES, cfg, fault_threshold=1.0, torque_threshold=1e9,
                  torque_directions=d)  # fmt: skip
    named = []
    for i in range(20):
        logp = _none_logp() if i < 10 else loss
        reading = (0, 0, 0, None if i < 15 else r1)  # the residual from 100 ms after the trigger
        for e in dec.step(i * 20_000, 0.0, lambda lp=logp: lp, torque=lambda x=reading: x):
            if e.event == "fault":
                named.append(e.motors)
    assert named[0] == (1, 2)
    assert (named[-1] == (1,)) is revised
