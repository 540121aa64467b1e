"""The one recording type the rest of fdid sees, whatever the file (``.tlog``, ``.bin``, ``.ulg``).

A :class:`Recording` holds, on the log's own vehicle clock (µs since boot): per IMU source the
samples in SI (:class:`fdid.tlog.ImuSeries`: accel m/s², gyro rad/s, mag gauss, zeros where the
log has no magnetometer), the motor outputs, the armed and airborne spans, attitude, flight modes
and the autopilot's own text messages, where the log has them. Readers fill it; nothing past them
needs to know which autopilot wrote the file.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fdid.errors import DataError
from fdid.recording.spans import Spans, gate_spans
from fdid.tlog import ImuSeries

log = logging.getLogger(__name__)

LANDED_WAIT_S = 2.0  # fdid.daemon.vehicle.Vehicle.flying: no landed state → airborne 2 s after


@dataclass
class MotorOutputs:
    """The motor (servo) outputs the autopilot commanded: (N,) µs and (N, C) values.

    ``unit`` says what the values are: ``pwm_us`` (RCOU, SERVO_OUTPUT_RAW, PX4 actuator_outputs)
    or ``normalised`` (PX4 actuator_motors: 0..1, NaN for an unused channel)."""

    source: str
    unit: str
    time_usec: np.ndarray
    values: np.ndarray
    channels: tuple[str, ...]

    @property
    def rate_hz(self) -> float:
        return rate_of(self.time_usec)


@dataclass
class Attitude:
    """Roll, pitch, yaw in radians: (N,) µs and (N, 3)."""

    source: str
    time_usec: np.ndarray
    rpy_rad: np.ndarray

    @property
    def rate_hz(self) -> float:
        return rate_of(self.time_usec)


@dataclass
class Recording:
    """One recorded flight. ``armed`` / ``airborne`` are spans of vehicle µs (end None: to the
    end), None where the log does not say; ``modes`` and ``messages`` are (µs, text) in order."""

    path: Path
    kind: str  # "tlog", "bin" (ArduPilot dataflash) or "ulg" (PX4 ULog)
    autopilot: str  # "ArduPilot", "PX4" or "unknown"
    sources: dict[str, float]  # IMU source → its rate in Hz (samples over the span they cover)
    preferred: str | None  # the source ``auto`` picks
    load_imu: Callable[[str], ImuSeries]
    motors: MotorOutputs | None = None
    armed: Spans | None = None
    airborne: Spans | None = None
    attitude: Attitude | None = None
    modes: list[tuple[int, str]] = field(default_factory=list)
    messages: list[tuple[int, str]] = field(default_factory=list)
    params: dict[str, float] = field(default_factory=dict)
    truncated: bool = False
    load_gate: Callable[[str], Spans] | None = None  # a reader's own gate (tlog: the daemon's)
    notes: list[str] = field(default_factory=list)  # what the reader assumed or worked around
    _imu: dict[str, ImuSeries] = field(default_factory=dict, repr=False)

    def source(self, source: str = "auto") -> str:
        """The IMU source ``source`` names (``auto``: the best one); a DataError if absent."""
        if source == "auto":
            if self.preferred is None:
                raise DataError(f"{self.path}: no IMU data")
            return self.preferred
        if source not in self.sources:
            raise DataError(
                f"{self.path}: no IMU source {source!r} in this log "
                f"(it has: {', '.join(self.sources) or 'none'})"
            )
        return source

    def imu(self, source: str = "auto") -> ImuSeries:
        """The samples of one IMU source, in SI, in time order (decoded once, then kept)."""
        name = self.source(source)
        if name not in self._imu:
            self._imu[name] = self.load_imu(name)
        return self._imu[name]

    def rate_hz(self, source: str = "auto") -> float:
        return self.sources[self.source(source)]

    @property
    def rates(self) -> dict[str, float]:
        """Every rate found: each IMU source, the motor outputs and attitude (Hz)."""
        out = dict(self.sources)
        if self.motors is not None:
            out[self.motors.source] = self.motors.rate_hz
        if self.attitude is not None:
            out[self.attitude.source] = self.attitude.rate_hz
        return out

    def gate_spans(self, source: str = "auto") -> list[tuple[int, int | None]]:
        """Where the daemon's default gate (armed and airborne) is open, as
        :func:`fdid.airborne.airborne_spans` gives it for a tlog: each span from the first
        ``source`` sample at or after it opens to the last before it closes."""
        if self.load_gate is not None:
            return self.load_gate(self.source(source))
        t = self.imu(source).time_usec
        return gate_spans(self.armed, self.airborne, t, LANDED_WAIT_S)


def rate_of(time_usec: np.ndarray) -> float:
    """Samples per second over the span they cover (0 for fewer than two)."""
    if len(time_usec) < 2:
        return 0.0
    span = float(time_usec[-1] - time_usec[0])
    return (len(time_usec) - 1) * 1e6 / span if span > 0 else 0.0
