"""PX4 ULogs (``.ulg``) as a :class:`~fdid.recording.model.Recording`, read with pyulog.

IMU sources: ``sensor_combined`` (gyro time stamps, the accelerometer at its relative time) and
``sensor_accel/gyro[i]`` (each instance's own topics at their full rate, paired); ``auto`` is the
fastest, ``sensor_combined`` first among equals. Magnetometer: ``sensor_combined``'s own in old
logs, else ``vehicle_magnetometer`` or ``sensor_mag``, held between samples. Motor outputs
``actuator_outputs`` (PWM µs) or else ``actuator_motors`` (normalised), armed from
``vehicle_status`` (``arming_state`` 2), landed from ``vehicle_land_detected``, attitude from
``vehicle_attitude``'s quaternion, modes from ``nav_state``. Only these topics are parsed.
"""

from __future__ import annotations

import logging
import struct
from pathlib import Path

import numpy as np

from fdid.errors import DataError
from fdid.recording import imu_build
from fdid.recording.model import Attitude, MotorOutputs, Recording, rate_of
from fdid.recording.spans import spans_of_changes
from fdid.tlog import ImuSeries

log = logging.getLogger(__name__)

ULOG_MAGIC = b"ULog\x01\x12\x35"
ARMING_STATE_ARMED = 2
TOPICS = [
    "sensor_combined",
    "sensor_accel",
    "sensor_gyro",
    "sensor_mag",
    "vehicle_magnetometer",
    "actuator_outputs",
    "actuator_motors",
    "vehicle_status",
    "vehicle_land_detected",
    "vehicle_attitude",
]
NAV_STATES = {
    0: "MANUAL",
    1: "ALTCTL",
    2: "POSCTL",
    3: "AUTO_MISSION",
    4: "AUTO_LOITER",
    5: "AUTO_RTL",
    10: "ACRO",
    12: "DESCEND",
    13: "TERMINATION",
    14: "OFFBOARD",
    15: "STAB",
    17: "AUTO_TAKEOFF",
    18: "AUTO_LAND",
    19: "AUTO_FOLLOW_TARGET",
    20: "AUTO_PRECLAND",
    21: "ORBIT",
}


def read_ulg(path: str | Path) -> Recording:
    """Read a PX4 ULog; a foreign or corrupt file is a DataError, a truncated one is read up to
    the cut (with a warning)."""
    from pyulog import ULog
    from pyulog.core import ULogException

    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as e:
        raise DataError(f"{p}: cannot read ({e.strerror})") from None
    if not data.startswith(ULOG_MAGIC):
        raise DataError(f"{p}: not a PX4 ULog (no ULog header)")
    try:
        ulog = ULog(str(p), TOPICS)
    except (
        ULogException,
        OSError,
        struct.error,
        ValueError,
        IndexError,
        KeyError,
        UnicodeDecodeError,
        TypeError,
    ) as e:
        raise DataError(f"{p}: corrupt ULog ({e})") from None
    topics: dict[tuple[str, int], dict[str, np.ndarray]] = {
        (d.name, d.multi_id): d.data for d in ulog.data_list
    }
    notes: list[str] = []
    truncated = _is_cut(data)
    if truncated:
        log.warning("%s: the log is cut inside its last message: read up to there", p)
        notes.append("truncated: read up to the cut")
    if ulog.file_corruption:
        notes.append("corrupt parts skipped (pyulog)")
    streams = _imu_streams(topics)
    if not streams:
        raise DataError(f"{p}: no IMU data (sensor_combined, sensor_accel/sensor_gyro)")
    sources = {n: rate_of(s.time_usec) for n, s in streams.items()}
    names = list(sources)
    preferred = max(names, key=lambda n: (sources[n], -names.index(n)))
    t0 = min(int(s.time_usec[0]) for s in streams.values())
    armed = airborne = None
    modes: list[tuple[int, str]] = []
    st = topics.get(("vehicle_status", 0))
    if st is not None and "arming_state" in st:
        t = st["timestamp"].astype(np.int64)
        arm = st["arming_state"] == ARMING_STATE_ARMED
        armed = spans_of_changes(_changes(t, arm), bool(arm[0]), min(t0, int(t[0])))
        if "nav_state" in st:
            nav = st["nav_state"].astype(int)
            keep = np.r_[True, nav[1:] != nav[:-1]]
            modes = [
                (int(a), NAV_STATES.get(int(m), f"nav_state {int(m)}"))
                for a, m in zip(t[keep], nav[keep], strict=True)
            ]
    else:
        notes.append("no vehicle_status: armed taken as throughout")
    ld = topics.get(("vehicle_land_detected", 0))
    if ld is not None and "landed" in ld:
        t = ld["timestamp"].astype(np.int64)
        air = ld["landed"] == 0
        airborne = spans_of_changes(_changes(t, air), bool(air[0]), min(t0, int(t[0])))
    params = {
        k: float(v) for k, v in ulog.initial_parameters.items() if isinstance(v, (int, float))
    }
    messages = sorted((int(m.timestamp), m.message) for m in ulog.logged_messages)
    return Recording(
        path=p,
        kind="ulg",
        autopilot="PX4",
        sources=sources,
        preferred=preferred,
        load_imu=streams.__getitem__,
        motors=_motors(topics),
        armed=armed,
        airborne=airborne,
        attitude=_attitude(topics),
        modes=modes,
        messages=messages,
        params=params,
        truncated=truncated,
        notes=notes,
        _imu=dict(streams),
    )


def _is_cut(data: bytes) -> bool:
    """Whether the last message runs past the end of the file (pyulog stops there silently)."""
    pos, n = 16, len(data)
    unpack = struct.Struct("<H").unpack_from
    while pos + 3 <= n:
        pos += 3 + unpack(data, pos)[0]
    return pos != n


def _changes(t: np.ndarray, state: np.ndarray) -> list[tuple[int, bool]]:
    idx = np.flatnonzero(state[1:] != state[:-1]) + 1
    return [(int(t[i]), bool(state[i])) for i in idx]


def _vec(d: dict[str, np.ndarray], name: str) -> np.ndarray:
    return np.stack([d[f"{name}[{k}]"].astype(np.float64) for k in range(3)], axis=1)


def _xyz(d: dict[str, np.ndarray]) -> np.ndarray:
    return np.stack([d[a].astype(np.float64) for a in "xyz"], axis=1)


def _time(d: dict[str, np.ndarray]) -> np.ndarray:
    return d.get("timestamp_sample", d["timestamp"]).astype(np.int64)


def _mag(topics: dict) -> tuple[np.ndarray, np.ndarray] | None:
    vm = topics.get(("vehicle_magnetometer", 0))
    if vm is not None and "magnetometer_ga[0]" in vm:
        return _time(vm), _vec(vm, "magnetometer_ga")
    sm = topics.get(("sensor_mag", 0))
    if sm is not None and "x" in sm:
        return _time(sm), _xyz(sm)
    return None


def _imu_streams(topics: dict) -> dict[str, ImuSeries]:
    out: dict[str, ImuSeries] = {}
    mag = _mag(topics)

    def mag_at(t: np.ndarray) -> np.ndarray:
        return imu_build.hold(mag[0], mag[1], t) if mag is not None else np.zeros((len(t), 3))

    sc = topics.get(("sensor_combined", 0))
    if sc is not None and "gyro_rad[0]" in sc and "accelerometer_m_s2[0]" in sc:
        t = sc["timestamp"].astype(np.int64)
        acc, gyr = _vec(sc, "accelerometer_m_s2"), _vec(sc, "gyro_rad")
        if "magnetometer_ga[0]" in sc:  # old PX4: the magnetometer in sensor_combined
            rel = sc.get("magnetometer_timestamp_relative")
            good = rel != np.iinfo(np.int32).max if rel is not None else np.ones(len(t), bool)
            m = _vec(sc, "magnetometer_ga")
            m_at = imu_build.hold(t[good], m[good], t)
        else:
            m_at = mag_at(t)
        out["sensor_combined"] = imu_build.series("sensor_combined", t, acc, gyr, m_at)
    for (name, inst), acc_d in sorted(topics.items(), key=lambda kv: kv[0][1]):
        if name != "sensor_accel" or ("sensor_gyro", inst) not in topics:
            continue
        gyr_d = topics[("sensor_gyro", inst)]
        if "x" not in acc_d or "x" not in gyr_d:
            continue
        tg = _time(gyr_d)
        dt = np.diff(np.sort(tg))
        gap = 2.5 * float(np.median(dt[dt > 0])) if np.any(dt > 0) else 1e4
        t, a, g = imu_build.pair_streams(_time(acc_d), _xyz(acc_d), tg, _xyz(gyr_d), gap)
        if len(t):
            src = f"sensor_accel/gyro[{inst}]"
            out[src] = imu_build.series(src, t, a, g, mag_at(t))
    return {k: v for k, v in out.items() if len(v.time_usec)}


def _motors(topics: dict) -> MotorOutputs | None:
    ao = topics.get(("actuator_outputs", 0))
    if ao is not None and "output[0]" in ao:
        n = int(np.max(ao["noutputs"])) if "noutputs" in ao and len(ao["noutputs"]) else 0
        cols = [c for c in (f"output[{k}]" for k in range(max(n, 1))) if c in ao]
        vals = np.stack([ao[c].astype(np.float64) for c in cols], axis=1)
        return MotorOutputs(
            "actuator_outputs", "pwm_us", ao["timestamp"].astype(np.int64), vals, tuple(cols)
        )
    am = topics.get(("actuator_motors", 0))
    if am is not None and "control[0]" in am:
        cols = [c for c in (f"control[{k}]" for k in range(12)) if c in am]
        cols = [c for c in cols if np.any(np.isfinite(am[c]))]
        if cols:
            vals = np.stack([am[c].astype(np.float64) for c in cols], axis=1)
            return MotorOutputs(
                "actuator_motors", "normalised", am["timestamp"].astype(np.int64), vals, tuple(cols)
            )
    return None


def _attitude(topics: dict) -> Attitude | None:
    va = topics.get(("vehicle_attitude", 0))
    if va is None or "q[0]" not in va:
        return None
    w, x, y, z = (va[f"q[{k}]"].astype(np.float64) for k in range(4))
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return Attitude(
        "vehicle_attitude", va["timestamp"].astype(np.int64), np.stack([roll, pitch, yaw], 1)
    )
