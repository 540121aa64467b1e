"""A calibrated bundle on disk: the base's ONNX files copied, its manifest with the fitted parts
in place and a ``calibration`` entry naming the base bundle and the flights it was fitted on."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from fdid import __version__
from fdid.bundle import MANIFEST, Bundle, sha256_file, write_derived_bundle
from fdid.calibration.fit import Fit


def write_bundle(
    base: Bundle,
    fit: Fit,
    out: Path,
    calibration: dict[str, Any],
    torque: dict[str, Any] | None = None,
) -> Path:
    """Write ``out`` (replacing a bundle there) and load it back as the daemon would.
    ``torque``: the vehicle's torque trigger (fdid.calibration.torque); None: the calibrated
    bundle has none, whatever the base had."""
    m = json.loads(json.dumps(base.manifest))  # a deep copy
    m.pop("torque", None)
    if torque is not None:
        m["torque"] = torque
    t = fit.thresholds
    m["normalisation"] = fit.normaliser.as_dict()
    det = m["detector"]
    det["mahalanobis_mean"] = [float(v) for v in fit.scorer.mean_]
    det["mahalanobis_inv_cov"] = fit.scorer.inv_cov_.tolist()
    det["threshold"], det["threshold_choice"] = t["threshold"], t["threshold_choice"]
    cl = m["classifier"]
    for key in ("fault_threshold", "slow_threshold", "thrust_threshold", "trim_threshold"):
        if key in cl or t[key] is not None:
            cl[key], cl[f"{key}_choice"] = t[key], t[f"{key}_choice"]
    if fit.gate_limits is not None:
        gate = cl["gate"]
        gate["limits"] = [float(v) for v in fit.gate_limits]
        gate["choice"] = {
            **gate["choice"],
            "scales_from": "the vehicle's normal windows (fdid calibrate)",
            "calm_share_normal": fit.gate_calm_share,
            "normal_windows": fit.windows,
        }
    elif "gate" in cl:
        del cl["gate"]
    m["decision"]["target_false_alarms_per_hour"] = calibration["target_false_alarms_per_hour"]
    m["decision"]["threshold_rule"] = calibration["threshold_rule"]
    m["calibration"] = {**calibration, "fdid_version": __version__}
    write_derived_bundle(base.path, m, out)
    return out


def base_entry(base: Bundle, given: str) -> dict[str, Any]:
    """How the calibrated manifest names its base bundle."""
    return {
        "path": given,
        "manifest_sha256": sha256_file(base.path / MANIFEST),
        "files": dict(base.manifest["files"]),
        "training_data": base.manifest.get("training", {}).get("data", []),
        "thresholds": {
            "detector": base.threshold,
            "fast": base.fault_threshold,
            "slow": base.slow_threshold,
            **({"thrust": base.thrust_threshold} if base.thrust_threshold is not None else {}),
            **({"trim": base.trim_threshold} if base.trim_threshold is not None else {}),
        },
    }
