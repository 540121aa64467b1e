"""Windowing and normalisation as small pure functions (shapes in the docstrings).

A window is stamped with the vehicle time of its *last* sample: that is the moment the daemon can
first act on it, so every delay is measured from there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

CHANNEL_GROUPS: dict[str, tuple[int, ...]] = {
    "accel": (0, 1, 2),
    "gyro": (3, 4, 5),
    "mag": (6, 7, 8),
    "outputs": (9, 10, 11, 12),  # motors 1-4's commands, 0..1 (fdid.motor_outputs)
    "hover": (13, 14, 15, 16),  # the same less the hover command learnt in flight (fdid.hover)
}
CHANNEL_NAMES = (
    "accel_x_mss", "accel_y_mss", "accel_z_mss",
    "gyro_x_rads", "gyro_y_rads", "gyro_z_rads",
    "mag_x_gauss", "mag_y_gauss", "mag_z_gauss",
    "motor1_cmd", "motor2_cmd", "motor3_cmd", "motor4_cmd",
    "motor1_hover", "motor2_hover", "motor3_hover", "motor4_hover",
)  # fmt: skip
IMU_CHANNELS = 9  # channels 0-8 come from the IMU sample; 9-16 from the motor outputs
OUTPUT_CHANNELS = CHANNEL_GROUPS["outputs"]
HOVER_CHANNELS = CHANNEL_GROUPS["hover"]


def reads_hover(channels: list[int] | tuple[int, ...]) -> bool:
    """True when the models read the commands less the hover estimate (channels 13-16)."""
    return any(c in HOVER_CHANNELS for c in channels)


def command_columns(channels: list[int] | tuple[int, ...]) -> list[int]:
    """Positions in ``channels`` of the four motors' commands, as they are or less the hover
    estimate (one motor's command against the others' is the same in both: fdid.trim reads
    either); a ValueError where neither is there whole."""
    ch = list(channels)
    for group in (OUTPUT_CHANNELS, HOVER_CHANNELS):
        if all(c in ch for c in group):
            return [ch.index(c) for c in group]
    raise ValueError("the four motor outputs are not among the channels")


def needs_outputs(channels: list[int] | tuple[int, ...]) -> bool:
    """True when the models read a motor-output channel (the bundle needs the outputs)."""
    return any(c >= IMU_CHANNELS for c in channels)


def channel_indices(groups: list[str] | tuple[str, ...]) -> list[int]:
    """``["accel", "gyro"]`` → indices into the channels of :data:`CHANNEL_NAMES` (nine of the
    IMU sample, the four motor outputs, then those less the hover estimate), in the fixed order."""
    out: list[int] = []
    for g in groups:
        if g not in CHANNEL_GROUPS:
            raise ValueError(
                f"unknown channel group {g!r}: choose from accel, gyro, mag, outputs, hover"
            )
        out.extend(CHANNEL_GROUPS[g])
    if not out or len(set(out)) != len(out):
        raise ValueError(
            "channels: name each of accel, gyro, mag, outputs, hover at most once, at least one"
        )
    if all(c >= IMU_CHANNELS for c in out):
        raise ValueError("channels: the motor outputs go beside the IMU, not alone")
    return sorted(out)


def sliding_windows(x: np.ndarray, window: int, stride: int) -> np.ndarray:
    """(T, C) → (N, window, C) view; window i covers samples [i·stride, i·stride + window)."""
    if x.ndim != 2:
        raise ValueError(f"expected (T, C), got shape {x.shape}")
    if window < 1 or stride < 1:
        raise ValueError("window and stride must be ≥ 1")
    if x.shape[0] < window:
        return np.zeros((0, window, x.shape[1]), x.dtype)
    v = np.lib.stride_tricks.sliding_window_view(x, window, axis=0)  # (T-w+1, C, w)
    return v[::stride].transpose(0, 2, 1)


def grid_index(time_usec: np.ndarray | int, rate_hz: float) -> np.ndarray:
    """Which period of vehicle time a grid row lies in: floor(t · rate_hz), (N,) µs → (N,)
    int64. Grid rows are one period apart from a sample at or just after a multiple of the
    period (:class:`fdid.resample.Resampler`), so consecutive rows have consecutive indices;
    the µs added absorbs the grid times' rounding. :func:`grid_index_of` is the same for one."""
    t = np.asarray(time_usec, np.float64)
    return np.floor((t + 1.0) * (rate_hz / 1e6)).astype(np.int64)


def grid_index_of(time_usec: int, rate_hz: float) -> int:
    """:func:`grid_index` of one time (the same arithmetic, so the same answer)."""
    return math.floor((float(time_usec) + 1.0) * (rate_hz / 1e6))


def anchored_window_ends(k: np.ndarray, window: int, stride: int) -> np.ndarray:
    """(N,) positions j in one contiguous run of grid rows, whose grid indices are ``k``, where
    a window ends: j ≥ window - 1 and k[j] a multiple of ``stride``. Windows anchored to vehicle
    time are the same whichever sample a stream or a recording started at (the daemon started
    mid-flight, a .tlog and a .bin of the same flight), and so are their events."""
    k = np.asarray(k, np.int64)
    j = np.arange(window - 1, len(k), dtype=np.int64)
    return j[k[window - 1 :] % stride == 0]


def windows_ending_at(x: np.ndarray, ends: np.ndarray, window: int) -> np.ndarray:
    """(T, C) rows and (N,) end positions → (N, window, C) view of the windows ending there."""
    if x.ndim != 2:
        raise ValueError(f"expected (T, C), got shape {x.shape}")
    if len(ends) == 0 or x.shape[0] < window:
        return np.zeros((0, window, x.shape[1]), x.dtype)
    v = np.lib.stride_tricks.sliding_window_view(x, window, axis=0)  # (T-w+1, C, w)
    return v[np.asarray(ends) - (window - 1)].transpose(0, 2, 1)


def window_end_index(n_samples: int, window: int, stride: int) -> np.ndarray:
    """(N,) index of the last sample of each window that :func:`sliding_windows` makes."""
    if n_samples < window:
        return np.zeros(0, np.int64)
    return np.arange(window - 1, n_samples, stride, dtype=np.int64)


def relative_to_window(x: np.ndarray, channels: tuple[int, ...]) -> np.ndarray:
    """(..., W, C) → same shape, float64: each window's ``channels`` (positions in C) less their
    mean over the window's rows and those channels (the collective command's level in it).

    A vehicle's hover command is its own (0.40 of the PWM range on the simulated F450, 0.59 on
    ArduCopter SITL's quad), so the motor outputs reach a network trained on one vehicle shifted
    by several spreads on another; what a loss changes, one motor against the others and the
    collective's rise within the window, survives the subtraction
    (docs/learning_experiments.md §27)."""
    y = np.array(x, dtype=np.float64, copy=True)
    if channels:
        c = list(channels)
        y[..., c] -= y[..., c].mean(axis=(-2, -1), keepdims=True)
    return y


@dataclass(frozen=True)
class Normaliser:
    """Per-channel standardisation: (x - mean) / std, fitted on normal training data; with
    ``relative`` (window positions of the motor outputs), those channels are first taken relative
    to their level in each window (:func:`relative_to_window`), so ``apply`` takes whole windows."""

    mean: np.ndarray  # (C,)
    std: np.ndarray  # (C,)
    relative: tuple[int, ...] = ()

    @classmethod
    def fit(cls, x: np.ndarray, relative: tuple[int, ...] = ()) -> Normaliser:
        """x: (N, W, C) normal windows (or (..., C) samples when ``relative`` is empty)."""
        rel = tuple(int(c) for c in relative)
        if rel and x.ndim < 2:
            raise ValueError("Normaliser.fit: outputs relative to the window need (N, W, C)")
        x = relative_to_window(x, rel) if rel else x
        flat = x.reshape(-1, x.shape[-1]).astype(np.float64)
        std = flat.std(axis=0)
        return cls(flat.mean(axis=0), np.where(std > 1e-9, std, 1.0), rel)

    def apply(self, x: np.ndarray) -> np.ndarray:
        """(..., W, C) → same shape, float32 (any (..., C) when ``relative`` is empty)."""
        if self.relative:
            x = relative_to_window(x, self.relative)
        return ((x - self.mean) / self.std).astype(np.float32)

    def as_dict(self) -> dict[str, list[float]]:
        d: dict[str, list[float]] = {
            "mean": [float(v) for v in self.mean],
            "std": [float(v) for v in self.std],
        }
        if self.relative:
            d["relative_channels"] = [int(c) for c in self.relative]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, list[float]]) -> Normaliser:
        rel = tuple(int(c) for c in d.get("relative_channels", ()))
        mean = np.asarray(d["mean"], np.float64)
        if any(not 0 <= c < len(mean) for c in rel):
            raise ValueError(f"normalisation: relative_channels {list(rel)} outside its channels")
        return cls(mean, np.asarray(d["std"], np.float64), rel)
