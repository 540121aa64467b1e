"""The vehicle's hover command, learnt in flight, so the motor outputs reach the networks as the
distance from it rather than as a level that is every vehicle's own.

ArduPilot learns ``MOT_THST_HOVER`` the same way: a slow average of the collective command while
flying. Here it is a running mean of the four commands' mean over the grid rows where that mean is
at least ``floor`` (spinning up to fly, not idling on the ground), the first ``tau_s`` of them
averaged alike and later ones weighted ``1 / (tau_s * rate)`` (an exponential average with time
constant ``tau_s``). A loss moves the collective within 100-300 ms; the estimate follows a few
per cent of that, so what a loss changes survives while 0.40 of the PWM range (the simulated
F450's hover) and 0.59 (ArduCopter SITL's quad) both read as zero (docs/learning_experiments.md
§28). Rows before the estimate has ``min_s`` of flight behind it are NaN, as missing outputs are:
the IMU-only path has them.

The daemon updates it row by row (:class:`HoverEstimate`), the training and evaluation sets over
a flight's rows at once (:func:`hover_relative`); both run the same arithmetic in the same order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class HoverConfig:
    """``tau_s``: the average's time constant; ``floor``: the collective (0..1) below which a row
    does not count; ``min_s``: flight needed before the estimate is used."""

    tau_s: float = 10.0
    floor: float = 0.2
    min_s: float = 1.0

    def __post_init__(self) -> None:
        if not (self.tau_s > 0 and self.min_s >= 0 and 0 <= self.floor < 1):
            raise ValueError(
                "hover: tau_s must be positive, min_s at least 0 and floor within 0..1"
            )

    def as_dict(self) -> dict[str, float]:
        return {"tau_s": self.tau_s, "floor": self.floor, "min_s": self.min_s}

    @classmethod
    def from_dict(cls, d: dict[str, float]) -> HoverConfig:
        return cls(float(d["tau_s"]), float(d["floor"]), float(d["min_s"]))


@dataclass
class HoverEstimate:
    """The running estimate for one vehicle at ``rate_hz`` grid rows."""

    config: HoverConfig
    rate_hz: float
    level: float = math.nan
    count: int = 0
    _n_tau: float = field(init=False)
    _n_min: int = field(init=False)

    def __post_init__(self) -> None:
        if not self.rate_hz > 0:
            raise ValueError("hover: rate_hz must be positive")
        self._n_tau = self.config.tau_s * self.rate_hz
        self._n_min = round(self.config.min_s * self.rate_hz)

    def update(self, motors: np.ndarray) -> np.ndarray:
        """(4,) commands 0..1 (NaN: missing) → (4,) the commands less the estimate after this
        row, NaN until it is ready or where the row has none."""
        c = float(np.mean(motors))
        if math.isfinite(c) and c >= self.config.floor:
            self.count += 1
            k = 1.0 / min(self.count, self._n_tau)
            self.level = c if self.count == 1 else self.level + (c - self.level) * k
        if self.count < max(1, self._n_min) or not math.isfinite(c):
            return np.full(4, np.nan)
        return np.asarray(motors, np.float64) - self.level


def hover_relative(outputs: np.ndarray, rate_hz: float, config: HoverConfig) -> np.ndarray:
    """(M, 4) a flight's commands on its grid rows, oldest first → (M, 4) each less the hover
    estimate at that row (NaN where not ready or missing), as the daemon computes them."""
    est = HoverEstimate(config, rate_hz)
    out = np.empty((len(outputs), 4), np.float64)
    for i, row in enumerate(np.asarray(outputs, np.float64)):
        out[i] = est.update(row)
    return out
