"""Wind, turbulence, gusts and payload, drawn from a flight's seed.

JSBSim's Dryden turbulence scales with airspeed, so it is almost nil in a calm hover; discrete
(1 - cos) gusts and a slow random wind wander are added here so hovering flights see air too.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from firmware_sim.errors import ConfigError

# Low-altitude MIL-HDBK-1797 (Dryden) turbulence: its intensity is set by W20, the "wind speed at
# 20 ft" (the exceedance severity matters only higher up). W20 equal to the mean wind gives about
# 19 % gust intensity near the ground, what drone pilots call moderate; light and severe scale it.
TURBULENCE_LEVELS = ("none", "light", "moderate", "severe")
TURBULENCE_W20_FACTOR = (0.0, 0.5, 1.0, 1.6)
TURBULENCE_MIN_WIND_MS = 3.0  # turbulence in near-calm air is scaled as if the wind were this


def turbulence_w20_ms(level: int, wind_ms: float) -> float:
    """JSBSim's W20 intensity for a turbulence level in a mean wind of ``wind_ms``."""
    return TURBULENCE_W20_FACTOR[level] * max(wind_ms, TURBULENCE_MIN_WIND_MS)


@dataclass(frozen=True)
class Environment:
    """The air and the load of one flight."""

    wind_speed_ms: float = 0.0
    wind_from_deg: float = 0.0  # meteorological: where the wind comes from
    turbulence_severity: int = 0  # 0 none, 1 light, 2 moderate, 3 severe (TURBULENCE_LEVELS)
    gust_rate_per_min: float = 0.0
    gust_max_ms: float = 0.0
    mass_kg: float | None = None  # take-off mass; None: the vehicle's nominal mass

    def __post_init__(self) -> None:
        if not 0 <= self.turbulence_severity < len(TURBULENCE_LEVELS):
            raise ConfigError(
                f"turbulence level {self.turbulence_severity}: expected 0..3 "
                f"({', '.join(TURBULENCE_LEVELS)})"
            )
        if not 0.0 <= self.wind_speed_ms <= 30.0:
            raise ConfigError(f"wind {self.wind_speed_ms} m/s: expected 0..30")
        if self.mass_kg is not None and not 0.2 <= self.mass_kg <= 8.0:
            raise ConfigError(f"mass {self.mass_kg} kg: expected 0.2..8 (the vehicle's ±30 %)")

    def as_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def draw(
        rng: np.random.Generator,
        wind_ms: float | None = None,
        nominal_mass_kg: float = 1.4,
        payload_range: tuple[float, float] = (0.7, 1.3),
    ) -> Environment:
        """A random environment: wind 0–10 m/s, turbulence of random severity, gusts, and the
        take-off mass within ``payload_range`` of the vehicle's nominal mass (F450: ±30 %)."""
        speed = float(rng.uniform(0.0, 10.0)) if wind_ms is None else wind_ms
        return Environment(
            wind_speed_ms=round(speed, 2),
            wind_from_deg=round(float(rng.uniform(0.0, 360.0)), 1),
            turbulence_severity=int(rng.choice(4, p=[0.2, 0.35, 0.35, 0.1])),
            gust_rate_per_min=round(float(rng.uniform(0.0, 4.0)), 2),
            gust_max_ms=round(float(rng.uniform(0.0, 2.0 + 0.2 * speed)), 2),
            mass_kg=round(nominal_mass_kg * float(rng.uniform(*payload_range)), 3),
        )

    @staticmethod
    def calm(wind_ms: float = 0.0, mass_kg: float | None = None) -> Environment:
        if not 0.0 <= wind_ms <= 30.0:
            raise ConfigError(f"wind {wind_ms} m/s: expected 0..30")
        return Environment(wind_speed_ms=wind_ms, mass_kg=mass_kg)


class WindField:
    """Steady wind plus gusts as a function of time (NED, m/s, the direction the air moves to)."""

    def __init__(self, env: Environment, rng: np.random.Generator, duration_s: float) -> None:
        to_rad = math.radians(env.wind_from_deg + 180.0)
        self._steady = (env.wind_speed_ms * math.cos(to_rad), env.wind_speed_ms * math.sin(to_rad))
        n = int(rng.poisson(env.gust_rate_per_min * duration_s / 60.0)) if env.gust_max_ms else 0
        self._gusts = [
            (
                float(rng.uniform(0.0, duration_s)),  # start
                float(rng.uniform(1.0, 4.0)),  # length
                float(rng.uniform(0.3, 1.0)) * env.gust_max_ms,  # peak
                float(rng.uniform(0.0, 2.0 * math.pi)),  # horizontal direction
                float(rng.uniform(-0.2, 0.2)),  # vertical share
            )
            for _ in range(n)
        ]

    def at(self, t_s: float) -> tuple[float, float, float]:
        n, e = self._steady
        d = 0.0
        for start, length, peak, heading, vert in self._gusts:
            if start <= t_s < start + length:
                g = 0.5 * peak * (1.0 - math.cos(2.0 * math.pi * (t_s - start) / length))
                n += g * math.cos(heading)
                e += g * math.sin(heading)
                d += g * vert
        return n, e, d
