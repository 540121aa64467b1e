"""The watched vehicle's motor outputs, off the link: decoded, checked, paired with IMU samples,
their rate measured and asked for (issue "Motor outputs"; :mod:`fdid.motor_outputs` does the
scaling and the pairing).

The first output message seen of the vehicle (``SERVO_OUTPUT_RAW`` port 0, else
``ACTUATOR_OUTPUT_STATUS``) is the one used; the other is counted unused. Outputs arriving slower
than ``min_rate_hz`` count as missing: the models were trained on outputs at the IMU rate, and a
staircase of slow ones is no such input.
"""

from __future__ import annotations

import logging
from collections import Counter, deque
from collections.abc import Callable
from typing import Any

from fdid.daemon.config import DaemonConfig
from fdid.motor_outputs import OUTPUT_MESSAGES as OUTPUT_IDS
from fdid.motor_outputs import SERVO_OUTPUT_RAW_ID as SERVO_OUTPUT_RAW
from fdid.motor_outputs import (
    OutputAligner,
    OutputDecodeError,
    OutputIdle,
    OutputMap,
    OutputSample,
    from_actuator_output_status,
    from_frame,
    from_servo_output_raw,
)

log = logging.getLogger(__name__)

MAV_DATA_STREAM_RC_CHANNELS = 3  # ArduPilot's SRn_RC_CHAN group carries SERVO_OUTPUT_RAW
RATE_WINDOW_S = 1.0  # the outputs' rate is measured over this much vehicle time
REQUEST_EVERY_S = 5.0  # at most one rate request this often ...
MAX_REQUESTS = 3  # ... and this many while the outputs stay slow


class MotorFeed:
    """Output messages of the vehicle in (:meth:`push`), the outputs of an IMU time out
    (:meth:`at`)."""

    def __init__(
        self, cfg: DaemonConfig, model_rate_hz: float, want_hz: float | None = None
    ) -> None:
        self.omap = OutputMap(
            tuple(cfg.motor_outputs_channels),
            cfg.motor_outputs_pwm_min_us,
            cfg.motor_outputs_pwm_max_us,
        )
        self.aligner = OutputAligner(cfg.motor_outputs_stale_s)
        self.min_rate_hz = 0.9 * model_rate_hz
        self.model_rate_hz = model_rate_hz
        # the rate asked for: the model's, or a torque trigger's (fdid.torque: the IMU's own)
        self.want_hz = float(want_hz or model_rate_hz)
        self.request_min_hz = 0.9 * self.want_hz
        self.source: str | None = None
        self.counts: Counter[str] = Counter()
        self._recent: deque[int] = deque()  # vehicle µs of the latest accepted outputs
        self._reference_usec = 0  # the latest IMU time, to unwrap SERVO_OUTPUT_RAW's uint32
        self._requests = 0
        self._next_request = 0.0

    @property
    def rate_hz(self) -> float:
        """Outputs a second over the last ``RATE_WINDOW_S`` of their vehicle time."""
        r = self._recent
        if len(r) < 2 or r[-1] == r[0]:
            return 0.0
        return (len(r) - 1) * 1e6 / (r[-1] - r[0])

    def push_frame(self, msg_id: int, frame: bytes, mavlink1: bool) -> str | None:
        """One CRC-checked output frame of the watched vehicle, read from its bytes (the daemon's
        path); the reason it was not used, if so."""
        ref = self._reference_usec
        return self._take(msg_id, lambda: from_frame(frame, msg_id, mavlink1, self.omap, ref))

    def push(self, msg_id: int, msg: Any) -> str | None:
        """One output message of the watched vehicle (a pymavlink message); the reason it was
        not used, if so."""
        if msg_id == SERVO_OUTPUT_RAW:
            return self._take(
                msg_id, lambda: from_servo_output_raw(msg, self.omap, self._reference_usec)
            )
        return self._take(msg_id, lambda: from_actuator_output_status(msg, self.omap))

    def _take(self, msg_id: int, decode: Callable[[], OutputSample]) -> str | None:
        name = OUTPUT_IDS[msg_id]
        if self.source is None:
            self.source = name
            log.info("motor outputs: %s of the vehicle", name)
        if name != self.source:
            self.counts["outputs_unused"] += 1
            return None
        try:
            s = decode()
        except OutputIdle:
            self.counts["outputs_idle"] += 1  # not driven (disarmed): missing, not bad
            return None
        except OutputDecodeError as e:
            self.counts["outputs_rejected"] += 1
            return str(e)
        except (AttributeError, TypeError, ValueError) as e:
            self.counts["outputs_rejected"] += 1
            return f"{name}: {e}"
        n_dup, n_late = self.aligner.duplicates, self.aligner.late
        self.aligner.push(s)
        if self.aligner.duplicates > n_dup or self.aligner.late > n_late:
            self.counts["outputs_duplicate_or_late"] += 1
            return None
        self.counts["outputs"] += 1
        r = self._recent
        if not r or s.time_usec > r[-1]:
            r.append(s.time_usec)
        while r and r[-1] - r[0] > RATE_WINDOW_S * 1e6:
            r.popleft()
        return None

    def at(self, imu_usec: int) -> tuple[float, ...] | None:
        """The motor commands to pair with the IMU sample at ``imu_usec`` (0..1 per motor), None
        where missing, stale or arriving too slowly."""
        self._reference_usec = imu_usec
        s = self.aligner.at(imu_usec)
        if s is None or self.rate_hz < self.min_rate_hz:
            return None
        return s.motors

    def live(self, imu_usec: int) -> bool:
        """The outputs are coming (the newest is fresh at ``imu_usec`` and their rate is enough):
        an IMU sample is worth holding until the outputs stamped with its time are in."""
        newest = self.aligner.newest_usec
        if newest is None or self.rate_hz < self.min_rate_hz:
            return False
        return imu_usec - newest <= self.aligner.stale_us

    def covers(self, imu_usec: int) -> bool:
        """Outputs stamped at or after ``imu_usec`` are in: the sample's pairing is final."""
        newest = self.aligner.newest_usec
        return newest is not None and newest >= imu_usec

    def reset(self) -> None:
        """A vehicle reboot or a clock jump: earlier outputs are on another clock."""
        self.aligner.reset()
        self._recent.clear()

    def should_request(self, now: float) -> bool:
        """Time to ask for the outputs at :attr:`want_hz` (they are missing or slower)."""
        if self.rate_hz >= self.request_min_hz or now < self._next_request:
            return False
        if self._requests >= MAX_REQUESTS:
            return False
        self._requests += 1
        self._next_request = now + REQUEST_EVERY_S
        return True

    def satisfied(self) -> None:
        """The outputs come at the rate needed: a later slow-down may be asked about again."""
        self._requests = 0
