"""The streaming resampler (fdid.resample): exact on a linear signal, drops duplicates and late
samples, restarts on gaps and reboots, starts its grid where any start would, and the batch form
is the streaming form."""

import numpy as np
import pytest

from fdid.resample import Resampler, resample_array

T0 = 5_000_000  # 5 s after boot
PERIOD_100HZ = 10_000


def _ramp(t_usec: np.ndarray) -> np.ndarray:
    """Two linear channels of vehicle time (seconds)."""
    t = np.asarray(t_usec, np.float64) / 1e6
    return np.column_stack([2.0 * t - 1.0, -3.0 * t + 0.5])


def _jittered_200hz(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = T0 + np.arange(n) * 5_000 + rng.integers(-1_500, 1_501, n)
    t[0] = T0
    assert (np.diff(t) > 0).all()
    return t.astype(np.int64)


def _stream(rs: Resampler, times, values) -> list[tuple[int, np.ndarray]]:
    out = []
    for t, v in zip(times, values, strict=True):
        out.extend(rs.push(int(t), v))
    return out


def test_linear_ramp_is_reproduced_exactly_on_the_grid():
    t = _jittered_200hz(2000)
    rs = Resampler(100.0)
    out = _stream(rs, t, _ramp(t))
    gt = np.array([o[0] for o in out])
    gv = np.vstack([o[1] for o in out])
    # the first sample has no predecessor: the grid starts at the first one past a multiple of
    # the period after it
    first = int(next(x for x in t[1:] if x // PERIOD_100HZ > t[0] // PERIOD_100HZ))
    n_expected = (t[-1] - first) // PERIOD_100HZ + 1
    assert len(gt) == n_expected
    np.testing.assert_array_equal(gt, first + np.arange(n_expected) * PERIOD_100HZ)
    np.testing.assert_allclose(gv, _ramp(gt), rtol=0, atol=1e-9)
    assert rs.generation == 0
    st = rs.stats
    assert (st.duplicates, st.out_of_order, st.gaps, st.restarts) == (0, 0, 0, 0)


def test_downsampling_a_sine_interpolates_between_neighbours():
    # a non-linear signal: each grid value lies between the two samples around it
    t = _jittered_200hz(400, seed=3)
    v = np.sin(t / 1e6 * 2 * np.pi * 3.0)[:, None]
    out = _stream(Resampler(100.0), t, v)
    for gt, gv in out[1:]:
        k = np.searchsorted(t, gt)
        lo, hi = sorted((v[k - 1, 0], v[k, 0]))
        assert lo - 1e-12 <= gv[0] <= hi + 1e-12


def test_duplicates_and_out_of_order_samples_are_dropped_and_counted():
    t = T0 + np.arange(0, 200) * 5_000
    clean = _stream(Resampler(100.0), t, _ramp(t))
    # the same stream with a duplicate of sample 50 and a late copy of sample 100 after 103
    noisy_t = [*t[:51], t[50], *t[51:104], t[100] - 1, *t[104:]]
    rs = Resampler(100.0)
    noisy = _stream(rs, noisy_t, _ramp(np.array(noisy_t)))
    assert rs.stats.duplicates == 1
    assert rs.stats.out_of_order == 1
    assert rs.stats.gaps == 0 and rs.stats.restarts == 0 and rs.generation == 0
    assert [o[0] for o in noisy] == [o[0] for o in clean]
    np.testing.assert_allclose(np.vstack([o[1] for o in noisy]), np.vstack([o[1] for o in clean]))


def test_a_duplicate_returns_nothing():
    rs = Resampler(100.0)
    assert rs.push(T0 - 1, np.zeros(2)) == []  # waits for a multiple of the period
    assert len(rs.push(T0, np.zeros(2))) == 1
    assert rs.push(T0, np.ones(2)) == []
    assert rs.stats.duplicates == 1


def test_the_grid_starts_where_any_start_would():
    """A stream joined at any sample gives the same grid points and values from where both
    have started (a daemon started mid-flight, a .bin of a .tlog's flight): the grid starts at
    the first sample at or after a multiple of the period, and grid points fall on samples."""
    t = T0 + 3_217 + np.arange(600) * 5_000  # 200 Hz, off the 10 ms boundaries
    v = np.random.default_rng(5).normal(size=(600, 2))
    full = dict(_stream(Resampler(100.0), t, v))
    on_samples = {int(x) for x in t}
    assert set(full) <= on_samples  # no interpolation on a steady stream
    for start in (1, 2, 3, 57):
        late = _stream(Resampler(100.0), t[start:], v[start:])
        assert late[0][0] - t[start] <= PERIOD_100HZ
        for gt, gv in late:
            np.testing.assert_array_equal(gv, full[gt])
    # (a jittered stream's grid depends on the jitter of the sample it starts at: no claim)


def test_a_gap_restarts_the_grid_at_the_next_sample():
    rs = Resampler(100.0, max_gap_s=0.1)
    t1 = T0 + np.arange(0, 100) * 5_000  # 0.5 s
    out1 = _stream(rs, t1, _ramp(t1))
    assert rs.generation == 0
    resume = int(t1[-1]) + 250_000 + 1_234  # 0.25 s silence, off the old grid
    first = rs.push(resume, _ramp([resume])[0])
    assert rs.stats.gaps == 1 and rs.stats.restarts == 1 and rs.generation == 1
    assert first == []  # it waits for the next multiple of the period, at most one period
    t2 = resume + np.arange(1, 50) * 5_000
    out2 = _stream(rs, t2, _ramp(t2))
    start = resume + 5_000  # the first sample past 5.75 s
    assert [o[0] for o in out2] == [start + k * PERIOD_100HZ for k in range(len(out2))]
    assert out1[-1][0] < resume
    # nothing interpolated across the gap
    assert not any(t1[-1] < o[0] < resume for o in out1 + out2)


def test_a_gap_just_under_max_gap_is_interpolated():
    rs = Resampler(100.0, max_gap_s=0.1)
    rs.push(T0 - 5_000, _ramp([T0 - 5_000])[0])
    rs.push(T0, _ramp([T0])[0])
    out = rs.push(T0 + 90_000, _ramp([T0 + 90_000])[0])
    assert rs.generation == 0 and rs.stats.gaps == 0
    assert [o[0] for o in out] == [T0 + k * PERIOD_100HZ for k in range(1, 10)]


def test_time_going_back_beyond_reboot_s_restarts():
    rs = Resampler(100.0, reboot_s=1.0)
    t = T0 + np.arange(0, 100) * 5_000
    _stream(rs, t, _ramp(t))
    # 0.5 s back: a late sample, not a reboot
    assert rs.push(T0, np.zeros(2)) == []
    assert rs.stats.out_of_order == 1 and rs.generation == 0
    # the vehicle reboots: its clock starts again near zero
    boot = 20_000
    assert rs.push(boot, np.zeros(2)) == []  # a new grid, from the next multiple of the period
    assert rs.generation == 1 and rs.stats.restarts == 1 and rs.stats.gaps == 0
    assert [o[0] for o in rs.push(boot + 5_000, np.ones(2))] == []
    assert [o[0] for o in rs.push(boot + 10_000, np.ones(2))] == [boot + 10_000]
    out = rs.push(boot + 35_000, np.ones(2))
    assert [o[0] for o in out] == [boot + 20_000, boot + 30_000]


def test_resample_array_equals_the_streaming_outputs():
    t = _jittered_200hz(600, seed=7)
    t[300:] += 400_000  # a gap of about 0.4 s
    v = np.random.default_rng(7).normal(size=(600, 3))
    rs = Resampler(100.0, max_gap_s=0.1)
    ts, vs, seg = [], [], []
    for ti, vi in zip(t, v, strict=True):
        for gt, gv in rs.push(int(ti), vi):
            ts.append(gt)
            vs.append(gv)
            seg.append(rs.generation)
    at, av, aseg = resample_array(t, v, 100.0, max_gap_s=0.1)
    np.testing.assert_array_equal(at, ts)
    np.testing.assert_array_equal(av, np.vstack(vs))
    np.testing.assert_array_equal(aseg, seg)
    assert set(aseg.tolist()) == {0, 1}
    assert aseg[0] == 0 and aseg[-1] == 1
    assert (np.diff(aseg) >= 0).all()
    assert at.dtype == np.int64 and av.shape == (len(at), 3)


def test_resample_array_of_nothing():
    at, av, aseg = resample_array(np.zeros(0, np.int64), np.zeros((0, 4)), 100.0)
    assert at.shape == (0,) and av.shape == (0, 4) and aseg.shape == (0,)


def test_rate_must_be_positive():
    with pytest.raises(ValueError):
        Resampler(0.0)
