"""A study script, not product code (issue 18, docs/daemon.md "Chaos bench"): how soon is a loss
named when the stream returns from a link loss just before it, and what do windows that start
before a whole window of fresh data is in (``PipelineConfig.partial_window_s``) cost in false
alarms? Each flight is replayed through the daemon's own service (:class:`fdid.daemon.cli_replay.
Replay`, the models folder's two paths) with the frames of a gap cut out of its tlog.

- fault flights (complete losses, one gap of ``--gap-s`` ending ``--ends-before`` s before the
  onset): the delay from the onset to the first fault event, and whether its motors are right;
- normal flights (a gap of ``--normal-gap-s`` every ``--normal-every-s``): fault or anomaly
  events, each a false alarm.

    .venv/bin/python tools/gap_study.py --data data/campaigns/train-b --configs none reflect:0.1

A config is ``none`` (wait for a whole window) or ``PAD:SECONDS``. Default data is train-b, the
dev flights no model was trained on; the test campaigns are for the report only.
"""

from __future__ import annotations

import argparse
import json
import logging
import struct
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from fdid.bundles import load_models
from fdid.daemon import config as config_mod
from fdid.daemon.cli_replay import Replay
from fdid.pipeline import PipelineConfig
from fdid.tlog import scan_frames

_STAMP = struct.Struct(">Q")
HIGHRES_IMU = 105


def pipeline_config(word: str) -> PipelineConfig:
    if word == "none":
        return PipelineConfig(partial_window_s=None)
    pad, s = word.split(":")
    return PipelineConfig(partial_window_s=float(s), partial_pad=pad)


def _imu_offset_usec(data: bytes, frames: list) -> int:
    """tlog stamp − vehicle time, from the first HIGHRES_IMU frame."""
    for _, start, end in frames:
        f = data[start:end]
        if f[0] == 0xFD and (f[7] | f[8] << 8 | f[9] << 16) == HIGHRES_IMU:
            (t,) = struct.unpack_from("<Q", f, 10)
            (stamp,) = _STAMP.unpack_from(data, start - 8)
            return stamp - t
    raise ValueError("no HIGHRES_IMU frame")


def _cut(path: Path, gaps_usec: list[tuple[int, int]]) -> bytes:
    """The tlog with every record whose (vehicle-time) stamp is inside a gap removed."""
    data = path.read_bytes()
    frames = scan_frames(data)
    off = _imu_offset_usec(data, frames)
    keep = []
    for _, start, end in frames:
        (stamp,) = _STAMP.unpack_from(data, start - 8)
        t = stamp - off
        if any(a <= t < b for a, b in gaps_usec):
            continue
        keep.append(data[start - 8 : end])
    return b"".join(keep)


def _replay(models: str, word: str, blob: bytes, tmp: Path) -> list:
    logging.disable(logging.WARNING)
    cfg = config_mod.load(None, {"models": models, "alert_only_airborne": False})
    pipe = load_models(models, 1, batch=1).pipeline(pipeline_config(word))
    tmp.write_bytes(blob)
    r = Replay(cfg, pipe)
    r.feed_file(tmp)
    return [e for e in r.emitted if e.event in ("fault", "anomaly")]


def _one(job: tuple) -> dict:
    models, words, path, label, gap_s, ends, every_s, ngap_s, tmp = job
    tmp = Path(tmp)
    boot = label["boot_time_usec"]
    out: dict = {"flight": path.name}
    f = label.get("fault")
    if f is None or f.get("kind") == "none":
        dur = label["duration_s"]
        starts = np.arange(every_s, dur - ngap_s, every_s)
        gaps = [(boot + int(a * 1e6), boot + int((a + ngap_s) * 1e6)) for a in starts]
        blob = _cut(path, gaps)
        out["gaps"] = len(gaps)
        for w in words:
            out[w] = len(_replay(models, w, blob, tmp))
        return out
    onset = f["onset_time_usec"]
    for e in [None, *ends]:  # None: no gap (the undisturbed delay)
        end = onset - int((e or 0) * 1e6)
        blob = _cut(path, [] if e is None else [(end - int(gap_s * 1e6), end)])
        for w in words if e is not None else words[:1]:
            evs = _replay(models, w, blob, tmp)
            before = [v for v in evs if v.time_usec < onset]
            after = [v for v in evs if v.time_usec >= onset and v.event == "fault"]
            first = after[0] if after else None
            out[f"{w}@{e}" if e is not None else "undisturbed"] = {
                "early": len(before),
                "delay_ms": None if first is None else (first.time_usec - onset) / 1e3,
                "right": first is not None and sorted(first.motors) == sorted(f["motors"]),
                "path": None if first is None else first.detail.get("path"),
            }
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", default="models")
    ap.add_argument("--data", default="data/campaigns/train-b", help="the fault flights")
    ap.add_argument("--normal-data", default="data/campaigns/val-normal-b")
    ap.add_argument("--configs", nargs="+", default=["none", "reflect:0.1", "edge:0.1"])
    ap.add_argument("--gap-s", type=float, default=3.0)
    ap.add_argument("--ends-before", type=float, nargs="+", default=[0.05, 0.1, 0.15])
    ap.add_argument("--normal-every-s", type=float, default=3.0)
    ap.add_argument("--normal-gap-s", type=float, default=0.5)
    ap.add_argument("--faults", type=int, default=60, help="complete-loss flights (every k-th)")
    ap.add_argument("--normals", type=int, default=60, help="normal flights (every k-th)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="build/gap_study.json")
    a = ap.parse_args(argv)
    flights = []
    for d in (a.data, a.normal_data):
        for p in sorted(Path(d).glob("flight_*.json")):
            flights.append((p.with_suffix(".tlog"), json.loads(p.read_text())))

    def normal(lab: dict) -> bool:
        return not lab.get("fault") or lab["fault"].get("kind") == "none"

    faults = [x for x in flights if not normal(x[1]) and x[1]["fault"]["thrust_factor"] == 0.0]
    normals = [x for x in flights if normal(x[1])]
    pick = lambda xs, n: xs[:: max(1, len(xs) // max(1, n))][:n]  # noqa: E731
    chosen = pick(faults, a.faults) + pick(normals, a.normals)
    tmpdir = Path("build/gap_study_tmp")
    tmpdir.mkdir(parents=True, exist_ok=True)
    jobs = [
        (
            a.models,
            a.configs,
            p,
            lab,
            a.gap_s,
            a.ends_before,
            a.normal_every_s,
            a.normal_gap_s,
            str(tmpdir / f"w{i % (4 * a.workers)}_{i}.tlog"),
        )
        for i, (p, lab) in enumerate(chosen)
    ]
    rows = []
    with ProcessPoolExecutor(a.workers) as ex:
        for i, r in enumerate(ex.map(_one, jobs), 1):
            rows.append(r)
            print(f"{i}/{len(jobs)} {r['flight']}", file=sys.stderr, flush=True)
    Path(a.out).write_text(json.dumps(rows, indent=1))
    summarise(rows, a.configs, a.ends_before)
    return 0


def summarise(rows: list[dict], words: list[str], ends: list[float]) -> None:
    normals = [r for r in rows if "gaps" in r]
    gaps = sum(r["gaps"] for r in normals)
    print(f"normal flights {len(normals)}, gaps {gaps}")
    for w in words:
        print(f"  {w:12s} false alarms {sum(r[w] for r in normals)}")
    faults = [r for r in rows if "undisturbed" in r]
    und = {r["flight"]: r["undisturbed"]["delay_ms"] for r in faults}
    _line("undisturbed", "", [r["undisturbed"] for r in faults], [None] * len(faults))
    for e in ends:
        for w in words:
            sel = [r for r in rows if f"{w}@{e}" in r]
            # the limit: undisturbed + 20 ms, or 50 ms after the return where the
            # loss ends after the onset (e < 0: the fault came during it)
            back_ms = max(0.0, -e * 1e3 + 50.0)
            _line(
                f"ends {e:4.2f} s before",
                w,
                [r[f"{w}@{e}"] for r in sel],
                [
                    None if und[r["flight"]] is None else max(und[r["flight"]] + 20, back_ms)
                    for r in sel
                ],
            )


def _line(what: str, w: str, xs: list[dict], ref: list) -> None:
    """One row: detected, named right, delay median and p95, alarms before the onset, and how
    many came later than their limit (``ref``: the same flight's undisturbed delay + 20 ms, or
    the return + 50 ms)."""
    d = np.array([x["delay_ms"] for x in xs if x["delay_ms"] is not None])
    right = sum(x["right"] for x in xs)
    early = sum(x["early"] for x in xs)
    q = (np.median(d), np.percentile(d, 95)) if len(d) else (np.nan, np.nan)
    late = sum(
        1
        for x, u in zip(xs, ref, strict=True)
        if u is not None and (x["delay_ms"] is None or x["delay_ms"] > u)
    )
    paths = sorted({str(x["path"]) for x in xs})
    print(
        f"{what:20s} {w:12s} n {len(xs)} detected {len(d)} right {right}"
        f" median {q[0]:.1f} p95 {q[1]:.1f} ms  early {early}  over the limit {late}"
        f"  paths {paths}"
    )


if __name__ == "__main__":
    raise SystemExit(main())
