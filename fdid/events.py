"""The events the pipeline emits: one JSON object each in the alert log, in ``fdid replay --json``
and (condensed) in STATUSTEXT and FDID_FAULT. Fields per SPEC.md."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

EVENT_KINDS = ("anomaly", "fault", "clear", "stream")
# the ``kind`` of a fault/anomaly decision
FAULT_KINDS = ("prop_loss", "partial", "unknown")


@dataclass(frozen=True)
class Event:
    """One alert-log event.

    ``event``: ``anomaly`` (the detector fired, cause not yet or not identifiable), ``fault`` (a
    cause identified, or the identification changed), ``clear`` (the stream is normal again),
    ``stream`` (the IMU stream is too slow, resumed, or was lost). ``time_usec`` is vehicle time;
    ``wall_time`` (Unix seconds) is recorded beside it and filled in by whoever emits it.
    """

    event: str
    time_usec: int
    score: float | None = None
    threshold: float | None = None
    kind: str | None = None  # prop_loss | partial | unknown (fault/anomaly), None otherwise
    motors: tuple[int, ...] = ()
    confidence: float | None = None
    wall_time: float | None = None
    onset_time_usec: int | None = None  # first window of this event above threshold
    detail: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready, fixed key order; non-finite numbers become null."""
        return {
            "time_usec": self.time_usec,
            "wall_time": _num(self.wall_time),
            "event": self.event,
            "score": _num(self.score),
            "threshold": _num(self.threshold),
            "kind": self.kind,
            "motors": list(self.motors),
            "confidence": _num(self.confidence),
            "onset_time_usec": self.onset_time_usec,
            **({"detail": self.detail} if self.detail else {}),
        }

    def to_json(self) -> str:
        return json.dumps(self.as_dict(), separators=(", ", ": "))

    @property
    def motor_text(self) -> str:
        """``M1+3`` (empty when no motors)."""
        return "M" + "+".join(str(m) for m in self.motors) if self.motors else ""


def _num(v: float | None) -> float | None:
    if v is None or not math.isfinite(v):
        return None
    return round(float(v), 4)
