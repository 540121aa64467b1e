"""The torque trigger fitted to one vehicle (``fdid calibrate``; :mod:`fdid.torque`).

The base bundle's command model is its training vehicle's: another airframe turns otherwise for
the same commands (inertia, arms, motors, propellers), so its normal manoeuvres would read as
lost thrust. Calibration fits the model again on the vehicle's own normal flights, with the
base's settings, and places the threshold by leaving one flight out at a time: each flight is
scored by the model fitted on the others, and the threshold is the highest of those held-out
peaks (so no flight, seen as new, would have alarmed). With fewer than two usable flights, or
flights at another IMU rate than the model's, the calibrated bundle has no torque trigger, and
the report says why.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

from fdid.dataset import FlightData, airborne_samples, at_rate
from fdid.torque import TorqueModel, fit, torque_series

log = logging.getLogger(__name__)
SKIP_S = 1.0  # of each airborne span, not fitted on (the take-off), as fdid torque


@dataclass
class TorqueFit:
    """A vehicle's torque trigger, or why it has none."""

    section: dict[str, Any] | None  # the manifest's "torque", None: no trigger
    reason: str = ""
    peaks: dict[str, float] = field(default_factory=dict)  # each flight's held-out peak


def _settings(m: TorqueModel) -> dict[str, float]:
    d = m.to_dict()
    return {k: d[k] for k in ("rate_hz", "rotor_tau_s", "tau_s", "res_tau_s", "min_explained",
                              "expo", "spin_min", "spin_max")}  # fmt: skip


def fit_vehicle(base: TorqueModel, flights: list[FlightData], source: str = "auto") -> TorqueFit:
    """Refit ``base``'s model on the vehicle's normal ``flights`` (any grid: each is decoded
    again at the model's rate) and place its threshold on them, one held out at a time."""
    rate = base.rate_hz
    own = [at_rate(f, rate, source) for f in flights if f.tlog is not None]
    rates = sorted({round(f.imu_rate_hz) for f in own if f.imu_rate_hz})
    if rates and rates != [round(rate)]:
        return TorqueFit(None, f"the flights' IMU rate is {rates} Hz, the torque model's "
                         f"{rate:g} Hz: no torque trigger")  # fmt: skip
    own = [
        f for f in own if f.outputs is not None and airborne_samples(f, SKIP_S).sum() > 10 * rate
    ]
    if len(own) < 2:
        return TorqueFit(
            None,
            f"{len(own)} flight(s) with motor outputs and 10 s of airborne "
            "flight: at least 2 are needed to place the torque threshold held out",
        )
    parts = [
        (f.values[:, 0:3], f.values[:, 3:6], f.outputs, airborne_samples(f, SKIP_S)) for f in own
    ]
    settings = _settings(base)
    peaks: dict[str, float] = {}
    for i, f in enumerate(own):
        m = fit(parts[:i] + parts[i + 1 :], **settings)
        s, _, _ = torque_series(m, *parts[i][:3], f.time_usec)
        peaks[f.name] = float(s[airborne_samples(f)].max())
    threshold = max(peaks.values())
    if not threshold > 0:
        return TorqueFit(None, "the held-out scores are all 0: no torque threshold", peaks)
    model = fit(parts, **settings)
    log.info("torque trigger: refitted on %d flights, threshold %.4f (highest held-out peak, %s)",
             len(own), threshold, max(peaks, key=peaks.get))  # fmt: skip
    section = {
        "model": model.to_dict(),
        "threshold": threshold,
        "threshold_choice": {
            "rule": "the highest peak of each flight scored by the model fitted on the others",
            "highest": threshold,
            "held_out_peaks": peaks,
            "flights": len(own),
        },
        "fitted_on": "the vehicle's own flights (fdid calibrate)",
    }
    return TorqueFit(section, "", peaks)
