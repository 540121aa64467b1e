"""``fdid calibrate``: fit a base bundle to one vehicle from its own normal flights.

    fdid calibrate --models models --logs flights/ --out models-myquad

Each log (``.tlog``, ``.bin``, ``.ulg``, or a folder of them) is decoded as ``fdid replay``
decodes it. Flights that cannot be fitted on are left out and named (a fault label, too slow,
hardly airborne, a crash, or one that looks like a fault to the bundle fitted on the others).
For the IMU-only bundle, and for the motor-outputs bundle in ``outputs/`` when the logs have the
outputs, it fits what depends on the vehicle (:mod:`fdid.calibration.fit`), estimates the
false-alarm rate by leaving one flight out at a time, and writes the bundle, ``report.txt``,
``report.json`` and ``peaks.png`` (with matplotlib).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import shutil
import time
from pathlib import Path
from typing import Any

from fdid.errors import ConfigError, DataError

log = logging.getLogger(__name__)
RULES = ("stricter", "empirical", "held-out")
MIN_FOLDS = 5  # fewer flights than this are held out in parts
PIECE_S = 15.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Fit a model bundle to one vehicle from its own normal flights: the networks stay, the "
        "normalisation, the detector's Mahalanobis model, the thresholds and the model gate are "
        "fitted on the vehicle's flights, and the false-alarm rate to expect is measured by "
        "leaving one flight out at a time. Fly 20 minutes or more of the flying the vehicle "
        "will do (hover, turns, climbs, take-offs and landings), with no fault."
    )
    p.add_argument(
        "--models",
        default="models",
        metavar="BASE",
        help="the base models folder (default models/)",
    )
    p.add_argument(
        "--logs",
        nargs="+",
        required=True,
        metavar="PATH",
        help="the vehicle's normal flights: .tlog, .bin, .ulg files or folders; PATH@START:END "
        "takes part of each flight (seconds from its start, or 0:60%%)",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="where to write the bundle")
    p.add_argument(
        "--target-false-alarms-per-hour",
        type=float,
        default=None,
        metavar="F",
        help="false alarms per flight-hour the thresholds aim at (default: the base bundle's)",
    )
    p.add_argument(
        "--rule",
        choices=RULES,
        default=None,
        help="threshold rule (default: the base bundle's, empirical): 'empirical' takes the "
        "highest peaks of normal flight; 'stricter' also extrapolates their exponential tail, "
        "which is far less sensitive (on a simulated 14-inch quad it slowed detection from 57 "
        "to 400 ms); 'held-out': empirical, then 'stricter' for each trigger whose threshold "
        "a held-out flight went over (the held-out estimate said it is too low), held out again",
    )
    p.add_argument(
        "--below-base",
        action="store_true",
        help="let the thresholds fall below the base bundle's where this vehicle's normal "
        "flight is calmer than the base's training flight: faster detection, but only as safe "
        "as the flights given are hard (fly the hardest manoeuvres the vehicle will ever do); "
        "the held-out false-alarm rate in the report says how safe. Default: never below the "
        "base's",
    )
    p.add_argument(
        "--normalisation",
        choices=("held-out", "vehicle", "base"),
        default="held-out",
        help="how the inputs are normalised: 'vehicle' fits each channel's mean and spread on "
        "these flights, 'base' keeps the base bundle's, 'held-out' (default) tries both and "
        "keeps the one whose held-out flights alarm least. Normal flights cannot show what a "
        "normalisation does to naming a fault: where the base bundle's inputs are already "
        "relative to the vehicle (its motor commands less the hover learnt in flight), 'base' "
        "keeps what its networks learnt a loss looks like",
    )
    p.add_argument("--source", default=None, help="IMU source (default: the bundle's)")


def run(args: argparse.Namespace) -> int:
    from fdid.bundles import OUTPUTS_DIR, load_models, needs_outputs
    from fdid.calibration import fit as cf
    from fdid.calibration import report as rep
    from fdid.calibration.checks import check_flight
    from fdid.calibration.write import base_entry

    t0 = time.monotonic()
    base_dir, out = Path(args.models), Path(args.out)
    if out.resolve() == base_dir.resolve():
        raise ConfigError("--out must not be the base bundle's folder (it would be replaced)")
    if out.exists() and not _replaceable(out):
        raise ConfigError(f"--out {out}: exists and is not a bundle folder; choose another")
    models = load_models(base_dir, threads=1)
    target = args.target_false_alarms_per_hour
    if target is None:
        target = models.imu.decision.target_false_alarms_per_hour
    if not target > 0:
        raise ConfigError("--target-false-alarms-per-hour must be above 0")
    rule = args.rule or models.imu.decision.threshold_rule
    source = args.source or models.imu.manifest["input"].get("source", "auto")
    flights = _load_logs(args.logs, models.imu.rate_hz, source)
    checks = [check_flight(f, models.imu.rate_hz, False) for f in flights]
    if not any(c.used for c in checks):
        why = "; ".join(f"{c.name}: {', '.join(c.reasons)}" for c in checks)
        raise DataError(f"none of the {len(checks)} flight(s) can be fitted on ({why})")
    report: dict[str, Any] = {
        "out": str(out),
        "base": base_entry(models.imu, str(base_dir)),
        "command": getattr(args, "command_line", ""),
        "target_false_alarms_per_hour": target,
        "threshold_rule": rule,
        "thresholds_below_base": bool(args.below_base),
        "normalisation": args.normalisation,
        "bundles": [],
        "warnings": [],
    }
    which = cf.NORMALISATIONS if args.normalisation == "held-out" else (args.normalisation,)
    pairs = [("IMU-only", models.imu, out)]
    if models.outputs is not None:
        pairs.append(("motor-outputs", models.outputs, out / OUTPUTS_DIR))
    for label, bundle, dest in pairs:
        use = [f for f, c in zip(flights, checks, strict=True) if c.used]
        if needs_outputs(bundle):
            use = [f for f in use if f.has_outputs]
            if not use:
                report["warnings"].append(
                    "no flight has the motor outputs: the motor-outputs bundle was not "
                    "calibrated, and the daemon will run the IMU-only one on this vehicle"
                )
                continue
        section, fit_checks = _calibrate(
            bundle, label, use, dest, target, rule, report, args.below_base, which
        )
        for name, why in fit_checks.items():
            c = next((c for c in checks if c.name == name), None)
            if c is not None:
                c.reasons.append(why)
            else:  # a part of a flight held out part by part
                report["warnings"].append(f"{label} bundle: part {name} left out: it {why}")
        report["bundles"].append(section)
    if not report["bundles"]:
        raise DataError("no bundle could be calibrated")
    stale = out / OUTPUTS_DIR
    if len(report["bundles"]) == 1 and (stale / "manifest.json").is_file():
        shutil.rmtree(stale)  # an earlier calibration's outputs bundle is not this one's
    report["flights"] = rep.check_dicts(checks)
    report["seconds"] = round(time.monotonic() - t0, 1)
    (out / "report.json").write_text(json.dumps(report, indent=1) + "\n")
    txt = rep.text(report)
    (out / "report.txt").write_text(txt)
    drew = rep.figure(report, out / "peaks.png")
    print(txt, end="")
    print(f"written: {out}/ (bundle, report.txt, report.json{', peaks.png' if drew else ''})")
    return 0


def _calibrate(
    bundle, label, flights, dest, target, rule, report, below_base, which
) -> tuple[dict, dict[str, str]]:
    """Fit one bundle; flights that look like a fault when held out are left out once, and the
    fit done again without them. Returns its report section and those flights' reasons."""
    from fdid.calibration import fit as cf
    from fdid.calibration import report as rep
    from fdid.calibration.torque import fit_vehicle
    from fdid.calibration.write import base_entry, write_bundle

    base = bundle
    # the networks' parts are fitted without the torque trigger, refitted on its own after
    bundle = dataclasses.replace(bundle, torque=None, torque_threshold=None)
    left: dict[str, str] = {}
    base_rule = "empirical" if rule == "held-out" else rule
    given = len(flights)
    flights, cut = _pieces(flights)
    if cut > 1:
        report["warnings"].append(
            f"{label} bundle: {given} flight(s) are too few to hold "
            f"out one at a time: each was cut into up to {cut} parts, held out part by part"
        )
    for _ in range(2):
        if not flights:
            why = "; ".join(left.values()) or "none usable"
            raise DataError(f"{label} bundle: no flight left to fit on ({why})")
        runs = [r for r in (cf.flight_runs(bundle, f) for f in flights) if r.runs]
        log.info(
            "%s bundle: %d flights, %.1f min of normal airborne flight",
            label,
            len(runs),
            60 * sum(r.hours for r in runs),
        )
        if len(runs) < 2:
            raise DataError(
                f"{label} bundle: {len(runs)} usable flight(s); at least 2 are needed, to hold "
                "one out at a time"
            )
        cands = cf.candidates(bundle, runs, target, base_rule, _progress(label), below_base, which)
        chosen = cf.best(cands)
        norm, runs, held = chosen.norm, chosen.runs, chosen.held
        log.info(
            "%s bundle: the %s normalisation (held out: %s)",
            label,
            chosen.name,
            ", ".join(
                f"{c.name} {c.false_alarms} alarms, mean peak {c.mean_peak:.2f}" for c in cands
            ),
        )
        bad = {
            h.name: f"looks like a fault to the bundle fitted on the other flights "
            f"({h.above_s:.1f} s above a threshold)"
            for h in held
            if h.fault_like
        }
        if len(held) - len(bad) < 2:  # too few would be left: kept, and said
            for name, why in bad.items():
                report["warnings"].append(
                    f"{label} bundle: {name} {why}, but without it too few flights are left: "
                    "kept; look at it (fdid replay) and add more normal flights"
                )
            bad = {}
        if not bad:
            break
        left.update(bad)
        flights = [r.flight for r in runs if r.name not in bad]
    stricter: frozenset[str] = frozenset()
    if rule == "held-out":  # the empirical rule, then the stricter one where held out was over
        stricter = cf.reached(held)
        if stricter:
            log.info("%s bundle: held out over %s: the stricter rule there", label,
                     ", ".join(sorted(stricter)))  # fmt: skip
            held = cf.leave_one_out(
                bundle, runs, norm, target, base_rule, _progress(label), below_base, stricter
            )
    fit = cf.fit_parts(bundle, norm, runs, target, base_rule, below_base, stricter)
    calibration = {
        "base": base_entry(bundle, str(bundle.path)),
        "flights": [
            {"name": r.name, "path": str(r.flight.tlog), "normal_s": round(r.hours * 3600, 1)}
            for r in runs
        ],
        "left_out": left,
        "normalisation": chosen.name,
        "normalisation_candidates": {c.name: c.summary() for c in cands},
        "target_false_alarms_per_hour": target,
        "threshold_rule": base_rule,
        "stricter_thresholds": sorted(stricter),
        "thresholds_below_base": below_base,
        "command": report["command"],
    }
    torque = None
    if base.torque is not None:
        source = base.manifest["input"].get("source", "auto")
        torque = fit_vehicle(base.torque, [r.flight for r in runs], source)
        if torque.section is None:
            report["warnings"].append(f"{label} bundle: {torque.reason}")
    write_bundle(bundle, fit, dest, calibration, None if torque is None else torque.section)
    thr = {
        "detector": bundle.threshold,
        "fast": bundle.fault_threshold,
        "slow": bundle.slow_threshold,
        "thrust": bundle.thrust_threshold,
        "trim": bundle.trim_threshold,
    }
    section = rep.bundle_section(label, dest, fit, thr, held, target, bundle)
    section["left_out"] = left
    section["stricter_thresholds"] = sorted(stricter)
    section["normalisation"] = {"chosen": chosen.name, **calibration["normalisation_candidates"]}
    if torque is not None:
        section["torque"] = {
            "base_threshold": base.torque_threshold,
            "threshold": None if torque.section is None else torque.section["threshold"],
            "held_out_peaks": torque.peaks,
            **({"off": torque.reason} if torque.section is None else {}),
        }
    return section, left


def _progress(label: str):
    """Progress lines: each held-out flight, for each normalisation tried."""
    t0 = time.monotonic()

    def say(k: int, n: int) -> None:
        if k == n or k % 5 == 0:
            log.info("%s bundle: held out %d/%d (%.0f s)", label, k, n, time.monotonic() - t0)

    return say


def _pieces(flights: list) -> tuple[list, int]:
    """Flights to hold out one at a time: fewer than MIN_FOLDS flights are cut into equal
    parts of at least PIECE_S each (the part's first second is the windows' warm-up)."""
    if len(flights) >= MIN_FOLDS or not flights:
        return flights, 1
    k = -(-MIN_FOLDS // len(flights))
    out = []
    for f in flights:
        n = max(1, min(k, int(f.duration_s // PIECE_S)))
        out += [f] if n == 1 else [f.sliced(f"{100 * i / n:.0f}%", f"{100 * (i + 1) / n:.0f}%")
                                   for i in range(n)]  # fmt: skip
    return out, k


def _replaceable(out: Path) -> bool:
    """An empty folder, or one holding a bundle (an earlier calibration)."""
    return out.is_dir() and (not any(out.iterdir()) or (out / "manifest.json").is_file())


def _load_logs(paths: list[str], rate_hz: float, source: str) -> list:
    from fdid.dataset import load_logs, split_slice

    flights = []
    for p in paths:
        if not Path(split_slice(p)[0]).exists():
            raise DataError(f"{p}: no such file or folder")
        flights += load_logs(p, rate_hz, source)
    names = [f.name for f in flights]
    if len(set(names)) != len(names):  # two folders with a flight of one name: tell them apart
        for f in flights:
            f.name = f"{Path(str(f.tlog)).parent.name}/{f.name}"
    if not flights:
        raise DataError("no flights in the logs given")
    return flights
