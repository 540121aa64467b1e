"""Reading at the models' pace: between two windows the live loop sleeps until the data that
completes the next window should have arrived, then reads everything the kernel kept meanwhile.

Why: a decision can change only when a window is complete (every ``stride`` grid rows, 20 ms
for the shipped bundles), but a vehicle sends a datagram or a burst every few milliseconds, and
on a small or virtual CPU each wake-up costs more than the work it brings (caches, the vCPU's
halt and resume). Waking once a window instead of once a datagram halves the wake-ups of a 200 Hz
stream sent in 10 ms bursts and cuts a stream of separate datagrams by far more.

When to wake is learnt, not assumed: the offset of each window's arrival (wall clock) from its
vehicle time, measured only where the loop was waiting when it came (a read that found the data
already buffered says only that it came earlier). Every ``probe_every`` windows the loop does
not sleep, so the earliest arrivals of the last ``keep_s`` keep being measured while the clocks
drift. The wake is the earliest recent offset plus ``margin_s``: a window read late by the
plan is late by about that margin at most. No plan (read per datagram, as without a pacer):
before ``min_measured`` arrivals are measured, after a read that brought a backlog, while no
window has come for a few periods (a gap, a restart), and right after a plan was missed.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass


@dataclass
class PacerConfig:
    """The pacer's settings (defaults for a window every 10-40 ms)."""

    margin_s: float = 0.001  # wake this long after the earliest recent arrival's offset
    keep_s: float = 2.0  # arrivals older than this are forgotten
    probe_every: int = 25  # one window in this many is waited for, not slept towards
    min_measured: int = 3  # arrivals measured before any sleep
    max_sleep_s: float = 0.03  # never sleep longer (a stop flag, the timers)
    backlog_reads: int = 64  # a read that brought this many chunks: no sleep before the next
    blocked_s: float = 0.0003  # a wait longer than this was a wait: it measured an arrival


class ReadPacer:
    """``done(...)`` after each read, ``sleep_s(now)`` before each wait; see the module doc."""

    def __init__(self, config: PacerConfig | None = None) -> None:
        self.config = config or PacerConfig()
        self._offsets: deque[tuple[float, float]] = deque()  # (arrival wall s, offset s)
        self._window_usec: int | None = None
        self._window_wall = 0.0
        self._due: float | None = None  # wall time to wake at, or None: wait at once
        self._since_probe = 0
        self.counts = {"windows": 0, "measured": 0, "slept": 0, "missed": 0, "probes": 0}

    def done(
        self, now: float, waited_s: float, window_usec: int | None, period_s: float, chunks: int
    ) -> None:
        """One read finished at ``now`` after a wait of ``waited_s``; ``window_usec``: the
        vehicle time of the latest window the pipeline has reached (None: none yet);
        ``period_s``: the time between two windows; ``chunks``: datagrams or chunks read."""
        c = self.config
        if window_usec is None or window_usec == self._window_usec:
            if self._due is not None and now >= self._due:  # woke for a window still to come
                self.counts["missed"] += 1
                self._due = None  # wait for it: its arrival is measured
            elif now - self._window_wall > 3 * period_s:
                self._due = None  # no window for a while: a gap or a restart
            return
        new_track = self._window_usec is None or window_usec < self._window_usec
        self._window_usec, self._window_wall = window_usec, now
        self.counts["windows"] += 1
        if new_track:
            self._offsets.clear()  # a reboot or a clock step: offsets of another track
        offset = now - window_usec / 1e6
        if waited_s > c.blocked_s:  # the loop was waiting when it came: a true arrival
            self._offsets.append((now, offset))
            self.counts["measured"] += 1
        while self._offsets and now - self._offsets[0][0] > c.keep_s:
            self._offsets.popleft()
        self._since_probe += 1
        self._due = None
        if len(self._offsets) < c.min_measured or chunks >= c.backlog_reads:
            return
        if self._since_probe >= c.probe_every:
            self._since_probe = 0
            self.counts["probes"] += 1
            return
        earliest = min(o for _, o in self._offsets)
        self._due = window_usec / 1e6 + period_s + earliest + c.margin_s

    @property
    def arrivals(self) -> int:
        """Arrivals measured within the last ``keep_s`` (as of the latest window)."""
        return len(self._offsets)

    def sleep_s(self, now: float) -> float:
        """How long to sleep before waiting on the links (0: wait at once); each plan is slept
        towards once."""
        if self._due is None:
            return 0.0
        d = self._due - now
        if d <= 0:
            return 0.0
        self.counts["slept"] += 1
        return min(d, self.config.max_sleep_s)
