"""IMU samples from MAVLink messages: the one edge where MAVLink's units become SI.

Every path (live link, tlog reading for training and evaluation, replay) turns a pymavlink message
into an :class:`ImuSample` with :func:`decode_imu`, so all of them see the same numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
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
    if kind == "HIGHRES_IMU":
        t = int(msg.time_usec)
        accel = (float(msg.xacc), float(msg.yacc), float(msg.zacc))
        gyro = (float(msg.xgyro), float(msg.ygyro), float(msg.zgyro))
        mag = (float(msg.xmag), float(msg.ymag), float(msg.zmag))
    elif kind == "RAW_IMU" or kind.startswith("SCALED_IMU"):
        t = int(msg.time_usec) if kind == "RAW_IMU" else int(msg.time_boot_ms) * 1000
        accel = (mg_to_accel(msg.xacc), mg_to_accel(msg.yacc), mg_to_accel(msg.zacc))
        gyro = (mrads_to_gyro(msg.xgyro), mrads_to_gyro(msg.ygyro), mrads_to_gyro(msg.zgyro))
        mag = (mgauss_to_mag(msg.xmag), mgauss_to_mag(msg.ymag), mgauss_to_mag(msg.zmag))
    else:
        return None
    _check(kind, accel, MAX_ACCEL_MSS, "acceleration")
    _check(kind, gyro, MAX_GYRO_RADS, "angular rate")
    _check(kind, mag, MAX_MAG_GAUSS, "magnetic field")
    if t < 0:
        raise ImuDecodeError(f"{kind}: negative time")
    return ImuSample(t, accel, gyro, mag, kind, int(msg.get_srcSystem()))


def _check(kind: str, values: tuple[float, float, float], limit: float, what: str) -> None:
    for v in values:
        if not math.isfinite(v) or abs(v) > limit:
            raise ImuDecodeError(f"{kind}: {what} {v!r} is not a plausible measurement")
