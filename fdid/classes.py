"""The classifier's classes: "no fault", the 15 propeller losses and a partial loss per motor.

A partial loss gets its own class per motor (not a separate head): the numbers in the model card
show the classes separate cleanly, and a single softmax keeps the decision one argmax.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

MOTOR_NAMES = {1: "FR", 2: "RL", 3: "FL", 4: "RR"}  # ArduPilot/PX4 Quad-X
PROP_LOSS_SETS: tuple[tuple[int, ...], ...] = tuple(
    c for k in range(1, 5) for c in combinations((1, 2, 3, 4), k)
)


@dataclass(frozen=True)
class FaultClass:
    """``kind`` is "none", "prop_loss" or "partial"; ``motors`` the motor set."""

    kind: str
    motors: tuple[int, ...] = ()

    @property
    def name(self) -> str:
        """``none``, ``M1+3``, ``P2`` (partial loss of motor 2)."""
        if self.kind == "none":
            return "none"
        joined = "+".join(str(m) for m in self.motors)
        return ("M" if self.kind == "prop_loss" else "P") + joined

    @property
    def bitmask(self) -> int:
        """Motor n is bit n-1."""
        return sum(1 << (m - 1) for m in self.motors)

    @property
    def positions(self) -> str:
        """``FR,FL`` for motors 1 and 3."""
        return ",".join(MOTOR_NAMES[m] for m in self.motors)


DEFAULT_CLASSES: tuple[FaultClass, ...] = (
    FaultClass("none"),
    *(FaultClass("prop_loss", s) for s in PROP_LOSS_SETS),
    *(FaultClass("partial", (m,)) for m in (1, 2, 3, 4)),
)


def parse_class(name: str) -> FaultClass:
    """Inverse of :attr:`FaultClass.name`."""
    if name == "none":
        return FaultClass("none")
    kind = {"M": "prop_loss", "P": "partial"}.get(name[:1])
    try:
        motors = tuple(int(p) for p in name[1:].split("+"))
    except ValueError:
        kind = None
    if kind is None or not motors or any(m not in MOTOR_NAMES for m in motors):
        raise ValueError(f"unknown class name {name!r}")
    if list(motors) != sorted(set(motors)):  # "M1+1" would have motor 2's bitmask
        raise ValueError(f"class name {name!r}: motors must be distinct and ascending (M1+3)")
    return FaultClass(kind, motors)


def class_of_label(fault: dict) -> FaultClass:
    """The class of a flight label's ``fault`` object (``fdid-flight-label/1``)."""
    kind = fault.get("kind", "none")
    if kind == "none":
        return FaultClass("none")
    return FaultClass(kind, tuple(sorted(int(m) for m in fault["motors"])))
