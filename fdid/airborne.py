"""When the daemon's default gate (alerts only while armed and airborne) is open in a recording.

``fdid run`` forwards alerts only while the vehicle is armed and its EXTENDED_SYS_STATE says it
is airborne (:meth:`fdid.daemon.vehicle.Vehicle.flying`), and starts its pipeline afresh each
time that becomes true. Evaluation applies the same gate, read from the recording's own
HEARTBEAT and EXTENDED_SYS_STATE messages, so that what it counts is what a user would see.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from fdid import mav
from fdid.daemon import vehicle as vehicle_mod
from fdid.daemon.vehicle import VehicleTracker
from fdid.imu import IMU_MSG_IDS, IMU_SOURCES
from fdid.tlog import best_imu_source, read_frames

HEARTBEAT, EXTENDED_SYS_STATE = 0, 245
_STAMP = 8


def airborne_spans(tlog: str | Path, source: str = "auto") -> list[tuple[int, int | None]]:
    """[(start, end)] vehicle-time µs spans in which the gate is open (end None: to the end of
    the recording). A transition takes the time of the next ``source`` IMU sample, which is where
    the daemon, reading the stream in order, acts on it; gate state follows the vehicle the
    daemon would pick (the first autopilot HEARTBEAT)."""
    data, frames = read_frames(tlog)
    return spans_of_frames(data, frames, source)


def spans_of_frames(
    data: bytes, frames: list[tuple[int, int, int]], source: str = "auto"
) -> list[tuple[int, int | None]]:
    """:func:`airborne_spans` of a tlog already read by :func:`fdid.tlog.read_frames`."""
    if source == "auto":  # as read_imu picks it
        source = best_imu_source(frames) or IMU_SOURCES[0]
    imu_id = IMU_MSG_IDS[source]
    parser = mav.common().MAVLink(None)
    parser.robust_parsing = True
    tracker = VehicleTracker(None)
    spans: list[tuple[int, int | None]] = []
    flying = opening = False
    last_imu: tuple[int, int] | None = None
    quiet = logging.getLogger(vehicle_mod.__name__)
    was, quiet.disabled = quiet.disabled, True  # its arming lines, one per flight, are the daemon's
    try:
        for msgid, start, end in frames:
            if msgid == imu_id:
                if opening and (t := _imu_time_usec(parser, data[start:end])) is not None:
                    spans.append((t, None))
                    opening = False
                last_imu = (start, end)
                continue
            if msgid not in (HEARTBEAT, EXTENDED_SYS_STATE):
                continue
            try:
                msg = parser.decode(bytearray(data[start:end]))
            except Exception:  # pymavlink raises a bare MAVError on a bad CRC
                continue
            now = int.from_bytes(data[start - _STAMP : start], "big") / 1e6  # the tlog stamp
            if msgid == HEARTBEAT:
                tracker.on_heartbeat(msg, now)
            else:
                tracker.on_extended_sys_state(msg)
            v = tracker.vehicle
            now_flying = v is not None and v.flying(now)
            if now_flying and not flying:
                opening = True
            elif flying and not now_flying:
                if opening:  # closed again before any IMU sample: no span
                    opening = False
                elif spans and last_imu is not None:
                    spans[-1] = (spans[-1][0], _imu_time_usec(parser, data[slice(*last_imu)]))
            flying = now_flying
    finally:
        quiet.disabled = was
    return spans


def _imu_time_usec(parser, frame: bytes) -> int | None:
    try:
        msg = parser.decode(bytearray(frame))
    except Exception:  # a bad CRC
        return None
    t = getattr(msg, "time_usec", None)
    return int(t) if t is not None else int(msg.time_boot_ms) * 1000


def gate_windows(
    spans: list[tuple[int, int | None]], end_usec: np.ndarray, window_s: float
) -> np.ndarray:
    """(N,) span number of each window lying wholly inside a span (the daemon restarts its
    windows when the gate opens), -1 for the others; ``end_usec`` the windows' end times."""
    out = np.full(len(end_usec), -1, np.int64)
    start = end_usec - round(window_s * 1e6)
    for k, (a, b) in enumerate(spans):
        inside = (start >= a) & (end_usec <= (b if b is not None else np.iinfo(np.int64).max))
        out[inside] = k
    return out
