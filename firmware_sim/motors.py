"""The chain from the mixer's thrust demand to the motors: the autopilot's output stage (PWM range,
thrust curve, spin limits, as ArduPilot's ``MOT_*`` parameters), the ESC (calibrated to that PWM
range, updating at its own rate), the four motors as built (each a little off nominal) and the
battery that feeds them (its voltage sags with load and with charge used).

The autopilot only knows the *nominal* motor: it inverts the nominal thrust curve, so real motors,
a sagging battery and the 1 µs PWM steps all make the thrust differ from what was asked, as on a
real vehicle. Everything here is SI; PWM in µs.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from firmware_sim.errors import ConfigError

AVIONICS_CURRENT_A = 0.5  # flight controller, receiver, companion computer
# LiPo cell open-circuit voltage against state of charge (a typical discharge curve, 0.2C)
CELL_OCV_SOC = (0.0, 0.05, 0.1, 0.2, 0.4, 0.6, 0.8, 0.9, 1.0)
CELL_OCV_V = (3.30, 3.55, 3.65, 3.72, 3.78, 3.85, 3.98, 4.07, 4.20)


@dataclass(frozen=True)
class MotorConfig:
    """The output stage and ESC (ArduPilot's names in brackets) and how far motors and battery may
    differ from nominal.

    The defaults are a tuned F450: ``thrust_expo`` 0.65 is ArduPilot's default, and with
    ``spin_min`` 0.05 the nominal curve is within about 2 % of full thrust of the bundled motor's
    steady thrust from a quarter of full thrust up (at ArduPilot's default 0.15 this motor, which
    starts turning at almost no duty, would give a quarter more thrust than the curve says in a
    hover). ``esc_hz`` 490 is ArduPilot's default PWM rate (``RC_SPEED``)."""

    pwm_min_us: int = 1000  # MOT_PWM_MIN; the ESC is calibrated to the same range
    pwm_max_us: int = 2000  # MOT_PWM_MAX
    thrust_expo: float = 0.65  # MOT_THST_EXPO: 0 linear, 1 thrust ~ actuator squared
    spin_arm: float = 0.04  # MOT_SPIN_ARM: armed on the ground
    spin_min: float = 0.05  # MOT_SPIN_MIN: the bottom of the thrust curve in flight
    spin_max: float = 0.95  # MOT_SPIN_MAX: the top of the thrust curve
    esc_hz: float = 490.0  # how often the ESC takes a new command
    nominal_voltage_v: float = 15.2  # battery voltage the curve's full thrust is taken at
    thrust_spread: float = 0.02  # standard deviation of each motor's thrust coefficient factor
    torque_spread: float = 0.02  # ... of its torque (drag) coefficient factor
    time_constant_spread: float = 0.03  # ... of its rotor inertia, hence its time constant
    battery_cells: int = 4
    battery_capacity_ah: float = 5.0
    battery_soc_range: tuple[float, float] = (0.3, 0.8)  # charge at take-off, drawn
    battery_resistance_range_ohm: tuple[float, float] = (0.015, 0.03)  # pack and wiring, drawn

    def validate(self) -> None:
        if not 500 <= self.pwm_min_us < self.pwm_max_us <= 2500:
            raise ConfigError(
                f"PWM range {self.pwm_min_us}..{self.pwm_max_us} us: expected 500 <= min < max "
                "<= 2500"
            )
        if not 0.0 <= self.thrust_expo <= 1.0:
            raise ConfigError(f"thrust expo {self.thrust_expo:g}: expected 0..1")
        if not 0.0 <= self.spin_arm <= self.spin_min < self.spin_max <= 1.0:
            raise ConfigError(
                f"spin arm/min/max {self.spin_arm:g}/{self.spin_min:g}/{self.spin_max:g}: "
                "expected 0 <= arm <= min < max <= 1"
            )
        if not 50.0 <= self.esc_hz <= 32_000.0:
            raise ConfigError(f"ESC rate {self.esc_hz:g} Hz: expected 50..32000")
        spreads = (self.thrust_spread, self.torque_spread, self.time_constant_spread)
        if not all(0.0 <= s <= 0.1 for s in spreads):
            raise ConfigError("motor spreads must lie in 0..0.1 (a few per cent)")
        lo, hi = self.battery_soc_range
        if not 0.0 <= lo <= hi <= 1.0:
            raise ConfigError(f"battery charge range {lo:g}..{hi:g}: expected within 0..1")

    def pwm_for_actuator(self, actuator: float) -> int:
        """The PWM (1 µs steps) for an actuator level 0..1 of the PWM range."""
        span = self.pwm_max_us - self.pwm_min_us
        return int(self.pwm_min_us + span * min(1.0, max(0.0, actuator)) + 0.5)

    def as_dict(self) -> dict:
        d = asdict(self)
        d["battery_soc_range"] = list(self.battery_soc_range)
        d["battery_resistance_range_ohm"] = list(self.battery_resistance_range_ohm)
        return d


class ThrustCurve:
    """The autopilot's nominal motor model: thrust (N) to PWM (µs) and back.

    ArduPilot's ``AP_MotorsMulticopter`` linearisation: for a normalised thrust ``n`` (0..1 of
    ``max_thrust_n``) the actuator is ``a = ((e - 1) + sqrt((1 - e)^2 + 4 e n)) / (2 e)`` (``a = n``
    for ``e = 0``), spread over ``spin_min..spin_max`` of the PWM range. ``coefficients`` gives the
    same map as ``pwm = c0 + c1 * (sqrt(k1 + k2 * T) + k3 * T)`` for the controller to inline."""

    def __init__(self, config: MotorConfig, max_thrust_n: float) -> None:
        self.config = config
        self.max_thrust_n = max_thrust_n
        e = config.thrust_expo
        span = float(config.pwm_max_us - config.pwm_min_us)
        c1 = span * (config.spin_max - config.spin_min)
        c0 = config.pwm_min_us + span * config.spin_min
        if e > 0.0:
            k0 = (e - 1.0) / (2.0 * e)
            k1 = ((1.0 - e) / (2.0 * e)) ** 2
            k2 = 1.0 / (e * max_thrust_n)
            k3 = 0.0
        else:
            k0 = k1 = k2 = 0.0
            k3 = 1.0 / max_thrust_n
        self.coefficients = (c0 + c1 * k0, c1, k1, k2, k3)

    def pwm_for_thrust(self, thrust_n: float) -> int:
        """PWM µs (rounded to 1 µs) that the nominal motor turns into ``thrust_n``."""
        c0, c1, k1, k2, k3 = self.coefficients
        t = min(max(thrust_n, 0.0), self.max_thrust_n)
        return int(c0 + c1 * (math.sqrt(k1 + k2 * t) + k3 * t) + 0.5)

    def thrust_for_pwm(self, pwm_us: float) -> float:
        """The nominal thrust of a PWM command (the forward curve ``n = (1 - e) a + e a^2``)."""
        cfg = self.config
        span = cfg.pwm_max_us - cfg.pwm_min_us
        duty = (pwm_us - cfg.pwm_min_us) / span
        a = min(1.0, max(0.0, (duty - cfg.spin_min) / (cfg.spin_max - cfg.spin_min)))
        e = cfg.thrust_expo
        return self.max_thrust_n * ((1.0 - e) * a + e * a * a)


@dataclass(frozen=True)
class MotorSet:
    """How each of the four motors as built differs from the nominal one (factors near 1)."""

    thrust_factor: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    torque_factor: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    inertia_factor: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)

    @staticmethod
    def draw(rng: np.random.Generator, config: MotorConfig) -> MotorSet:
        """Seeded factors, normal about 1 with the configured spreads, cut at three of them."""

        def factors(spread: float) -> tuple[float, float, float, float]:
            x = np.clip(rng.standard_normal(4), -3.0, 3.0) * spread + 1.0
            return tuple(round(float(v), 5) for v in x)  # type: ignore[return-value]

        return MotorSet(
            factors(config.thrust_spread),
            factors(config.torque_spread),
            factors(config.time_constant_spread),
        )


class Battery:
    """A LiPo pack: open-circuit voltage from the charge left, less the internal resistance's drop
    under the present current. The flight loop inlines ``voltage`` (``open_circuit_v -
    resistance_ohm * current``) and calls ``drain`` every few steps."""

    def __init__(self, cells: int, capacity_ah: float, soc: float, resistance_ohm: float):
        self.cells = cells
        self.capacity_ah = capacity_ah
        self.soc_start = soc
        self.soc = soc
        self.resistance_ohm = resistance_ohm
        self.used_ah = 0.0
        self.open_circuit_v = self._ocv(soc)
        self.min_v = self.open_circuit_v

    @staticmethod
    def draw(rng: np.random.Generator, config: MotorConfig) -> Battery:
        soc = round(float(rng.uniform(*config.battery_soc_range)), 4)
        r = round(float(rng.uniform(*config.battery_resistance_range_ohm)), 5)
        return Battery(config.battery_cells, config.battery_capacity_ah, soc, r)

    def _ocv(self, soc: float) -> float:
        return self.cells * float(np.interp(soc, CELL_OCV_SOC, CELL_OCV_V))

    def voltage(self, current_a: float) -> float:
        """Terminal voltage under ``current_a``."""
        return self.open_circuit_v - self.resistance_ohm * current_a

    def drain(self, charge_as: float) -> None:
        """Take ``charge_as`` ampere-seconds out and update the open-circuit voltage."""
        self.used_ah += charge_as / 3600.0
        self.soc = max(0.0, self.soc_start - self.used_ah / self.capacity_ah)
        self.open_circuit_v = self._ocv(self.soc)

    def as_dict(self) -> dict:
        return {
            "cells": self.cells,
            "capacity_ah": self.capacity_ah,
            "soc_start": self.soc_start,
            "soc_end": round(self.soc, 5),
            "open_circuit_v_start": round(self._ocv(self.soc_start), 4),
            "internal_resistance_ohm": self.resistance_ohm,
            "min_v": round(self.min_v, 4),
            "used_ah": round(self.used_ah, 5),
        }
