"""What the daemon says over MAVLink: STATUSTEXT and FDID_FAULT per event, and its own HEARTBEAT
as an onboard controller, written to the input link and every ``--alerts-to`` endpoint."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

from fdid import dialect
from fdid.classes import MOTOR_NAMES
from fdid.events import Event

log = logging.getLogger(__name__)

STATUSTEXT_MAX = 50
PREFIX = "FDID: "
# MAV_SEVERITY
EMERGENCY, ALERT, CRITICAL, ERROR, WARNING, NOTICE, INFO, DEBUG = range(8)
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_STANDBY, MAV_STATE_ACTIVE, MAV_STATE_CRITICAL = 3, 4, 5
EVENT_CODES = {"anomaly": 1, "fault": 2, "clear": 3, "stream": 4}  # FDID_EVENT
KIND_CODES = {None: 0, "none": 0, "prop_loss": 1, "partial": 2, "unknown": 3}  # FDID_FAULT_KIND

Sink = Callable[[bytes], None]


def _hz(rate: float | None) -> str:
    if rate is None or not math.isfinite(rate):
        return "?"
    return f"{rate:.1f}" if rate < 10 else f"{rate:.0f}"


def _percent(confidence: float | None) -> str:
    if confidence is None or not math.isfinite(confidence):
        return ""
    return f" {round(100 * confidence)}%"


def _score(event: Event) -> str:
    if event.score is None or not math.isfinite(event.score):
        return ""
    if event.threshold is None or not math.isfinite(event.threshold):
        return f" (score {event.score:.3g})"
    # "score/threshold": the deciding window's score may sit below the threshold (the debounce
    # counts earlier windows; the classifier trigger fires on its own evidence)
    return f" (score {event.score:.3g}/{event.threshold:.3g})"


def statustext(event: Event) -> tuple[int, str]:
    """(MAV_SEVERITY, text of at most 50 ASCII characters) for an event, e.g.
    ``FDID: PROP LOSS M1+3 (FR,FL) 97%`` at EMERGENCY."""
    motors = event.motor_text
    where = f" ({','.join(MOTOR_NAMES.get(m, '?') for m in event.motors)})" if motors else ""
    if event.event in ("fault", "anomaly") and event.kind == "prop_loss" and motors:
        severity, text = EMERGENCY, f"PROP LOSS {motors}{where}{_percent(event.confidence)}"
    elif event.event in ("fault", "anomaly") and event.kind == "partial" and motors:
        severity, text = ALERT, f"PARTIAL LOSS {motors}{where}{_percent(event.confidence)}"
    elif event.event == "fault":
        severity, text = CRITICAL, f"FAULT, CAUSE UNKNOWN{_score(event)}"
    elif event.event == "anomaly":
        severity, text = CRITICAL, f"ANOMALY{_score(event)}"
    elif event.event == "clear":
        severity, text = INFO, "CLEAR, IMU NORMAL AGAIN"
    else:
        d = event.detail
        status = d.get("status")
        if status == "too_slow":
            rate, need = _hz(d.get("rate_hz")), _hz(d.get("required_hz"))
            severity, text = WARNING, f"IMU {rate}Hz < {need}Hz, NOT MONITORING"
        elif status == "lost":
            severity, text = WARNING, "IMU STREAM LOST, NOT MONITORING"
        elif status == "resumed":
            severity, text = INFO, f"IMU {_hz(d.get('rate_hz'))}Hz OK, MONITORING"
        elif status == "conflict":
            severity, text = CRITICAL, "TWO SENDERS CLAIM THE VEHICLE"
        elif status == "order":
            severity, text = NOTICE, f"MAVLINK {str(d.get('reason', '?')).upper()}"
        elif status == "clock":
            severity, text = NOTICE, f"IMU TIME {str(d.get('reason', '?')).upper()}"
        elif status == "outputs":
            o = d.get("outputs") or {}
            if o.get("path") == "outputs":
                severity, text = INFO, "MOTOR OUTPUTS IN USE"
            elif o.get("status") == "absent":
                severity, text = NOTICE, "NO MOTOR OUTPUTS, IMU ONLY"
            else:
                severity, text = WARNING, "MOTOR OUTPUTS LOST, IMU ONLY"
        elif status == "source_changed":
            severity, text = WARNING, f"{d.get('from')} BAD, USING {d.get('source')}"
        else:
            severity, text = NOTICE, f"STREAM {status or '?'}".upper()
    text = (PREFIX + text).encode("ascii", "replace").decode("ascii")
    return severity, text[:STATUSTEXT_MAX]


def _nan(v: float | None) -> float:
    return float("nan") if v is None else float(v)


class Outputs:
    """Packs the daemon's messages with the dialect's MAVLink object and writes each to every
    sink (the input link first, then the ``--alerts-to`` endpoints)."""

    def __init__(
        self,
        mav: Any,
        sinks: list[Sink] | None = None,
        send_statustext: bool = True,
        send_fdid_fault: bool = True,
        send_fault_tunnel: bool = True,
    ) -> None:
        self.mav = mav
        self.send_fault_tunnel = send_fault_tunnel
        self.sinks: list[Sink] = list(sinks or [])
        self.send_statustext = send_statustext
        self.send_fdid_fault = send_fdid_fault
        self._m = dialect.module()
        self.event_seq = 0
        self.sent = 0
        # signing (fdid.daemon.signing.sign_outgoing): the clock its timestamps keep up with
        self.signing_clock: Callable[[], int] | None = None

    def _pack(self, msg: Any) -> bytes:
        mav = self.mav
        if self.signing_clock is not None and mav.signing.sign_outgoing:
            mav.signing.timestamp = max(mav.signing.timestamp, self.signing_clock())
        buf = bytes(msg.pack(mav))
        mav.seq = (mav.seq + 1) & 0xFF
        return buf

    def _send(self, msg: Any) -> None:
        buf = self._pack(msg)
        for sink in self.sinks:
            sink(buf)
        self.sent += 1

    def heartbeat(self, system_status: int) -> None:
        self._send(
            self._m.MAVLink_heartbeat_message(
                MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, system_status, 3
            )
        )

    def statustext(self, severity: int, text: str) -> None:
        self._send(self._m.MAVLink_statustext_message(severity, text.encode("ascii")[:50], 0, 0))

    def fdid_fault(self, event: Event, target_system: int, imu_rate_hz: float | None) -> None:
        """FDID_FAULT, and (``send_fault_tunnel``) the same in a TUNNEL, which autopilots that
        do not know the dialect still route to the ground station."""
        msg = self._m.MAVLink_fdid_fault_message(
            event.time_usec,
            event.onset_time_usec or 0,
            _nan(event.score),
            _nan(event.threshold),
            _nan(event.confidence),
            _nan(imu_rate_hz),
            self.event_seq & 0xFFFF,
            target_system & 0xFF,
            EVENT_CODES.get(event.event, 0),
            KIND_CODES.get(event.kind, 3),
            sum(1 << (m - 1) for m in event.motors if 1 <= m <= 8),
        )
        self._send(msg)
        if self.send_fault_tunnel:
            self._send(dialect.fault_tunnel(msg, self.mav))

    def event(self, event: Event, target_system: int = 0, imu_rate_hz: float | None = None) -> None:
        """STATUSTEXT and FDID_FAULT for one event (each where enabled)."""
        self.event_seq += 1
        if self.send_statustext:
            self.statustext(*statustext(event))
        if self.send_fdid_fault:
            self.fdid_fault(event, target_system, imu_rate_hz)

    def command_long(self, target: tuple[int, int], command: int, *params: float) -> bytes:
        """A packed COMMAND_LONG (for the input link only; not written to the sinks)."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        msg = self._m.MAVLink_command_long_message(target[0], target[1], command, 0, *p)
        return self._pack(msg)

    def request_data_stream(self, target: tuple[int, int], stream_id: int, rate_hz: int) -> bytes:
        """A packed REQUEST_DATA_STREAM (older ArduPilot), for the input link only."""
        msg = self._m.MAVLink_request_data_stream_message(
            target[0], target[1], stream_id, rate_hz, 1
        )
        return self._pack(msg)
