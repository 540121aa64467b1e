"""``fdid gate``: choose a bundle's gate (:mod:`fdid.gate`), which lets the daemon skip both
models on plainly normal windows, on its own training campaigns and write it into the manifest.

Every flight is run as ``fdid eval`` runs it, without a gate; the windows the gate must leave
open are those whose classifier evidence was above the lower threshold, or whose autoencoder
score was above its threshold, where the decider would have heeded the gate (nothing pending,
no alert yet on the flight) in airborne flight (on the ground alerts are held, and the decision
starts afresh at take-off); the normal windows are those of normal airborne flight. The networks
and the thresholds are not touched.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from pathlib import Path

import numpy as np

from fdid.errors import ConfigError, DataError

log = logging.getLogger(__name__)
NORMAL_EVERY = 4  # every 4th normal window is enough for the medians
_BUNDLE = None  # per worker process


def add_arguments(p: argparse.ArgumentParser) -> None:
    from fdid.gate import DEFAULT_MARGIN

    p.add_argument("--models", default="models", metavar="DIR", help="bundle (default models/)")
    p.add_argument(
        "--data",
        action="append",
        required=True,
        metavar="DIR",
        help="a campaign the bundle was trained on; repeat (faults, partial losses, normal)",
    )
    p.add_argument(
        "--margin",
        type=float,
        default=DEFAULT_MARGIN,
        help=f"the level's fraction of the lowest safe one (default {DEFAULT_MARGIN})",
    )
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")


def _init(models: str) -> None:
    global _BUNDLE
    from fdid.bundle import load_bundle

    _BUNDLE = load_bundle(models, threads=1)
    _BUNDLE.gate_limits = None  # choose on the ungated decisions


def _one(flight) -> tuple[np.ndarray, np.ndarray, int]:
    """(normal windows' features, every NORMAL_EVERY-th), (guarded windows' features), windows."""
    from fdid.evaluation.flights import evaluate_flight
    from fdid.gate import gate_features

    b = _BUNDLE
    o = evaluate_flight(b, flight)
    x, _ = flight.windows(b.window, b.stride, b.channels)
    f = gate_features(b.normaliser.apply(x)).astype(np.float32)
    return f[o.roc_label == 0][::NORMAL_EVERY], f[o.guarded], len(f)


def run(args: argparse.Namespace) -> int:
    from fdid.bundle import MANIFEST, load_bundle
    from fdid.dataset import load_campaign
    from fdid.gate import GATE_FEATURES, choose_gate

    bundle = load_bundle(args.models)
    if bundle.fault_threshold is None:
        raise ConfigError(
            f"{args.models}: the classifier is no trigger here, there is nothing to gate"
        )
    if not 0 < args.margin <= 1:
        raise ConfigError("--margin must be in (0, 1]")
    t0 = time.monotonic()
    src = bundle.manifest["input"].get("source", "auto")
    trained_on = set(bundle.manifest["training"].get("data", []))
    flights = []
    for d in args.data:
        camp = load_campaign(d, bundle.rate_hz, src, args.workers)
        if camp and camp[0].campaign not in trained_on:
            raise DataError(
                f"{d} ({camp[0].campaign}) is not one of the bundle's training campaigns "
                f"({', '.join(sorted(trained_on))}): the gate is chosen on training data only"
            )
        flights += camp
    if not flights:
        raise DataError("no flights in the campaigns given")
    workers = args.workers or os.cpu_count() or 1
    log.info("running %d flights without a gate on %d workers", len(flights), workers)
    normal, guarded, windows = [], [], 0
    with ProcessPoolExecutor(workers, initializer=_init, initargs=(args.models,)) as ex:
        for k, (n, g, w) in enumerate(ex.map(_one, flights, chunksize=2), 1):
            normal.append(n)
            guarded.append(g)
            windows += w
            if k % 100 == 0 or k == len(flights):
                log.info("%d/%d flights (%.0f s)", k, len(flights), time.monotonic() - t0)
    choice = choose_gate(np.concatenate(normal), np.concatenate(guarded), args.margin)
    path = Path(args.models) / MANIFEST
    m = json.loads(path.read_text())
    m["classifier"]["gate"] = {
        "features": GATE_FEATURES,
        "limits": choice.limits,
        "choice": {
            **{k: v for k, v in asdict(choice).items() if k != "limits"},
            "windows": windows,
            "data": sorted({f.campaign for f in flights}),
            "command": args.command_line,
        },
        "use": "the daemon runs neither model on a window whose every gate feature is below its "
        "limit while nothing is pending and the flight has had no alert (fdid/gate.py)",
    }
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(m, indent=1) + "\n")
    tmp.replace(path)
    load_bundle(args.models)  # what the daemon will do: verify it loads
    log.info(
        "gate written to %s: level %.3f (%.2f of the lowest safe %.3f over %d guarded windows); "
        "calm in %.1f %% of %d normal windows (%.0f s)",
        path,
        choice.level,
        choice.margin,
        choice.lowest_level,
        choice.guarded_windows,
        100 * choice.calm_share_normal,
        choice.normal_windows,
        time.monotonic() - t0,
    )
    return 0
