"""``fdid torque``: fit a bundle's torque trigger (:mod:`fdid.torque`) and place its threshold.

The command model is fitted by least squares on the airborne samples of the ``--fit-data``
campaigns before any fault (past the first second of each airborne span: the take-off's ground
contact is not flight), at the IMU's own rate; the threshold is the highest score over the
airborne samples of the ``--threshold-data`` campaigns' normal flights (validation flights: no
alarm on them, as the trim's threshold), times ``--margin``. No network runs and torch is not
needed; the bundle's networks and other thresholds are not touched.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from fdid.errors import ConfigError, DataError

log = logging.getLogger(__name__)
SKIP_S = 1.0  # of each airborne span, not fitted on (the take-off)
DEFAULT_RATE_HZ = 200.0  # the F450's IMU


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--models",
        default="models/outputs",
        metavar="DIR",
        help="a bundle that reads the motor outputs (default models/outputs/)",
    )
    p.add_argument(
        "--fit-data",
        action="append",
        required=True,
        metavar="DIR",
        help="campaign whose fault-free flight the command model is fitted on; repeat",
    )
    p.add_argument(
        "--threshold-data",
        action="append",
        required=True,
        metavar="DIR",
        help="campaign of normal validation flights that place the threshold; repeat",
    )
    p.add_argument("--out", metavar="DIR", help="write the bundle here (default: in place)")
    p.add_argument(
        "--rate",
        type=float,
        default=None,
        metavar="HZ",
        help=f"the IMU's own rate (default {DEFAULT_RATE_HZ:g}; the recordings' must agree)",
    )
    p.add_argument(
        "--res-tau",
        type=float,
        default=0.3,
        metavar="S",
        help="the residual's low-pass time constant (default 0.3 s)",
    )
    p.add_argument(
        "--rotor-tau",
        type=float,
        default=0.05,
        metavar="S",
        help="the rotors' thrust lag (default 0.05 s)",
    )
    p.add_argument(
        "--min-explained",
        type=float,
        default=0.7,
        help="share of the residual one motor's pattern must explain (default 0.7)",
    )
    p.add_argument(
        "--margin",
        type=float,
        default=1.0,
        help="threshold = margin × the highest validation score (default 1.0)",
    )
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")


def _peak(args) -> tuple[str, float, float]:
    from fdid.dataset import airborne_samples
    from fdid.torque import torque_series

    model, f = args
    if f.outputs is None:
        return f.name, 0.0, 0.0
    s, _, _ = torque_series(model, f.values[:, 0:3], f.values[:, 3:6], f.outputs, f.time_usec)
    m = airborne_samples(f)
    hours = float(m.sum()) / model.rate_hz / 3600.0
    return f"{f.campaign}/{f.name}", float(s[m].max()) if m.any() else 0.0, hours


def _check_rate(flights, rate: float) -> None:
    """The recordings' own IMU rate must be the one the model is fitted at."""
    rates = sorted({round(f.imu_rate_hz) for f in flights if f.imu_rate_hz})
    if rates and rates != [round(rate)]:
        raise DataError(
            f"the recordings' IMU rate is {', '.join(map(str, rates))} Hz, not {rate:g}: give "
            "--rate (the torque trigger runs on a stream at the rate it was fitted at)"
        )


def run(args: argparse.Namespace) -> int:
    from fdid.bundle import MANIFEST, load_bundle, write_derived_bundle
    from fdid.dataset import airborne_samples, load_campaign
    from fdid.torque import fit

    t0 = time.monotonic()
    bundle = load_bundle(args.models)
    if "outputs" not in (bundle.manifest["input"].get("inputs") or []):
        raise ConfigError(
            f"{args.models}: the torque trigger needs a bundle that reads the motor "
            "outputs (its manifest's input.inputs has no 'outputs')"
        )
    if not args.margin > 0 or not args.res_tau > 0 or not args.rotor_tau > 0:
        raise ConfigError("--margin, --res-tau and --rotor-tau must be positive")
    source = bundle.manifest["input"].get("source", "auto")
    rate = float(args.rate or DEFAULT_RATE_HZ)
    fit_flights = [
        f for d in args.fit_data for f in load_campaign(d, rate, source) if f.outputs is not None
    ]
    if args.rate is None:
        _check_rate(fit_flights, rate)
    if not fit_flights:
        raise DataError("no flight with motor outputs in the --fit-data campaigns")
    log.info("fitting the command model on %d flights at %g Hz", len(fit_flights), rate)
    try:
        model = fit(
            [
                (f.values[:, 0:3], f.values[:, 3:6], f.outputs, airborne_samples(f, SKIP_S))
                for f in fit_flights
            ],
            rate_hz=rate,
            rotor_tau_s=args.rotor_tau,
            res_tau_s=args.res_tau,
            min_explained=args.min_explained,
        )
    except ValueError as e:
        raise DataError(f"the command model: {e}") from None
    fitted_on = sorted({f.campaign for f in fit_flights})
    del fit_flights
    log.info(
        "fitted on %d samples (%.1f h); residual sd %s rad/s²",
        model.rows,
        model.rows / rate / 3600,
        np.round(model.sd, 2).tolist(),
    )
    thr_flights = [
        f
        for d in args.threshold_data
        for f in load_campaign(d, rate, source)
        if f.labelled and f.fault_class.kind == "none"
    ]
    if not thr_flights:
        raise DataError("no normal flight in the --threshold-data campaigns")
    workers = args.workers or os.cpu_count() or 1
    with ProcessPoolExecutor(workers) as ex:
        peaks = list(ex.map(_peak, [(model, f) for f in thr_flights], chunksize=8))
    hours = sum(h for _, _, h in peaks)
    top = sorted(peaks, key=lambda p: -p[1])[:3]
    threshold = args.margin * top[0][1]
    if not threshold > 0:
        raise DataError("the validation flights' scores are all 0: nothing to place a threshold on")
    log.info(
        "threshold %.4f: %.2f × the highest score over %d normal flights (%.1f h airborne; "
        "highest %s)",
        threshold,
        args.margin,
        len(peaks),
        hours,
        ", ".join(f"{n} {p:.4f}" for n, p, _ in top),
    )
    m = json.loads(json.dumps(bundle.manifest))
    m["torque"] = {
        "model": model.to_dict(),
        "threshold": threshold,
        "threshold_choice": {
            "rule": "margin × the highest score over the normal flights",
            "margin": args.margin,
            "highest": top[0][1],
            "highest_flights": [n for n, _, _ in top],
            "p99_of_flight_peaks": float(np.quantile([p for _, p, _ in peaks], 0.99)),
            "flights": len(peaks),
            "airborne_hours": hours,
            "data": sorted({f.campaign for f in thr_flights}),
        },
        "fitted_on": fitted_on,
        "command": args.command_line,
        "use": "the decision's torque trigger: the score (a motor's lost share of full thrust "
        "that explains the angular acceleration the commands do not) above the threshold; its "
        "motor names a partial loss where the classifier names nothing (fdid/torque.py)",
    }
    out = Path(args.out) if args.out else Path(args.models)
    if args.out:
        write_derived_bundle(Path(args.models), m, out)
    else:
        path = out / MANIFEST
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(m, indent=1) + "\n")
        tmp.replace(path)
        load_bundle(out)  # what the daemon will do: verify it loads
    log.info("torque trigger written to %s (%.0f s)", out / MANIFEST, time.monotonic() - t0)
    return 0
