"""``fdid train``: both networks from campaign recordings, into a checkpoint folder."""

from __future__ import annotations

import argparse
import dataclasses
import logging
import time
from pathlib import Path

from fdid.errors import require_torch

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    require_torch()
    p.add_argument(
        "--data",
        action="append",
        required=True,
        metavar="DIR",
        help="campaign folder (firmware-sim campaign); repeat for several",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="checkpoint folder to write")
    p.add_argument(
        "--val-data",
        action="append",
        default=[],
        metavar="DIR",
        help="campaign used only for validation (early stopping and thresholds), e.g. normal "
        "flights",
    )
    p.add_argument(
        "--threshold-data",
        action="append",
        default=[],
        metavar="DIR",
        help="campaign of normal flights used only to choose the thresholds (more flight-hours "
        "place them for a low false-alarm rate; the networks do not change)",
    )
    p.add_argument(
        "--trim-threshold-data",
        action="append",
        default=[],
        metavar="DIR",
        help="campaign of normal flights used only to place the trim trigger's threshold (it "
        "runs no network, so many more hours cost little); needs decision.trim_trigger",
    )
    p.add_argument(
        "--namer-data",
        action="append",
        default=[],
        metavar="DIR",
        help="campaign whose faulty flights train only the partial-loss namer (split by flight "
        "for its validation); the detector, the classifier and the thresholds do not change",
    )
    p.add_argument(
        "--negatives-data",
        action="append",
        default=[],
        metavar="DIR",
        help='campaign of normal flights whose windows join only the classifier\'s "no fault" '
        "examples and the hard negatives' search, e.g. hard manoeuvres (firmware-sim campaign "
        "--kinds none --missions aggressive,velocity); the detector, the split and the "
        "thresholds do not see them",
    )
    p.add_argument("--config", metavar="FILE", help="YAML recipe overriding the defaults")
    p.add_argument(
        "--thresholds-only",
        metavar="CKPT|BUNDLE",
        help="train nothing: take the networks, normalisation and namer of checkpoint CKPT (or "
        "of an exported bundle folder) and choose only the thresholds again, for this recipe's "
        "decision settings (its triggers and their debounce), on the same campaigns it was "
        "trained on; from a bundle, --out is the new bundle folder (run fdid gate on it after)",
    )
    p.add_argument(
        "--teacher",
        metavar="BUNDLE",
        help="distil: the classifier also learns this bundle's probabilities (e.g. an average "
        "of classifiers, fdid average), weighted by the recipe's distil settings; a bundle of "
        "the same channels, window, rate and classes",
    )
    p.add_argument(
        "--threads",
        type=int,
        metavar="N",
        help="threads for torch and ONNX Runtime (default: the recipe's threads, 2); results "
        "depend on it",
    )
    p.add_argument(
        "--torch-seed",
        type=int,
        metavar="N",
        help="the networks' initialisation and batch order (default: the recipe's torch_seed, "
        "else its seed); the flights' split and windows stay the recipe's: another classifier to "
        "average with (fdid average)",
    )
    p.add_argument("--workers", type=int, default=None, help="decoding processes (default: all)")


def run(args: argparse.Namespace) -> int:
    from fdid.dataset import load_campaign
    from fdid.errors import ConfigError
    from fdid.learn.allocator import keep_freed_memory
    from fdid.learn.config import load_config
    from fdid.learn.distil import Teacher
    from fdid.learn.rebundle import is_bundle, rethreshold_bundle
    from fdid.learn.train import rethreshold, save_checkpoint, train

    cfg = load_config(args.config)
    if args.threads is not None:
        if args.threads < 1:
            raise ConfigError("--threads must be ≥ 1")
        cfg = dataclasses.replace(cfg, threads=args.threads)
    if args.torch_seed is not None:
        cfg = dataclasses.replace(cfg, torch_seed=args.torch_seed)
    if args.teacher and args.thresholds_only:
        raise ConfigError("--teacher trains a classifier; --thresholds-only trains nothing")
    if args.negatives_data and args.thresholds_only:
        raise ConfigError("--negatives-data trains a classifier; --thresholds-only trains nothing")
    teacher = Teacher(Path(args.teacher), cfg) if args.teacher else None
    if args.trim_threshold_data and not cfg.decision.trim_trigger:
        raise ConfigError("--trim-threshold-data places the trim trigger's threshold: the recipe "
                          "has no trim trigger (decision.trim_trigger: true)")  # fmt: skip
    if args.thresholds_only and not is_bundle(Path(args.thresholds_only)):
        _same_threshold_campaigns(Path(args.thresholds_only), bool(args.threshold_data))
    t0 = time.monotonic()
    if keep_freed_memory():  # 20-30 % off each epoch here, same numbers (fdid/learn/allocator.py)
        log.info("allocator: freed memory stays in the heap (glibc), for speed; results unchanged")

    def load(dirs: list[str]) -> list:
        return [
            f
            for d in dirs
            for f in load_campaign(d, cfg.data.rate_hz, cfg.data.source, args.workers)
        ]

    flights, val_only, thr_only = load(args.data), load(args.val_data), load(args.threshold_data)
    trim_only = load(args.trim_threshold_data)
    neg_only = load(args.negatives_data)
    faulty = [f for f in neg_only if f.fault_class.kind != "none"]
    if faulty:
        raise ConfigError(f"--negatives-data takes normal flights only: {faulty[0].campaign}/"
                          f"{faulty[0].name} and {len(faulty) - 1} more have a fault")  # fmt: skip
    namer_only = [] if args.thresholds_only else load(args.namer_data)  # its namer is kept
    log.info(
        "%d flights from %d campaign(s) decoded in %.1f s",
        len(flights),
        len(args.data),
        time.monotonic() - t0,
    )
    if args.thresholds_only and is_bundle(Path(args.thresholds_only)):
        src, out = Path(args.thresholds_only), Path(args.out)
        rethreshold_bundle(src, flights, cfg, val_only, thr_only, out, args.command_line, trim_only)
        log.info("bundle written to %s in %.1f s", out, time.monotonic() - t0)
        return 0
    if args.thresholds_only:
        result = rethreshold(
            Path(args.thresholds_only), flights, cfg, val_only, thr_only, trim_only
        )
    else:
        result = train(flights, cfg, val_only, thr_only, namer_only, teacher, trim_only, neg_only)
    out = Path(args.out)
    data = {f.campaign for f in flights + val_only + thr_only + namer_only + trim_only + neg_only}
    data |= set(result.state.get("thresholds_only", {}).get("trained_by", {}).get("data", []))
    meta = {
        "command": args.command_line,
        "data": sorted(data),  # every campaign the bundle learnt from (a kept namer's too)
        "train_seconds": round(time.monotonic() - t0, 1),
    }
    save_checkpoint(result, cfg, out, meta)
    log.info("checkpoint written to %s in %.1f s", out, time.monotonic() - t0)
    return 0


def _same_threshold_campaigns(ckpt: Path, given: bool) -> None:
    """Before any campaign is decoded: a checkpoint's thresholds are chosen again only on the
    threshold flights it was trained with, so --threshold-data where it had none (or none where
    it had some) is refused at once, with the way to use other flights."""
    import json

    from fdid.errors import DataError

    try:
        was = json.loads((ckpt / "state.json").read_text()).get("flights", {}).get("threshold")
    except (OSError, ValueError):
        return  # not a checkpoint: the full check says so
    if was is None or bool(was) == given:
        return
    had = f"{len(was)} threshold flights" if was else "no --threshold-data"
    raise DataError(
        f"{ckpt}: it was trained with {had}; give the same --threshold-data, or export it "
        "(fdid export) and pass the bundle to --thresholds-only, which takes other flights"
    )
