"""Building an IMU source's (N, 9) SI samples from the separate streams logs keep: accelerometer
and gyroscope logged apart (ArduPilot ACC/GYR and its batch sampler, PX4 sensor_accel and
sensor_gyro), a magnetometer at its own, slower rate."""

from __future__ import annotations

import numpy as np

from fdid.imu import MAX_ACCEL_MSS, MAX_GYRO_RADS, MAX_MAG_GAUSS
from fdid.tlog import ImuSeries


def pair_streams(
    t_a: np.ndarray, acc: np.ndarray, t_g: np.ndarray, gyr: np.ndarray, max_gap_usec: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Accelerometer samples with the gyroscope interpolated (linearly) to their times; only
    where a gyro sample lies within ``max_gap_usec`` on each side. (M,) µs, (M, 3), (M, 3)."""
    oa, og = np.argsort(t_a, kind="stable"), np.argsort(t_g, kind="stable")
    t_a, acc, t_g, gyr = t_a[oa], acc[oa], t_g[og], gyr[og]
    if len(t_a) == 0 or len(t_g) == 0:
        return np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3))
    j = np.searchsorted(t_g, t_a, side="left")
    after = np.clip(j, 0, len(t_g) - 1)
    before = np.clip(j - 1, 0, len(t_g) - 1)
    exact = t_g[after] == t_a
    near = (np.abs(t_g[after] - t_a) <= max_gap_usec) & (np.abs(t_a - t_g[before]) <= max_gap_usec)
    ok = exact | (near & (j > 0) & (j < len(t_g)))
    tf = t_g.astype(np.float64)
    g = np.stack([np.interp(t_a[ok].astype(np.float64), tf, gyr[:, k]) for k in range(3)], 1)
    return t_a[ok], acc[ok], g


def hold(t_src: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``values`` (K, 3) held from each of their times ``t_src`` to the next, at times ``t``;
    zeros before the first (as HIGHRES_IMU carries zeros without a magnetometer)."""
    out = np.zeros((len(t), 3))
    if len(t_src) == 0:
        return out
    o = np.argsort(t_src, kind="stable")
    i = np.searchsorted(t_src[o], t, side="right") - 1
    have = i >= 0
    out[have] = values[o][i[have]]
    return out


def series(
    name: str,
    time_usec: np.ndarray,
    accel_mss: np.ndarray,
    gyro_rads: np.ndarray,
    mag_gauss: np.ndarray | None = None,
) -> ImuSeries:
    """An :class:`ImuSeries` in time order (stable), rows the daemon would reject (accelerometer
    or gyroscope not finite or beyond ±16 g, ±2000 °/s: :func:`fdid.imu.decode_imu`'s limits, or
    a negative time) dropped and counted. The magnetometer, which no model reads, never rejects
    a row (as in the daemon): one that is not finite or beyond 8 gauss is carried as zeros."""
    mag = np.zeros_like(accel_mss) if mag_gauss is None else np.array(mag_gauss, np.float64)
    with np.errstate(invalid="ignore"):
        mag[~np.all(np.isfinite(mag) & (np.abs(mag) <= MAX_MAG_GAUSS), axis=1)] = 0.0
    values = np.concatenate([accel_mss, gyro_rads, mag], axis=1).astype(np.float64)
    t = np.asarray(time_usec, np.int64)
    ok = np.all(np.isfinite(values), axis=1) & (t >= 0)
    with np.errstate(invalid="ignore"):
        ok &= np.all(np.abs(values[:, 0:3]) <= MAX_ACCEL_MSS, axis=1)
        ok &= np.all(np.abs(values[:, 3:6]) <= MAX_GYRO_RADS, axis=1)
    t, values = t[ok], values[ok]
    order = np.argsort(t, kind="stable")
    return ImuSeries(name, t[order], values[order], 1, int(np.sum(~ok)))
