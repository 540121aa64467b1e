"""SI ↔ MAVLink unit conversion for IMU messages: the edge where MAVLink's mG, mrad/s and mgauss
become m/s², rad/s and gauss. The simulator encodes with these functions and the daemon decodes with
them, so both sides agree by construction."""

from __future__ import annotations

import numpy as np

GRAVITY_MSS = 9.80665
INT16_MAX = 32767


_MG_PER_MSS = 1000.0 / GRAVITY_MSS
MG_PER_MSS = _MG_PER_MSS


def accel_to_mg(accel_mss: float) -> int:
    """m/s² → milli-g, rounded and clamped to int16 (MAVLink's SCALED_IMU/RAW_IMU fields)."""
    v = round(accel_mss * _MG_PER_MSS)
    return INT16_MAX if v > INT16_MAX else (-INT16_MAX if v < -INT16_MAX else v)


def gyro_to_mrads(gyro_rads: float) -> int:
    """rad/s → mrad/s, clamped to int16 (±32.8 rad/s, about ±1877 °/s)."""
    v = round(gyro_rads * 1000.0)
    return INT16_MAX if v > INT16_MAX else (-INT16_MAX if v < -INT16_MAX else v)


def mag_to_mgauss(mag_gauss: float) -> int:
    """gauss → milligauss, clamped to int16."""
    v = round(mag_gauss * 1000.0)
    return INT16_MAX if v > INT16_MAX else (-INT16_MAX if v < -INT16_MAX else v)


def mg_to_accel(mg: float) -> float:
    """milli-g → m/s²."""
    return mg * GRAVITY_MSS / 1000.0


def mrads_to_gyro(mrads: float) -> float:
    """mrad/s → rad/s."""
    return mrads / 1000.0


def mgauss_to_mag(mgauss: float) -> float:
    """milligauss → gauss."""
    return mgauss / 1000.0


# one LSB of each integer MAVLink field, in SI: the quantisation a round trip may add
ACCEL_MG_LSB_MSS = GRAVITY_MSS / 1000.0
GYRO_MRADS_LSB_RADS = 1.0e-3
MAG_MGAUSS_LSB_GAUSS = 1.0e-3


def to_int16_units(values: np.ndarray, per_si: float) -> np.ndarray:
    """The array form of ``accel_to_mg`` (``per_si`` = ``MG_PER_MSS``), ``gyro_to_mrads`` and
    ``mag_to_mgauss`` (1000): ``values * per_si`` rounded half to even, as ``round``, and clamped
    to ±INT16_MAX; int64, the same integers element by element."""
    return np.clip(np.rint(values * per_si), -INT16_MAX, INT16_MAX).astype(np.int64)
