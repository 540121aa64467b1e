"""Aggregate per-flight outcomes into the report's numbers (all in vehicle time)."""

from __future__ import annotations

from collections import Counter

import numpy as np
from sklearn.metrics import f1_score, roc_auc_score

from fdid.evaluation.flights import IDENT_DELAYS_MS, FlightOutcome

IDENT_AT_MS = 300  # identification "within 300 ms": the class in force at onset + 300 ms
PARTIAL_STRONG = 0.5  # partial losses of ≥ 50 % of thrust (factor ≤ 0.5) are scored
PARTIAL_NAMED_MS = 500  # ... their motor named by the identification in force at onset + 500 ms


def _pct(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def _scored_fault(o: FlightOutcome) -> bool:
    return o.cls.kind == "prop_loss" or (
        o.cls.kind == "partial" and o.thrust_factor <= PARTIAL_STRONG
    )


def summarise(outcomes: list[FlightOutcome]) -> dict:
    """The report's metrics from every test flight's outcome."""
    labels = np.concatenate([o.roc_label for o in outcomes if _keep_roc(o)])
    sel = labels >= 0
    two = len(set(labels[sel])) == 2
    aucs = {}
    for name in ("detection", "scores"):
        s = np.concatenate([getattr(o, name) for o in outcomes if _keep_roc(o)])
        aucs[name] = float(roc_auc_score(labels[sel], s[sel])) if two else None
    auc = aucs["detection"]
    hours = sum(o.normal_hours for o in outcomes)
    fa = sum(o.false_alarms for o in outcomes)
    fa_missions: Counter[str] = Counter()
    for o in outcomes:
        fa_missions[o.mission] += o.false_alarms
    loss = [o for o in outcomes if o.cls.kind == "prop_loss"]
    partial = [o for o in outcomes if o.cls.kind == "partial" and o.thrust_factor <= PARTIAL_STRONG]
    delays = [o.delay_ms for o in loss if o.delay_ms is not None]
    out: dict = {
        "flights": len(outcomes),
        "normal_flight_hours": round(hours, 3),
        "detection": {
            "window_roc_auc": auc,
            "window_roc_auc_autoenc_only": aucs["scores"],
            "prop_loss_flights": len(loss),
            "prop_loss_detected": sum(o.first_alert_usec is not None for o in loss),
            "delay_ms_median": _pct(delays, 50),
            "delay_ms_p95": _pct(delays, 95),
            "delay_ms_max": max(delays) if delays else None,
            "false_alarms": fa,
            "false_alarms_per_flight_hour": fa / hours if hours else None,
            "false_alarms_by_mission": dict(fa_missions),
        },
        "identification": _ident(loss),
        "partial_ge_50pct": {
            "flights": len(partial),
            "detected": sum(o.first_alert_usec is not None for o in partial),
            "motor_named": sum(_motor_right(o) for o in partial),
            "first_alert_named_right": sum(_first_right(o) for o in partial),
            "delay_ms_median": _pct([o.delay_ms for o in partial if o.delay_ms is not None], 50),
        },
        "partial_all": _partial_by_factor([o for o in outcomes if o.cls.kind == "partial"]),
        "classifier_gate": _gate(outcomes),
        "labels": label_groups(outcomes),
    }
    return out


def _status(o: FlightOutcome) -> str:
    """What the label says of a flight: ``normal``, ``unlabelled`` (taken as normal),
    ``persistent_fault`` (e.g. propeller damage throughout) or its fault kind."""
    if o.persistent_fault:
        return "persistent_fault"
    if not o.labelled:
        return "unlabelled"
    return "normal" if o.cls.kind == "none" else o.cls.kind


def _said(o: FlightOutcome) -> Counter[str]:
    """What the alerts of a flight said, by cause: ``prop_loss M1+3``, ``partial M2``,
    ``unknown`` (an anomaly or a fault of unknown cause)."""
    said: Counter[str] = Counter()
    for e in o.events:
        if e.event in ("anomaly", "fault"):
            motors = "+".join(str(m) for m in e.motors)
            cause = e.kind if e.kind in ("prop_loss", "partial") and motors else "unknown"
            said[cause if cause == "unknown" else f"{cause} M{motors}"] += 1
    return said


def _group(group: list[FlightOutcome]) -> dict:
    hours = sum(o.normal_hours for o in group)
    fa = sum(o.false_alarms for o in group)
    return {
        "flights": [o.name for o in group],
        "normal_flight_hours": round(hours, 4),
        "false_alarms": fa,
        "false_alarms_per_flight_hour": fa / hours if hours else None,
    }


def label_groups(outcomes: list[FlightOutcome]) -> dict:
    """Flights by what their label says: labelled normal flights and flights with no label
    (taken as normal: their alerts are false alarms here, over their airborne hours), each with
    its false alarms per flight-hour; flights with a persistent fault (a damaged propeller for
    the whole flight: no propeller loss, so neither false alarms nor misses) with what their
    alerts said; and one row per flight."""
    by = {k: [o for o in outcomes if _status(o) == k] for k in ("normal", "unlabelled")}
    damaged = [o for o in outcomes if _status(o) == "persistent_fault"]
    rows = []
    for o in outcomes:
        pf = o.persistent_fault or {}
        rows.append(
            {
                "flight": o.name,
                "campaign": o.campaign,
                "label": _status(o),
                "persistent_fault": (
                    f"{pf.get('kind')} M{'+'.join(str(m) for m in pf.get('motors', []))}"
                    if pf
                    else None
                ),
                "mission": o.mission,
                "fault": o.cls.name if o.cls.kind != "none" else None,
                "thrust_factor": o.thrust_factor if o.cls.kind == "partial" else None,
                "delay_ms": o.delay_ms,
                f"named_at_{IDENT_AT_MS}ms": o.ident_at.get(IDENT_AT_MS),
                "partial_named": _motor_right(o) if o.cls.kind == "partial" else None,
                f"named_at_{PARTIAL_NAMED_MS}ms": o.ident_at.get(PARTIAL_NAMED_MS),
                "airborne_hours": round(o.airborne_hours, 4),
                "normal_flight_hours": round(o.normal_hours, 4),
                "alert_episodes": o.alert_episodes,
                "false_alarms": o.false_alarms,
                "false_alarms_per_flight_hour": (
                    o.false_alarms / o.normal_hours if o.normal_hours else None
                ),
                "alerts_said": dict(_said(o)),
            }
        )
    return {
        "labelled_normal": _group(by["normal"]),
        "unlabelled": _group(by["unlabelled"]),
        "persistent_fault": {
            "flights": [o.name for o in damaged],
            "airborne_hours": round(sum(o.airborne_hours for o in damaged), 4),
            "flagged": sum(o.alert_episodes > 0 for o in damaged),
            "alert_episodes": sum(o.alert_episodes for o in damaged),
            "said_prop_loss": sum(
                any(k.startswith("prop_loss") for k in _said(o)) for o in damaged
            ),
        },
        "per_flight": rows,
    }


def _gate(outcomes: list[FlightOutcome]) -> dict:
    """How often the gate let the daemon skip the models: its share of calm windows in normal
    flight (overall and by mission) and after a fault's onset, and the calm windows that it
    should not have hidden (where heeded, the classifier's evidence above its lower threshold or
    the autoencoder's score above its threshold: where it changed what the decision saw)."""
    scored = [o for o in outcomes if o.calm is not None]
    by_mission: dict[str, list[np.ndarray]] = {}
    for o in scored:
        by_mission.setdefault(o.mission, []).append(o.calm[o.roc_label == 0])

    def share(parts: list[np.ndarray]) -> float | None:
        n = sum(len(p) for p in parts)
        return float(sum(int(p.sum()) for p in parts) / n) if n else None

    return {
        "calm_share_normal": share([p for ps in by_mission.values() for p in ps]),
        "calm_share_normal_by_mission": {m: share(p) for m, p in sorted(by_mission.items())},
        "calm_share_fault": share([o.calm[o.roc_label == 1] for o in scored]),
        "missed_windows": sum(o.gate_missed for o in scored),
    }


def _keep_roc(o: FlightOutcome) -> bool:
    return o.cls.kind in ("none", "prop_loss") or _scored_fault(o)


def _motor_right(o: FlightOutcome) -> bool:
    """A partial loss counts as named when the identification in force at 500 ms names its motor
    (as a partial loss or a loss of that motor alone)."""
    name = o.ident_at.get(PARTIAL_NAMED_MS)
    return name in (o.cls.name, "M" + o.cls.name[1:])


def _first_right(o: FlightOutcome) -> bool:
    """A partial loss whose first identification, whenever it came (the trim trigger names a
    mild one seconds after onset), names its motor."""
    return o.first_ident in (o.cls.name, "M" + o.cls.name[1:])


def _ident(loss: list[FlightOutcome]) -> dict:
    truth = [o.cls.name for o in loss]
    res: dict = {
        "first_identification_accuracy": _acc([o.first_ident for o in loss], truth),
    }
    for d in IDENT_DELAYS_MS:
        res[f"accuracy_at_{d}ms"] = _acc([o.ident_at.get(d) for o in loss], truth)
        res[f"window_accuracy_at_{d}ms"] = _acc([o.window_pred_at.get(d) for o in loss], truth)
    pred = [o.ident_at.get(IDENT_AT_MS) or "none" for o in loss]
    classes = sorted(set(truth))
    res["per_class_recall_at_300ms"] = {
        c: _acc([p for p, t in zip(pred, truth, strict=True) if t == c], [c] * truth.count(c))
        for c in classes
    }
    res["macro_f1_at_300ms"] = (
        float(f1_score(truth, pred, labels=classes, average="macro")) if truth else None
    )
    res["confusion_at_300ms"] = {"labels": [*classes, "none", "?"], "truth": truth, "pred": pred}
    return res


def _partial_by_factor(partial: list[FlightOutcome]) -> list[dict]:
    rows = []
    for lo, hi in ((0.0, 0.35), (0.35, 0.5), (0.5, 0.7), (0.7, 1.0)):
        g = [o for o in partial if lo < o.thrust_factor <= hi]
        rows.append(
            {
                "thrust_factor": f"({lo}, {hi}]",
                "flights": len(g),
                "detected": sum(o.first_alert_usec is not None for o in g),
                "motor_named": sum(_motor_right(o) for o in g),
                "first_alert_named_right": sum(_first_right(o) for o in g),
                "delay_ms_median": _pct([o.delay_ms for o in g if o.delay_ms is not None], 50),
            }
        )
    return rows


def _acc(pred: list, truth: list) -> float | None:
    if not truth:
        return None
    return sum(p == t for p, t in zip(pred, truth, strict=True)) / len(truth)
