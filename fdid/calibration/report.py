"""The calibration report: what was fitted on how much flight, each flight's held-out peaks
against its thresholds, the false-alarm rate to expect, and warnings (text, JSON, a figure)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from fdid.bundle import Bundle
from fdid.calibration.checks import FlightCheck
from fdid.calibration.fit import PEAK_KEYS, Fit, HeldOut
from fdid.windows import CHANNEL_GROUPS

MIN_MINUTES = 10.0  # less normal flight than this gives thresholds nobody should trust
GOOD_MINUTES = 20.0
LOW_SPREAD = 0.3  # a gyro spread under this share of the base's: hardly any manoeuvring


def bundle_section(
    label: str,
    out: Path,
    fit: Fit,
    base_thresholds: dict[str, float | None],
    held: list[HeldOut],
    target: float,
    base: Bundle,
) -> dict[str, Any]:
    """The report.json entry of one calibrated bundle (``base``: the bundle it was fitted from)."""
    hours = sum(h.hours for h in held)
    alarms = sum(h.false_alarms for h in held)
    t = fit.thresholds
    warnings = []
    minutes = fit.hours * 60
    if minutes < MIN_MINUTES:
        warnings.append(
            f"only {minutes:.1f} minutes of normal flight: at least {MIN_MINUTES:.0f} (better "
            f"{GOOD_MINUTES:.0f}) are needed for thresholds to trust"
        )
    gyro = [k for k, c in enumerate(base.channels) if c in CHANNEL_GROUPS["gyro"]]
    if gyro and np.max(fit.normaliser.std[gyro] / base.normaliser.std[gyro]) < LOW_SPREAD:
        warnings.append(
            "the flights hold little manoeuvring (rotation rates under "
            f"{LOW_SPREAD:.0%} of the base bundle's training flights'): calibrate on flights "
            "like the ones the vehicle will fly, or hard turns will raise alarms"
        )
    rate = alarms / hours if hours > 0 else float("nan")
    upper = poisson_upper_95(alarms) / hours if hours else None
    if alarms and rate > target:
        warnings.append(
            f"{alarms} false alarm(s) in {hours:.2f} h of held-out flight ({rate:.2f} per hour) "
            f"against a target of {target:g}: fly more normal flights like the ones that alarmed "
            "and calibrate again"
        )
    thresholds = {}
    for name, key in PEAK_KEYS.items():
        choice: Any = t.get(f"{key}_choice")
        if t.get(key) is not None and choice is not None:
            thresholds[name] = {
                "value": t[key],
                "base": base_thresholds.get(name),
                "empirical": choice["empirical"],
                "tail": choice["extrapolated"],
            }
    return {
        "bundle": label,
        "out": str(out),
        "normal_minutes": round(minutes, 2),
        "windows": fit.windows,
        "thresholds": thresholds,
        "gate_calm_share": fit.gate_calm_share,
        "leave_one_out": {
            "false_alarms": alarms,
            "hours": round(hours, 4),
            "per_hour": None if not hours else round(rate, 4),
            "per_hour_upper_95": None if upper is None else round(upper, 3),
            "target_per_hour": target,
        },
        "flights": [
            {
                "name": h.name,
                "hours": round(h.hours, 4),
                "false_alarms": h.false_alarms,
                "peaks_over_threshold": {k: round(v, 3) for k, v in h.peaks.items()},
                "seconds_above": round(h.above_s, 2),
            }
            for h in held
        ],
        "warnings": warnings,
    }


def poisson_upper_95(events: int) -> float:
    """The one-sided 95 % upper bound of a Poisson mean after ``events`` (0 → 3.0)."""
    from scipy.stats import chi2

    return float(chi2.ppf(0.95, 2 * (events + 1)) / 2)


def text(report: dict[str, Any]) -> str:
    """The report as a person reads it."""
    lines = [f"fdid calibrate: {report['base']['path']} → {report['out']}"]
    checks = report["flights"]
    used = [c for c in checks if c["used"]]
    left = [c for c in checks if not c["used"]]
    lines.append(
        f"flights: {len(checks)} given, {len(used)} used "
        f"({sum(c['airborne_s'] for c in used) / 60:.1f} min airborne), {len(left)} left out"
    )
    for c in left:
        lines.append(f"  left out {c['name']}: {'; '.join(c['reasons'])}")
    for b in report["bundles"]:
        lines.append("")
        lines.append(f"{b['bundle']} bundle → {b['out']}")
        lines.append(
            f"  fitted on {b['normal_minutes']:.1f} min of normal airborne flight "
            f"({b['windows']} windows)"
        )
        nz = b.get("normalisation")
        if nz:
            tried = ", ".join(
                f"{k}'s: {v['false_alarms']} alarm(s), mean peak {v['mean_peak']:.2f}"
                for k, v in nz.items()
                if k != "chosen"
            )
            asked = len(nz) == 2  # one tried: asked for with --normalisation
            how = f"--normalisation {nz['chosen']}; held out" if asked else "held out"
            lines.append(f"  normalisation: the {nz['chosen']}'s ({how}, {tried})")
        th = ", ".join(
            f"{n} {v['value']:.3f} (base {v['base']:.3f})"
            for n, v in b["thresholds"].items()
            if v["base"] is not None
        )
        floor = (
            "the vehicle's alone (--below-base)"
            if report.get("thresholds_below_base")
            else "never below the base's"
        )
        lines.append(f"  thresholds ({floor}): {th}")
        if b.get("stricter_thresholds"):
            names = ", ".join(b["stricter_thresholds"])
            lines.append(
                f"  --rule held-out: the stricter rule for {names} (a held-out flight went over "
                "the empirical threshold); the flights held out again with it, below"
            )
        tq = b.get("torque")
        if tq and tq["threshold"] is not None:
            peaks = tq["held_out_peaks"]
            lines.append(
                f"  torque trigger: refitted on the {len(peaks)} flights, threshold "
                f"{tq['threshold']:.3f} (the highest held-out peak; base "
                f"{tq['base_threshold']:.3f})"
            )
        elif tq:
            lines.append(f"  torque trigger: off ({tq['off']})")
        if b["gate_calm_share"] is not None:
            lines.append(f"  model gate: calm on {100 * b['gate_calm_share']:.0f} % of them")
        loo = b["leave_one_out"]
        if loo["hours"]:
            bound = loo["per_hour_upper_95"]
            lines.append(
                f"  leave one flight out: {loo['false_alarms']} false alarm(s) in "
                f"{loo['hours']:.2f} h → {loo['per_hour']:.2f} per flight-hour (95 % bound "
                f"{bound:.2f}; target {loo['target_per_hour']:g})"
            )
        lines.append(
            "  per flight, held out: peak / threshold (detector, fast, slow), alarms "
            "(over 1: the trigger fired; the decision may still have held it back)"
        )
        for f in b["flights"]:
            p = f["peaks_over_threshold"]
            cells = "  ".join(
                f"{p[k]:5.2f}" if k in p else "    -" for k in ("detector", "fast", "slow")
            )
            flag = "  ← above" if any(v > 1 for v in p.values()) else ""
            name = f["name"] if len(f["name"]) <= 30 else "…" + f["name"][-29:]
            lines.append(f"    {name:30s} {cells}   {f['false_alarms']}{flag}")
        for w in b["warnings"]:
            lines.append(f"  warning: {w}")
    for w in report.get("warnings", []):
        lines.append(f"warning: {w}")
    return "\n".join(lines) + "\n"


def figure(report: dict[str, Any], path: Path) -> bool:
    """Each flight's held-out peaks over their thresholds (PNG); False without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    bundles = report["bundles"]
    fig, axes = plt.subplots(
        len(bundles), 1, figsize=(8, 2.8 * len(bundles)), squeeze=False,
        gridspec_kw={"hspace": 1.0},
    )  # fmt: skip
    for ax, b in zip(axes[:, 0], bundles, strict=True):
        names = [f["name"] for f in b["flights"]]
        for j, (k, colour) in enumerate((("detector", "C0"), ("fast", "C3"), ("slow", "C1"))):
            vals = [f["peaks_over_threshold"].get(k, 0.0) for f in b["flights"]]
            ax.bar(
                [i + (j - 1) * 0.27 for i in range(len(names))], vals, 0.27, color=colour, label=k
            )
        ax.axhline(1.0, color="k", lw=0.8, ls="--")
        ax.set_xticks(range(len(names)), names, rotation=60, fontsize=6, ha="right")
        ax.set_ylabel("peak / threshold")
        ax.set_title(f"{b['bundle']} bundle: each flight held out", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return True


def check_dicts(checks: list[FlightCheck]) -> list[dict[str, Any]]:
    return [c.as_dict() for c in checks]
