"""A study script, not product code (docs/learning_experiments.md §19): which debounce of the
classifier's two triggers names the losses soonest, each rule's thresholds placed as ``fdid
train`` places them? The networks do not depend on the rule, so each candidate needs no training:
the bundle's network outputs are computed once per flight (cached under ``--cache``), the
thresholds chosen on the threshold flights (val-normal-b and val-normal: 19.2 of the 19.6 h
training used, which adds its validation split's flights before their onsets; the shipped
3-of-4 rule's thresholds came out the same to two decimals), and each candidate run by
``evaluate_flight`` over the faults of train-b (flights the classifier and the detector never
saw) and its normal flights (dev false alarms). The test campaigns are not read.

    .venv/bin/python tools/trigger_debounce.py --models models/outputs --cache build/debounce \\
        "[[1,1,6,8],[1,1,3,3],[1,1,3,4],[2,2,6,8]]"

A candidate may also be a mapping of decision settings to change (docs/learning_experiments.md
§20, the thrust trigger), e.g. ``'[{"thrust_trigger": true, "thrust_evidence": 2}]'``: the
thrust drop of every window (fdid.thrust, cheap, no network) is then computed for its settings.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from fdid.bundle import load_bundle
from fdid.dataset import FlightData, load_campaign
from fdid.decision import fault_evidence_batch
from fdid.evaluation.flights import evaluate_flight, network_outputs
from fdid.scoring import choose_trigger_thresholds
from fdid.thrust import WindowDrop

CAMPAIGNS = Path("data/campaigns")
DEV, THRESHOLD = "train-b", ("val-normal-b", "val-normal")
_state: dict = {}


def _bundle(models: str):
    if "b" not in _state:
        _state["b"] = load_bundle(models, threads=1)
    return _state["b"]


def _cache(args: tuple[str, Path, FlightData]) -> None:
    models, out, f = args
    p = out / f"{f.name}.npz"
    if p.exists():
        return
    b = _bundle(models)
    x, t = f.windows(b.window, b.stride, b.channels)
    e, lp = network_outputs(b, b.normaliser.apply(x))
    np.savez(p, errors=e.astype(np.float32), logp=lp.astype(np.float32), t=t)


def _nets(cache: Path, camp: str, name: str):
    z = np.load(cache / camp / f"{name}.npz")
    return z["errors"], z["logp"], z["t"]


def _drops(f: FlightData, b, d) -> np.ndarray:
    """The thrust drop of each of the flight's windows (the cached ones, in order)."""
    x, _ = f.windows(b.window, b.stride, b.channels)
    return WindowDrop(d.thrust_drop(), list(b.channels), b.window, b.rate_hz)(x)


def _thrust_drops(args) -> np.ndarray:
    models, f, d = args
    return _drops(f, _bundle(models), d)


def _run(args):
    models, cache, camp, f, d, thr = args
    b = _bundle(models)
    b.decision = d
    b.threshold, b.fault_threshold, b.slow_threshold, b.thrust_threshold = thr
    b.thrust_drop = None
    if thr[3] is not None:
        b.thrust_drop = WindowDrop(d.thrust_drop(), list(b.channels), b.window, b.rate_hz)
    e, lp, _ = _nets(cache, camp, f.name)
    o = evaluate_flight(b, f, networks=(e, lp))
    late = o.first_alert_usec is None or o.onset_usec is None
    delay = None if late else (o.first_alert_usec - o.onset_usec) / 1e3
    return (o.cls.name, o.thrust_factor, delay, o.ident_at.get(100), o.ident_at.get(300),
            o.false_alarms, o.normal_hours)  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("candidates", help="JSON list of [fast_n, fast_m, slow_n, slow_m]")
    p.add_argument("--models", required=True, help="the bundle")
    p.add_argument("--cache", required=True, type=Path, help="network outputs, per flight")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument(
        "--cached-only",
        action="store_true",
        help="place the thresholds on the threshold flights already cached (fewer hours: a "
        "quick first look; the shipped thresholds come from fdid train)",
    )
    a = p.parse_args()
    base = load_bundle(a.models, threads=1)
    camps = {c: load_campaign(CAMPAIGNS / c, base.rate_hz, workers=a.workers, progress=False)
             for c in (DEV, *THRESHOLD)}  # fmt: skip
    if a.cached_only:
        for c in THRESHOLD:
            camps[c] = [f for f in camps[c] if (a.cache / c / f"{f.name}.npz").exists()][:-1]
            # (the newest one left out: a cache being written beside this run may be partial)
    with ProcessPoolExecutor(a.workers) as ex:
        for c, fl in camps.items():
            (a.cache / c).mkdir(parents=True, exist_ok=True)
            list(ex.map(_cache, [(a.models, a.cache / c, f) for f in fl], chunksize=2))
    faults = [f for f in camps[DEV] if f.onset_usec is not None]
    normal = [f for f in camps[DEV] if f.onset_usec is None]
    memo: dict = {}
    for cand in json.loads(a.candidates):
        if isinstance(cand, dict):
            d = dataclasses.replace(base.decision, **cand)
            label = json.dumps(cand)
        else:
            fn, fm, sn, sm = cand
            d = dataclasses.replace(base.decision, fault_debounce_n=fn, fault_debounce_m=fm,
                                    slow_debounce_n=sn, slow_debounce_m=sm)  # fmt: skip
            label = f"fast {fn}/{fm} slow {sn}/{sm}"
        scores, ev, drops, sec = [], [], [], 0.0
        for c in THRESHOLD:
            fd = [None] * len(camps[c])
            key = (c, d.thrust_drop())
            if d.thrust_trigger and key not in memo:  # the drops depend on their settings only
                with ProcessPoolExecutor(a.workers) as ex:
                    jobs = [(a.models, f, d) for f in camps[c]]
                    memo[key] = list(ex.map(_thrust_drops, jobs, chunksize=4))
            if d.thrust_trigger:
                fd = memo[key]
            for f, dr in zip(camps[c], fd, strict=True):
                e, lp, t = _nets(a.cache, c, f.name)
                runs, s = f.normal_run_index(t, base.window)
                sec += s
                for r in runs:
                    scores.append(base.scorer.score(e[r][:: d.detector_every]))
                    ev.append(fault_evidence_batch(lp[r], 0))
                    if dr is not None:
                        drops.append(dr[r])
        out = choose_trigger_thresholds(scores, ev, sec / 3600, d, drops=drops or None)
        thr = (out["threshold"], out["fault_threshold"], out["slow_threshold"],
               out["thrust_threshold"])  # fmt: skip
        jobs = [(a.models, a.cache, DEV, f, d, thr) for f in faults + normal]
        with ProcessPoolExecutor(a.workers) as ex:
            rows = list(ex.map(_run, jobs, chunksize=8))
        full = [r for r in rows if r[0].startswith("M")]
        part = [r for r in rows if r[0].startswith("P")]
        dd = np.array([1e9 if r[2] is None else r[2] for r in full])
        by = collections.defaultdict(list)
        for r, x in zip(full, dd, strict=True):
            by[r[0]].append(x)
        slow = {c: round(float(np.median(v))) for c, v in by.items() if np.median(v) > 60}
        nr = [r for r in rows if r[0] == "none"]

        mild = [r[2] is not None for r in part if 0.5 < r[1] <= 0.7]
        severe = [r[2] is not None for r in part if r[1] <= 0.5]

        print(
            f"{label}: thresholds detector {thr[0]:.2f} fast {thr[1]:.2f} slow {thr[2]:.2f}"
            + ("" if thr[3] is None else f" thrust {thr[3]:.3f}")
            + f" on {sec / 3600:.1f} h | {len(full)} losses: median "
            f"{np.median(dd):.1f} ms, p95 {np.percentile(dd, 95):.1f}, missed {(dd >= 1e9).sum()}, "
            f"named at +100 ms {np.mean([r[3] == r[0] for r in full]):.3f}, +300 ms "
            f"{np.mean([r[4] == r[0] for r in full]):.3f} | partial detected: ≤ 0.5 "
            f"{sum(severe)}/{len(severe)}, 0.5-0.7 {sum(mild)}/{len(mild)} | false alarms "
            f"{sum(r[5] for r in nr)}"
            f" in {sum(r[6] for r in nr):.2f} h, {sum(r[5] for r in rows if r[0] != 'none')} in "
            f"fault flights before onset | classes over 60 ms (median) {slow}",
            flush=True,
        )


if __name__ == "__main__":
    main()
