"""The command trim (fdid.trim) and its trigger: window by window as in one batch; a motor held
above the others for seconds is found and named, a manoeuvre's asymmetry is not; the trigger
names a partial loss the classifier calls normal; its threshold is chosen like the others."""

from __future__ import annotations

import numpy as np
import pytest

from fdid.classes import DEFAULT_CLASSES, parse_class
from fdid.decision import Decider, DecisionConfig
from fdid.scoring import choose_trigger_thresholds
from fdid.trim import TrimFilter, new_rows, trim_series

RATE, STRIDE = 100.0, 2
NONE = next(i for i, c in enumerate(DEFAULT_CLASSES) if c.kind == "none")


def _hover(n_rows: int, seed: int = 0) -> np.ndarray:
    """(n_rows, 4) hover commands about 0.45 with a little noise."""
    rng = np.random.default_rng(seed)
    return 0.45 + 0.01 * rng.standard_normal((n_rows, 4))


def _by_window(rows: np.ndarray) -> np.ndarray:
    """(n_rows, 4) → (N, STRIDE, 4): each window's new rows."""
    n = len(rows) // STRIDE
    return rows[: n * STRIDE].reshape(n, STRIDE, 4)


def test_window_by_window_is_the_batch_series_missing_rows_included():
    rows = _hover(3000)
    rows[500:520] = np.nan  # a stale stream: those rows are skipped
    rows[1001, 2] = np.nan
    windows = _by_window(rows)
    f = TrimFilter(5.0, RATE)
    streaming = np.array([f.update(w) for w in windows])
    batch = trim_series(windows, 5.0, RATE)
    assert np.allclose(streaming, batch, atol=1e-12)
    # new_rows takes the rows a window added: the last STRIDE of each (N, W, C) window
    x = np.zeros((3, 25, 13))
    x[:, -STRIDE:, 9:13] = 1.0
    assert new_rows(x, STRIDE, [9, 10, 11, 12]).shape == (3, STRIDE, 4)
    assert (new_rows(x, STRIDE, [9, 10, 11, 12]) == 1.0).all()


def test_a_motor_held_high_is_found_and_named_and_a_manoeuvre_is_not():
    rows = _hover(4000, seed=1)
    onset = 1000
    rows[onset:, 2] += 0.12  # motor 3 works harder from here on (a partial loss)
    rows[onset:, [0, 1, 3]] -= 0.04
    f = TrimFilter(5.0, RATE)
    trims = [f.update(w) for w in _by_window(rows)]
    assert f.motor == 3 and f.confidence > 0.95
    assert trims[onset // STRIDE - 1] < 0.01  # nothing before the onset
    assert trims[-1] > 0.1  # 30 s on, six time constants: close to the offset, 0.12
    # a manoeuvre: a larger asymmetry on motor 1 for 0.5 s, then even again
    man = _hover(4000, seed=2)
    man[1000:1050, 0] += 0.3
    man[1000:1050, 1:] -= 0.1
    g = TrimFilter(5.0, RATE)
    peak = max(g.update(w) for w in _by_window(man))
    assert peak < 0.05 < trims[-1]


# one motor weak: its command up, the others a third of that down; each motor's spinning pair
# (SPEC: M1, M2 counter-clockwise; M3, M4 clockwise) and the side it sits on
ONE_UP = {k: np.where(np.arange(4) == k - 1, 0.09, -0.03) for k in (1, 2, 3, 4)}
PARTNER = {1: 2, 2: 1, 3: 4, 4: 3}  # the diagonal motor spinning the same way


@pytest.mark.parametrize("motor", [1, 2, 3, 4])
def test_roll_pitch_names_a_weak_motor_saturated_or_not_and_reads_a_held_yaw_as_zero(motor):
    def run(offset: np.ndarray, statistic: str) -> TrimFilter:
        rows = _hover(4000, seed=motor)
        rows[1000:] += offset
        f = TrimFilter(5.0, RATE, statistic)
        for w in _by_window(rows):
            f.update(w)
        return f

    one = run(ONE_UP[motor], "roll_pitch")
    assert one.motor == motor and one.confidence > 0.9
    assert one.update(np.full((1, 4), 0.45)) > 0.05  # half of 0.12 against the others
    # saturated: the weak motor at its top, its diagonal partner lowered to keep roll and pitch
    sat = np.zeros(4)
    sat[motor - 1], sat[PARTNER[motor] - 1] = 0.08, -0.08
    f = run(sat, "roll_pitch")
    assert f.motor == motor and f.update(np.full((1, 4), 0.45)) > 0.06
    # a yaw held for seconds: one spinning direction's pair up, the other down
    yaw = np.array([0.06, 0.06, -0.06, -0.06]) * (1 if motor % 2 else -1)
    assert run(yaw, "motor").update(np.full((1, 4), 0.45)) > 0.05  # the old statistic: a trim
    assert run(yaw, "roll_pitch").update(np.full((1, 4), 0.45)) < 0.005
    # the centre of mass off to one side: one moment alone
    assert (
        run(np.array([-0.05, 0.05, 0.05, -0.05]), "roll_pitch").update(np.full((1, 4), 0.45))
        < 0.005
    )


def test_roll_pitch_window_by_window_is_the_batch_series():
    rows = _hover(3000, seed=7)
    rows[1500:] += ONE_UP[2]
    rows[700:720] = np.nan
    windows = _by_window(rows)
    f = TrimFilter(5.0, RATE, "roll_pitch")
    streaming = np.array([f.update(w) for w in windows])
    assert np.allclose(streaming, trim_series(windows, 5.0, RATE, "roll_pitch"), atol=1e-12)
    with pytest.raises(ValueError, match="unknown trim statistic"):
        TrimFilter(5.0, RATE, "yaw")
    with pytest.raises(ValueError, match="unknown trim statistic"):
        trim_series(windows, 5.0, RATE, "yaw")


def _decider(trim_threshold: float) -> Decider:
    cfg = DecisionConfig(trim_trigger=True, trim_tau_s=5.0)
    return Decider(10.0, DEFAULT_CLASSES, cfg, 9.0, 6.0, trim_threshold=trim_threshold)


def _normal_logp() -> np.ndarray:
    p = np.full(len(DEFAULT_CLASSES), 0.001)
    p[NONE] = 1.0 - p.sum() + p[NONE]
    return np.log(p)


def test_the_trim_trigger_names_a_partial_loss_the_classifier_calls_normal():
    rows = _hover(6000, seed=3)
    rows[2000:, 1] += 0.1  # motor 2
    rows[2000:, [0, 2, 3]] -= 0.033
    dec = _decider(0.05)
    events = []
    for i, w in enumerate(_by_window(rows)):
        t = int(i * STRIDE / RATE * 1e6)
        events += dec.step(t, 1.0, _normal_logp, commands=lambda w=w: w)
    faults = [e for e in events if e.event == "fault"]
    assert len(faults) == 1
    assert faults[0].kind == "partial" and faults[0].motors == (2,)
    assert faults[0].confidence > 0.9
    assert faults[0].time_usec > 20.0e6  # after the onset, seconds later
    assert parse_class("P2").motors == faults[0].motors
    # the same flight without the offset: nothing
    quiet = _decider(0.05)
    for i, w in enumerate(_by_window(_hover(6000, seed=3))):
        assert not quiet.step(int(i * 2e4), 1.0, _normal_logp, commands=lambda w=w: w)


def test_the_trim_threshold_is_chosen_with_the_others():
    rng = np.random.default_rng(4)
    runs = [rng.normal(size=500) for _ in range(4)]
    trims = [np.abs(rng.normal(scale=0.02, size=500)) for _ in range(4)]
    trims[2][100] = 0.2  # the highest normal trim
    cfg = DecisionConfig(trim_trigger=True, slow_debounce_n=0)
    out = choose_trigger_thresholds(runs, runs, 0.5, cfg, trims=trims)
    assert out["trim_threshold"] == pytest.approx(0.2)  # no alarm allowed in half an hour
    assert out["trim_threshold_choice"]["alarms_at_threshold"] == 0
    off = choose_trigger_thresholds(runs, runs, 0.5, DecisionConfig(slow_debounce_n=0))
    assert off["trim_threshold"] is None


def test_a_trim_trigger_needs_a_positive_time_constant():
    with pytest.raises(ValueError, match="trim_tau_s"):
        Decider(10.0, DEFAULT_CLASSES, DecisionConfig(trim_tau_s=0.0), 9.0, trim_threshold=0.1)
