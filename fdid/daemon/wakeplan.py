"""When the live loop next needs to wake: at the IMU sample that completes the model's next window.

A 200 Hz stream arrives as 100–200 datagrams a second, and waking for each costs more CPU on a
small machine than the work they carry (a wake-up of a sleeping process, and the models running
on cold caches). Nothing is due between two windows, so the loop may sleep until the sample that
completes the next window should arrive and then take everything the kernel buffered meanwhile
in one go. The alert latency is unchanged: the loop wakes when that sample arrives (or, if it is
late, waits for it as before).

When a sample should arrive comes from the stream itself: ``offset_s`` is the least
``arrival − vehicle time`` seen lately (the freshest sample of a read), leaking upwards slowly so
that it follows a link whose delay grows. It restarts when the two clocks jump apart (a vehicle
reboot, a replay started again). Samples that travel in groups (two IMU samples to a packet)
arrive later than that for all but the last of a group; the loop then wakes a second time, for
the sample, as it would without the plan. (Learning that lateness was tried: on a busy machine
it learnt the jitter's tail and added 6 ms of alert latency, for 50 wake-ups a second instead of
about 100.)
"""

from __future__ import annotations

from dataclasses import dataclass

MAX_HOLD_S = 0.025  # never sleep longer than this (timers, a link that went quiet)
MIN_HOLD_S = 0.001  # not worth a sleep
LATE_S = 0.0005  # wake this long after the sample's expected arrival
LEAK_S = 20e-6  # per sample: the offset may rise by 4 ms a second at 200 Hz
RESTART_S = 0.5  # a jump of the clocks' offset by more than this restarts the estimate
MAX_BATCH = 64  # a read with more chunks than this: a backlog or a flood; do not hold


@dataclass
class WakePlan:
    """``observe`` every IMU sample with the time of the read that brought it; ``hold_s`` says
    how long the loop may sleep before waiting for input again (0: do not sleep)."""

    offset_s: float | None = None

    def observe(self, time_usec: int, now_s: float) -> None:
        d = now_s - time_usec * 1e-6
        off = self.offset_s
        if off is None or abs(d - off) > RESTART_S:
            self.offset_s = d
        else:
            self.offset_s = min(off + LEAK_S, d)

    def reset(self) -> None:
        self.offset_s = None

    def hold_s(self, due_usec: float | None, now_s: float, last_batch: int) -> float:
        """Seconds to sleep so as to wake when the sample at vehicle time ``due_usec`` should
        have arrived; 0 when unknown, already due, or while the input is backlogged."""
        if due_usec is None or self.offset_s is None or last_batch > MAX_BATCH:
            return 0.0
        hold = due_usec * 1e-6 + self.offset_s + LATE_S - now_s
        if hold < MIN_HOLD_S:
            return 0.0
        return min(hold, MAX_HOLD_S)
