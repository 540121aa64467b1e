"""Windowing and normalisation (fdid.windows): shapes, which samples each window covers, end
indices, the normaliser's statistics and its manifest round trip, channel selection errors."""

import json

import numpy as np
import pytest

from fdid.windows import (
    Normaliser,
    channel_indices,
    relative_to_window,
    sliding_windows,
    window_end_index,
)


def _ramp(t: int, c: int) -> np.ndarray:
    # every element unique, so a window's content names the samples it came from
    return np.arange(t * c, dtype=np.float64).reshape(t, c)


@pytest.mark.parametrize(("t", "w", "s"), [(57, 10, 3), (100, 25, 10), (50, 50, 10), (11, 1, 1)])
def test_window_i_covers_samples_i_stride_to_i_stride_plus_w(t, w, s):
    x = _ramp(t, 6)
    win = sliding_windows(x, w, s)
    n = len(range(0, t - w + 1, s))
    assert win.shape == (n, w, 6)
    for i in range(n):
        np.testing.assert_array_equal(win[i], x[i * s : i * s + w])
    ends = window_end_index(t, w, s)
    assert ends.shape == (n,)
    np.testing.assert_array_equal(ends, np.arange(n) * s + w - 1)
    np.testing.assert_array_equal(x[ends], win[:, -1, :])


def test_last_window_does_not_run_past_the_data():
    x = _ramp(57, 3)
    win = sliding_windows(x, 10, 3)
    # 57 samples, window 10, stride 3: starts 0, 3, ..., 45 (45 + 10 = 55 ≤ 57; 48 + 10 > 57)
    assert len(win) == 16
    np.testing.assert_array_equal(win[-1], x[45:55])
    assert window_end_index(57, 10, 3)[-1] == 54


def test_too_short_input_gives_no_windows():
    x = _ramp(9, 4)
    win = sliding_windows(x, 10, 1)
    assert win.shape == (0, 10, 4)
    assert window_end_index(9, 10, 1).shape == (0,)
    assert sliding_windows(_ramp(0, 4), 10, 10).shape == (0, 10, 4)


def test_bad_shapes_and_sizes_are_rejected():
    with pytest.raises(ValueError):
        sliding_windows(np.zeros(100), 10, 10)
    with pytest.raises(ValueError):
        sliding_windows(np.zeros((100, 3)), 0, 10)
    with pytest.raises(ValueError):
        sliding_windows(np.zeros((100, 3)), 10, 0)


def test_normaliser_gives_zero_mean_unit_std_per_channel():
    rng = np.random.default_rng(1)
    mean = np.array([0.0, 9.8, -3.0, 100.0])
    std = np.array([1.0, 0.01, 5.0, 30.0])
    x = rng.normal(mean, std, size=(400, 25, 4))
    norm = Normaliser.fit(x)
    np.testing.assert_allclose(norm.mean, x.reshape(-1, 4).mean(axis=0))
    y = norm.apply(x)
    assert y.dtype == np.float32 and y.shape == x.shape
    flat = y.reshape(-1, 4).astype(np.float64)
    np.testing.assert_allclose(flat.mean(axis=0), 0.0, atol=1e-5)
    np.testing.assert_allclose(flat.std(axis=0), 1.0, rtol=1e-5)


def test_normaliser_leaves_a_constant_channel_finite():
    x = np.column_stack([np.linspace(0, 1, 100), np.full(100, 3.0)])
    norm = Normaliser.fit(x)
    assert norm.std[1] == 1.0
    y = norm.apply(x)
    assert np.isfinite(y).all()
    np.testing.assert_array_equal(y[:, 1], 0.0)


def test_normaliser_dict_round_trip_through_json():
    rng = np.random.default_rng(2)
    norm = Normaliser.fit(rng.normal(5.0, 2.0, size=(300, 6)))
    back = Normaliser.from_dict(json.loads(json.dumps(norm.as_dict())))
    np.testing.assert_array_equal(back.mean, norm.mean)
    np.testing.assert_array_equal(back.std, norm.std)
    x = rng.normal(size=(10, 6))
    np.testing.assert_array_equal(back.apply(x), norm.apply(x))


def test_outputs_relative_to_the_window_lose_the_vehicles_hover_level_only():
    # two vehicles hovering at 0.40 and 0.59 of the PWM range, the same loss on each: motor 2's
    # command climbing against the others' in the window's last rows
    rng = np.random.default_rng(3)
    imu = rng.normal(size=(1, 25, 6))
    step = np.zeros((1, 25, 4))
    step[0, 15:, 1] = 0.3
    step[0, 15:, 3] = -0.1
    low = np.concatenate([imu, 0.40 + step], axis=2)
    high = np.concatenate([imu, 0.59 + step], axis=2)
    a, b = relative_to_window(low, (6, 7, 8, 9)), relative_to_window(high, (6, 7, 8, 9))
    np.testing.assert_allclose(a, b, atol=1e-12)
    np.testing.assert_array_equal(a[..., :6], imu)  # the IMU channels are untouched
    assert abs(a[..., 6:].mean()) < 1e-12
    # motor 2 against motor 4 and the collective's rise within the window survive
    assert a[0, -1, 7] - a[0, -1, 9] == pytest.approx(0.4)
    assert a[0, -1, 6:].mean() - a[0, 0, 6:].mean() == pytest.approx(0.05)
    np.testing.assert_array_equal(low, np.concatenate([imu, 0.40 + step], axis=2))  # not in place


def test_a_relative_normaliser_fits_applies_and_round_trips_with_its_channels():
    rng = np.random.default_rng(4)
    x = np.concatenate(
        [rng.normal(size=(50, 25, 6)), 0.4 + 0.05 * rng.normal(size=(50, 25, 4))], axis=2
    )
    norm = Normaliser.fit(x, (6, 7, 8, 9))
    assert abs(norm.mean[6:]).max() < 0.01  # fitted on the relative outputs, not on 0.4
    back = Normaliser.from_dict(json.loads(json.dumps(norm.as_dict())))
    assert back.relative == (6, 7, 8, 9)
    np.testing.assert_array_equal(back.apply(x + np.r_[np.zeros(6), 0.19 * np.ones(4)]),
                                  norm.apply(x))  # fmt: skip
    assert "relative_channels" not in Normaliser.fit(x).as_dict()  # bundles as before
    with pytest.raises(ValueError, match="relative_channels"):
        Normaliser.from_dict({"mean": [0.0, 0.0], "std": [1.0, 1.0], "relative_channels": [2]})


def test_channel_indices():
    assert channel_indices(["accel"]) == [0, 1, 2]
    assert channel_indices(["accel", "gyro"]) == [0, 1, 2, 3, 4, 5]
    assert channel_indices(("gyro", "accel")) == [0, 1, 2, 3, 4, 5]  # always the fixed order
    assert channel_indices(["mag", "accel"]) == [0, 1, 2, 6, 7, 8]
    assert channel_indices(["accel", "gyro", "mag"]) == list(range(9))


@pytest.mark.parametrize("groups", [["baro"], ["accel", "Gyro"], ["accel", "accel"], []])
def test_channel_indices_rejects_unknown_duplicate_or_no_groups(groups):
    with pytest.raises(ValueError):
        channel_indices(groups)


def test_anchored_windows_end_on_multiples_of_the_stride():
    from fdid.windows import anchored_window_ends, grid_index, windows_ending_at

    t = 5_004_000 + np.arange(40) * 10_000  # 100 Hz grid rows, not starting on a multiple of 2
    k = grid_index(t, 100.0)
    assert k[0] == 500 and (np.diff(k) == 1).all()
    ends = anchored_window_ends(k, 10, 2)
    assert ends[0] == 10 and (k[ends] % 2 == 0).all() and (np.diff(ends) == 2).all()
    # joined three rows later, the windows still end on the same rows
    assert (anchored_window_ends(k[3:], 10, 2) + 3 == ends[ends >= 12]).all()
    x = np.arange(40.0)[:, None] * np.ones((1, 3))
    w = windows_ending_at(x, ends, 10)
    assert w.shape == (len(ends), 10, 3) and (w[:, -1, 0] == ends).all()
    assert windows_ending_at(x, ends[:0], 10).shape == (0, 10, 3)
