"""The daemon's pipeline, sample by sample: resample → ring buffer → normalise → ONNX detector every
stride → Mahalanobis score → debounced threshold → classifier on trigger → decision → events.
Neither model runs on a window that the bundle's cheap gate finds plainly normal while nothing is
pending and the flight has had no alert (:mod:`fdid.gate`); otherwise the classifier, a trigger
itself, runs on every window.

``fdid run`` and ``fdid replay`` push live or recorded samples through it; ``fdid eval`` uses the
same bundle, windows and :class:`~fdid.decision.Decider` in batch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from fdid.bundle import Bundle
from fdid.events import Event
from fdid.hover import HoverConfig, HoverEstimate
from fdid.imu import ImuSample
from fdid.resample import Resampler
from fdid.torque import TorqueObserver
from fdid.windows import (
    HOVER_CHANNELS,
    IMU_CHANNELS,
    OUTPUT_CHANNELS,
    grid_index_of,
    needs_outputs,
    reads_hover,
)

NO_MOTORS = (float("nan"),) * 4  # a sample's motor outputs where there are none


PADS = ("reflect", "edge")  # how the part of a window from before a gap is filled


@dataclass(frozen=True)
class PipelineConfig:
    """Runtime knobs that are not the model's: the resampler's gap tolerance, and how soon the
    windows resume after a gap or at the start.

    ``partial_window_s``: once this much fresh data is in, the models run on windows whose older
    part, from before the gap, is filled from the fresh rows (``partial_pad``: ``reflect`` mirrors
    them back in time, ``edge`` repeats the first), so that a fault just after the stream returns
    is seen as soon as the data shows it instead of a whole window later; None waits for a whole
    window of fresh data. Chosen and measured in docs/daemon.md, "After a gap".
    """

    max_gap_s: float = 0.1
    partial_window_s: float | None = 0.02
    partial_pad: str = "edge"

    def __post_init__(self) -> None:
        if self.partial_pad not in PADS:
            raise ValueError(f"partial_pad must be one of {PADS}")
        if self.partial_window_s is not None and not self.partial_window_s > 0:
            raise ValueError("partial_window_s must be positive (or None)")


def pad_window(rows: np.ndarray, window: int, mode: str) -> np.ndarray:
    """(n, C) fresh rows, oldest first, n ≤ window → (window, C): the rows at the end, the part
    before them filled as ``mode`` says (``reflect``: the fresh rows mirrored back in time about
    the first, repeatedly where they are fewer than the gap to fill; ``edge``: the first row)."""
    n = len(rows)
    if n == 0:
        raise ValueError("pad_window: no rows")
    if n >= window:
        return rows[n - window :]
    if mode == "edge" or n == 1:
        return np.pad(rows, ((window - n, 0), (0, 0)), mode="edge")
    return np.pad(rows, ((window - n, 0), (0, 0)), mode="reflect")


class RowBuilder:
    """A bundle's grid rows from the measured channels the resampler interpolates: as they are,
    or, for a bundle reading the commands less the hover estimate (:mod:`fdid.hover`), with the
    estimate updated on each row and taken off. The estimate lives as long as the pipeline, a
    property of the vehicle, not of one window or one decision."""

    def __init__(self, channels: tuple[int, ...], rate_hz: float) -> None:
        self.hover = HoverEstimate(HoverConfig(), rate_hz) if reads_hover(channels) else None
        if self.hover is None:
            self.measured = channels
            return
        raw = {c - len(HOVER_CHANNELS) if c in HOVER_CHANNELS else c for c in channels}
        self.measured = tuple(sorted(raw | set(OUTPUT_CHANNELS)))
        n = len(self.measured)
        self._commands = [self.measured.index(c) for c in OUTPUT_CHANNELS]
        self._take = [
            n + HOVER_CHANNELS.index(c) if c in HOVER_CHANNELS else self.measured.index(c)
            for c in channels
        ]

    def row(self, measured: np.ndarray) -> np.ndarray | None:
        """(len(measured),) one grid row → (len(channels),) the bundle's row, None while the
        hover estimate is not ready or the row's commands are missing."""
        if self.hover is None:
            return measured
        h = self.hover.update(measured[self._commands])
        if np.isnan(h).any():
            return None
        return np.concatenate([measured, h])[self._take]


class Pipeline:
    """Push :class:`ImuSample` objects in; get :class:`Event` objects out (``wall_time`` unset)."""

    def __init__(self, bundle: Bundle, config: PipelineConfig | None = None) -> None:
        self.bundle = bundle
        self.config = config or PipelineConfig()
        self._channels = tuple(int(c) for c in bundle.channels)
        self.needs_outputs = needs_outputs(self._channels)
        self._rows_of = RowBuilder(self._channels, bundle.rate_hz)
        ps = self.config.partial_window_s
        # the fewest fresh rows a window is run on (a whole window where partial ones are off)
        self._min_rows = (
            bundle.window
            if ps is None
            else min(bundle.window, max(2, math.ceil(ps * bundle.rate_hz - 1e-9)))
        )
        self._normaliser = bundle.normaliser
        self.stats: dict[str, int] = {
            "samples": 0,
            "grid": 0,
            "windows": 0,
            "scored": 0,
            "classified": 0,
            "calm": 0,
            "partial": 0,
        }
        self.reset()

    @property
    def rate_hz(self) -> float:
        return self.bundle.rate_hz

    @property
    def channels(self) -> tuple[int, ...]:
        """The IMU channels the models read (indices into :meth:`ImuSample.values`)."""
        return tuple(c for c in self._channels if c < IMU_CHANNELS)

    @property
    def state(self) -> str:
        """``filling`` until the first window, then the decider's state."""
        if self._since_window < 0:
            return "filling"
        return self.decider.state

    @property
    def last_score(self) -> float | None:
        return self._last_score

    def full(self) -> bool:
        """A whole window is in the ring since the start or the last gap."""
        return self._rows >= self.bundle.window

    @property
    def window_period_s(self) -> float:
        """Vehicle seconds from one window's end to the next."""
        return self.bundle.stride / self.bundle.rate_hz

    @property
    def fresh_s(self) -> float:
        """Seconds of fresh data the first window after a gap reads."""
        return self._min_rows / self.bundle.rate_hz

    def ready(self) -> bool:
        """Enough fresh rows since the start or the last gap for the models to run: a whole
        window, or ``partial_window_s`` of one where partial windows are on."""
        return self._rows >= self._min_rows

    def restart_decision(self) -> None:
        """A fresh decision state, the window kept (this path takes over from the other)."""
        self.decider = self.bundle.decider()

    def reset(self) -> None:
        """Forget everything (vehicle reboot, landing, a new flight)."""
        b = self.bundle
        self.resampler = Resampler(b.rate_hz, self.config.max_gap_s)
        self.decider = b.decider()
        # the latest grid rows, each written twice (at k and k + window), so that the window
        # ending at any row is one contiguous slice; normalised a window at a time
        self._ring = np.zeros((2 * b.window, len(self._channels)), np.float64)
        self._rows = 0  # grid rows since the start or the last gap
        self._generation = self.resampler.generation
        self._since_window = -1  # -1 until the first window since the start or the last gap
        self.window_usec: int | None = None  # the latest window's end reached (run or not)
        self._last_score: float | None = None
        self._skipped: tuple[int, int] | None = None  # the window the latest push did not run
        # the motor commands' columns, for a bundle with the trim trigger (fdid.trim)
        self._trim_cols = b.trim_columns if b.trim_threshold is not None else None
        # the unexplained torque, fed every IMU sample as it comes (fdid.torque)
        self.torque = TorqueObserver(b.torque) if b.torque is not None else None

    def push(
        self, sample: ImuSample, motors: tuple[float, ...] | None = None, infer: bool = True
    ) -> list[Event]:
        """One IMU sample (with the motor outputs paired with it, for a bundle that reads them:
        :mod:`fdid.motor_outputs`). ``infer`` False keeps the window filled without running the
        models (the path not in use, ready to take over)."""
        self.stats["samples"] += 1
        self._skipped = None
        v = sample.values()
        if self.needs_outputs:
            v = (*v, *(motors or NO_MOTORS))
            if self.torque is not None:  # at the IMU's own rate, before the grid
                self.torque.push(sample.time_usec, v[0:3], v[3:6], v[9:13])
        values = np.array([v[i] for i in self._rows_of.measured], np.float64)
        grid = self.resampler.push(sample.time_usec, values)
        if self.resampler.generation != self._generation:  # a gap or reboot: refill the window
            self._generation = self.resampler.generation
            self._rows = 0
            self._since_window = -1
        events: list[Event] = []
        b = self.bundle
        w = b.window
        ring = self._ring
        for t_usec, measured in grid:
            self.stats["grid"] += 1
            g = self._rows_of.row(measured)
            if g is None:  # no hover estimate yet: as missing outputs, the IMU path has it
                self._rows = 0
                self._since_window = -1
                self._skipped = None
                continue
            k = self._rows % w
            ring[k] = g
            ring[k + w] = g
            self._rows += 1
            self._skipped = None  # only a window the push's last row completed can still run
            if self._rows < self._min_rows:
                continue
            k = grid_index_of(t_usec, b.rate_hz)  # windows end where k % stride == 0
            if k % b.stride:
                continue
            self._since_window = 0
            self.window_usec = t_usec
            if infer:
                events.extend(self._window(t_usec, k // b.stride))
            else:
                self._skipped = (t_usec, k // b.stride)
        return events

    def run_skipped(self) -> list[Event]:
        """Run the models on the window that the latest push completed without running them
        (``infer`` False), if any: a path that takes over at that sample decides from it at
        once instead of a stride later."""
        skipped, self._skipped = self._skipped, None
        if skipped is None:
            return []
        return self._window(*skipped)

    def _window(self, t_usec: int, n: int) -> list[Event]:
        """The window ending at grid row ``t_usec``, the ``n``-th window of vehicle time."""
        b = self.bundle
        if self._rows < b.window:  # fresh rows since a gap: ring[0 : rows], padded
            rows = pad_window(self._ring[: self._rows], b.window, self.config.partial_pad)
            self.stats["partial"] += 1
        else:
            start = self._rows % b.window  # the oldest row of the window
            rows = self._ring[start : start + b.window]
        x = self._normaliser.apply(rows)[None]
        drop = None  # the thrust drop (fdid.thrust), for a bundle with the thrust trigger
        if b.thrust_threshold is not None:
            drops: list[float] = []

            def drop_once() -> float:  # at most once per window
                if not drops:
                    drops.append(float(b.drops(rows[None])[0]))
                return drops[0]

            drop = drop_once

        # the gate, asked only while the decider heeds it: a calm window runs neither model,
        # unless its thrust drop is above the thrust trigger's threshold
        calm = self.decider.gate_active and bool(b.calm(x)[0])
        if calm and drop is not None:
            calm = drop() <= b.thrust_threshold
        self.stats["calm"] += calm
        due = n % b.decision.detector_every == 0  # anchored to vehicle time, as the windows
        score: float | None = None
        if due and not calm:
            score = float(b.scores(x)[0])
            self._last_score = score
            self.stats["scored"] += 1
        self.stats["windows"] += 1

        memo: list[np.ndarray] = []

        def classify() -> np.ndarray:  # at most one classifier run per window
            if not memo:
                self.stats["classified"] += 1
                memo.append(b.decision_log_probabilities(x)[0])
            return memo[0]

        commands = None  # the rows this window added, for the trim trigger (fdid.trim)
        if self._trim_cols is not None:
            fresh = min(b.stride, self._rows)  # after a gap: only the fresh rows, never the pad
            commands = lambda: rows[-fresh:, self._trim_cols]  # noqa: E731
        torque = self.torque.reading if self.torque is not None else None
        events = self.decider.step(
            t_usec, score, classify, x, calm, due, drop, commands, torque
        )  # x: the namer's handle
        path = "outputs" if self.needs_outputs else "imu"  # which models decided
        return [replace(e, detail={**e.detail, "path": path}) for e in events]
