"""Vehicle time checked, not trusted: each IMU sample's ``time_usec`` against the stream's track,
before the pipeline sees it.

A sample that continues the track passes. A duplicate or a slightly late one is dropped (counted).
A jump (back by more than a gap, or forward while samples kept arriving) is not believed from one
sample: the jumped samples are held as a candidate track, and only ``confirm`` of them in a row,
consistent among themselves and with no sample of the old track between them, make it the track
(a reboot, or a clock step); then the caller restarts its windows and gets the held samples. A
sample of the old track in between shows the candidates were outliers (a stray frame stamped near
zero, an impostor): they are dropped and counted, and the stream is undisturbed.
"""

from __future__ import annotations

import statistics
from collections import deque
from dataclasses import dataclass, field
from typing import Generic, TypeVar

T = TypeVar("T")

# what happened, as :meth:`TimeGuard.push` says it
PASS, DUPLICATE, LATE, HELD, OUTLIERS, REBOOT, STEP_BACK, STEP_FORWARD = (
    "pass",
    "duplicate",
    "late",
    "held",
    "outliers",
    "reboot",
    "step_back",
    "step_forward",
)
JUMPS = (REBOOT, STEP_BACK, STEP_FORWARD)
STEPS_KEPT = 17
LEARN_STEPS = 3  # until a track has this many steps, any step forward continues it


@dataclass
class Verdict(Generic[T]):
    """What to feed on (``samples``, in order; a jump's held samples after a restart), what
    happened, and for a jump from where to where (µs)."""

    what: str
    samples: list[T] = field(default_factory=list)
    from_usec: int = 0
    to_usec: int = 0
    dropped: int = 0  # outliers dropped by this sample


class TimeGuard(Generic[T]):
    """``push(time_usec, now_s, sample)`` per IMU sample; see the module docstring.

    ``max_gap_s``: the largest step that continues the track (the resampler's gap limit);
    ``reboot_s``: a confirmed jump back by more than this is a reboot, else a clock step;
    ``confirm``: held samples in a row that make a jump believed."""

    def __init__(self, max_gap_s: float = 0.1, reboot_s: float = 1.0, confirm: int = 5) -> None:
        self.max_gap_us = max_gap_s * 1e6
        self.reboot_us = reboot_s * 1e6
        self.confirm = confirm
        self.counts: dict[str, int] = dict.fromkeys(
            (DUPLICATE, LATE, OUTLIERS, REBOOT, STEP_BACK, STEP_FORWARD), 0
        )
        self._last: int | None = None  # the track's latest time
        self._steps: deque[int] = deque(maxlen=STEPS_KEPT)  # the track's latest steps (µs)
        self._typical_us = 0.0  # their median
        self._n_steps = 0
        self._last_arrival = 0.0
        self._held: list[tuple[int, T]] = []

    def reset(self) -> None:
        """Forget the track (a new vehicle, a new flight): the next sample starts one."""
        self._last = None
        self._steps.clear()
        self._typical_us = 0.0
        self._held.clear()

    @property
    def step_limit_us(self) -> float:
        """The largest step that continues a track: ``max_gap_s``, or eight typical steps of a
        slow stream (a 1 Hz telemetry log is a track too)."""
        return max(self.max_gap_us, 8.0 * self._typical_us)

    def push(self, time_usec: int, now_s: float, sample: T) -> Verdict[T]:
        last = self._last
        if last is None:
            return self._pass(time_usec, now_s, sample)
        dt = time_usec - last
        limit = self.step_limit_us
        if 0 < dt <= limit or (dt > 0 and len(self._steps) < LEARN_STEPS):
            dropped = self._drop_held()
            v = self._pass(time_usec, now_s, sample)
            v.dropped = dropped
            if dropped:
                v.what = OUTLIERS
            return v
        if dt == 0:
            self.counts[DUPLICATE] += 1
            return Verdict(DUPLICATE)
        if -limit <= dt < 0 and not self._held:
            self.counts[LATE] += 1
            return Verdict(LATE)
        silent_s = now_s - self._last_arrival
        if dt > 0 and not self._held and silent_s >= min(limit, 0.1 * dt) / 1e6:
            return self._pass(time_usec, now_s, sample)  # a real gap: the link was quiet too
        return self._hold(time_usec, now_s, sample)

    def _pass(self, time_usec: int, now_s: float, sample: T) -> Verdict[T]:
        if self._last is not None:
            self._steps.append(time_usec - self._last)
            self._n_steps += 1
            if self._n_steps < STEPS_KEPT or self._n_steps % 4 == 1:  # every few is plenty
                self._typical_us = float(statistics.median(self._steps))
        self._last = time_usec
        self._last_arrival = now_s
        return Verdict(PASS, [sample])

    def _drop_held(self) -> int:
        n = len(self._held)
        if n:
            self.counts[OUTLIERS] += n
            self._held.clear()
        return n

    def _hold(self, time_usec: int, now_s: float, sample: T) -> Verdict[T]:
        held = self._held
        dropped = 0
        if held and not 0 < time_usec - held[-1][0] <= self.step_limit_us:
            dropped = self._drop_held()  # not one track either: start a new candidate
        held.append((time_usec, sample))
        if len(held) < self.confirm:
            return Verdict(OUTLIERS if dropped else HELD, dropped=dropped)
        assert self._last is not None
        old, new = self._last, held[0][0]
        what = REBOOT if new < old - self.reboot_us else (STEP_BACK if new < old else STEP_FORWARD)
        self.counts[what] += 1
        samples = [s for _, s in held]
        self._last = held[-1][0]
        self._last_arrival = now_s
        held.clear()
        return Verdict(what, samples, old, new, dropped)
