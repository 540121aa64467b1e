"""IMU model: true specific force and body rate, plus magnetometer, turned into what a MEMS IMU
reports: per-flight bias, white noise, rotor-speed-dependent vibration, range limits and
quantisation.

Noise is drawn in blocks from the flight's own generator so a seed gives the same samples, and so
the per-sample cost stays a few scalar operations (campaigns run at ≥ 50× real time).
``sample_block`` computes many samples at once with numpy, the same arithmetic in the same order
(a recording with no live link uses it: the inputs of a block are gathered first).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

GRAVITY_MSS = 9.80665
ACCEL_RANGE_MSS = 16.0 * GRAVITY_MSS
GYRO_RANGE_RADS = math.radians(2000.0)
ACCEL_LSB_MSS = 2.0 * ACCEL_RANGE_MSS / 65536.0  # 16-bit over ±16 g
GYRO_LSB_RADS = 2.0 * GYRO_RANGE_RADS / 65536.0  # 16-bit over ±2000 °/s
MAG_LSB_GAUSS = 1.0 / 1090.0  # HMC5883-class magnetometer at its default gain
MAG_RANGE_GAUSS = 8.0
# Earth's field at the bundled airfield (44.7 N, 93.1 W), NED, gauss
EARTH_FIELD_NED_GAUSS = (0.180, -0.004, 0.520)
_BLOCK = 1024


@dataclass(frozen=True)
class ImuSpec:
    """Error magnitudes (1-sigma) of one IMU."""

    accel_bias_mss: float = 0.08
    gyro_bias_rads: float = math.radians(0.4)
    mag_bias_gauss: float = 0.02
    accel_noise_mss: float = 0.04  # white noise per sample at 200 Hz; scaled by sqrt(rate / 200)
    gyro_noise_rads: float = math.radians(0.12)
    mag_noise_gauss: float = 0.003
    # vibration from propeller imbalance, per rotor, at hover speed (scales with speed squared)
    vib_accel_mss: float = 0.6
    vib_gyro_rads: float = math.radians(1.5)


@dataclass(slots=True)
class ImuBlock:
    """``n`` samples at once: (n, 3) arrays in SI, body FRD axes, quantised as ``ImuSample``'s."""

    accel_mss: np.ndarray
    gyro_rads: np.ndarray
    mag_gauss: np.ndarray
    temperature_degc: float

    @classmethod
    def quantised(
        cls, accel_mss: np.ndarray, gyro_rads: np.ndarray, mag_gauss: np.ndarray, temp: float
    ) -> ImuBlock:
        """From the sensor's true readings: each clipped to its range and rounded to its LSB."""
        return cls(
            quantise(accel_mss, ACCEL_RANGE_MSS, ACCEL_LSB_MSS),
            quantise(gyro_rads, GYRO_RANGE_RADS, GYRO_LSB_RADS),
            quantise(mag_gauss, MAG_RANGE_GAUSS, MAG_LSB_GAUSS),
            temp,
        )


@dataclass(slots=True)
class ImuSample:
    """One IMU sample in SI, body FRD axes, stamped with vehicle time."""

    time_usec: int
    accel_mss: tuple[float, float, float]
    gyro_rads: tuple[float, float, float]
    mag_gauss: tuple[float, float, float]
    temperature_degc: float


def body_from_ned(euler_rad: tuple[float, float, float], v: tuple[float, float, float]):
    """Rotate an NED vector into body axes (ZYX Euler angles)."""
    phi, theta, psi = euler_rad
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    x, y, z = v
    bx = ct * cp * x + ct * sp * y - st * z
    by = (sf * st * cp - cf * sp) * x + (sf * st * sp + cf * cp) * y + sf * ct * z
    bz = (cf * st * cp + sf * sp) * x + (cf * st * sp - sf * cp) * y + cf * ct * z
    return bx, by, bz


def body_from_ned_block(euler_rad: np.ndarray, v: tuple[float, float, float]) -> np.ndarray:
    """``body_from_ned`` for (n, 3) Euler angles: (n, 3), the same arithmetic in the same order."""
    phi, theta, psi = euler_rad[:, 0], euler_rad[:, 1], euler_rad[:, 2]
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    x, y, z = v
    bx = ct * cp * x + ct * sp * y - st * z
    by = (sf * st * cp - cf * sp) * x + (sf * st * sp + cf * cp) * y + sf * ct * z
    bz = (cf * st * cp + sf * sp) * x + (cf * st * sp - sf * cp) * y + cf * ct * z
    return np.stack((bx, by, bz), axis=1)


def quantise(x: np.ndarray, limit: float, lsb: float) -> np.ndarray:
    """Clip to ±``limit`` and round to a multiple of ``lsb`` (half to even, as ``round``); a zero
    is +0.0 as ``round(x) * lsb`` gives, never -0.0."""
    return np.rint(np.clip(x, -limit, limit) / lsb) * lsb + 0.0


class ImuModel:
    """One simulated IMU; ``sample`` is called at the IMU rate with the true state."""

    def __init__(
        self,
        rng: np.random.Generator,
        rate_hz: float,
        hover_speed_rads: float,
        spec: ImuSpec | None = None,
        temperature_degc: float = 35.0,
    ) -> None:
        s = spec or ImuSpec()
        self.spec = s
        self.rate_hz = rate_hz
        self._rng = rng
        self.accel_bias = tuple(float(x) for x in rng.normal(0.0, s.accel_bias_mss, 3))
        self.gyro_bias = tuple(float(x) for x in rng.normal(0.0, s.gyro_bias_rads, 3))
        self.mag_bias = tuple(float(x) for x in rng.normal(0.0, s.mag_bias_gauss, 3))
        scale = math.sqrt(rate_hz / 200.0)
        self._sigma = np.array(
            [s.accel_noise_mss * scale] * 3
            + [s.gyro_noise_rads * scale] * 3
            + [s.mag_noise_gauss] * 3
        )
        # each propeller's own imbalance: a direction and a size, drawn per flight
        self.imbalance = [float(x) for x in rng.uniform(0.4, 1.6, 4)]
        self._vib_dir = [tuple(float(x) for x in rng.normal(0.0, 1.0, 6)) for _ in range(4)]
        self._hover_w2 = hover_speed_rads**2
        self._phase = [float(x) for x in rng.uniform(0.0, 2.0 * math.pi, 4)]  # imbalance angle
        self._noise = np.empty((0, 9))
        self._rows: list[list[float]] | None = None  # self._noise as lists, for ``sample``
        self._k = 0
        self.temperature_degc = temperature_degc

    def _draw_noise(self) -> None:
        self._noise = self._rng.standard_normal((_BLOCK, 9)) * self._sigma
        self._rows = None
        self._k = 0

    def _next_noise(self) -> list[float]:
        if self._k >= len(self._noise):
            self._draw_noise()
        rows = self._rows
        if rows is None:
            rows = self._rows = self._noise.tolist()
        row = rows[self._k]
        self._k += 1
        return row

    def _noise_rows(self, n: int) -> np.ndarray:
        """The next ``n`` rows of noise, (n, 9): the draws ``_next_noise`` gives one by one."""
        parts = []
        while n > 0:
            if self._k >= len(self._noise):
                self._draw_noise()
            k = self._k
            take = min(n, len(self._noise) - k)
            parts.append(self._noise[k : k + take])
            self._k = k + take
            n -= take
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def _vibration_block(self, speeds: np.ndarray, phase: np.ndarray, vib: np.ndarray):
        """Each sample's six vibration terms (accel xyz, gyro xyz before their gains), (n, 6)."""
        v = np.zeros((len(speeds), 6))
        inv_w2 = 1.0 / self._hover_w2
        for i in range(4):
            w, gain = speeds[:, i], vib[:, i]
            on = (w > 0.0) & (gain > 0.0)
            if not on.any():
                continue
            amp = self.imbalance[i] * gain * w * w * inv_w2 * np.sin(phase[:, i] + self._phase[i])
            v = np.where(on[:, None], v + amp[:, None] * np.asarray(self._vib_dir[i]), v)
        return v

    def sample_block(
        self,
        specific_force_mss: np.ndarray,
        rate_rads: np.ndarray,
        field_body_gauss: np.ndarray,
        speeds_rads: np.ndarray,
        phase_rad: np.ndarray,
        vib_gain: np.ndarray,
    ) -> ImuBlock:
        """``sample`` for ``n`` instants at once (inputs (n, 3) and (n, 4)): the same values, from
        the same noise draws, as ``n`` calls of ``sample``."""
        s = self.spec
        n = self._noise_rows(len(specific_force_mss))
        v = self._vibration_block(speeds_rads, phase_rad, vib_gain)
        ab, gb = np.asarray(self.accel_bias), np.asarray(self.gyro_bias)
        accel = specific_force_mss + ab + n[:, 0:3] + s.vib_accel_mss * v[:, 0:3]
        gyro = rate_rads + gb + n[:, 3:6] + s.vib_gyro_rads * v[:, 3:6]
        mag = field_body_gauss + np.asarray(self.mag_bias) + n[:, 6:9]
        return ImuBlock.quantised(accel, gyro, mag, self.temperature_degc)

    def sample(
        self,
        time_usec: int,
        specific_force_mss: tuple[float, float, float],
        rate_rads: tuple[float, float, float],
        field_body_gauss: tuple[float, float, float],
        speeds_rads: list[float],
        phase_rad: list[float],
        vib_gain: list[float],
    ) -> ImuSample:
        """One sample. ``field_body_gauss`` is Earth's field in body axes (``body_from_ned``);
        ``vib_gain`` scales each rotor's imbalance (a damaged propeller shakes more)."""
        s = self.spec
        n = self._next_noise()
        v0 = v1 = v2 = v3 = v4 = v5 = 0.0
        inv_w2 = 1.0 / self._hover_w2
        for i in range(4):
            w = speeds_rads[i]
            gain = vib_gain[i]
            if w <= 0.0 or gain <= 0.0:
                continue
            amp = (
                self.imbalance[i] * gain * w * w * inv_w2 * math.sin(phase_rad[i] + self._phase[i])
            )
            d = self._vib_dir[i]
            v0 += amp * d[0]
            v1 += amp * d[1]
            v2 += amp * d[2]
            v3 += amp * d[3]
            v4 += amp * d[4]
            v5 += amp * d[5]
        ab, gb, mb = self.accel_bias, self.gyro_bias, self.mag_bias
        va, vg = s.vib_accel_mss, s.vib_gyro_rads
        f, w_, b = specific_force_mss, rate_rads, field_body_gauss
        # each channel clipped to its range and rounded to its LSB, written out (no helper call):
        # this runs 18 times per IMU sample
        al, gl, ml = ACCEL_RANGE_MSS, GYRO_RANGE_RADS, MAG_RANGE_GAUSS
        aq, gq, mq = ACCEL_LSB_MSS, GYRO_LSB_RADS, MAG_LSB_GAUSS
        x0 = f[0] + ab[0] + n[0] + va * v0
        x1 = f[1] + ab[1] + n[1] + va * v1
        x2 = f[2] + ab[2] + n[2] + va * v2
        accel = (
            round((al if x0 > al else (-al if x0 < -al else x0)) / aq) * aq,
            round((al if x1 > al else (-al if x1 < -al else x1)) / aq) * aq,
            round((al if x2 > al else (-al if x2 < -al else x2)) / aq) * aq,
        )
        x0 = w_[0] + gb[0] + n[3] + vg * v3
        x1 = w_[1] + gb[1] + n[4] + vg * v4
        x2 = w_[2] + gb[2] + n[5] + vg * v5
        gyro = (
            round((gl if x0 > gl else (-gl if x0 < -gl else x0)) / gq) * gq,
            round((gl if x1 > gl else (-gl if x1 < -gl else x1)) / gq) * gq,
            round((gl if x2 > gl else (-gl if x2 < -gl else x2)) / gq) * gq,
        )
        x0 = b[0] + mb[0] + n[6]
        x1 = b[1] + mb[1] + n[7]
        x2 = b[2] + mb[2] + n[8]
        mag = (
            round((ml if x0 > ml else (-ml if x0 < -ml else x0)) / mq) * mq,
            round((ml if x1 > ml else (-ml if x1 < -ml else x1)) / mq) * mq,
            round((ml if x2 > ml else (-ml if x2 < -ml else x2)) / mq) * mq,
        )
        return ImuSample(time_usec, accel, gyro, mag, self.temperature_degc)
