"""Propeller faults: what is broken and from when. The vehicle never announces them; the truth goes
only to the label file."""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

from firmware_sim.errors import ConfigError

MOTOR_NAMES = {1: "FR", 2: "RL", 3: "FL", 4: "RR"}  # Quad-X
PROP_LOSS_CLASSES: tuple[tuple[int, ...], ...] = tuple(
    c for k in range(1, 5) for c in combinations((1, 2, 3, 4), k)
)  # the 15 non-empty subsets, ordered by size then lexicographically
PARTIAL_FACTOR_RANGE = (0.2, 0.9)


@dataclass(frozen=True)
class FaultSpec:
    """``kind`` is "none", "prop_loss" (those motors give no thrust, no torque) or "partial"
    (one motor's thrust scaled by ``thrust_factor``); ``onset_s`` is flight time, None = random."""

    kind: str = "none"
    motors: tuple[int, ...] = ()
    thrust_factor: float = 1.0
    onset_s: float | None = None

    def health(self) -> list[float]:
        """Per-motor thrust factor once the fault is active."""
        h = [1.0, 1.0, 1.0, 1.0]
        for m in self.motors:
            h[m - 1] = 0.0 if self.kind == "prop_loss" else self.thrust_factor
        return h

    @property
    def label(self) -> str:
        """Text form: ``none``, ``M1+3``, ``M2@0.50``."""
        if self.kind == "none":
            return "none"
        motors = "M" + "+".join(str(m) for m in self.motors)
        return motors if self.kind == "prop_loss" else f"{motors}@{self.thrust_factor:.2f}"


def parse_motor_set(text: str) -> tuple[int, ...]:
    """``"1+3"`` → ``(1, 3)``; each motor 1..4 at most once."""
    parts = [p.strip() for p in str(text).replace(",", "+").split("+")]
    try:
        motors = [int(p) for p in parts]
    except ValueError:
        raise ConfigError(
            f"motor set {text!r}: expected motors 1..4 joined by '+', e.g. 1+3"
        ) from None
    if not motors or any(m not in MOTOR_NAMES for m in motors):
        raise ConfigError(f"motor set {text!r}: motors are numbered 1..4 (Quad-X)")
    if len(set(motors)) != len(motors):
        raise ConfigError(f"motor set {text!r}: a motor appears twice")
    return tuple(sorted(motors))


def parse_prop_loss(text: str, onset_s: float | None = None) -> FaultSpec:
    """``--fault 1+3``."""
    return FaultSpec("prop_loss", parse_motor_set(text), 0.0, onset_s)


def parse_partial(text: str, onset_s: float | None = None) -> FaultSpec:
    """``--partial 2:0.5``: motor 2 keeps 50 % of its thrust."""
    motor_text, sep, factor_text = str(text).partition(":")
    if not sep:
        raise ConfigError(f"partial loss {text!r}: expected MOTOR:FACTOR, e.g. 2:0.5")
    motors = parse_motor_set(motor_text)
    if len(motors) != 1:
        raise ConfigError(f"partial loss {text!r}: a partial loss is of one motor")
    try:
        factor = float(factor_text)
    except ValueError:
        raise ConfigError(
            f"partial loss {text!r}: factor {factor_text!r} is not a number"
        ) from None
    if not 0.0 < factor < 1.0:
        raise ConfigError(f"partial loss {text!r}: the thrust factor must be between 0 and 1")
    return FaultSpec("partial", motors, factor, onset_s)
