"""Two senders claiming one vehicle, told apart by their MAVLink sequence numbers.

Every MAVLink sender numbers its frames 0..255 in turn, so one vehicle's frames (those the daemon
reads, with the others it skips in between) advance its number by a few each time. An impostor
that copies the vehicle's system and component ids has a counter of its own: interleaved, the two
make two *lanes* of small steps. Each frame goes to the lane it continues (the smaller forward
step, within ``window``); the lane that was there first is the vehicle's, and frames of the other
are not used. A lane that goes quiet while the other goes on (a reboot, a long drop) gives way to
it after ``switch_after`` frames. Without MAVLink 2 signing this is a heuristic: an impostor that
was there before the vehicle would be taken for it (``signing.require`` is the cure).
"""

from __future__ import annotations

from dataclasses import dataclass

MAIN, OTHER, HOLD, DUPLICATE, SWITCHED = "main", "other", "hold", "duplicate", "switched"
AMBIGUOUS, LATE = "ambiguous", "late"
LATE_BY = 8  # a frame at most this far behind the main lane's latest is a late one of its own
OTHER_FORGOTTEN_AFTER = 512  # frames with none of the other lane: it has gone


@dataclass
class LaneStats:
    """What :class:`SeqLanes` sorted out: frames of the other lane, repeated frames, switches."""

    other: int = 0
    duplicates: int = 0
    late: int = 0  # frames of the vehicle's that came after newer ones (reordered on the way)
    switches: int = 0
    ambiguous: int = 0  # frames either sender could have sent, while both were sending
    swaps: int = 0  # the lanes found crossed (the vehicle's frames in the other) and put right


class SeqLanes:
    """``frame(seq)`` per frame of the watched vehicle's ids (every one, those the daemon skips
    too: the framer reports them) → MAIN (use it), OTHER (another sender's: drop it), HOLD
    (another lane while the main one is quiet: keep it until it is known whose), DUPLICATE (a
    frame seen again: drop it), LATE (a few behind the vehicle's latest: one of its own that came
    out of order; drop it, its sample is older than one already used), AMBIGUOUS (while two
    senders are both sending, a frame either could have sent: drop it), SWITCHED (the other lane
    took over: use it and those held, and the caller should say so).

    A frame continues the lane whose latest number it follows most closely (within ``window``,
    for frames lost on the way); one that follows neither starts the other lane. While the main
    lane is quiet the other lane's frames are held: if the main lane goes on, they were another
    sender's; if not for ``switch_after`` frames (a reboot, a long loss), the other lane is the
    vehicle, and nothing was lost."""

    def __init__(self, window: int = 32, switch_after: int = 8) -> None:
        self.window = window
        self.switch_after = switch_after
        self.stats = LaneStats()
        self._last: list[int | None] = [None, None]  # main lane, other lane
        self._misses = 0  # frames of the other lane since the main lane's last
        self._run_other = 0  # frames of the other lane that continued it
        self._interleaved = 0  # frames of the main lane since the other lane began
        self._since_other = 0  # frames since the other lane's latest

    @property
    def conflict(self) -> bool:
        """Both lanes are going on (frames of the other lane continue it while the main lane
        does too): two senders, not one that restarted."""
        return self._run_other >= 3 and self._interleaved >= 3

    def frame(self, seq: int, imu: bool = False) -> str:
        """``imu``: the frame is an IMU message. While two senders are sending, a lane that
        carries anything else (heartbeats, the messages the daemon skips) is the vehicle's: an
        injector sends what it wants the daemon to believe, the vehicle sends everything."""
        last = self._last
        if last[0] is None:
            last[0] = seq
            return MAIN
        self._since_other += 1
        if last[1] is not None and self._since_other > OTHER_FORGOTTEN_AFTER:
            last[1] = None  # an other lane that has gone quiet is forgotten
            self._run_other = self._interleaved = 0
        d = [(seq - x) & 0xFF if x is not None else 256 for x in last]
        if d[0] == 0:  # the main lane's number again: a copy, or another sender on it
            if last[1] is None:
                self.stats.duplicates += 1
                return DUPLICATE
            self.stats.other += 1
            return OTHER
        if d[1] == 0:  # the other lane's number: the vehicle's next if it continues its lane
            if imu or d[0] > self.window:  # and is not an IMU frame, which could be either's
                self.stats.other += 1
                return OTHER
            d[1] = 256
        if d[0] >= 256 - LATE_BY and last[1] is None:
            self.stats.late += 1  # just behind the vehicle's latest: one of its own, reordered
            return LATE
        fits = [x <= self.window for x in d]
        if fits[0] and fits[1]:
            if imu and self.conflict and abs(d[0] - d[1]) <= 1:  # either's next: not used,
                self.stats.ambiguous += 1  # but the lane further behind moves up to it, so the
                last[0 if d[0] > d[1] else 1] = seq  # lanes stay the two latest numbers
                return AMBIGUOUS
            lane = 0 if d[0] <= d[1] or (not imu and self.conflict) else 1
        elif fits[0] or fits[1]:
            lane = 0 if fits[0] else 1
        else:  # follows neither: a new other lane
            lane = 1
            last[1], self._run_other, self._interleaved = None, 0, 0
        if lane == 1:
            self._since_other = 0
        if lane == 1 and last[1] is not None:
            self._run_other += 1
        if lane == 1 and not imu and self.conflict:  # the vehicle's lane: the lanes were crossed
            last[0], last[1] = seq, last[0]
            self._misses = 0
            self.stats.swaps += 1
            return MAIN
        last[lane] = seq
        if lane == 0:
            self._misses = 0
            if last[1] is not None:
                self._interleaved += 1
            return MAIN
        self._misses += 1
        if self._misses >= self.switch_after:  # the main lane went quiet: this one is the vehicle
            self._last = [seq, None]
            self._misses = self._run_other = self._interleaved = 0
            self.stats.switches += 1
            return SWITCHED
        if self._interleaved == 0:
            return HOLD
        self.stats.other += 1
        return OTHER
