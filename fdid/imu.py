"""IMU samples from MAVLink messages: the one edge where MAVLink's units become SI.

Every path (live link, tlog reading for training and evaluation, replay) turns a pymavlink message
into an :class:`ImuSample` with :func:`decode_imu`, so all of them see the same numbers.
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from operator import itemgetter
from typing import Any

from fdid.units import mg_to_accel, mgauss_to_mag, mrads_to_gyro

# preference order of ``auto``: floats in SI first, then the integer messages
IMU_SOURCES: tuple[str, ...] = (
    "HIGHRES_IMU",
    "RAW_IMU",
    "SCALED_IMU",
    "SCALED_IMU2",
    "SCALED_IMU3",
)
IMU_MSG_IDS = {
    "HIGHRES_IMU": 105,
    "RAW_IMU": 27,
    "SCALED_IMU": 26,
    "SCALED_IMU2": 116,
    "SCALED_IMU3": 129,
}
# physical plausibility: beyond these a value is corrupt, not a measurement (±16 g, ±2000 °/s
# sensors; a few times the Earth's field)
MAX_ACCEL_MSS = 16.5 * 9.80665
MAX_GYRO_RADS = math.radians(2100.0)
MAX_MAG_GAUSS = 8.0
# the three sensors of a sample: (name in messages, channels of :meth:`ImuSample.values`, limit)
GROUPS: tuple[tuple[str, tuple[int, int, int], float], ...] = (
    ("acceleration", (0, 1, 2), MAX_ACCEL_MSS),
    ("angular rate", (3, 4, 5), MAX_GYRO_RADS),
    ("magnetic field", (6, 7, 8), MAX_MAG_GAUSS),
)
ALL_GROUPS = (True, True, True)


def required_groups(channels: Iterable[int] | None) -> tuple[bool, bool, bool]:
    """Which of accel, gyro, mag a model reading ``channels`` (indices into the nine) needs;
    None: all three. A sensor no model reads never rejects a sample (an autopilot may fill it
    with anything: ArduPilot's HIGHRES_IMU magnetometer, for one)."""
    if channels is None:
        return ALL_GROUPS
    used = {int(c) for c in channels}
    a, g, m = (bool(used.intersection(ch)) for _, ch, _ in GROUPS)
    return (a, g, m)


@dataclass(frozen=True, slots=True)
class ImuSample:
    """One IMU reading in SI, stamped with vehicle time (µs since boot)."""

    time_usec: int
    accel_mss: tuple[float, float, float]
    gyro_rads: tuple[float, float, float]
    mag_gauss: tuple[float, float, float]
    source: str
    system_id: int = 0

    def values(self) -> tuple[float, ...]:
        """The nine channels in the fixed order accel xyz, gyro xyz, mag xyz."""
        return (*self.accel_mss, *self.gyro_rads, *self.mag_gauss)


class ImuDecodeError(ValueError):
    """The message is an IMU message but its contents are not a usable measurement."""


def decode_imu(msg: Any) -> ImuSample | None:
    """A pymavlink IMU message → :class:`ImuSample`; None for other message types.

    Raises :class:`ImuDecodeError` for NaN, infinities and physically impossible values, so the
    caller can count and log them instead of feeding them to the models.
    """
    kind = msg.get_type()
    if kind in ("HIGHRES_IMU", "RAW_IMU"):
        t = msg.time_usec
    elif kind.startswith("SCALED_IMU"):
        t = int(msg.time_boot_ms) * 1000
    else:
        return None
    return _sample(kind, t, *(getattr(msg, f) for f in _NINE), int(msg.get_srcSystem()))


_NINE = ("xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro", "xmag", "ymag", "zmag")


def _sample(
    kind: str,
    t: Any,
    *v: Any,
    required: tuple[bool, bool, bool] = ALL_GROUPS,
    suspect: Callable[[str, str], None] | None = None,
) -> ImuSample:
    """The one conversion of every path: MAVLink's fields (time, nine channels, system id) →
    a checked :class:`ImuSample` in SI.

    A sensor in ``required`` with a NaN, infinite or impossible value rejects the sample
    (:class:`ImuDecodeError`); one not required is only reported to ``suspect`` (as
    ``("KIND sensor", text)``)."""
    if kind == "HIGHRES_IMU":
        accel = (float(v[0]), float(v[1]), float(v[2]))
        gyro = (float(v[3]), float(v[4]), float(v[5]))
        mag = (float(v[6]), float(v[7]), float(v[8]))
    else:
        accel = (mg_to_accel(v[0]), mg_to_accel(v[1]), mg_to_accel(v[2]))
        gyro = (mrads_to_gyro(v[3]), mrads_to_gyro(v[4]), mrads_to_gyro(v[5]))
        mag = (mgauss_to_mag(v[6]), mgauss_to_mag(v[7]), mgauss_to_mag(v[8]))
    for values, req, (what, _, limit) in zip((accel, gyro, mag), required, GROUPS, strict=True):
        problem = _check(kind, values, limit, what)
        if problem is not None:
            if req:
                raise ImuDecodeError(problem)
            if suspect is not None:
                suspect(f"{kind} {what}", problem)
    t = int(t)
    if t < 0:
        raise ImuDecodeError(f"{kind}: negative time")
    return ImuSample(t, accel, gyro, mag, kind, v[9])


class FrameImuDecoder:
    """IMU samples straight from CRC-checked MAVLink frames, without pymavlink's message objects
    (and its second CRC check in Python): the payload layout (wire order, MAVLink 2's trailing
    zeros restored) comes from the dialect's message classes, the conversion is
    :func:`decode_imu`'s, so the samples are the same (``tests/test_imu_decode.py`` checks).

    ``channels``: the channels the models read (None: all nine). A sensor outside them is still
    checked, and what looks wrong is counted in :attr:`suspect` (per message and sensor, the
    first text kept in :attr:`suspect_notes`), but never rejects a sample."""

    def __init__(self, mavlink_map: dict[int, Any], channels: Iterable[int] | None = None) -> None:
        self.required = required_groups(channels)
        self.suspect: Counter[str] = Counter()
        self.suspect_notes: dict[str, str] = {}
        # message id → (name, payload struct, picks the time field and the nine from the wire)
        self._layout: dict[int, tuple[str, struct.Struct, Callable[[tuple], tuple]]] = {}
        for name, mid in IMU_MSG_IDS.items():
            cls = mavlink_map[mid]
            wire = list(cls.ordered_fieldnames)
            time_field = "time_boot_ms" if name.startswith("SCALED_IMU") else "time_usec"
            pick = itemgetter(*(wire.index(f) for f in (time_field, *_NINE)))
            self._layout[mid] = (name, cls.unpacker, pick)

    def decode(self, frame: bytes, msg_id: int, mavlink1: bool) -> ImuSample | None:
        """One whole frame (header, payload, CRC, any signature) of message ``msg_id``."""
        layout = self._layout.get(msg_id)
        if layout is None:
            return None
        kind, st, pick = layout
        head = 6 if mavlink1 else 10
        payload = frame[head : head + frame[1]]
        size = st.size
        if len(payload) != size:  # MAVLink 2 drops trailing zeros; extensions we do not know
            payload = (payload + bytes(size))[:size]
        t, *nine = pick(st.unpack(payload))
        if kind.startswith("SCALED_IMU"):
            t = int(t) * 1000
        sysid = frame[3] if mavlink1 else frame[5]
        return _sample(kind, t, *nine, sysid, required=self.required, suspect=self._suspect)

    def _suspect(self, name: str, problem: str) -> None:
        if name not in self.suspect_notes:
            self.suspect_notes[name] = problem
        self.suspect[name] += 1


def _check(kind: str, values: tuple[float, float, float], limit: float, what: str) -> str | None:
    """What is wrong with one sensor's three values, or None."""
    for v in values:
        if not math.isfinite(v) or abs(v) > limit:
            return f"{kind}: {what} {v!r} is not a plausible measurement"
    return None
