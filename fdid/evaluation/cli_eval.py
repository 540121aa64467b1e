"""``fdid eval``: run the ONNX bundle over test campaigns as the daemon would, write report.json,
report.md and figures; optionally the paper's SVM and MiniRocket on the same windows.

``--data`` takes campaign folders, folders of real logs (their subfolders too) or single
recordings (``.tlog``, ``.bin``, ``.ulg``). A recording whose IMU is slower than the daemon
would monitor (0.9 × the bundle's rate, as ``min_imu_rate_hz: auto``) is skipped, and the
report says why and what to set on the autopilot; a recording without a label is taken as a
normal flight and the report names it."""

from __future__ import annotations

import argparse
import logging
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from fdid.errors import ConfigError, DataError
from fdid.recording import SUFFIXES

log = logging.getLogger(__name__)
_BUNDLE = None  # per worker process: loaded once by the pool initializer
_GATE = True  # per worker process: the airborne gate (fdid eval --ungated turns it off)
MIN_RATE_SHARE = 0.9  # slower than this share of the bundle's rate: not monitored (skipped)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--data",
        action="append",
        required=True,
        metavar="DIR",
        help="test campaign folder, folder of logs (subfolders included) or one .tlog/.bin/.ulg; "
        "repeat for several (e.g. faults and normal); PATH@START:END: that part of each flight "
        "(seconds from its start, or 60%%:)",
    )
    p.add_argument(
        "--models",
        default="models",
        metavar="DIR",
        help="bundle (default models/); with a motor-outputs bundle in DIR/outputs/, both paths "
        "on the same flights, side by side",
    )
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
    from fdid.bundles import OUTPUT_MESSAGES, needs_outputs, outputs_bundle_dir
    from fdid.dataset import load_campaign, split_slice
    from fdid.evaluation import figures, metrics, report

    names = [n for n in args.baselines.split(",") if n]
    bad = [n for n in names if n not in ("svm", "minirocket")]
    if bad:
        raise ConfigError(f"--baselines: unknown {bad[0]!r}; choose from svm, minirocket")
    if names and not args.train_data:
        raise ConfigError("--baselines needs --train-data DIR (they are supervised)")
    bundle = load_bundle(args.models)
    outputs_dir = outputs_bundle_dir(args.models) if not needs_outputs(bundle) else None
    t0 = time.monotonic()
    src = bundle.manifest["input"].get("source", "auto")
    loaded = []
    for spec in args.data:  # PATH, or PATH@START:END: that part of each flight
        path, part = split_slice(spec)
        for d in data_folders(path):
            camp = load_campaign(d, bundle.rate_hz, src, args.workers)
            loaded += camp if part is None else [f.sliced(*part) for f in camp]
    test, skipped = split_too_slow(loaded, MIN_RATE_SHARE * bundle.rate_hz, src)
    if needs_outputs(bundle):  # an outputs bundle alone: only the flights that recorded them
        test, no_outputs = split_without_outputs(test)
        skipped += no_outputs
        if not test:
            raise DataError(
                f"{args.models}: this bundle reads the motor outputs ({OUTPUT_MESSAGES}) and none "
                f"of the {len(no_outputs)} recordings has them; evaluate an IMU-only bundle"
            )
    for s in skipped:
        log.warning("skipped %s: %s", s["file"], s["reason"])
    if not test:
        raise DataError(
            f"no recording fast enough to evaluate ({len(skipped)} skipped: IMU below "
            f"{MIN_RATE_SHARE * bundle.rate_hz:.0f} Hz)"
        )
    trained_on = set(bundle.manifest["training"].get("data", []))
    overlap = sorted({f.campaign for f in test} & trained_on)
    if overlap:
        raise DataError(f"test campaign(s) {', '.join(overlap)} were used for training")
    outcomes = _evaluate(args.models, test, not args.ungated, args.workers, t0)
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
        "skipped": skipped,
        "seconds": round(time.monotonic() - t0, 1),
    }
    paths = None
    if outputs_dir is not None:
        with_out, _ = split_without_outputs(test)
        meta["outputs_models"] = str(outputs_dir)
        out_trained = set(load_bundle(outputs_dir).manifest["training"].get("data", []))
        out_overlap = sorted({f.campaign for f in with_out} & out_trained)
        if out_overlap:
            raise DataError(
                f"test campaign(s) {', '.join(out_overlap)} were used to train {outputs_dir}"
            )
        if with_out:
            log.info("the motor-outputs bundle %s on the %d flights with outputs", outputs_dir,
                     len(with_out))  # fmt: skip
            out_outcomes = _evaluate(str(outputs_dir), with_out, not args.ungated, args.workers, t0)
            out_summary = metrics.summarise(out_outcomes)
            out_summary["identification"].pop("confusion_at_300ms")
            imu_same = [o for o, f in zip(outcomes, test, strict=True) if f.has_outputs]
            imu_summary = metrics.summarise(imu_same) if len(imu_same) < len(test) else summary
            imu_summary["identification"].pop("confusion_at_300ms", None)
            paths = {"imu": imu_summary, "outputs": out_summary}
            if baselines is not None:  # the outputs bundle's row: windows drawn the same way
                from fdid.evaluation.baselines import run_baselines

                ob = run_baselines([], [], with_out, load_bundle(outputs_dir))
                baselines["fdid with motor outputs"] = ob["fdid"]
            report.write(out / "outputs", out_summary, {**meta, "models": str(outputs_dir)}, None)
            for what, value, ok in report.checks(out_summary, outputs=True):
                log.info("outputs: %-32s %s %s", what, value, "ok" if ok else "NOT MET")
        else:
            log.warning("no flight recorded the motor outputs: %s not evaluated", outputs_dir)
    report.write(out, summary, meta, baselines, paths)
    for what, value, ok in report.checks(summary):
        verdict = "n/a" if value.startswith("n/a") else "ok" if ok else "NOT MET"
        log.info("%-32s %s %s", what, value, verdict)
    g = summary["classifier_gate"]
    if bundle.gate_limits is not None and g["calm_share_normal"] is not None:
        log.info(
            "model gate: calm on %.1f %% of normal windows, %d windows hidden that mattered",
            100 * g["calm_share_normal"],
            g["missed_windows"],
        )
    log.info("report written to %s", out)
    return 0


def _evaluate(models: str, flights: list, gate: bool, workers: int | None, t0: float) -> list:
    """Each flight through the bundle at ``models`` as the daemon would, in worker processes."""
    workers = workers or os.cpu_count() or 1
    log.info("evaluating %d flights on %d workers", len(flights), workers)
    outcomes = []
    with ProcessPoolExecutor(workers, initializer=_init, initargs=(models, gate)) as ex:
        for k, o in enumerate(ex.map(_one, flights, chunksize=2), 1):
            outcomes.append(o)
            if k % 50 == 0 or k == len(flights):
                log.info("evaluated %d/%d flights (%.0f s)", k, len(flights), time.monotonic() - t0)
    return outcomes


def split_without_outputs(flights: list) -> tuple[list, list[dict]]:
    """(flights that recorded the motor outputs, the others as skipped entries)."""
    keep = [f for f in flights if f.has_outputs]
    skipped = [
        {
            "flight": f.name,
            "campaign": f.campaign,
            "file": f.tlog.name if f.tlog is not None else f.name,
            "reason": "no motor outputs in the recording",
            "what_to_set": "stream SERVO_OUTPUT_RAW (ArduPilot SRn_RC_CHAN) or "
            "ACTUATOR_OUTPUT_STATUS (PX4) at the IMU's rate",
            "labelled": f.labelled,
        }
        for f in flights
        if not f.has_outputs
    ]
    return keep, skipped


def data_folders(path: str | Path) -> list[Path]:
    """The folders (or the one recording) a ``--data`` names: a recording, or a folder and every
    subfolder of it that holds recordings (hidden ones, such as caches, left out)."""
    p = Path(path)
    if p.is_file() or not p.is_dir():
        return [p]  # load_campaign says what is wrong with it
    found = [
        d
        for d in [p, *sorted(q for q in p.rglob("*") if q.is_dir())]
        if not any(part.startswith(".") for part in d.relative_to(p).parts)
        and any(f.suffix.lower() in SUFFIXES and f.is_file() for f in d.iterdir())
    ]
    if not found:
        raise DataError(f"{p}: no recordings (.tlog, .bin, .ulg) in it or its subfolders")
    return found


def split_too_slow(flights: list, required_hz: float, source: str) -> tuple[list, list[dict]]:
    """(flights to evaluate, skipped): a flight whose recording's IMU is slower than
    ``required_hz`` is skipped, with the rate, the reason and what to set on the autopilot."""
    from fdid.imu import IMU_SOURCES
    from fdid.recording import open_recording, rates

    keep, skipped = [], []
    for f in flights:
        rate = f.imu_rate_hz
        rec = None
        if rate is None:  # an older cache: read the recording's own rate
            rec = open_recording(f.tlog, details=False)
            rate = rec.rate_hz(
                "auto" if rec.kind != "tlog" or source not in IMU_SOURCES else source
            )
        if rate >= required_hz:
            keep.append(f)
            continue
        rec = rec or open_recording(f.tlog)
        log_src = "auto" if rec.kind != "tlog" or source not in IMU_SOURCES else source
        skipped.append(
            {
                "flight": f.name,
                "campaign": f.campaign,
                "file": f.tlog.name,
                "imu_rate_hz": round(float(rate), 2),
                "reason": f"IMU {rate:.1f} Hz, below the {required_hz:.0f} Hz the model needs",
                "what_to_set": rates.how_to_log_faster(rec.kind, rec.params, required_hz),
                "labelled": f.labelled,
                "source": rec.source(log_src),
            }
        )
    return keep, skipped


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
