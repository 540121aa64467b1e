"""A study script, not product code: does the torque the motor commands leave unexplained name a
partial loss of one motor within 500 ms, where the trim takes seconds? (docs/learning_experiments.md
§39; the model and its reading are fdid/torque.py's)

Fits the command model on the fault-free airborne samples of ``--fit`` campaigns (before any
onset), places the threshold at the highest peak over the ``--normal`` campaigns' flights (their
airborne samples before any onset), and reports, for the losses of ``--faults``, when the score
first passes it and which motor it names then. Every campaign is read at ``--rate`` (the IMU's
own rate, 200 Hz for the F450; the outputs bundle's 100 Hz grid aliases the commands).

    .venv/bin/python tools/torque_observer.py --fit data/campaigns/train \\
        --normal data/campaigns/val-normal --faults data/campaigns/dev-partial
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from fdid.dataset import FlightData, airborne_samples, load_campaign
from fdid.torque import TorqueModel, fit, torque_series


def _inputs(f: FlightData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return f.values[:, 0:3], f.values[:, 3:6], f.outputs


def _score(args: tuple[TorqueModel, FlightData]) -> dict:
    m, f = args
    s, k, _ = torque_series(m, *_inputs(f), f.time_usec)
    normal = airborne_samples(f)
    out = {
        "name": f"{f.campaign}/{f.name}",
        "peak": float(s[normal].max()) if normal.any() else 0.0,
    }
    fault = f.label["fault"]
    if fault["kind"] in ("partial", "prop_loss") and f.onset_usec is not None:
        k0 = int(np.searchsorted(f.time_usec, f.onset_usec))
        out |= {
            "fault": fault["label"],
            "left": fault["thrust_factor"],
            "motors": fault["motors"],
            "t_ms": ((f.time_usec[k0:] - f.onset_usec) / 1e3).tolist(),
            "s": s[k0:].tolist(),
            "k": k[k0:].tolist(),
        }
    return out


def _load(dirs: list[str], rate: float) -> list[FlightData]:
    return [
        f for d in dirs for f in load_campaign(d, rate, progress=False) if f.outputs is not None
    ]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--fit", action="append", required=True)
    p.add_argument("--normal", action="append", required=True)
    p.add_argument("--faults", action="append", required=True)
    p.add_argument(
        "--check",
        action="append",
        default=[],
        help="normal flights held out: how many go over the threshold (false alarms)",
    )
    p.add_argument("--rate", type=float, default=200.0)
    p.add_argument("--rotor-tau", type=float, default=0.05)
    p.add_argument("--tau", type=float, default=0.02)
    p.add_argument("--res-tau", type=float, default=0.3)
    p.add_argument("--min-explained", type=float, default=0.7)
    p.add_argument("--margin", type=float, default=1.0, help="threshold = margin × highest peak")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", type=Path)
    a = p.parse_args()
    fl = _load(a.fit, a.rate)
    m = fit(
        [(*_inputs(f), airborne_samples(f, 1.0)) for f in fl],
        rate_hz=a.rate,
        rotor_tau_s=a.rotor_tau,
        tau_s=a.tau,
        res_tau_s=a.res_tau,
        min_explained=a.min_explained,
    )
    del fl
    print(f"fit on {m.rows} samples; residual sd {np.round(m.sd, 2)} rad/s²")
    print("patterns (roll, pitch, yaw rad/s² per unit thrust):\n", np.round(m.pattern, 1))
    with ProcessPoolExecutor(a.workers) as ex:
        normal = list(ex.map(_score, [(m, f) for f in _load(a.normal, a.rate)], chunksize=8))
        peaks = [r["peak"] for r in normal]
        thr = a.margin * max(peaks)
        top = sorted(normal, key=lambda r: -r["peak"])[:3]
        print(
            f"normal: {len(peaks)} flights, highest peak {max(peaks):.3f} "
            f"({', '.join(r['name'] for r in top)}), p99 {np.quantile(peaks, 0.99):.3f}; "
            f"threshold {thr:.3f}"
        )
        for d in a.check:
            rows = list(ex.map(_score, [(m, f) for f in _load([d], a.rate)], chunksize=8))
            over = [r["name"] for r in rows if r["peak"] > thr]
            print(
                f"{d}: {len(rows)} flights, {len(over)} over the threshold {over[:5]}, "
                f"highest {max(r['peak'] for r in rows):.3f}"
            )
        faults = [
            r
            for d in a.faults
            for r in ex.map(_score, [(m, f) for f in _load([d], a.rate)], chunksize=8)
            if "fault" in r
        ]
    rows = []
    for r in faults:
        s, k, t = np.array(r["s"]), np.array(r["k"]), np.array(r["t_ms"])
        over = np.nonzero(s > thr)[0]
        first = None if len(over) == 0 else int(over[0])
        right = r["motors"][0] if len(r["motors"]) == 1 else None
        by500 = t <= 500
        rows.append(
            {
                "name": r["name"],
                "fault": r["fault"],
                "left": r["left"],
                "delay_ms": None if first is None else float(t[first]),
                "named": None if first is None else int(k[first]),
                "right_by_500ms": bool(
                    right is not None and np.any((s > thr) & by500 & (k == right))
                ),
            }
        )
    singles = [r for r in rows if r["left"] == 0 and r["fault"] in ("M1", "M2", "M3", "M4")]
    if singles:
        det = [r["delay_ms"] for r in singles if r["delay_ms"] is not None]
        print(
            f"single-motor losses: {len(singles)}, detected {len(det)}, named right first "
            f"{sum(r['named'] == int(r['fault'][1]) for r in singles)}, delay median "
            f"{np.median(det):.1f}, p95 {np.quantile(det, 0.95):.1f} ms"
        )
    part = [r for r in rows if r["left"] > 0]
    for lo, hi in [(0, 0.35), (0.35, 0.5), (0.5, 0.7), (0.7, 1.0)]:
        b = [r for r in part if lo < r["left"] <= hi]
        det = [r["delay_ms"] for r in b if r["delay_ms"] is not None]
        print(
            f"partial, thrust left {lo}-{hi}: {len(b)} flights, detected {len(det)}, its motor "
            f"over the threshold by +500 ms {sum(r['right_by_500ms'] for r in b)}, first named "
            f"right {sum(r['named'] == int(r['fault'][1]) for r in b if r['named'])}, median "
            f"delay {np.median(det) if det else float('nan'):.1f} ms"
        )
    if a.out:
        a.out.write_text(
            json.dumps(
                {"threshold": thr, "model": m.to_dict(), "peaks": peaks, "rows": rows}, indent=1
            )
        )


if __name__ == "__main__":
    main()
