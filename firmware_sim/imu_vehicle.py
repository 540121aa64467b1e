"""The IMU of a designed vehicle: the F450's model (``imu.ImuModel``) plus what differs from one
airframe and autopilot to the next: a per-axis scale error, frame vibration at the rotors' first
two harmonics through a frame resonance, the autopilot's on-board low-pass filters (a 2-pole
Butterworth as ArduPilot's ``INS_GYRO_FILTER`` / ``INS_ACCEL_FILTER``), and a logger's time-stamp
jitter and dropped samples (``ImuTiming``).

The vibration is attenuated by the filter at its true frequency (the autopilot filters at the
sensor's kHz rate, before logging decimates), then sampled at the IMU rate, so what is above the
logging rate's Nyquist frequency folds down as in a real log. Truth, bias and noise go through the
same filter run at the IMU rate (its cut-off held below 0.4 of that rate).
"""

from __future__ import annotations

import math

import numpy as np

from firmware_sim.imu import (
    ACCEL_LSB_MSS,
    ACCEL_RANGE_MSS,
    GYRO_LSB_RADS,
    GYRO_RANGE_RADS,
    MAG_LSB_GAUSS,
    MAG_RANGE_GAUSS,
    ImuBlock,
    ImuModel,
    ImuSample,
    ImuSpec,
)

TWO_PI = 2.0 * math.pi
MAX_CUTOFF_SHARE = 0.4  # of the IMU rate: a digital biquad's cut-off stays below this
_BLOCK = 1024
TABLE_BINS = 512  # rotor-speed bins of the vibration gain table, 0..4x hover speed


def biquad_coefficients(sample_hz: float, cutoff_hz: float) -> tuple[float, ...] | None:
    """(b0, b1, b2, a1, a2) of a 2-pole Butterworth low-pass by the bilinear transform (as
    ArduPilot's ``LowPassFilter2p``); None for no filter."""
    if cutoff_hz <= 0.0:
        return None
    fc = min(cutoff_hz, MAX_CUTOFF_SHARE * sample_hz)
    ohm = math.tan(math.pi * fc / sample_hz)
    q = 2.0 * math.cos(math.pi / 4.0)
    c = 1.0 + q * ohm + ohm * ohm
    b0 = ohm * ohm / c
    return (b0, 2.0 * b0, b0, 2.0 * (ohm * ohm - 1.0) / c, (1.0 - q * ohm + ohm * ohm) / c)


def lowpass_gain(freq_hz: float, cutoff_hz: float) -> float:
    """Magnitude of a 2-pole Butterworth low-pass at ``freq_hz`` (1 with no filter)."""
    if cutoff_hz <= 0.0:
        return 1.0
    r = freq_hz / cutoff_hz
    return 1.0 / math.sqrt(1.0 + r**4)


def resonance_gain(freq_hz: float, frame_hz: float, damping: float) -> float:
    """A frame mode's amplification at ``freq_hz`` (1 for a rigid frame)."""
    if frame_hz <= 0.0:
        return 1.0
    r = freq_hz / frame_hz
    return 1.0 / math.sqrt((1.0 - r * r) ** 2 + (2.0 * damping * r) ** 2)


class VehicleImuModel(ImuModel):
    """``ImuModel`` with scale error, two vibration harmonics, a frame mode and low-pass filters.
    Its extra draws come after the base model's, from the same generator."""

    def __init__(
        self,
        rng: np.random.Generator,
        rate_hz: float,
        hover_speed_rads: float,
        spec: ImuSpec,
        temperature_degc: float,
        *,
        scale_error: float,
        blade_pass_ratio: float,
        frame_hz: float,
        frame_damping: float,
        gyro_filter_hz: float,
        accel_filter_hz: float,
    ) -> None:
        super().__init__(rng, rate_hz, hover_speed_rads, spec, temperature_degc)
        self.scale = tuple(float(x) for x in 1.0 + scale_error * rng.standard_normal(6))
        self._vib_dir2 = [tuple(float(x) for x in rng.normal(0.0, 1.0, 6)) for _ in range(4)]
        self._phase2 = [float(x) for x in rng.uniform(0.0, TWO_PI, 4)]
        self.blade_pass_ratio = blade_pass_ratio
        self.frame_hz, self.frame_damping = frame_hz, frame_damping
        self.gyro_filter_hz, self.accel_filter_hz = gyro_filter_hz, accel_filter_hz
        f_hover = math.sqrt(self._hover_w2) / TWO_PI
        # each harmonic's amplitude is the drawn one at hover; the frame mode moves it with speed
        self._norm1 = 1.0 / resonance_gain(f_hover, frame_hz, frame_damping)
        self._norm2 = blade_pass_ratio / resonance_gain(2.0 * f_hover, frame_hz, frame_damping)
        coeffs = [biquad_coefficients(rate_hz, accel_filter_hz)] * 3
        coeffs += [biquad_coefficients(rate_hz, gyro_filter_hz)] * 3
        self._coeffs = coeffs
        self._state: list[float] | None = None  # two delay elements per channel
        self._gain_table()

    def label(self) -> dict:
        """What was drawn for this IMU."""
        fc = [
            biquad_coefficients(self.rate_hz, f)
            for f in (self.accel_filter_hz, self.gyro_filter_hz)
        ]
        return {
            "accel_bias_mss": [round(x, 5) for x in self.accel_bias],
            "gyro_bias_rads": [round(x, 6) for x in self.gyro_bias],
            "scale": [round(x, 6) for x in self.scale],
            "imbalance": [round(x, 4) for x in self.imbalance],
            "accel_filter_hz_applied": _applied(self.rate_hz, self.accel_filter_hz, fc[0]),
            "gyro_filter_hz_applied": _applied(self.rate_hz, self.gyro_filter_hz, fc[1]),
        }

    def _gain_table(self) -> None:
        """Each harmonic's amplitude factor (frame mode x filter) against rotor speed, tabulated
        once: (1x accel, 2x accel, 1x gyro, 2x gyro) per speed bin."""
        w_top = 4.0 * math.sqrt(self._hover_w2)
        self._inv_dw = (TABLE_BINS - 1) / w_top
        fa, fg = self.accel_filter_hz, self.gyro_filter_hz
        fr, zeta = self.frame_hz, self.frame_damping
        table = []
        for k in range(TABLE_BINS):
            f1 = k / self._inv_dw / TWO_PI
            r1 = self._norm1 * resonance_gain(f1, fr, zeta)
            r2 = self._norm2 * resonance_gain(2.0 * f1, fr, zeta)
            table.append(
                (
                    r1 * lowpass_gain(f1, fa),
                    r2 * lowpass_gain(2.0 * f1, fa),
                    r1 * lowpass_gain(f1, fg),
                    r2 * lowpass_gain(2.0 * f1, fg),
                )
            )
        self._table = table
        self._table_np = np.array(table)

    def _settle(self, x: list[float]) -> list[float]:
        """Filter state that starts settled on ``x`` (two delay elements per channel)."""
        st = []
        for i, c in enumerate(self._coeffs):
            d = x[i] if c is None else x[i] / (1.0 + c[3] + c[4])
            st += [d, d]
        return st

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
        s = self.spec
        n = self._next_noise()
        v0 = v1 = v2 = v3 = v4 = v5 = 0.0
        inv_w2 = 1.0 / self._hover_w2
        table, inv_dw, top = self._table, self._inv_dw, TABLE_BINS - 1
        sin = math.sin
        for i in range(4):
            w = speeds_rads[i]
            gain = vib_gain[i]
            if w <= 0.0 or gain <= 0.0:
                continue
            k = int(w * inv_dw)
            ga1, ga2, gg1, gg2 = table[k if k < top else top]
            base = self.imbalance[i] * gain * w * w * inv_w2
            s1 = base * sin(phase_rad[i] + self._phase[i])
            s2 = base * sin(2.0 * phase_rad[i] + self._phase2[i])
            d, e = self._vib_dir[i], self._vib_dir2[i]
            a1, a2, g1, g2 = s1 * ga1, s2 * ga2, s1 * gg1, s2 * gg2
            v0 += a1 * d[0] + a2 * e[0]
            v1 += a1 * d[1] + a2 * e[1]
            v2 += a1 * d[2] + a2 * e[2]
            v3 += g1 * d[3] + g2 * e[3]
            v4 += g1 * d[4] + g2 * e[4]
            v5 += g1 * d[5] + g2 * e[5]
        ab, gb, mb, sc = self.accel_bias, self.gyro_bias, self.mag_bias, self.scale
        f, w_, b = specific_force_mss, rate_rads, field_body_gauss
        x = (
            sc[0] * f[0] + ab[0] + n[0],
            sc[1] * f[1] + ab[1] + n[1],
            sc[2] * f[2] + ab[2] + n[2],
            sc[3] * w_[0] + gb[0] + n[3],
            sc[4] * w_[1] + gb[1] + n[4],
            sc[5] * w_[2] + gb[2] + n[5],
        )
        st = self._state
        if st is None:
            st = self._state = self._settle(list(x))
        y = []
        for i, c in enumerate(self._coeffs):  # the biquads (direct form II, as ArduPilot's)
            if c is None:
                y.append(x[i])
                continue
            d1, d2 = st[2 * i], st[2 * i + 1]
            d0 = x[i] - d1 * c[3] - d2 * c[4]
            y.append(d0 * c[0] + d1 * c[1] + d2 * c[2])
            st[2 * i], st[2 * i + 1] = d0, d1
        va, vg = s.vib_accel_mss, s.vib_gyro_rads
        al, gl, ml = ACCEL_RANGE_MSS, GYRO_RANGE_RADS, MAG_RANGE_GAUSS
        aq, gq, mq = ACCEL_LSB_MSS, GYRO_LSB_RADS, MAG_LSB_GAUSS
        x0, x1, x2 = y[0] + va * v0, y[1] + va * v1, y[2] + va * v2
        accel = (
            round((al if x0 > al else (-al if x0 < -al else x0)) / aq) * aq,
            round((al if x1 > al else (-al if x1 < -al else x1)) / aq) * aq,
            round((al if x2 > al else (-al if x2 < -al else x2)) / aq) * aq,
        )
        x0, x1, x2 = y[3] + vg * v3, y[4] + vg * v4, y[5] + vg * v5
        gyro = (
            round((gl if x0 > gl else (-gl if x0 < -gl else x0)) / gq) * gq,
            round((gl if x1 > gl else (-gl if x1 < -gl else x1)) / gq) * gq,
            round((gl if x2 > gl else (-gl if x2 < -gl else x2)) / gq) * gq,
        )
        x0, x1, x2 = b[0] + mb[0] + n[6], b[1] + mb[1] + n[7], b[2] + mb[2] + n[8]
        mag = (
            round((ml if x0 > ml else (-ml if x0 < -ml else x0)) / mq) * mq,
            round((ml if x1 > ml else (-ml if x1 < -ml else x1)) / mq) * mq,
            round((ml if x2 > ml else (-ml if x2 < -ml else x2)) / mq) * mq,
        )
        return ImuSample(time_usec, accel, gyro, mag, self.temperature_degc)

    def sample_block(
        self,
        specific_force_mss: np.ndarray,
        rate_rads: np.ndarray,
        field_body_gauss: np.ndarray,
        speeds_rads: np.ndarray,
        phase_rad: np.ndarray,
        vib_gain: np.ndarray,
    ) -> ImuBlock:
        """``sample`` for ``n`` instants at once: the same arithmetic in the same order (the
        biquads' recursion still runs sample by sample, on plain floats), so the same values."""
        s = self.spec
        n = self._noise_rows(len(specific_force_mss))
        v = np.zeros((len(n), 6))
        inv_w2 = 1.0 / self._hover_w2
        table, inv_dw, top = self._table_np, self._inv_dw, TABLE_BINS - 1
        for i in range(4):
            w, gain = speeds_rads[:, i], vib_gain[:, i]
            on = (w > 0.0) & (gain > 0.0)
            if not on.any():
                continue
            g = table[np.clip((w * inv_dw).astype(np.int64), 0, top)]
            base = self.imbalance[i] * gain * w * w * inv_w2
            s1 = base * np.sin(phase_rad[:, i] + self._phase[i])
            s2 = base * np.sin(2.0 * phase_rad[:, i] + self._phase2[i])
            d, e = np.asarray(self._vib_dir[i]), np.asarray(self._vib_dir2[i])
            acc = (s1 * g[:, 0])[:, None] * d[:3] + (s2 * g[:, 1])[:, None] * e[:3]
            gyr = (s1 * g[:, 2])[:, None] * d[3:] + (s2 * g[:, 3])[:, None] * e[3:]
            v = np.where(on[:, None], v + np.concatenate((acc, gyr), axis=1), v)
        sc = np.asarray(self.scale)
        x = np.concatenate(
            (
                sc[:3] * specific_force_mss + np.asarray(self.accel_bias) + n[:, 0:3],
                sc[3:] * rate_rads + np.asarray(self.gyro_bias) + n[:, 3:6],
            ),
            axis=1,
        )
        if self._state is None:
            self._state = self._settle(x[0].tolist())
        y = np.empty_like(x)
        st = self._state
        for i, c in enumerate(self._coeffs):
            if c is None:
                y[:, i] = x[:, i]
                continue
            d1, d2 = st[2 * i], st[2 * i + 1]
            d, d1, d2 = _all_pole(x[:, i].tolist(), c[3], c[4], d1, d2)
            y[:, i] = d[2:] * c[0] + d[1:-1] * c[1] + d[:-2] * c[2]
            st[2 * i], st[2 * i + 1] = d1, d2
        accel = y[:, 0:3] + s.vib_accel_mss * v[:, 0:3]
        gyro = y[:, 3:6] + s.vib_gyro_rads * v[:, 3:6]
        mag = field_body_gauss + np.asarray(self.mag_bias) + n[:, 6:9]
        return ImuBlock.quantised(accel, gyro, mag, self.temperature_degc)


def _all_pole(
    x: list[float], a1: float, a2: float, d1: float, d2: float
) -> tuple[np.ndarray, float, float]:
    """A biquad's recursive half (direct form II) over a block: the delay line, the two values
    before the block first, then the state after it."""
    out = [d2, d1]
    append = out.append
    for xn in x:
        d0 = xn - d1 * a1 - d2 * a2
        append(d0)
        d2 = d1
        d1 = d0
    return np.array(out), d1, d2


def _applied(rate_hz: float, cutoff_hz: float, coeffs: tuple | None) -> float:
    return 0.0 if coeffs is None else round(min(cutoff_hz, MAX_CUTOFF_SHARE * rate_hz), 3)


class ImuTiming:
    """A logger's IMU time stamps: each sample stamped ``jitter_us`` (1-sigma, held within 0.4 of
    the period) off its true instant, and a share ``drop_rate`` of the samples never sent."""

    def __init__(
        self, rng: np.random.Generator, rate_hz: float, jitter_us: float, drop_rate: float
    ) -> None:
        self._rng = rng
        self.jitter_us = jitter_us
        self.drop_rate = drop_rate
        self._limit_us = 0.4 * 1e6 / rate_hz
        self._jit: list[int] = []
        self._drop: list[bool] = []
        self._k = _BLOCK
        self.dropped = 0

    def next(self) -> tuple[int, bool]:
        """(offset of this sample's stamp in µs, whether it is dropped)."""
        if self._k >= _BLOCK:
            lim = self._limit_us
            j = np.clip(self._rng.standard_normal(_BLOCK) * self.jitter_us, -lim, lim)
            self._jit = np.rint(j).astype(int).tolist()
            self._drop = (self._rng.random(_BLOCK) < self.drop_rate).tolist()
            self._k = 0
        k = self._k
        self._k += 1
        drop = self._drop[k]
        self.dropped += drop
        return self._jit[k], drop
