"""``fdid train --thresholds-only BUNDLE``: an exported bundle's networks, normalisation,
Mahalanobis model, namer and gate as they are, with the decision settings of a recipe and every
trigger's threshold chosen again on the validation and threshold flights the bundle was trained
on, written as a new bundle.

A checkpoint (``--thresholds-only CKPT``) does the same before export; this is for a bundle whose
checkpoint is not at hand (a shipped one). The thresholds come from the bundle's own ONNX files
run as training runs them (:class:`~fdid.learn.infer.OrtScorer`), so they are the numbers the
checkpoint would give. The recipe's data settings and seed must be the bundle's, and the
campaigns must give its validation and threshold flights (by count and campaign); more threshold
campaigns may be added (normal flights the networks never saw place the thresholds on more hours).
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

from fdid.bundle import MANIFEST, load_bundle, write_derived_bundle
from fdid.dataset import FlightData, split_flights
from fdid.errors import ConfigError, DataError
from fdid.learn.config import TrainConfig
from fdid.learn.infer import BoundedEvidence, OrtScorer
from fdid.learn.train import NONE, thresholds_from_scorers

log = logging.getLogger(__name__)
TRIGGERS = ("fault_threshold", "slow_threshold", "thrust_threshold", "trim_threshold")


def is_bundle(path: Path) -> bool:
    return (Path(path) / MANIFEST).is_file()


def rethreshold_bundle(
    src: Path,
    flights: list[FlightData],
    cfg: TrainConfig,
    val_only: list[FlightData],
    threshold_only: list[FlightData],
    out: Path,
    command: str,
    trim_only: list[FlightData] | None = None,
) -> dict[str, Any]:
    """Write ``out``: the bundle at ``src`` with ``cfg``'s decision settings and its thresholds
    chosen again; returns the new manifest. ConfigError / DataError when the recipe or the
    campaigns are not the bundle's."""
    if Path(out).resolve() == Path(src).resolve():
        raise ConfigError(f"{out}: write the new bundle to another folder than {src}")
    b = load_bundle(src)
    m = json.loads(json.dumps(b.manifest))  # a deep copy
    inp, tr = m["input"], m.get("training", {})
    mine = {"channels": list(cfg.data.channels), "rate_hz": cfg.data.rate_hz,
            "window": cfg.data.window, "stride": cfg.data.stride}  # fmt: skip
    differ = [k for k, v in mine.items() if inp.get(k) != v]
    if tr.get("seed") != cfg.seed:
        differ.append("seed")
    if differ:
        raise ConfigError(
            f"{src}: trained with other {', '.join(differ)} than this recipe's; only the "
            "decision settings may change when the thresholds alone are chosen again"
        )
    _, val_f = split_flights(flights, cfg.data.val_fraction, cfg.seed)
    val_f = val_f + list(val_only)
    counts = tr.get("flights", {})
    known = set(tr.get("data", []))
    trained_on = {f.campaign for f in flights + val_only}
    if len(val_f) != counts.get("validation") or not trained_on <= known:
        raise DataError(
            f"{src}: these campaigns are not the ones it was trained on (its validation flights "
            "differ); give the same --data and --val-data"
        )
    old_thr = [f for f in threshold_only if f.campaign in known]
    if len(old_thr) < counts.get("threshold", 0):  # (more: a known campaign joins them)
        raise DataError(
            f"{src}: its threshold flights are not all here ({len(old_thr)} of "
            f"{counts.get('threshold', 0)}); give its --threshold-data (more campaigns may follow)"
        )
    added = sorted({f.campaign for f in threshold_only} - known)
    if added:
        log.info("thresholds also on %d flights of %s", len(threshold_only) - len(old_thr), added)
    d = b.manifest["detector"]
    errors = OrtScorer.from_file(src / d["file"], len(d["mahalanobis_mean"]), cfg.threads)
    c = b.manifest["classifier"]
    log_probs = OrtScorer.from_file(src / c["file"], len(b.classes), cfg.threads)
    normal = val_f + list(threshold_only)
    bounded = _bounded_evidence(b, log_probs, cfg)
    t = thresholds_from_scorers(
        errors, log_probs, b.scorer, b.normaliser, normal, cfg, trim_only, evidence=bounded
    )
    if bounded is not None:
        if _bound_decided(t, bounded.floor):
            for key in ("fault_threshold", "slow_threshold"):  # its tail fit saw the bounds
                if t.get(f"{key}_choice") is not None:
                    t[f"{key}_choice"]["evidence_bounded_below"] = bounded.floor
            log.info(
                "thresholds: the average ran on %d windows, its first member alone on the rest "
                "(their evidence bounded below %.3f, under every threshold chosen)",
                bounded.exact,
                bounded.floor,
            )
        else:
            log.info("thresholds: a threshold came near the bound: scoring with the whole average")
            t = thresholds_from_scorers(
                errors, log_probs, b.scorer, b.normaliser, normal, cfg, trim_only
            )
    before = {"threshold": b.threshold, **{k: c.get(k) for k in TRIGGERS}}
    m["decision"] = dict(cfg.decision.__dict__)
    m["detector"]["threshold"], m["detector"]["threshold_choice"] = (
        t["threshold"],
        t["threshold_choice"],
    )
    cl = m["classifier"]
    for key in TRIGGERS:
        cl[key], cl[f"{key}_choice"] = t[key], t[f"{key}_choice"]
    for key in ("thrust_threshold", "trim_threshold"):  # as export writes them: only for a
        if t[key] is None:  # bundle that has that trigger
            del cl[key], cl[f"{key}_choice"]
    if "gate" in m["classifier"]:
        log.warning("the model gate was chosen for the previous thresholds: run fdid gate again")
    m["training"]["thresholds_only"] = {"from": str(src), "command": command, "before": before}
    trim_data = {f.campaign for f in trim_only or []}
    m["training"]["data"] = sorted(known | set(added) | trim_data)
    m["training"]["flights"]["threshold"] = len(threshold_only)
    if trim_only:
        m["training"]["flights"]["trim_threshold"] = len(trim_only)
    write_derived_bundle(b.path, m, out)
    after = {k: t[k] for k in before}
    log.info("thresholds before %s, now %s", _fmt(before), _fmt(after))
    return m


def _bounded_evidence(b: Any, log_probs: OrtScorer, cfg: TrainConfig) -> BoundedEvidence | None:
    """For an averaged classifier with its first member alone (``fdid average``), its fault
    evidence bounded where it is under P(no fault) 0.9 of the first member, when the thresholds
    are ones that bound leaves exact: the empirical rule and no thrust trigger (which counts
    windows of evidence above its own level); None: score with the whole average."""
    fm = b.manifest["classifier"].get("first_member")
    d = cfg.decision
    exact_rule = d.threshold_rule == "empirical" and not d.thrust_trigger
    if fm is None or not exact_rule or not d.classifier_trigger:
        return None
    k = int(fm["members"])
    floor = float(np.log(k / 0.9 - 1.0))
    first = OrtScorer.from_file(b.path / fm["file"], len(b.classes), cfg.threads)
    return BoundedEvidence(first, log_probs, k, floor, NONE)


def _bound_decided(t: dict[str, Any], floor: float) -> bool:
    """Whether the classifier's thresholds in ``t`` are what the whole average would give: each
    the highest debounced evidence of the normal flights (no alarm allowed) and above ``floor``."""
    for key in ("fault_threshold", "slow_threshold"):
        c = t.get(f"{key}_choice")
        if c is None:
            continue
        allowed = math.floor(c["target_per_hour"] * c["normal_hours"])
        if allowed != 0 or not c["threshold"] > floor + 1e-6:
            return False
    return True


def _fmt(t: dict[str, Any]) -> str:
    return ", ".join(f"{k} {v:.3f}" for k, v in t.items() if v is not None)
