"""``report.json`` and ``report.md``: the numbers, and plainly where the bundle meets its targets
and where a baseline does better."""

from __future__ import annotations

import json
from pathlib import Path

from fdid.evaluation.metrics import PARTIAL_NAMED_MS, PARTIAL_STRONG

TARGETS = [  # (label, path in the summary, comparison, value)
    ("window ROC-AUC", ("detection", "window_roc_auc"), ">=", 0.99),
    ("delay median (ms)", ("detection", "delay_ms_median"), "<=", 80.0),
    ("delay p95 (ms)", ("detection", "delay_ms_p95"), "<=", 150.0),
    ("false alarms per flight-hour", ("detection", "false_alarms_per_flight_hour"), "<=", 0.1),
    ("identification at 300 ms", ("identification", "accuracy_at_300ms"), ">=", 0.99),
]


# the motor-outputs path's targets (issue "Motor outputs")
OUTPUTS_TARGETS = [
    ("delay median (ms)", ("detection", "delay_ms_median"), "<=", 30.0),
    ("delay p95 (ms)", ("detection", "delay_ms_p95"), "<=", 100.0),
    ("false alarms per flight-hour", ("detection", "false_alarms_per_flight_hour"), "<=", 0.1),
    ("identification at 100 ms", ("identification", "accuracy_at_100ms"), ">=", 0.95),
    ("identification at 300 ms", ("identification", "accuracy_at_300ms"), ">=", 0.99),
]
SIDE_BY_SIDE = [  # (label, path in the summary, digits)
    ("flights", ("flights",), 4),
    ("normal flight-hours", ("normal_flight_hours",), 4),
    ("window ROC-AUC", ("detection", "window_roc_auc"), 4),
    ("propeller losses detected", ("detection", "prop_loss_detected"), 4),
    ("of", ("detection", "prop_loss_flights"), 4),
    ("delay median (ms)", ("detection", "delay_ms_median"), 4),
    ("delay p95 (ms)", ("detection", "delay_ms_p95"), 4),
    ("delay max (ms)", ("detection", "delay_ms_max"), 4),
    ("false alarms", ("detection", "false_alarms"), 4),
    ("false alarms per flight-hour", ("detection", "false_alarms_per_flight_hour"), 3),
    ("identification at 100 ms", ("identification", "accuracy_at_100ms"), 4),
    ("identification at 200 ms", ("identification", "accuracy_at_200ms"), 4),
    ("identification at 300 ms", ("identification", "accuracy_at_300ms"), 4),
    ("identification at 500 ms", ("identification", "accuracy_at_500ms"), 4),
    ("partial ≥ 50 %: detected", ("partial_ge_50pct", "detected"), 4),
    ("partial ≥ 50 %: motor named", ("partial_ge_50pct", "motor_named"), 4),
    ("partial ≥ 50 %: flights", ("partial_ge_50pct", "flights"), 4),
]


def _get(d: dict, path: tuple[str, ...]):
    for k in path:
        d = d.get(k) if isinstance(d, dict) else None
    return d


def _fmt(v, digits: int = 4) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)


def checks(summary: dict, outputs: bool = False) -> list[tuple[str, str, bool]]:
    """(what, measured with its target, met) for the IMU path's targets, or with ``outputs``
    the motor-outputs path's."""
    rows = []
    for label, path, op, target in OUTPUTS_TARGETS if outputs else TARGETS:
        v = _get(summary, path)
        ok = v is not None and (v >= target if op == ">=" else v <= target)
        rows.append((label, f"{_fmt(v)} (target {op} {target:g})", bool(ok)))
    d = summary["detection"]
    rows.append(
        (
            "every propeller loss detected",
            f"{d['prop_loss_detected']}/{d['prop_loss_flights']}",
            d["prop_loss_detected"] == d["prop_loss_flights"],
        )
    )
    p = summary["partial_ge_50pct"]
    if p["flights"]:
        rows.append(
            (
                "partial ≥ 50 % detected",
                f"{p['detected']}/{p['flights']} (target ≥ 95 %)",
                p["detected"] >= 0.95 * p["flights"],
            )
        )
        share = 0.95 if outputs else 0.9
        rows.append(
            (
                "partial ≥ 50 %: motor named",
                f"{p['motor_named']}/{p['flights']} (target ≥ {100 * share:.0f} %)",
                p["motor_named"] >= share * p["flights"],
            )
        )
    mild = [r for r in summary.get("partial_all", []) if r["thrust_factor"] == "(0.5, 0.7]"]
    if outputs and mild and mild[0]["flights"]:
        r = mild[0]
        rows.append(
            (
                "partial 30-50 % detected",
                f"{r['detected']}/{r['flights']} (target ≥ 80 %)",
                r["detected"] >= 0.8 * r["flights"],
            )
        )
    return rows


def side_by_side(columns: dict[str, dict]) -> list[str]:
    """Markdown lines: one row per figure, one column per path's summary."""
    names = list(columns)
    lines = [
        "| what | " + " | ".join(names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for label, path, digits in SIDE_BY_SIDE:
        vals = [_fmt(_get(columns[n], path), digits) for n in names]
        lines.append(f"| {label} | " + " | ".join(vals) + " |")
    return lines


def write(
    report_dir: Path,
    summary: dict,
    meta: dict,
    baselines: dict | None,
    paths: dict[str, dict] | None = None,
) -> None:
    """report.json and report.md; ``paths``: with a motor-outputs bundle, each path's summary
    by name (``imu``, ``outputs``), shown side by side with the outputs path's own targets."""
    report_dir.mkdir(parents=True, exist_ok=True)
    outputs = (paths or {}).get("outputs")
    out_checks = checks(outputs, True) if outputs else []
    doc = {
        "meta": meta,
        "summary": summary,
        "baselines": baselines,
        "checks": [{"what": a, "value": b, "met": c} for a, b, c in checks(summary)],
        **({"paths": paths} if paths else {}),
        **(
            {"outputs_checks": [{"what": a, "value": b, "met": c} for a, b, c in out_checks]}
            if outputs
            else {}
        ),
    }
    (report_dir / "report.json").write_text(json.dumps(doc, indent=1, default=_plain) + "\n")
    md = markdown(summary, meta, baselines)
    if paths and outputs:
        md = _paths_section(paths, meta) + md
    (report_dir / "report.md").write_text(md)


def _paths_section(paths: dict[str, dict], meta: dict) -> str:
    """The two paths on the same flights, first in the report."""
    out = paths["outputs"]
    lines = [
        "# Both paths on the same flights",
        "",
        f"`imu`: the IMU-only bundle `{meta['models']}`; `outputs`: the motor-outputs bundle "
        f"`{meta.get('outputs_models', '?')}` on the flights that recorded the outputs "
        f"({out['flights']} of {paths['imu']['flights']}). The rest of this report is the IMU-only "
        "path's; the outputs path's own report is in `outputs/`.",
        "",
        *side_by_side(paths),
        "",
        "Motor-outputs path, its targets:",
        "",
        "| what | measured | met |",
        "|---|---|---|",
        *[f"| {a} | {b} | {_met(b, c)} |" for a, b, c in checks(out, True)],
        "",
    ]
    return "\n".join(lines) + "\n"


def _plain(o):
    """numpy scalars → Python numbers for JSON."""
    if hasattr(o, "item"):
        return o.item()
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def markdown(s: dict, meta: dict, baselines: dict | None) -> str:
    d, i, p = s["detection"], s["identification"], s["partial_ge_50pct"]
    lines = [
        "# fdid evaluation report",
        "",
        f"Bundle `{meta['models']}` on {s['flights']} test flights from "
        f"{', '.join(meta['data'])} ({s['normal_flight_hours']:.2f} hours of normal flight). "
        f"Command: `{meta['command']}`.",
        f"Training campaigns: {', '.join(meta.get('training_data', [])) or 'unknown'}; "
        f"overlap with the test campaigns: {meta.get('overlap') or 'none'}.",
        "",
        "## Targets",
        "",
        "| what | measured | met |",
        "|---|---|---|",
        *[f"| {a} | {b} | {_met(b, c)} |" for a, b, c in checks(s)],
        "",
        *_label_lines(s.get("labels"), meta.get("skipped") or []),
        "## Detection (vehicle time)",
        "",
        f"- window ROC-AUC {_fmt(d['window_roc_auc'])}",
        f"- propeller losses detected {d['prop_loss_detected']}/{d['prop_loss_flights']}; delay "
        f"median {_fmt(d['delay_ms_median'])} ms, p95 {_fmt(d['delay_ms_p95'])} ms, max "
        f"{_fmt(d['delay_ms_max'])} ms",
        f"- false alarms {d['false_alarms']} in {s['normal_flight_hours']:.2f} h = "
        f"{_fmt(d['false_alarms_per_flight_hour'])} per flight-hour "
        f"(by mission: {d['false_alarms_by_mission'] or 'none'}); one per alert episode, its "
        "identification updates included; "
        + (
            "alerts and hours only while the recording says armed and airborne, as `fdid run` "
            "alerts by default"
            if meta.get("airborne_gate", True)
            else "every alert and hour, armed and airborne or not (`--ungated`)"
        ),
        "",
        "## Identification of the 15 propeller losses",
        "",
        "| first identification | 100 ms | 200 ms | 300 ms | 500 ms | macro-F1 (300 ms) |",
        "|---|---|---|---|---|---|",
        f"| {_fmt(i['first_identification_accuracy'])} | {_fmt(i['accuracy_at_100ms'])} | "
        f"{_fmt(i['accuracy_at_200ms'])} | {_fmt(i['accuracy_at_300ms'])} | "
        f"{_fmt(i['accuracy_at_500ms'])} | {_fmt(i['macro_f1_at_300ms'])} |",
        "",
        "Per-class recall at 300 ms: "
        + ", ".join(f"{k} {_fmt(v, 3)}" for k, v in i["per_class_recall_at_300ms"].items()),
        "",
        "## Partial losses",
        "",
        f"≥ 50 % of one motor's thrust lost: {p['detected']}/{p['flights']} detected, motor named "
        f"in {p['motor_named']}/{p['flights']} (median delay {_fmt(p['delay_ms_median'])} ms).",
        "",
        "| thrust factor | flights | detected | motor named at +500 ms | first alert's motor "
        "right | median delay |",
        "|---|---|---|---|---|---|",
        *[
            f"| {r['thrust_factor']} | {r['flights']} | {r['detected']} | {r['motor_named']} | "
            f"{r.get('first_alert_named_right', '-')} | {_fmt(r.get('delay_ms_median'))} ms |"
            for r in s["partial_all"]
        ],
        "",
        *_look_at_lines(s.get("labels")),
        *_gate_lines(s.get("classifier_gate")),
        "Figures: `roc.png`, `confusion.png`, `delays.png`, `scores.png`.",
        "",
    ]
    if baselines:
        lines += _baseline_table(baselines)
    return "\n".join(lines)


def _met(value: str, ok: bool) -> str:
    """``yes``, ``**no**``, or ``n/a`` where the test flights had nothing to measure it on."""
    return "n/a" if value.startswith("n/a") else "yes" if ok else "**no**"


def _hours(h: float) -> str:
    return f"{h:.3f} h ({h * 60:.1f} min)"


def _label_lines(lab: dict | None, skipped: list[dict]) -> list[str]:
    """Plainly: which flights had a label and which did not (taken as normal), the false alarms
    per flight-hour over each (airborne hours only, unless --ungated), the flights with a
    persistent fault and what was said there, and the recordings skipped, with why."""
    if not lab:
        return []
    out = ["## Flights by label", ""]
    for key, what in (
        ("labelled_normal", "Labelled normal flights"),
        ("unlabelled", "No label beside the recording, taken as normal flights (fault unknown)"),
    ):
        g = lab[key]
        if not g["flights"]:
            out.append(f"- {what}: none.")
            continue
        names = ", ".join(f"`{n}`" for n in g["flights"][:20])
        if len(g["flights"]) > 20:
            names += f" and {len(g['flights']) - 20} more (report.json lists each)"
        out.append(
            f"- {what}: {len(g['flights'])} ({names}); {_hours(g['normal_flight_hours'])} of "
            f"normal flight; {g['false_alarms']} false alarms = "
            f"**{_fmt(g['false_alarms_per_flight_hour'])} per flight-hour**."
        )
    pf = lab["persistent_fault"]
    if pf["flights"]:
        out.append(
            f"- With a persistent fault the whole flight (e.g. a damaged propeller: no propeller "
            f"loss, so neither a false alarm nor a miss; an anomaly of unknown cause is the right "
            f"answer): {len(pf['flights'])}, {_hours(pf['airborne_hours'])} airborne; flagged "
            f"{pf['flagged']}/{len(pf['flights'])} ({pf['alert_episodes']} alert episodes); "
            f"{pf['said_prop_loss']} named a propeller loss (wrong)."
        )
    if skipped:
        out.append(
            "- Skipped (IMU too slow, or no motor outputs for a bundle that reads them): "
            f"{len(skipped)}: " + "; ".join(f"`{k['file']}` ({k['reason']})" for k in skipped) + "."
        )
        hints = {k["what_to_set"] for k in skipped}
        out += ["", *[f"  What to set: {h}" for h in sorted(hints)]]
    rows = lab["per_flight"]
    if rows and (len(rows) <= 30 or lab["unlabelled"]["flights"] or pf["flights"]):
        out += [
            "",
            "| flight | label | airborne | normal | alert episodes | false alarms "
            "| per flight-hour "
            "| alerts said |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in rows:
            label = r["persistent_fault"] or r["label"]
            said = ", ".join(f"{k} ×{v}" for k, v in r["alerts_said"].items()) or "-"
            out.append(
                f"| {r['flight']} | {label} | {r['airborne_hours'] * 60:.1f} min | "
                f"{r['normal_flight_hours'] * 60:.1f} min | {r['alert_episodes']} | "
                f"{r['false_alarms']} | {_fmt(r['false_alarms_per_flight_hour'])} | {said} |"
            )
    return [*out, ""]


def _look_at_lines(lab: dict | None, slowest: int = 5) -> list[str]:
    """The flights behind the figures that miss: each false alarm, each propeller loss named
    wrong at onset + 300 ms (what was said), and the slowest detections."""
    rows = (lab or {}).get("per_flight") or []
    key = "named_at_300ms"  # metrics.IDENT_AT_MS
    if not rows:
        return []
    loss = [r for r in rows if r["label"] == "prop_loss"]
    alarms = [r for r in rows if r["false_alarms"]]
    wrong = [r for r in loss if r[key] != r["fault"]]
    slow = sorted((r for r in loss if r["delay_ms"] is not None), key=lambda r: -r["delay_ms"])

    def where(r: dict) -> str:
        return f"`{r['campaign']}/{r['flight']}` ({r['mission']})"

    out = ["## Flights to look at", ""]
    out.append(
        "- False alarms: "
        + ("; ".join(f"{where(r)} ×{r['false_alarms']}" for r in alarms) if alarms else "none")
        + "."
    )
    out.append(
        "- Propeller losses named wrong at onset + 300 ms: "
        + (
            "; ".join(f"{where(r)} {r['fault']}, said {r[key] or 'nothing'}" for r in wrong)
            if wrong
            else "none"
        )
        + "."
    )
    if slow:
        out.append(
            f"- The {min(slowest, len(slow))} slowest detections: "
            + "; ".join(f"{where(r)} {r['fault']} {_fmt(r['delay_ms'])} ms" for r in slow[:slowest])
            + "."
        )
    undetected = [r for r in loss if r["delay_ms"] is None]
    if undetected:
        out.append("- Not detected: " + "; ".join(f"{where(r)} {r['fault']}" for r in undetected))
    strong = [
        r for r in rows
        if r["label"] == "partial" and r.get("thrust_factor") is not None
        and r["thrust_factor"] <= PARTIAL_STRONG and r.get("partial_named") is False
    ]  # fmt: skip
    if strong:
        late = f"named_at_{PARTIAL_NAMED_MS}ms"
        out.append(
            f"- Partial losses of ≥ 50 % not named by onset + {PARTIAL_NAMED_MS} ms: "
            + "; ".join(
                f"{where(r)} {r['fault']} at {r['thrust_factor']:.2f}, first alert "
                + (f"{_fmt(r['delay_ms'])} ms" if r["delay_ms"] is not None else "never")
                + f", said {r.get(late) or 'nothing'}"
                for r in strong
            )
            + "."
        )
    return [*out, ""]


def _gate_lines(g: dict | None) -> list[str]:
    """The gate's section, for a bundle that has one (some window found calm)."""
    if not g or not g["calm_share_normal"]:
        return []
    missions = ", ".join(f"{m} {_fmt(v, 3)}" for m, v in g["calm_share_normal_by_mission"].items())
    return [
        "## The model gate",
        "",
        f"Windows of normal flight the gate found calm (the daemon runs neither model there "
        f"while nothing is pending and the flight has had no alert): "
        f"{_fmt(g['calm_share_normal'], 3)} (by mission: {missions}); "
        f"of fault windows (50 ms to 1 s after onset): {_fmt(g['calm_share_fault'], 3)}. Calm "
        f"windows it should not have hidden (where heeded, fault evidence above the "
        f"classifier's lower threshold or anomaly score above the autoencoder's): "
        f"{g['missed_windows']}.",
        "",
    ]


def _baseline_table(b: dict) -> list[str]:
    names = [n for n in b if n not in ("windows", "classes")]
    cols = [
        "window_roc_auc",
        *[f"window_accuracy_at_{d}ms" for d in (100, 200, 300, 500)],
        "ms_per_window",
    ]
    lines = [
        "## Baselines on the same windows",
        "",
        f"Detection on {b['windows']['detection_test']} test windows, identification on "
        f"{b['windows']['identification_test']} windows at fixed delays after onset (single "
        "window, no decision logic); time per window single-threaded, detector and classifier.",
        "",
        "| model | ROC-AUC | acc 100 ms | acc 200 ms | acc 300 ms | acc 500 ms | ms/window |",
        "|---|---|---|---|---|---|---|",
    ]
    for n in names:
        lines.append(f"| {n} | " + " | ".join(_fmt(b[n].get(c)) for c in cols) + " |")
    wins = []
    for n in names:
        if n.startswith("fdid"):
            continue
        better = [c for c in cols[:-1] if (b[n].get(c) or 0) > (b["fdid"].get(c) or 0)]
        if better:
            wins.append(f"{n} beats fdid on {', '.join(better)}")
        if b[n]["ms_per_window"] < b["fdid"]["ms_per_window"]:
            wins.append(f"{n} is faster per window")
    lines += ["", "Where the baselines win: " + ("; ".join(wins) if wins else "nowhere") + ".", ""]
    return lines
