"""``fdid eval``: run the ONNX bundle over test campaigns as the daemon would, write report.json,
report.md and figures; optionally the paper's SVM and MiniRocket on the same windows."""

from __future__ import annotations

import argparse
import logging
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from fdid.errors import ConfigError, DataError

log = logging.getLogger(__name__)
_BUNDLE = None  # per worker process: loaded once by the pool initializer
_GATE = True  # per worker process: the airborne gate (fdid eval --ungated turns it off)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--data",
        action="append",
        required=True,
        metavar="DIR",
        help="test campaign folder; repeat for several (e.g. faults and normal)",
    )
    p.add_argument("--models", default="models", metavar="DIR", help="bundle (default models/)")
    p.add_argument("--report", required=True, metavar="DIR", help="where to write the report")
    p.add_argument(
        "--baselines",
        default="",
        metavar="LIST",
        help="comma-separated: svm,minirocket (needs --train-data)",
    )
    p.add_argument(
        "--train-data",
        action="append",
        default=[],
        metavar="DIR",
        help="training campaign for the (supervised) baselines",
    )
    p.add_argument(
        "--ungated",
        action="store_true",
        help="count alerts whatever the recorded armed and landed state says (as fdid run with "
        "alert_only_airborne: false); by default, as fdid run does, only while armed and airborne",
    )
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")


def _init(models: str, gate: bool = True) -> None:
    global _BUNDLE, _GATE
    from fdid.bundle import load_bundle

    _BUNDLE = load_bundle(models, threads=1)
    _GATE = gate


def _one(flight):
    from fdid.evaluation.flights import evaluate_flight

    return evaluate_flight(_BUNDLE, flight, gate=_GATE)


def run(args: argparse.Namespace) -> int:
    from fdid.bundle import load_bundle
    from fdid.dataset import load_campaign
    from fdid.evaluation import figures, metrics, report

    names = [n for n in args.baselines.split(",") if n]
    bad = [n for n in names if n not in ("svm", "minirocket")]
    if bad:
        raise ConfigError(f"--baselines: unknown {bad[0]!r}; choose from svm, minirocket")
    if names and not args.train_data:
        raise ConfigError("--baselines needs --train-data DIR (they are supervised)")
    bundle = load_bundle(args.models)
    t0 = time.monotonic()
    src = bundle.manifest["input"].get("source", "auto")
    test = [f for d in args.data for f in load_campaign(d, bundle.rate_hz, src, args.workers)]
    trained_on = set(bundle.manifest["training"].get("data", []))
    overlap = sorted({f.campaign for f in test} & trained_on)
    if overlap:
        raise DataError(f"test campaign(s) {', '.join(overlap)} were used for training")
    workers = args.workers or os.cpu_count() or 1
    log.info("evaluating %d flights on %d workers", len(test), workers)
    outcomes = []
    with ProcessPoolExecutor(
        workers, initializer=_init, initargs=(args.models, not args.ungated)
    ) as ex:
        for k, o in enumerate(ex.map(_one, test, chunksize=2), 1):
            outcomes.append(o)
            if k % 50 == 0 or k == len(test):
                log.info("evaluated %d/%d flights (%.0f s)", k, len(test), time.monotonic() - t0)
    summary = metrics.summarise(outcomes)
    out = Path(args.report)
    out.mkdir(parents=True, exist_ok=True)
    figures.roc(outcomes, out / "roc.png")
    conf = summary["identification"].pop("confusion_at_300ms")
    figures.confusion(conf["truth"], conf["pred"], conf["labels"], out / "confusion.png")
    loss = [o for o in outcomes if o.cls.kind == "prop_loss"]
    figures.delays([o.delay_ms for o in loss if o.delay_ms is not None], out / "delays.png")
    picks = _trace_picks(outcomes)
    figures.score_traces(picks, bundle.threshold, out / "scores.png")
    baselines = None
    if names:
        train = [f for d in args.train_data for f in load_campaign(d, bundle.rate_hz, src)]
        from fdid.evaluation.baselines import run_baselines

        baselines = run_baselines(names, train, test, bundle)
    meta = {
        "command": args.command_line,
        "models": str(args.models),
        "data": sorted({f.campaign for f in test}),
        "training_data": sorted(trained_on),
        "overlap": overlap,
        "airborne_gate": not args.ungated,
        "seconds": round(time.monotonic() - t0, 1),
    }
    report.write(out, summary, meta, baselines)
    for what, value, ok in report.checks(summary):
        log.info("%-32s %s %s", what, value, "ok" if ok else "NOT MET")
    g = summary["classifier_gate"]
    if bundle.gate_limits is not None and g["calm_share_normal"] is not None:
        log.info(
            "model gate: calm on %.1f %% of normal windows, %d windows hidden that mattered",
            100 * g["calm_share_normal"],
            g["missed_windows"],
        )
    log.info("report written to %s", out)
    return 0


def _trace_picks(outcomes):
    """A few flights for the score-over-time figure: losses of 1, 2 and 3 motors, a partial loss
    and a normal flight."""
    picks = []
    for want in ((1, "prop_loss"), (2, "prop_loss"), (3, "prop_loss"), (1, "partial"), (0, "none")):
        for o in outcomes:
            if o.cls.kind == want[1] and len(o.cls.motors) == want[0]:
                picks.append(o)
                break
    return picks
