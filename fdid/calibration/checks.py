"""Which of a vehicle's flights ``fdid calibrate`` may fit on, and why not the others.

A flight is left out (and named, with why) when its label says it had a fault, its IMU is slower
than the bundle's rate, it was hardly airborne, its specific force says it crashed or landed hard
while airborne, or (for a bundle that needs them) it has no motor outputs. A flight that looks
like a fault to the bundle fitted on the others is found later (:mod:`fdid.calibration.fit`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fdid.dataset import WARMUP_S, FlightData

MIN_AIRBORNE_S = 20.0  # a flight shorter than this in the air adds too little to fit on
RATE_MARGIN = 0.9  # an IMU slower than this share of the bundle's rate is too slow
CRASH_G = 6.0  # |specific force| over 30 ms above this many g while airborne: a crash
CRASH_SAMPLES_S = 0.03
G_MSS = 9.80665


@dataclass
class FlightCheck:
    """One flight as calibration sees it (seconds are vehicle time)."""

    name: str
    path: str
    duration_s: float
    airborne_s: float
    imu_rate_hz: float | None
    has_outputs: bool
    peak_g: float  # the highest 30 ms mean |specific force| while airborne, in g
    reasons: list[str] = field(default_factory=list)  # why it is left out; empty: used

    @property
    def used(self) -> bool:
        return not self.reasons

    def as_dict(self) -> dict[str, object]:
        return {
            "name": self.name,
            "path": self.path,
            "duration_s": round(self.duration_s, 1),
            "airborne_s": round(self.airborne_s, 1),
            "imu_rate_hz": None if self.imu_rate_hz is None else round(self.imu_rate_hz, 1),
            "has_outputs": self.has_outputs,
            "peak_g": round(self.peak_g, 2),
            "used": self.used,
            "reasons": list(self.reasons),
        }


def airborne_mask(flight: FlightData) -> np.ndarray:
    """(M,) bool: samples inside the recording's airborne spans, after the warm-up."""
    t = flight.time_usec
    inside = np.zeros(len(t), bool)
    if not len(t):
        return inside
    for a, b in flight.airborne_spans():
        inside |= (t >= a) & (t <= (b if b is not None else np.iinfo(np.int64).max))
    return inside & (t >= t[0] + WARMUP_S * 1e6)


def check_flight(flight: FlightData, rate_hz: float, needs_outputs: bool) -> FlightCheck:
    """The checks that need no model: label, IMU rate, time airborne, crash, outputs."""
    air = airborne_mask(flight)
    dt = 1.0 / flight.grid_rate_hz
    airborne_s = float(air.sum()) * dt
    mag = np.linalg.norm(flight.values[:, :3], axis=1)
    k = max(1, round(CRASH_SAMPLES_S * flight.grid_rate_hz))
    smooth = np.convolve(mag, np.ones(k) / k, mode="same") if len(mag) >= k else mag
    peak_g = float(smooth[air].max() / G_MSS) if air.any() else 0.0
    check = FlightCheck(
        flight.name,
        str(flight.tlog or ""),
        flight.duration_s,
        airborne_s,
        flight.imu_rate_hz,
        flight.has_outputs,
        peak_g,
    )
    why = check.reasons
    if flight.labelled and flight.fault_class.kind != "none":
        why.append(f"its label says it had a fault ({flight.fault_class.name})")
    if flight.persistent_fault:
        pf = flight.persistent_fault
        why.append(f"its label says it flew with a fault throughout ({pf.get('kind', 'damage')})")
    if flight.imu_rate_hz is not None and flight.imu_rate_hz < RATE_MARGIN * rate_hz:
        why.append(
            f"too slow: its IMU runs at {flight.imu_rate_hz:.0f} Hz, the bundle needs "
            f"{rate_hz:.0f} Hz"
        )
    if airborne_s < MIN_AIRBORNE_S:
        why.append(f"not airborne: {airborne_s:.0f} s in the air (at least {MIN_AIRBORNE_S:.0f})")
    if peak_g > CRASH_G:
        why.append(f"looks like a crash: {peak_g:.1f} g while airborne (over {CRASH_G:.0f} g)")
    if needs_outputs and not flight.has_outputs:
        why.append("no motor outputs in the recording (the outputs bundle needs them)")
    return check
