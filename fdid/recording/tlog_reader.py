"""MAVLink telemetry logs (``.tlog``) as a :class:`~fdid.recording.model.Recording`: the samples
and the daemon's gate exactly as :mod:`fdid.tlog` and :mod:`fdid.airborne` give them; with
``details``, the motor outputs (SERVO_OUTPUT_RAW), attitude (ATTITUDE), armed and landed state
(HEARTBEAT, EXTENDED_SYS_STATE), modes and STATUSTEXT of the vehicle too."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from fdid import mav
from fdid.airborne import spans_of_frames
from fdid.errors import DataError
from fdid.imu import GROUPS, IMU_MSG_IDS, IMU_SOURCES
from fdid.recording.model import Attitude, MotorOutputs, Recording, rate_of
from fdid.recording.spans import spans_of_changes
from fdid.tlog import best_imu_source, imu_of_frames, read_frames

log = logging.getLogger(__name__)
HEARTBEAT, SERVO_OUTPUT_RAW, ATTITUDE, STATUSTEXT, EXTENDED_SYS_STATE = 0, 36, 30, 253, 245
_DETAIL_IDS = (HEARTBEAT, SERVO_OUTPUT_RAW, ATTITUDE, STATUSTEXT, EXTENDED_SYS_STATE)
MAV_MODE_FLAG_SAFETY_ARMED = 128
AIRBORNE_LANDED_STATES = (2, 3, 4)  # as fdid.daemon.vehicle's
# the sensors the models read (accelerometer, gyroscope): a field of another one never rejects a
# sample (ArduPilot's HIGHRES_IMU carries a magnetic field the plausibility check refuses)
MODEL_CHANNELS = (*GROUPS[0][1], *GROUPS[1][1])


def read_tlog(path: str | Path, details: bool = True) -> Recording:
    p = Path(path)
    data, frames = read_frames(p)
    if not frames:
        raise DataError(f"{p}: no MAVLink frames (is it a .tlog?)")
    ids = np.fromiter((f[0] for f in frames), np.int64, len(frames))
    starts = np.fromiter((f[1] for f in frames), np.int64, len(frames))
    stamps = _stamps_usec(data, starts)
    sources = {
        s: rate_of(stamps[ids == IMU_MSG_IDS[s]])
        for s in IMU_SOURCES
        if np.any(ids == IMU_MSG_IDS[s])
    }
    rec = Recording(
        path=p,
        kind="tlog",
        autopilot="unknown",
        sources=sources,
        preferred=best_imu_source(frames),
        load_imu=lambda s: imu_of_frames(data, frames, s, p, MODEL_CHANNELS),
        load_gate=lambda s: spans_of_frames(data, frames, s),
    )
    if details and rec.preferred is not None:
        _add_details(rec, data, frames, ids, stamps)
    return rec


def _stamps_usec(data: bytes, starts: np.ndarray) -> np.ndarray:
    """The tlog's 8-byte big-endian µs stamp before each frame."""
    buf = np.frombuffer(data, np.uint8)
    raw = np.ascontiguousarray(buf[(starts - 8)[:, None] + np.arange(8)])
    return raw.view(">u8").reshape(-1).astype(np.int64)


def _add_details(rec: Recording, data: bytes, frames, ids: np.ndarray, stamps: np.ndarray) -> None:
    series = rec.imu()
    imu_stamps = stamps[ids == IMU_MSG_IDS[series.source]]
    # vehicle time of a record: its stamp moved by the IMU's median stamp-to-vehicle-time offset
    offset = 0
    if len(imu_stamps) == len(series.time_usec) + series.rejected and len(series.time_usec):
        offset = int(np.median(series.time_usec - imu_stamps[: len(series.time_usec)]))
    parser = mav.common().MAVLink(None)
    parser.robust_parsing = True
    vehicle: tuple[int, int] | None = None
    armed_ch: list[tuple[int, bool]] = []
    air_ch: list[tuple[int, bool]] = []
    servo_t, servo_v, att_t, att_v = [], [], [], []
    for k in np.flatnonzero(np.isin(ids, _DETAIL_IDS)):
        mid, start, end = frames[k]
        try:
            msg = parser.decode(bytearray(data[start:end]))
        except Exception:  # pymavlink raises a bare MAVError on a bad CRC
            continue
        t = int(stamps[k]) + offset
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if mid == HEARTBEAT:
            if vehicle is None and msg.autopilot != 8 and msg.type not in (6, 18):
                vehicle = src
                rec.autopilot = {3: "ArduPilot", 12: "PX4"}.get(msg.autopilot, "unknown")
            if src == vehicle:
                armed_ch.append((t, bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)))
        elif vehicle is None or src[0] != vehicle[0]:
            continue
        elif mid == EXTENDED_SYS_STATE and msg.landed_state != 0:
            air_ch.append((t, msg.landed_state in AIRBORNE_LANDED_STATES))
        elif mid == SERVO_OUTPUT_RAW:
            servo_t.append(int(msg.time_usec))
            servo_v.append([getattr(msg, f"servo{i}_raw", 0) for i in range(1, 17)])
        elif mid == ATTITUDE:
            att_t.append(int(msg.time_boot_ms) * 1000)
            att_v.append((msg.roll, msg.pitch, msg.yaw))
        elif mid == STATUSTEXT:
            rec.messages.append((t, msg.text))
    if armed_ch:
        rec.armed = _from_samples(armed_ch)
    if air_ch:
        rec.airborne = _from_samples(air_ch)
    if servo_t:
        cols = tuple(f"servo{i}_raw" for i in range(1, 17))
        rec.motors = MotorOutputs(
            "SERVO_OUTPUT_RAW",
            "pwm_us",
            np.asarray(servo_t, np.int64),
            np.asarray(servo_v, np.float64),
            cols,
        )
    if att_t:
        rec.attitude = Attitude("ATTITUDE", np.asarray(att_t, np.int64), np.asarray(att_v))


def _from_samples(samples: list[tuple[int, bool]]):
    """Spans of a state sampled by periodic messages, known from the first of them on (as the
    daemon knows it)."""
    first = samples[0][1]
    changes = [(t, s) for (t, s), (_, prev) in zip(samples[1:], samples, strict=False) if s != prev]
    return spans_of_changes(changes, first, samples[0][0])
