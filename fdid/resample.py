"""Streaming resampling of irregular IMU samples onto the model's fixed-rate grid.

The same :class:`Resampler` runs on live samples in the daemon and over recorded flights when
building datasets, so the models are trained on exactly what they will see. It copes with
duplicates and late (out-of-order) samples by dropping them, with gaps by restarting the grid,
and with a vehicle reboot (time going back) the same way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class ResampleStats:
    """What the resampler had to drop or restart, for the daemon's counters."""

    duplicates: int = 0
    out_of_order: int = 0
    gaps: int = 0
    restarts: int = 0


@dataclass
class Resampler:
    """Linear interpolation onto the grid ``t0 + k / rate_hz``, where ``t0`` is the first sample
    at or after a multiple of the grid period (vehicle time): so the grid, and the windows on it,
    are the same whichever sample a stream or a recording began with (a daemon started
    mid-flight, a .tlog and a .bin of one flight), and on a steady stream whose rate is a
    multiple of the grid's, grid points fall on samples, as in training.

    ``push(time_usec, values)`` returns the grid points that the new sample completes, as a list
    of ``(time_usec, values)``. A gap longer than ``max_gap_s`` or time going back by more than
    ``reboot_s`` restarts the grid (the caller must then refill its windows: see ``generation``);
    the samples before the next multiple of the period then only wait for it (at most one
    period).
    """

    rate_hz: float
    max_gap_s: float = 0.1
    reboot_s: float = 1.0
    stats: ResampleStats = field(default_factory=ResampleStats)
    generation: int = 0  # incremented on every restart
    _last_t: int | None = None
    _last_v: np.ndarray | None = None
    _next_t: float = 0.0
    _before: int | None = None  # the latest sample while waiting for the grid to start

    def __post_init__(self) -> None:
        if not self.rate_hz > 0:
            raise ValueError("rate_hz must be positive")
        self._period_us = 1e6 / self.rate_hz

    def reset(self) -> None:
        """Forget the past; the next sample starts a new grid."""
        self._last_t = None
        self._last_v = None
        self._before = None
        self.generation += 1
        self.stats.restarts += 1

    def push(self, time_usec: int, values: np.ndarray) -> list[tuple[int, np.ndarray]]:
        last = self._last_t
        if last is None:
            return self._wait(time_usec, values)
        dt = time_usec - last
        if dt == 0:
            self.stats.duplicates += 1
            return []
        if dt < 0:
            if -dt > self.reboot_s * 1e6:  # the vehicle rebooted: its clock starts again
                self.reset()
                return self._wait(time_usec, values)
            self.stats.out_of_order += 1
            return []
        if dt > self.max_gap_s * 1e6:
            self.stats.gaps += 1
            self.reset()
            return self._wait(time_usec, values)
        out: list[tuple[int, np.ndarray]] = []
        lv = self._last_v
        nt = self._next_t
        while nt <= time_usec:
            g = round(nt)
            if g == time_usec:  # on the sample: the sample itself, not an interpolation of it
                out.append((g, values))
            else:
                out.append((g, lv + ((nt - last) / dt) * (values - lv)))
            nt += self._period_us
        self._next_t = nt
        self._last_t = time_usec
        self._last_v = values
        return out

    def _wait(self, time_usec: int, values: np.ndarray) -> list[tuple[int, np.ndarray]]:
        """No grid yet: start it at this sample if a multiple of the period lies between the
        sample before and this one, else remember this one."""
        before, p = self._before, self._period_us
        if before is not None and time_usec == before:
            self.stats.duplicates += 1
            return []
        if before is not None and before < time_usec <= before + self.max_gap_s * 1e6:
            if math.floor(time_usec / p) > math.floor(before / p):
                self._before = None
                self._start(time_usec, values)
                return [(time_usec, values)]
        elif before is not None and before - self.reboot_s * 1e6 <= time_usec < before:
            self.stats.out_of_order += 1
            return []
        self._before = time_usec
        return []

    def _start(self, time_usec: int, values: np.ndarray) -> None:
        self._last_t = time_usec
        self._last_v = values
        self._next_t = time_usec + self._period_us


def resample_array(
    time_usec: np.ndarray, values: np.ndarray, rate_hz: float, max_gap_s: float = 0.1
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Batch form of :class:`Resampler` (same code path): (N,) times and (N, C) values in →
    (M,) grid times, (M, C) values and (M,) segment index (a new segment after each restart)."""
    rs = Resampler(rate_hz, max_gap_s)
    ts: list[int] = []
    vs: list[np.ndarray] = []
    seg: list[int] = []
    for t, v in zip(time_usec.tolist(), values, strict=True):
        for gt, gv in rs.push(int(t), v):
            ts.append(gt)
            vs.append(gv)
            seg.append(rs.generation)
    c = values.shape[1] if values.ndim == 2 else 0
    if not ts:
        return np.zeros(0, np.int64), np.zeros((0, c)), np.zeros(0, np.int64)
    return np.asarray(ts, np.int64), np.vstack(vs), np.asarray(seg, np.int64)
