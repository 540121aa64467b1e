"""A recording as the MAVLink 2 stream the daemon reads live, so ``fdid replay`` runs the
daemon's own message handling on a ``.bin`` or ``.ulg`` as on a tlog.

The stream: ``HEARTBEAT`` at 1 Hz and at each arming change (the armed flag), where the log
has a landed state ``EXTENDED_SYS_STATE`` at 5 Hz and at each change, the motor outputs logged
in µs (RCOU, PX4 ``actuator_outputs``) as ``SERVO_OUTPUT_RAW``, and every sample of the
chosen IMU source as a ``HIGHRES_IMU`` (SI floats, as the log's own float32 samples), each frame
stamped with its vehicle time. The IMU frames are built and CRC'd with numpy (a 10-minute 400 Hz
log has a quarter of a million), the few others by pymavlink.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from fdid import mav
from fdid.recording.model import Recording
from fdid.recording.spans import Spans

SYSTEM_ID, COMPONENT_ID = 1, 1
HIGHRES_IMU = 105
HEARTBEAT_S, EXTENDED_SYS_STATE_S = 1.0, 0.2
MAV_TYPE_QUADROTOR = 2
MAV_AUTOPILOT = {"ArduPilot": 3, "PX4": 12}
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MAV_MODE_FLAG_SAFETY_ARMED = 1, 128
MAV_STATE_STANDBY, MAV_STATE_ACTIVE = 3, 4
MAV_LANDED_STATE_ON_GROUND, MAV_LANDED_STATE_IN_AIR = 1, 2
FIELDS_UPDATED = 0x1FF  # accel, gyro, mag (and keeps the payload's length fixed at 62 bytes)
_STAMP_DTYPE = np.dtype(">u8")


def frames(rec: Recording, source: str = "auto") -> Iterator[tuple[int, bytes]]:
    """(vehicle µs, one MAVLink 2 frame) of the whole recording, in time order."""
    stamps, blob, bounds = _build(rec, source)
    for k in range(len(stamps)):
        yield int(stamps[k]), blob[bounds[k] : bounds[k + 1]]


def to_tlog_bytes(rec: Recording, source: str = "auto") -> bytes:
    """The stream as a telemetry log (pymavlink's: an 8-byte big-endian µs stamp per frame)."""
    stamps, blob, bounds = _build(rec, source)
    parts = []
    for k in range(len(stamps)):
        parts.append(int(stamps[k]).to_bytes(8, "big"))
        parts.append(blob[bounds[k] : bounds[k + 1]])
    return b"".join(parts)


def _state_at(spans: Spans | None, t: np.ndarray, default: bool) -> np.ndarray:
    if spans is None:
        return np.full(len(t), default)
    out = np.zeros(len(t), bool)
    for a, b in spans:
        out |= (t >= a) & (t < (np.iinfo(np.int64).max if b is None else b))
    return out


def _ticks(t0: int, t1: int, every_s: float, spans: Spans | None) -> np.ndarray:
    """Periodic times from t0 to t1, and every span edge (where the state changes)."""
    periodic = np.arange(t0, t1 + 1, round(every_s * 1e6), dtype=np.int64)
    edges = [e for s in (spans or []) for e in s if e is not None and t0 <= e <= t1]
    return np.unique(np.concatenate([periodic, np.asarray(edges, np.int64)]))


def _state_start(rec: Recording, t_imu0: int) -> int:
    """When the stream starts saying the vehicle's state: where the log's first state is known
    (a tlog converted to a log knows it from its first HEARTBEAT), not before its first sample."""
    firsts = [s[0][0] for s in (rec.armed, rec.airborne) if s]
    return max(t_imu0, min(firsts)) if firsts else t_imu0


def _build(rec: Recording, source: str) -> tuple[np.ndarray, bytes, np.ndarray]:
    """Stamps (M,), the frames one after another, and (M + 1,) frame boundaries in the blob."""
    series = rec.imu(source)
    t_imu = series.time_usec
    t0, t1 = _state_start(rec, int(t_imu[0])), int(t_imu[-1])
    t_hb = _ticks(t0, t1, HEARTBEAT_S, rec.armed)
    t_ess = (
        _ticks(t0, t1, EXTENDED_SYS_STATE_S, rec.airborne)
        if rec.airborne is not None
        else np.zeros(0, np.int64)
    )
    t_srv, pulses = _servo_rows(rec, t0, t1)
    all_t = np.concatenate([t_hb, t_ess, t_srv, t_imu])
    kind = np.concatenate(
        [np.zeros(len(t_hb)), np.ones(len(t_ess) + len(t_srv)), np.full(len(t_imu), 2)]
    )
    order = np.lexsort((kind, all_t))  # at one instant: state and outputs first, then the sample
    seq = np.empty(len(all_t), np.int64)
    seq[order] = np.arange(len(all_t)) % 256
    n_before = len(t_hb) + len(t_ess) + len(t_srv)
    imu_frames = _highres_frames(series.values, t_imu, seq[n_before:])
    common = mav.common()
    m = common.MAVLink(None, SYSTEM_ID, COMPONENT_ID)
    armed = _state_at(rec.armed, t_hb, True)
    ap = MAV_AUTOPILOT.get(rec.autopilot, 0)
    sparse: list[bytes] = []
    for k, a in enumerate(armed):
        m.seq = int(seq[k])
        base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if a else 0)
        state = MAV_STATE_ACTIVE if a else MAV_STATE_STANDBY
        sparse.append(
            common.MAVLink_heartbeat_message(MAV_TYPE_QUADROTOR, ap, base, 0, state, 3).pack(m)
        )
    air = _state_at(rec.airborne, t_ess, False)
    for k, a in enumerate(air):
        m.seq = int(seq[len(t_hb) + k])
        landed = MAV_LANDED_STATE_IN_AIR if a else MAV_LANDED_STATE_ON_GROUND
        sparse.append(common.MAVLink_extended_sys_state_message(0, landed).pack(m))
    for k, row in enumerate(pulses):
        m.seq = int(seq[len(t_hb) + len(t_ess) + k])
        t32 = int(t_srv[k]) % (1 << 32)  # a uint32, as the autopilot's
        sparse.append(common.MAVLink_servo_output_raw_message(t32, 0, *row).pack(m))
    lengths = np.concatenate(
        [
            np.fromiter((len(f) for f in sparse), np.int64, len(sparse)),
            np.full(len(t_imu), imu_frames.shape[1], np.int64),
        ]
    )
    # the blob in time order: sparse frames and IMU rows interleaved
    pieces: list[bytes] = []
    n_sparse = len(sparse)
    imu_bytes = imu_frames.tobytes()
    width = imu_frames.shape[1]
    k = 0
    ordered = order.tolist()
    while k < len(ordered):
        i = ordered[k]
        if i < n_sparse:
            pieces.append(sparse[i])
            k += 1
            continue
        j = k  # a run of IMU frames: one slice of the IMU block
        while j < len(ordered) and ordered[j] >= n_sparse:
            j += 1
        first = ordered[k] - n_sparse
        pieces.append(imu_bytes[first * width : (first + j - k) * width])
        k = j
    bounds = np.concatenate([[0], np.cumsum(lengths[order])])
    return all_t[order], b"".join(pieces), bounds


def _servo_rows(rec: Recording, t0: int, t1: int) -> tuple[np.ndarray, list[list[int]]]:
    """The log's motor outputs in µs (RCOU, PX4 actuator_outputs) as SERVO_OUTPUT_RAW rows of 16
    outputs between t0 and t1; none for outputs logged normalised or not at all."""
    mo = rec.motors
    if mo is None or mo.unit != "pwm_us" or not len(mo.time_usec):
        return np.zeros(0, np.int64), []
    keep = (mo.time_usec >= t0) & (mo.time_usec <= t1)
    vals = np.nan_to_num(mo.values[keep][:, :16], nan=0.0)
    vals = np.clip(np.rint(vals), 0, 65535).astype(np.int64)
    rows = np.zeros((len(vals), 16), np.int64)
    rows[:, : vals.shape[1]] = vals
    return mo.time_usec[keep].astype(np.int64), rows.tolist()


def _highres_frames(values: np.ndarray, t: np.ndarray, seq: np.ndarray) -> np.ndarray:
    """(N, 74) HIGHRES_IMU frames (MAVLink 2, 62-byte payload: the zero ``id`` dropped)."""
    cls = mav.common().mavlink_map[HIGHRES_IMU]
    fields = cls.ordered_fieldnames
    np_types = {"Q": "<u8", "f": "<f4", "H": "<u2", "B": "u1"}
    dtype = np.dtype(
        [(f, np_types[c]) for f, c in zip(fields, cls.unpacker.format[1:], strict=True)]
    )
    n = len(t)
    payload = np.zeros(n, dtype)
    payload["time_usec"] = t
    for k, f in enumerate(
        ("xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro", "xmag", "ymag", "zmag")
    ):
        payload[f] = values[:, k]
    payload["fields_updated"] = FIELDS_UPDATED
    body = payload.view(np.uint8).reshape(n, dtype.itemsize)[:, :62]
    frame = np.zeros((n, 10 + 62 + 2), np.uint8)
    frame[:, 0] = 0xFD
    frame[:, 1] = 62
    frame[:, 4] = seq
    frame[:, 5] = SYSTEM_ID
    frame[:, 6] = COMPONENT_ID
    frame[:, 7] = HIGHRES_IMU & 0xFF
    frame[:, 10:72] = body
    crc = x25_crc(frame[:, 1:72], cls.crc_extra)
    frame[:, 72] = crc & 0xFF
    frame[:, 73] = crc >> 8
    return frame


def x25_crc(rows: np.ndarray, extra: int) -> np.ndarray:
    """MAVLink's CRC-16/MCRF4XX of each row (then the message's CRC extra byte), vectorised
    over the rows."""
    crc = np.full(len(rows), 0xFFFF, np.uint32)
    cols = [rows[:, j].astype(np.uint32) for j in range(rows.shape[1])]
    for b in [*cols, np.full(len(rows), extra, np.uint32)]:
        tmp = b ^ (crc & 0xFF)
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc.astype(np.uint16)
