"""What the chaos relay does to the vehicle's stream: one :class:`Disturbance` per row of the
chaos bench. Each sees every datagram the vehicle sends, with the vehicle time it carries
(flight seconds, the vehicle's own clock before anything is restamped), and says what goes on to
the daemon in its place; it may send more (an impostor's frames, a flood, random bytes from new
ports) through the :class:`Injector` it is given.

Times are flight seconds (0 at the vehicle's first sample) so a row reads "3 s of link loss ending
0.25 s before the onset at 6 s". All randomness is seeded: a row is the same each time.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field
from typing import Protocol

from fdid.bench.chaos_frames import HIGHRES_IMU, Frame


class Injector(Protocol):
    """Where a disturbance's extra datagrams go."""

    def inject(self, data: bytes) -> None:
        """To the daemon from the relay's own port (the vehicle's, as the daemon sees it)."""

    def from_new_port(self, data: bytes) -> None:
        """To the daemon from a new source port, used once."""


class Disturbance:
    """The undisturbed stream: everything passes. Subclasses override :meth:`vehicle`."""

    name = "undisturbed"

    def vehicle(self, data: bytes, frame: Frame | None, t_s: float, out: Injector) -> list[bytes]:
        """What goes on to the daemon in place of the vehicle's ``data`` (flight time ``t_s``)."""
        return [data]

    def back(self, t_s: float) -> bool:
        """Whether the daemon's datagrams reach the vehicle at flight time ``t_s``."""
        return True

    def to_vehicle_usec(self, seen_usec: int) -> int:
        """The vehicle's own time of a time the daemon saw (restamping rows map it back)."""
        return seen_usec


@dataclass
class LinkLoss(Disturbance):
    """Nothing passes, either way, from ``start_s`` to ``end_s``."""

    start_s: float
    end_s: float
    name: str = "link loss"
    dropped: int = 0

    def vehicle(self, data: bytes, frame: Frame | None, t_s: float, out: Injector) -> list[bytes]:
        if self.start_s <= t_s < self.end_s:
            self.dropped += 1
            return []
        return [data]

    def back(self, t_s: float) -> bool:
        return not self.start_s <= t_s < self.end_s


@dataclass
class Restamp(Disturbance):
    """From ``at_s`` on, every time field ``shift_usec`` earlier (negative: later), or shifted so
    that the first is ``reboot_to_usec``; with ``restart_seq`` the MAVLink sequence starts again
    at 0 as well: a vehicle reboot. Without it, a clock step."""

    at_s: float
    shift_usec: int = 0
    restart_seq: bool = False
    reboot_to_usec: int | None = None  # instead of a shift: the time the first frame gets
    name: str = "restamp"
    _seq: int = 0
    _switched_usec: int | None = None  # the first restamped time, in the daemon's clock

    def vehicle(self, data: bytes, frame: Frame | None, t_s: float, out: Injector) -> list[bytes]:
        if t_s < self.at_s or frame is None:
            return [data]
        t = frame.time_usec
        if t is not None:
            if self._switched_usec is None and self.reboot_to_usec is not None:
                self.shift_usec = t - self.reboot_to_usec
            frame = frame.with_time_usec(t - self.shift_usec)
            if self._switched_usec is None:
                self._switched_usec = t - self.shift_usec
        if self.restart_seq:
            frame = frame.with_seq(self._seq)
            self._seq += 1
        return [frame.pack()]

    def to_vehicle_usec(self, seen_usec: int) -> int:
        s = self._switched_usec
        return seen_usec + self.shift_usec if s is not None and seen_usec >= s - 1000 else seen_usec


@dataclass
class StrayFrames(Disturbance):
    """About ``rate_hz`` extra HIGHRES_IMU frames a second from the vehicle's ids, copies of its
    own stamped near zero, with random sequence numbers (issue 18, item 2)."""

    imu_hz: float
    rate_hz: float = 11.0
    from_s: float = 1.5
    seed: int = 2
    name: str = "stray frames"
    sent: int = 0
    _n: int = 0
    _rnd: random.Random = field(default_factory=random.Random)

    def __post_init__(self) -> None:
        self._rnd = random.Random(self.seed)

    def vehicle(self, data: bytes, frame: Frame | None, t_s: float, out: Injector) -> list[bytes]:
        if frame is not None and frame.msgid == HIGHRES_IMU and t_s >= self.from_s:
            self._n += 1
            if self._n % max(1, round(self.imu_hz / self.rate_hz)) == 0:
                stray = frame.with_time_usec(1000 + 1000 * (self.sent % 50))
                out.inject(stray.with_seq(self._rnd.randrange(256)).pack())
                self.sent += 1
        return [data]


@dataclass
class Duplicate(Disturbance):
    """Every datagram twice (a router loop)."""

    name: str = "duplicated stream"

    def vehicle(self, data: bytes, frame: Frame | None, t_s: float, out: Injector) -> list[bytes]:
        return [data, data]


@dataclass
class Reorder(Disturbance):
    """A share ``p`` of the IMU samples (HIGHRES_IMU) sent after the next one (a swap)."""

    p: float = 0.1
    seed: int = 3
    name: str = "reordered frames"
    swapped: int = 0
    _held: bytes | None = None
    _rnd: random.Random = field(default_factory=random.Random)

    def __post_init__(self) -> None:
        self._rnd = random.Random(self.seed)

    def vehicle(self, data: bytes, frame: Frame | None, t_s: float, out: Injector) -> list[bytes]:
        if frame is None or frame.msgid != HIGHRES_IMU:
            return [data]
        if self._held is not None:
            held, self._held = self._held, None
            return [data, held]
        if self._rnd.random() < self.p:
            self._held = data
            self.swapped += 1
            return []
        return [data]


@dataclass
class Flood(Disturbance):
    """``per_s`` other messages a second (ATTITUDE from another system on the same link), sent
    in bursts with each of the vehicle's IMU samples."""

    imu_hz: float
    per_s: float = 10_000.0
    from_s: float = 1.0
    system_id: int = 2
    name: str = "flood"
    sent: int = 0
    _frames: list[bytes] = field(default_factory=list)

    def __post_init__(self) -> None:
        payload = bytes(range(1, 29))  # ATTITUDE's 28 bytes, none zero (no truncation)
        self._frames = [Frame(s, self.system_id, 1, 30, payload).pack() for s in range(256)]

    def vehicle(self, data: bytes, frame: Frame | None, t_s: float, out: Injector) -> list[bytes]:
        if frame is not None and frame.msgid == HIGHRES_IMU and t_s >= self.from_s:
            n = round(self.per_s / self.imu_hz)
            for _ in range(n):
                out.inject(self._frames[self.sent & 0xFF])
                self.sent += 1
        return [data]


@dataclass
class RandomPorts(Disturbance):
    """``per_s`` datagrams of random bytes a second, each from a new source port."""

    imu_hz: float
    per_s: float = 1000.0
    from_s: float = 1.0
    seed: int = 4
    name: str = "random bytes, rotating ports"
    sent: int = 0
    _rnd: random.Random = field(default_factory=random.Random)

    def __post_init__(self) -> None:
        self._rnd = random.Random(self.seed)

    def vehicle(self, data: bytes, frame: Frame | None, t_s: float, out: Injector) -> list[bytes]:
        if frame is not None and frame.msgid == HIGHRES_IMU and t_s >= self.from_s:
            for _ in range(max(1, round(self.per_s / self.imu_hz))):
                out.from_new_port(self._rnd.randbytes(self._rnd.randrange(1, 300)))
                self.sent += 1
        return [data]


@dataclass
class Impostor(Disturbance):
    """A second sender with the vehicle's ids: after each of the vehicle's IMU samples one of its
    own, stamped ``offset_usec`` later, rotating at ``gyro_rads``, numbered by its own sequence
    (unsigned, even when the relay signs the vehicle's frames)."""

    from_s: float = 2.0
    offset_usec: int = 2500
    gyro_rads: tuple[float, float, float] = (6.0, -6.0, 6.0)
    name: str = "impostor"
    sent: int = 0
    _seq: int = 77

    def vehicle(self, data: bytes, frame: Frame | None, t_s: float, out: Injector) -> list[bytes]:
        if frame is not None and frame.msgid == HIGHRES_IMU and t_s >= self.from_s:
            t = frame.time_usec or 0
            fake = frame.with_time_usec(t + self.offset_usec).with_gyro_rads(self.gyro_rads)
            out.inject(fake.with_seq(self._seq).pack())
            self._seq += 1
            self.sent += 1
        return [data]


@dataclass
class Cycle(Disturbance):
    """For the soak: each of ``parts`` in turn, ``on_s`` seconds each, with ``off_s`` of clean
    stream after it, over and over."""

    parts: list[Disturbance]
    on_s: float = 5.0
    off_s: float = 5.0
    name: str = "cycle"

    def _current(self, t_s: float) -> Disturbance | None:
        period = self.on_s + self.off_s
        k, phase = divmod(t_s, period)
        return self.parts[int(k) % len(self.parts)] if phase < self.on_s else None

    def vehicle(self, data: bytes, frame: Frame | None, t_s: float, out: Injector) -> list[bytes]:
        d = self._current(t_s)
        return [data] if d is None else d.vehicle(data, frame, t_s, out)

    def back(self, t_s: float) -> bool:
        d = self._current(t_s)
        return True if d is None else d.back(t_s)
