"""Feasibility study, not product code: would the autopilot's motor commands tell a propeller
loss from a hard manoeuvre sooner than the IMU alone? (docs/learning_experiments.md, section 16)

Flies campaign flights again from their seeds (the simulator is deterministic) and records, at
each 200 Hz IMU sample, IMU 0's gyro and accelerometer and the four throttle commands the flight
controller gave the motors (what SERVO_OUTPUT_RAW would carry). A linear model fitted on normal
flights only predicts the angular acceleration (and the body-z specific force) from the squared
and plain commands at lags 0..50 ms and the body rates; the score is the RMS of the residuals over
the axes, each in units of its normal-flight standard deviation, after a 20 ms mean. It reports
every normal flight's peak score, and for losses the delay until the score passes the highest
normal peak.

    .venv/bin/python tools/command_residual.py --fit 40 --normal 20 --faults 40
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from firmware_sim.campaign import CampaignSpec, PlannedFlight, plan
from firmware_sim.flight import Flight, FlightConfig
from firmware_sim.mavlink_out import Streamer

IMU_HZ = 200.0
LAGS = 10  # command lags in IMU samples (50 ms): the motors' response
SMOOTH = 4  # samples in the mean of the targets (20 ms)
HARDEST = 426  # val-normal-b's flight with the highest validation fault evidence (section 12)


def fly(pf: PlannedFlight, duration_s: float, cache: Path | None) -> tuple[np.ndarray, int | None]:
    """(N, 10): time_usec, gyro (3), throttle commands (4), on ground, specific force z; and the
    fault's onset (vehicle µs) or None. Kept in ``cache`` (a folder) when given."""
    path = cache / f"{pf.seed}-{duration_s:g}.npz" if cache else None
    if path is not None and path.exists():
        z = np.load(path)
        return z["a"], (int(z["onset"]) if z["onset"] >= 0 else None)
    a, onset = _fly(pf, duration_s)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, a=a, onset=-1 if onset is None else onset)
    return a, onset


def _fly(pf: PlannedFlight, duration_s: float) -> tuple[np.ndarray, int | None]:
    fl = Flight(FlightConfig(pf.mission, duration_s, pf.fault, pf.seed, IMU_HZ))
    last = [np.zeros(4)]
    rotor_step = fl.rotors.step

    def step(throttle, dt, air, rate):  # the commands on their way to the motors
        last[0] = np.asarray(throttle, float)
        return rotor_step(throttle, dt, air, rate)

    fl.rotors.step = step
    rows: list[tuple] = []

    def on_sample(t_usec, state, s0, s1) -> None:
        rows.append((t_usec, *s0.gyro_rads, *last[0], state.on_ground, s0.accel_mss[2]))

    label = fl.run(Streamer(IMU_HZ, fl.physics_hz), on_sample=on_sample)
    return np.array(rows, float), label["fault"].get("onset_time_usec")


def features(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Regressors (N', F), targets (N', 4: angular acceleration, specific force z), time_usec
    (N',) and on-ground flags (N',)."""
    g, u = a[:, 1:4], a[:, 4:8]
    y = np.concatenate([np.gradient(g, axis=0) * IMU_HZ, a[:, 9:10]], 1)
    ker = np.ones(SMOOTH) / SMOOTH
    y = np.stack([np.convolve(y[:, j], ker, "full")[: len(y)] for j in range(y.shape[1])], 1)
    k = LAGS + SMOOTH
    n = len(u)
    cols = [u[k - lag : n - lag] ** 2 for lag in range(LAGS + 1)]
    cols += [u[k - lag : n - lag] for lag in range(0, LAGS + 1, 2)]
    x = np.concatenate([*cols, g[k:], np.ones((n - k, 1))], 1)
    return x, y[k:], a[k:, 0], a[k:, 8] > 0.5


def _slow_mean(r: np.ndarray, tau_s: float, behind_s: float = 0.1) -> np.ndarray:
    """Causal exponential mean of (N, K) residuals with time constant ``tau_s``, as it stood
    ``behind_s`` earlier (so that a fault's own step is not subtracted from itself at once)."""
    alpha = 1.0 / (tau_s * IMU_HZ)
    m = np.empty_like(r)
    acc = r[0].copy()
    for i in range(len(r)):
        acc += alpha * (r[i] - acc)
        m[i] = acc
    lag = round(behind_s * IMU_HZ)
    return np.concatenate([np.repeat(m[:1], lag, 0), m[: len(m) - lag]])


def _split(r: np.ndarray, sizes: list[int]) -> list[np.ndarray]:
    return np.split(r, np.cumsum(sizes)[:-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--fit", type=int, default=40, help="normal 30 s flights to fit on (seed 1001)")
    p.add_argument("--normal", type=int, default=20, help="120 s aggressive flights (seed 1004)")
    p.add_argument("--faults", type=int, default=40, help="single/diagonal losses (seed 2000)")
    p.add_argument("--detrend-s", type=float, default=0.0,
                   help="minus the residuals' causal mean over this long (0: off)")  # fmt: skip
    p.add_argument("--combine", choices=["rms", "max"], default="rms",
                   help="the axes' normalised residuals into a score: RMS or largest")  # fmt: skip
    p.add_argument("--cache", type=Path, help="keep the flown flights here (npz) for reruns")
    args = p.parse_args()
    t0 = time.monotonic()
    fit_plan = plan(CampaignSpec(400, 1001, kinds=("none",), duration_s=30))[: args.fit]
    val_b = plan(CampaignSpec(450, 1004, kinds=("none",), duration_s=120))
    others = [f for f in val_b if f.mission == "aggressive" and f.index != HARDEST]
    normal_plan = [val_b[HARDEST], *others[: args.normal - 1]]
    fault_plan = [
        f
        for f in plan(CampaignSpec(340, 2000, duration_s=30))
        if f.fault.kind == "prop_loss"
        and (len(f.fault.motors) == 1 or tuple(f.fault.motors) in ((1, 2), (3, 4)))
    ][: args.faults]

    xs, ys = [], []
    for f in fit_plan:
        x, y, _, ground = features(fly(f, 30, args.cache)[0])
        xs.append(x[~ground])
        ys.append(y[~ground])
    x, y = np.concatenate(xs), np.concatenate(ys)
    w, *_ = np.linalg.lstsq(x, y, rcond=None)
    r = y - x @ w
    if args.detrend_s > 0:
        r = np.concatenate(
            [(ri - _slow_mean(ri, args.detrend_s)) for ri in _split(r, [len(v) for v in ys])]
        )
    sd = r.std(0)
    print(f"fit: {len(fit_plan)} normal flights, {len(x)} samples; residual sd {sd.round(2)}, "
          f"target sd {y.std(0).round(2)} ({time.monotonic() - t0:.0f} s)")  # fmt: skip

    def score(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x, y, t, ground = features(a)
        r = y - x @ w
        if args.detrend_s > 0:  # minus the residuals' own slow mean (the mass, the wind)
            r = r - _slow_mean(r, args.detrend_s)
        z = r / sd
        s = np.abs(z).max(1) if args.combine == "max" else np.sqrt((z**2).mean(1))
        s[ground] = 0.0
        return t, s

    peaks = []
    for f in normal_plan:
        _, s = score(fly(f, 120, args.cache)[0])
        peaks.append(float(s.max()))
        print(f"normal {f.name} {f.mission}: peak {s.max():.2f}, p99.9 {np.quantile(s, 0.999):.2f}")
    thr = max(peaks)
    print(f"threshold: the highest normal peak, {thr:.2f} ({time.monotonic() - t0:.0f} s)")
    by_class: dict[str, list[float]] = {}
    for f in fault_plan:
        a, onset = fly(f, 30, args.cache)
        t, s = score(a)
        hit = (t >= onset) & (s > thr)
        d = (t[hit][0] - onset) / 1e3 if hit.any() else float("nan")
        name = "M" + "+".join(map(str, f.fault.motors))
        by_class.setdefault(name, []).append(float(d))
        print(f"fault {f.name} {name} {f.mission}: delay {d:.1f} ms, "
              f"peak before onset {s[t < onset].max():.2f}")  # fmt: skip
    for name, d in sorted(by_class.items()):
        print(f"{name}: delays {sorted(d)} ms")
    d = np.array([v for ds in by_class.values() for v in ds])
    took = time.monotonic() - t0
    print(f"losses: median {np.nanmedian(d):.1f} ms, p95 {np.nanquantile(d, 0.95):.1f}, max "
          f"{np.nanmax(d):.1f}, missed {int(np.isnan(d).sum())} ({took:.0f} s)")  # fmt: skip


if __name__ == "__main__":
    main()
