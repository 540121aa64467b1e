"""The unexplained torque: the angular acceleration the gyro measures less the one the motor
commands explain (issue "Motor outputs"; docs/learning_experiments.md §39).

A manoeuvre is commanded, so the vehicle turns as its commands say; a motor that lost part of its
thrust turns it without a command, from the first sample, and for as long as the loss lasts (the
controller's answer, that motor's command held higher, is not followed by the weak motor either).
So a linear model of the angular acceleration from the commands, fitted on normal flight, leaves a
residual that reads a weak motor's lost thrust directly, where the trim (fdid.trim), which reads
the commands alone, waits seconds for a manoeuvre's asymmetry to pass:

    T_k   = lag(curve(cmd_k))                       each motor's thrust (curve: ArduPilot's
                                                    MOT_THST_EXPO inverse; lag: the rotors')
    F     = [T, dT/dt, gyro, 1, accel_x, accel_y, q·spin, p·spin]   (16 features of a sample)
    y     = d/dt gyro, low-passed                   (3 axes, rad/s²)
    r     = low-pass_res((y - coef · lp(F)) / sd)                     (whitened residual)
    delta_k = -(r · a_k) / (a_k · a_k)              a_k = pattern[:, k] / sd: motor k's torque per
                                                    unit of thrust
    score = max over k whose pattern explains ≥ min_explained of |r|² of delta_k

``delta_k`` is the share of one motor's full thrust motor k would have lost to explain the
residual; ``accel_x/y`` carry the rotors' drag at hub height, ``q·spin``, ``p·spin`` the rotors'
gyroscopic moment. Derivatives are taken as ``x - lp(x)`` over the filter's lag (no
differencing of noise).

It runs at the recording's own IMU rate, on each sample with the commands paired to it: the
simulated commands chatter at that rate (the rate controller's D term on the gyro's vibration),
and a grid at half the rate aliases them (§39). :class:`TorqueObserver` is the daemon's streaming
form, :func:`torque_series` the batch one over a flight; they agree to rounding.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from fdid.thrust import ThrustDrop, motor_thrust

YAW_DIR = (1.0, 1.0, -1.0, -1.0)  # M1, M2 spin one way, M3, M4 the other (SPEC's quad X)
N_FEATURES = 16
WARMUP_S = 0.1  # after a (re)start the score reads 0 this long (the derivative filters settle)
# sample steps, in model periods, that keep a stretch going: a dropped sample, or a stream at
# another rate than the model's, restarts it (a stream at half the rate never reads)
MAX_STEP, MIN_STEP = 1.5, 0.5
# commands repeated from the sample before in more than HELD_MAX of the latest HELD_WINDOW
# samples: the outputs come slower than the IMU (held for its samples), no input for the model
HELD_WINDOW, HELD_MAX = 40, 12


@dataclass(frozen=True)
class TorqueModel:
    """A fitted command model and how its residual is read (a manifest's ``torque`` section)."""

    coef: np.ndarray  # (16, 3) features → angular acceleration
    sd: np.ndarray  # (3,) the residual's standard deviation on the fit rows, per axis
    pattern: np.ndarray  # (3, 4) each motor's angular acceleration per unit of thrust
    rate_hz: float = 200.0  # the sample rate it was fitted at (the IMU's own)
    rotor_tau_s: float = 0.05
    tau_s: float = 0.02
    res_tau_s: float = 0.3
    min_explained: float = 0.7
    expo: float = ThrustDrop.expo  # the training vehicle's thrust curve, as the thrust drop's
    spin_min: float = ThrustDrop.spin_min
    spin_max: float = ThrustDrop.spin_max
    rows: int = 0  # how many samples it was fitted on
    extra: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        coef = np.asarray(self.coef, np.float64)
        sd = np.asarray(self.sd, np.float64)
        pattern = np.asarray(self.pattern, np.float64)
        if coef.shape != (N_FEATURES, 3) or sd.shape != (3,) or pattern.shape != (3, 4):
            raise ValueError("a torque model needs coef (16, 3), sd (3,) and pattern (3, 4)")
        if not np.all(np.isfinite(coef)) or not np.all(sd > 0) or not np.all(np.isfinite(pattern)):
            raise ValueError("a torque model needs finite coefficients and a positive sd")
        taus = (self.rate_hz, self.rotor_tau_s, self.tau_s, self.res_tau_s)
        if not all(v > 0 for v in taus):
            raise ValueError("a torque model needs a positive rate and time constants")
        if not 0.0 <= self.min_explained <= 1.0:
            raise ValueError("min_explained must be in 0..1")
        object.__setattr__(self, "coef", coef)
        object.__setattr__(self, "sd", sd)
        object.__setattr__(self, "pattern", pattern)

    def to_dict(self) -> dict:
        return {
            "coef": self.coef.round(6).tolist(),
            "sd": self.sd.round(6).tolist(),
            "pattern": self.pattern.round(6).tolist(),
            "rate_hz": self.rate_hz,
            "rotor_tau_s": self.rotor_tau_s,
            "tau_s": self.tau_s,
            "res_tau_s": self.res_tau_s,
            "min_explained": self.min_explained,
            "expo": self.expo,
            "spin_min": self.spin_min,
            "spin_max": self.spin_max,
            "rows": self.rows,
        }

    @classmethod
    def from_dict(cls, d: dict) -> TorqueModel:
        keys = set(cls.__dataclass_fields__) - {"extra"}
        unknown = set(d) - keys
        if unknown:
            raise ValueError(f"unknown torque model keys: {', '.join(sorted(unknown))}")
        return cls(**{k: d[k] for k in d if k in keys})

    # --- what the residual reads, for one residual or (M, 3) of them -----------------------
    def whitened_patterns(self) -> np.ndarray:
        """(3, 4) each motor's pattern in units of the residual's sd."""
        return self.pattern / self.sd[:, None]

    def read(self, r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(..., 3) whitened residuals → (...) score, (...) its motor (1-4; 0 where no motor's
        pattern explains enough), (...) the share of |r|² that motor explains."""
        a = self.whitened_patterns()
        dots = np.asarray(r) @ a  # (..., 4)
        norms = (a * a).sum(axis=0)
        delta = -dots / norms
        r2 = np.maximum((np.asarray(r) ** 2).sum(axis=-1, keepdims=True), 1e-300)
        explained = dots * dots / norms / r2
        ok = explained >= self.min_explained
        d = np.where(ok, delta, -np.inf)
        k = d.argmax(axis=-1)
        best = np.take_along_axis(d, k[..., None], -1)[..., 0]
        found = np.isfinite(best)
        score = np.where(found, best, 0.0)
        share = np.take_along_axis(explained, k[..., None], -1)[..., 0]
        return score, np.where(found, k + 1, 0), np.where(found, share, 0.0)


def class_directions(m: TorqueModel, motor_sets: list[tuple[int, ...]]) -> np.ndarray:
    """(n, 3) the whitened residual a loss of each set of motors leaves per unit of lost thrust
    share: minus the sum of their patterns (an empty set, "none": zeros; a partial loss of a
    motor: that motor's, as a full loss of it; four motors: nearly zero, they cancel)."""
    a = m.whitened_patterns()
    rows = [-a[:, [k - 1 for k in s]].sum(axis=1) if s else np.zeros(3) for s in motor_sets]
    return np.array(rows, np.float64).reshape(len(motor_sets), 3)


def class_misfit(r: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """(3,) residual, (n, 3) directions → (n,) the least |r − δ·d|² over a lost share δ in
    0..1: how much of the residual each class leaves unexplained (|r|² for "none")."""
    r = np.asarray(r, np.float64)
    d = np.asarray(directions, np.float64)
    nn = (d * d).sum(axis=1)
    dots = d @ r
    delta = np.clip(np.divide(dots, nn, out=np.zeros(len(d)), where=nn > 1e-12), 0.0, 1.0)
    res = r[None, :] - delta[:, None] * d
    return (res * res).sum(axis=1)


def weigh_faults(
    p: np.ndarray, r: np.ndarray, directions: np.ndarray, weight: float, none_index: int
) -> np.ndarray:
    """The classifier's (n,) class probabilities with its fault classes weighed by how well each
    explains the residual ``r``: p_c · exp(−weight · (misfit_c − the least misfit)), scaled
    back to the fault classes' own total. P(none), and with it whether there is a fault, stays
    the classifier's; the residual only says which."""
    p = np.asarray(p, np.float64)
    mis = class_misfit(r, directions)
    fault = np.ones(len(p), bool)
    fault[none_index] = False
    w = np.exp(-weight * (mis - mis[fault].min()))
    q = p.copy()
    total, weighed = p[fault].sum(), (p * w)[fault].sum()
    if total > 0 and weighed > 0:
        q[fault] = p[fault] * w[fault] * (total / weighed)
    return q


def _alpha(tau_s: float, rate_hz: float) -> float:
    return 1.0 - math.exp(-1.0 / (rate_hz * tau_s))


def _ramp_lag_s(tau_s: float, rate_hz: float) -> float:
    """How far the discrete low-pass lags a ramp: x - lp(x) over it is the ramp's slope."""
    a = _alpha(tau_s, rate_hz)
    return (1.0 - a) / (a * rate_hz)


def _curve(m: TorqueModel, cmd: np.ndarray) -> np.ndarray:
    """Commands 0..1 of the PWM range → each motor's thrust in shares of its full thrust."""
    return motor_thrust(cmd, m.expo, m.spin_min, m.spin_max)


def _lfilter(x: np.ndarray, a: float) -> np.ndarray:
    """The first-order low-pass along axis 0, started at its first row's steady state (a
    stretch that starts mid-flight does not read its start as a step)."""
    from scipy.signal import lfilter  # batch work only: the daemon never loads scipy.signal

    x = np.asarray(x, np.float64)
    if len(x) == 0:
        return x.copy()
    zi = ((1.0 - a) * x[:1]).reshape((1, *x.shape[1:]))
    return lfilter([a], [1.0, -(1.0 - a)], x, axis=0, zi=zi)[0]


def _lfilter0(x: np.ndarray, a: float) -> np.ndarray:
    """The first-order low-pass along axis 0, from 0."""
    from scipy.signal import lfilter

    return lfilter([a], [1.0, -(1.0 - a)], x, axis=0)


def fit_rows(
    m: TorqueModel, accel: np.ndarray, gyro: np.ndarray, cmd: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(M, 3), (M, 3), (M, 4) one stretch's samples → (M, 16) low-passed features and (M, 3)
    targets, as the model is fitted (rows are contiguous samples at ``m.rate_hz``; missing
    commands read 0)."""
    cmd = np.nan_to_num(np.asarray(cmd, np.float64), nan=0.0)
    gyro = np.asarray(gyro, np.float64)
    accel = np.asarray(accel, np.float64)
    a_rot, a_tau = _alpha(m.rotor_tau_s, m.rate_hz), _alpha(m.tau_s, m.rate_hz)
    t = _lfilter(_curve(m, cmd), a_rot)
    lag = _ramp_lag_s(m.tau_s, m.rate_hz)
    dt = (t - _lfilter(t, a_tau)) / lag
    spin = np.sqrt(np.maximum(t, 0.0)) @ np.array(YAW_DIR)
    feats = np.column_stack(
        [t, dt, gyro, np.ones(len(t)), accel[:, :2], gyro[:, 1] * spin, gyro[:, 0] * spin]
    )
    y = (gyro - _lfilter(gyro, a_tau)) / lag
    return _lfilter(feats, a_tau), y


def fit(
    samples: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]], **settings: float
) -> TorqueModel:
    """Least squares over normal flight: ``samples`` holds, per stretch, (M, 3) accel, (M, 3)
    gyro, (M, 4) commands and (M,) a mask of the rows to fit on (airborne, fault-free)."""
    probe = TorqueModel(np.zeros((N_FEATURES, 3)), np.ones(3), np.zeros((3, 4)), **settings)
    xs, ys = [], []
    for accel, gyro, cmd, mask in samples:
        x, y = fit_rows(probe, accel, gyro, cmd)
        xs.append(x[mask])
        ys.append(y[mask])
    x, y = np.vstack(xs), np.vstack(ys)
    if len(x) < 10 * N_FEATURES:
        raise ValueError(f"too few samples to fit the torque model ({len(x)})")
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    sd = (y - x @ coef).std(axis=0)
    # each motor's pattern from the thrust, rate and bias terms alone: with the drag and
    # gyroscopic terms beside them the thrust columns share what they explain
    simple = list(range(12))
    c2, *_ = np.linalg.lstsq(x[:, simple], y, rcond=None)
    kw = {k: v for k, v in probe.to_dict().items() if k not in ("coef", "sd", "pattern", "rows")}
    return TorqueModel(coef, sd, c2[:4].T, rows=len(x), **kw)


def warmup_samples(m: TorqueModel) -> int:
    """Samples after a (re)start whose score reads 0: the derivative filters settle."""
    return math.ceil(WARMUP_S * m.rate_hz)


def stretches(time_usec: np.ndarray, rate_hz: float) -> np.ndarray:
    """(M,) sample times → (M,) the index of the stretch each sample is in: a new one wherever
    the time steps by less than ``MIN_STEP`` or more than ``MAX_STEP`` sample periods, as the
    observer restarts (batch series lie on a grid: no duplicates or late samples to skip)."""
    d = np.diff(np.asarray(time_usec, np.int64))
    brk = (d < MIN_STEP * 1e6 / rate_hz) | (d > MAX_STEP * 1e6 / rate_hz)
    return np.concatenate([[0], np.cumsum(brk)])


def torque_series(
    m: TorqueModel,
    accel: np.ndarray,
    gyro: np.ndarray,
    cmd: np.ndarray,
    time_usec: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M,) score, motor, explained share after each sample, as :class:`TorqueObserver` gives
    them sample by sample: restarted where ``time_usec``, if given, breaks the stretch and after
    a sample with a missing command (skipped: its score is 0); 0 while warming up and while the
    commands are held (:data:`HELD_MAX`)."""
    return read_series(m, *residual_series(m, accel, gyro, cmd, time_usec))


def read_series(
    m: TorqueModel, r: np.ndarray, off: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:meth:`TorqueModel.read` over a :func:`residual_series`, 0 where it reads nothing."""
    score, motor, share = m.read(r)
    score[off], motor[off], share[off] = 0.0, 0, 0.0
    return score, motor, share


def residual_series(
    m: TorqueModel,
    accel: np.ndarray,
    gyro: np.ndarray,
    cmd: np.ndarray,
    time_usec: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(M, 3) the whitened, low-passed residual after each sample (zeros where it reads
    nothing) and (M,) where it reads nothing (warming up, commands held or missing), restarted
    as :func:`torque_series` says."""
    cmd = np.asarray(cmd, np.float64)
    n = len(accel)
    seg = np.zeros(n, np.int64) if time_usec is None else stretches(time_usec, m.rate_hz)
    missing = np.isnan(cmd).any(axis=1)
    seg = seg * 2 * (n + 1) + np.cumsum(missing)  # a new stretch after each missing one
    r = np.zeros((n, 3))
    off = missing.copy()  # samples that read 0
    a_res = _alpha(m.res_tau_s, m.rate_hz)
    for s0, s1 in _runs(seg):
        if missing[s0]:
            s0 += 1  # the missing sample itself is skipped
        if s1 <= s0:
            continue
        c = cmd[s0:s1]
        x, y = fit_rows(m, accel[s0:s1], gyro[s0:s1], c)
        raw = (y - x @ m.coef) / m.sd
        r[s0:s1] = _lfilter0(raw, a_res)  # the residual's filter starts from 0
        off[s0 : min(s1, s0 + warmup_samples(m))] = True
        rep = np.concatenate([[0], np.all(c[1:] == c[:-1], axis=1).astype(np.int64)])
        cs = np.cumsum(rep)
        held = cs - np.concatenate([np.zeros(HELD_WINDOW, np.int64), cs[:-HELD_WINDOW]])[: len(cs)]
        off[s0:s1] |= held > HELD_MAX
    r[off] = 0.0
    return r, off


def _runs(seg: np.ndarray) -> list[tuple[int, int]]:
    edges = np.flatnonzero(np.diff(seg)) + 1
    bounds = [0, *edges.tolist(), len(seg)]
    return [(a, b) for a, b in itertools.pairwise(bounds) if b > a]


def at_windows(time_usec: np.ndarray, series: np.ndarray, window_end_usec: np.ndarray):
    """The value each window reads: the (M, ...) series after the first sample at or past its end
    (the sample that completes the grid row the window ends on, as the daemon's resampler has
    it); 0 for a window past the last sample."""
    i = np.searchsorted(time_usec, window_end_usec, side="left")
    ok = i < len(time_usec)
    out = np.zeros((len(window_end_usec), *series.shape[1:]), series.dtype)
    out[ok] = series[i[ok]]
    return out


class TorqueObserver:
    """The streaming residual, fed each IMU sample with the commands paired with it. It restarts
    by itself where the samples' time goes back or jumps (a gap, a reboot) and reads 0 while it
    warms up; a stream at another rate than the model's keeps it restarting (it never reads)."""

    def __init__(self, model: TorqueModel) -> None:
        self.model = model
        m = model
        self._a_rot = _alpha(m.rotor_tau_s, m.rate_hz)
        self._a_tau = _alpha(m.tau_s, m.rate_hz)
        self._a_res = _alpha(m.res_tau_s, m.rate_hz)
        self._max_step_us = MAX_STEP * 1e6 / m.rate_hz
        self._min_step_us = MIN_STEP * 1e6 / m.rate_hz
        self._warmup = warmup_samples(m)
        # the linear filters commute with the model's product: keep lp(coef_dT · T) and
        # lp(coef · F) per axis instead of sixteen filtered features
        c = m.coef
        self._lag = _ramp_lag_s(m.tau_s, m.rate_hz)
        self._c_t = c[0:4].T.tolist()  # (3, 4)
        self._c_dt = (c[4:8].T / self._lag).tolist()
        self._c_rest = c[8:16].T.tolist()  # gyro (3), 1, accel x, y, q·spin, p·spin
        self._inv_sd = (1.0 / m.sd).tolist()
        a = m.whitened_patterns()
        self._cols = a.T.tolist()  # (4, 3) each motor's whitened pattern
        self._norms = (a * a).sum(axis=0).tolist()
        self.restarts = 0
        self.samples = 0
        self.reset()

    def reset(self) -> None:
        self._last_usec: int | None = None
        self._n = 0  # samples since the (re)start
        self._r = [0.0, 0.0, 0.0]  # the whitened residual, low-passed
        self._prev_cmd: tuple | None = None
        self._held: deque[bool] = deque(maxlen=HELD_WINDOW)  # repeated commands, latest samples
        self._held_n = 0

    def push(self, time_usec: int, accel: tuple, gyro: tuple, cmd: tuple) -> None:
        """One sample: (3,) accel m/s², (3,) gyro rad/s, (4,) commands 0..1 (NaN: missing)."""
        last = self._last_usec
        if last is not None:
            step = time_usec - last
            if step < self._min_step_us:  # a duplicate, out of order or off the model's rate
                if step <= 0 and -step < 1e6:
                    return  # a duplicate or a late sample: ignored, as the resampler does
                self.restarts += 1
                self.reset()
            elif step > self._max_step_us:
                self.restarts += 1
                self.reset()
        if any(uk != uk for uk in cmd):  # a missing command: skipped, a fresh start after it
            if self._n:
                self.restarts += 1
            self.reset()
            return
        self._last_usec = time_usec
        self.samples += 1
        cmd = tuple(cmd)
        rep = cmd == self._prev_cmd
        if len(self._held) == HELD_WINDOW:
            self._held_n -= self._held[0]
        self._held.append(rep)
        self._held_n += rep
        self._prev_cmd = cmd
        m = self.model
        lo, span, e = m.spin_min, m.spin_max - m.spin_min, m.expo
        thrust = []
        for uk in cmd:
            x = (uk - lo) / span
            x = 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)
            thrust.append((1.0 - e) * x + e * x * x)
        ax, ay = accel[0], accel[1]
        g = gyro
        if self._n == 0:  # the filters start at this sample's steady state
            self._t = thrust
            self._lp_g = list(g)
            self._lp_dt = [0.0, 0.0, 0.0]
            self._lp_z = [0.0, 0.0, 0.0]
        t, ar = self._t, self._a_rot
        spin = 0.0
        for k in range(4):
            if self._n:
                t[k] += ar * (thrust[k] - t[k])
            spin += YAW_DIR[k] * math.sqrt(t[k] if t[k] > 0.0 else 0.0)
        at, ares, inv_lag = self._a_tau, self._a_res, 1.0 / self._lag
        lp_dt, lp_z, lp_g, r = self._lp_dt, self._lp_z, self._lp_g, self._r
        rest = (g[0], g[1], g[2], 1.0, ax, ay, g[1] * spin, g[0] * spin)
        for i in range(3):
            ct, cd, cr = self._c_t[i], self._c_dt[i], self._c_rest[i]
            v_dt = cd[0] * t[0] + cd[1] * t[1] + cd[2] * t[2] + cd[3] * t[3]
            if self._n:
                lp_dt[i] += at * (v_dt - lp_dt[i])
            else:
                lp_dt[i] = v_dt
            z = ct[0] * t[0] + ct[1] * t[1] + ct[2] * t[2] + ct[3] * t[3] + (v_dt - lp_dt[i])
            for j in range(8):
                z += cr[j] * rest[j]
            if self._n:
                lp_z[i] += at * (z - lp_z[i])
                lp_g[i] += at * (g[i] - lp_g[i])
            else:
                lp_z[i] = z
            y = (g[i] - lp_g[i]) * inv_lag
            r[i] += ares * ((y - lp_z[i]) * self._inv_sd[i] - r[i])
        self._n += 1

    def update(self, time_usec: np.ndarray, accel: np.ndarray, gyro: np.ndarray, cmd: np.ndarray):
        """(R,) µs, (R, 3), (R, 3), (R, 4): samples in order (tests, batch feeding)."""
        rows = zip(
            np.asarray(time_usec).tolist(),
            np.asarray(accel, np.float64).tolist(),
            np.asarray(gyro, np.float64).tolist(),
            np.asarray(cmd, np.float64).tolist(),
            strict=True,
        )
        for t, a, g, u in rows:
            self.push(t, a, g, u)

    @property
    def residual(self) -> np.ndarray:
        return np.array(self._r)

    def reading(self) -> tuple[float, int, float, tuple[float, float, float] | None]:
        """:meth:`read` and the residual it read (None while it reads nothing)."""
        score, motor, share = self.read()
        return score, motor, share, None if self._off() else (self._r[0], self._r[1], self._r[2])

    def _off(self) -> bool:
        """Reading nothing: warming up, or the commands held (slower than the IMU)."""
        return self._n <= self._warmup or self._held_n > HELD_MAX

    def read(self) -> tuple[float, int, float]:
        """The score, its motor (0: none) and the share it explains, after the latest sample
        (0, 0, 0 while warming up)."""
        if self._off():
            return 0.0, 0, 0.0
        r0, r1, r2 = self._r  # as TorqueModel.read, in plain floats (a few µs a window)
        rr = max(r0 * r0 + r1 * r1 + r2 * r2, 1e-300)
        best, motor, share = -math.inf, 0, 0.0
        for k in range(4):
            c, n = self._cols[k], self._norms[k]
            dot = r0 * c[0] + r1 * c[1] + r2 * c[2]
            explained = dot * dot / n / rr
            if explained >= self.model.min_explained and -dot / n > best:
                best, motor, share = -dot / n, k + 1, explained
        return (best, motor, share) if motor else (0.0, 0, 0.0)
