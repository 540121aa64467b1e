"""A study script, not product code: does the direction of the unexplained torque (fdid.torque)
name *which* motors were lost, pairs and triples included, in the first 100 ms? (docs/
learning_experiments.md §40)

Each loss of a set S of motors leaves a residual along -sum(a_k, k in S), a_k motor k's whitened
pattern; the fit of a direction d to a residual r is (r·d)² / |d|² where r·d > 0 (the share of
|r|² it explains). For the losses of ``--faults`` at onset + each of ``--at`` ms the best set is
compared with the true one; for ``--normal`` flights the highest fit over their airborne samples
says how large a fit normal flight reaches.

    .venv/bin/python tools/torque_classes.py --models models/outputs \\
        --faults data/campaigns/dev --normal data/campaigns/dev-normal
"""

from __future__ import annotations

import argparse
import itertools
import json
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from fdid.dataset import FlightData, airborne_samples, load_campaign
from fdid.torque import TorqueModel, residual_series

SETS = [s for n in (1, 2, 3) for s in itertools.combinations((1, 2, 3, 4), n)]


def directions(m: TorqueModel) -> np.ndarray:
    """(len(SETS), 3) unit directions of each set's loss."""
    a = m.whitened_patterns()
    d = np.array([-a[:, [k - 1 for k in s]].sum(axis=1) for s in SETS])
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def best_sets(m: TorqueModel, r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N, 3) residuals → (N,) best set index, (N,) its fit (|r|² units), (N,) its share."""
    d = directions(m)
    dots = r @ d.T
    fitv = np.where(dots > 0, dots * dots, 0.0)
    k = fitv.argmax(axis=1)
    best = fitv[np.arange(len(r)), k]
    rr = np.maximum((r * r).sum(axis=1), 1e-300)
    return k, best, best / rr


def _one(args: tuple[TorqueModel, FlightData, list[float]]) -> dict:
    m, f, at = args
    r, _ = residual_series(m, f.values[:, 0:3], f.values[:, 3:6], f.outputs, f.time_usec)
    k, fitv, share = best_sets(m, r)
    normal = airborne_samples(f)
    out = {"name": f"{f.campaign}/{f.name}", "peak_fit": float(fitv[normal].max(initial=0.0))}
    fault = f.label["fault"]
    if fault["kind"] in ("partial", "prop_loss") and f.onset_usec is not None:
        rows = []
        for ms in at:
            i = int(np.searchsorted(f.time_usec, f.onset_usec + ms * 1e3))
            if i >= len(r):
                break
            rows.append(
                {
                    "ms": ms,
                    "set": list(SETS[k[i]]),
                    "fit": float(fitv[i]),
                    "share": float(share[i]),
                }
            )
        out |= {
            "fault": fault["label"],
            "kind": fault["kind"],
            "left": fault["thrust_factor"],
            "motors": sorted(fault["motors"]),
            "mission": f.label.get("mission"),
            "at": rows,
        }
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--models", type=Path, required=True, help="a bundle with a torque section")
    p.add_argument("--faults", action="append", required=True)
    p.add_argument("--normal", action="append", default=[])
    p.add_argument("--at", type=float, nargs="+", default=[20, 30, 50, 100, 200, 300])
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", type=Path)
    a = p.parse_args()
    man = json.loads((a.models / "manifest.json").read_text())
    m = TorqueModel.from_dict(man["torque"]["model"])
    res: dict[str, list[dict]] = {}
    with ProcessPoolExecutor(a.workers) as ex:
        for d in [*a.faults, *a.normal]:
            fl = [f for f in load_campaign(d, m.rate_hz, progress=False) if f.outputs is not None]
            res[d] = list(ex.map(_one, [(m, f, a.at) for f in fl], chunksize=4))
    normal_peaks = [r["peak_fit"] for d in a.normal for r in res[d]]
    if normal_peaks:
        q = np.quantile(normal_peaks, [0.5, 0.9, 0.99, 1.0])
        print(f"normal flights {len(normal_peaks)}: peak fit median {q[0]:.4f}, p90 {q[1]:.4f}, "
              f"p99 {q[2]:.4f}, max {q[3]:.4f}")  # fmt: skip
    faults = [r for d in a.faults for r in res[d] if "at" in r]
    for ms in a.at:
        by = defaultdict(lambda: [0, 0])
        for r in faults:
            row = next((x for x in r["at"] if x["ms"] == ms), None)
            if row is None or len(r["motors"]) == 4:
                continue
            key = ("partial " if r["kind"] == "partial" else "") + "+".join(map(str, r["motors"]))
            by[key][0] += row["set"] == r["motors"]
            by[key][1] += 1
        right = sum(v[0] for v in by.values())
        total = sum(v[1] for v in by.values())
        print(f"+{ms:.0f} ms: set right {right}/{total}; "
              + ", ".join(f"{k} {v[0]}/{v[1]}" for k, v in sorted(by.items())))  # fmt: skip
    if a.out:
        a.out.write_text(json.dumps(res))


if __name__ == "__main__":
    main()
