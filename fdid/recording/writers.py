"""Writing small dataflash (``.bin``) and ULog (``.ulg``) files: a recording converted (the same
flight as a tlog and as a log, for the equality tests) and synthetic logs for the decoding
benchmark. The layouts are ArduPilot's and PX4's (FMT/UNIT/MULT/FMTU records; ULog's header,
format, subscription and data messages), enough for pymavlink's DFReader and pyulog to read."""

from __future__ import annotations

import struct

import numpy as np

from fdid.recording.dataflash import _NP, FMT_LEN, FMT_TYPE, HEAD1, HEAD2
from fdid.recording.model import Recording

_UNITS = {
    "-": "",
    "s": "s",
    "E": "rad/s",
    "o": "m/s/s",
    "G": "Gauss",
    "d": "deg",
    "Y": "us",
    "#": "instance",
    "k": "deg/s",
    "h": "degheading",
}
_MULTS = {"-": 0.0, "0": 1.0, "F": 1e-6, "B": 0.01, "C": 0.001}


class DataflashWriter:
    """Message types defined with units and multipliers, records added as column arrays, the
    whole log written in time order (``TimeUS``)."""

    def __init__(self) -> None:
        self._defs: list[tuple[int, str, str, list[str], str, str]] = []
        self._dtypes: dict[str, tuple[int, np.dtype]] = {}
        self._rows: list[tuple[np.ndarray, np.ndarray]] = []  # (TimeUS, (N, L) bytes)

    def define(self, type_id: int, name: str, fmt: str, columns: str, units: str, mults: str):
        cols = columns.split(",")
        self._defs.append((type_id, name, fmt, cols, units, mults))
        self._dtypes[name] = (
            type_id,
            np.dtype([(c, _NP[f]) for c, f in zip(cols, fmt, strict=True)]),
        )
        return self

    def add(self, name: str, **columns: np.ndarray) -> None:
        type_id, dt = self._dtypes[name]
        n = len(next(iter(columns.values())))
        rec = np.zeros(n, np.dtype([("h1", "u1"), ("h2", "u1"), ("t", "u1"), ("body", dt)]))
        rec["h1"], rec["h2"], rec["t"] = HEAD1, HEAD2, type_id
        for c, v in columns.items():
            rec["body"][c] = v
        self._rows.append(
            (rec["body"]["TimeUS"].astype(np.int64), rec.view(np.uint8).reshape(n, -1))
        )

    def tobytes(self) -> bytes:
        head = [_fmt_record(FMT_TYPE, FMT_LEN, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns")]
        meta = [
            (0x81, "UNIT", "QbZ", "TimeUS,Id,Label"),
            (0x82, "MULT", "Qbd", "TimeUS,Id,Mult"),
            (0x83, "FMTU", "QBNN", "TimeUS,FmtType,UnitIds,MultIds"),
        ]
        for t, name, fmt, cols in meta:
            head.append(
                _fmt_record(
                    t,
                    3
                    + np.dtype(
                        [(c, _NP[f]) for c, f in zip(cols.split(","), fmt, strict=True)]
                    ).itemsize,
                    name,
                    fmt,
                    cols,
                )
            )
        for t, name, fmt, cols, _, _ in self._defs:
            head.append(
                _fmt_record(t, 3 + self._dtypes[name][1].itemsize, name, fmt, ",".join(cols))
            )
        for uid, label in _UNITS.items():
            head.append(
                bytes([HEAD1, HEAD2, 0x81]) + struct.pack("<Qb64s", 0, ord(uid), label.encode())
            )
        for mid, m in _MULTS.items():
            head.append(bytes([HEAD1, HEAD2, 0x82]) + struct.pack("<Qbd", 0, ord(mid), m))
        for t, _, _, _, units, mults in self._defs:
            head.append(
                bytes([HEAD1, HEAD2, 0x83])
                + struct.pack("<QB16s16s", 0, t, units.encode(), mults.encode())
            )
        return b"".join(head) + _merge(self._rows)


def _fmt_record(t: int, length: int, name: str, fmt: str, cols: str) -> bytes:
    body = struct.pack("<BB4s16s64s", t, length, name.encode(), fmt.encode(), cols.encode())
    return bytes([HEAD1, HEAD2, FMT_TYPE]) + body


def _merge(rows: list[tuple[np.ndarray, np.ndarray]]) -> bytes:
    """Records of every type in time order (stable: file order of types at one instant)."""
    if not rows:
        return b""
    t = np.concatenate([r[0] for r in rows])
    which = np.concatenate([np.full(len(r[0]), k) for k, r in enumerate(rows)])
    idx = np.concatenate([np.arange(len(r[0])) for r in rows])
    order = np.lexsort((which, t))
    return b"".join(
        rows[w][1][i].tobytes()
        for w, i in zip(which[order].tolist(), idx[order].tolist(), strict=True)
    )


def define_ardupilot(w: DataflashWriter) -> DataflashWriter:
    """The message types the converters write, as ArduCopter 4.x defines them (IMU and MAG with
    float fields: their units come from FMTU)."""
    w.define(
        162, "IMU", "QBffffff", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ", "s#EEEooo", "F-000000"
    )
    w.define(117, "MAG", "QBfff", "TimeUS,I,MagX,MagY,MagZ", "s#GGG", "F-000")
    w.define(
        94,
        "RCOU",
        "QHHHHHHHHHHHHHH",
        "TimeUS," + ",".join(f"C{i}" for i in range(1, 15)),
        "s" + "Y" * 14,
        "F" + "-" * 14,
    )
    w.define(100, "ATT", "Qccc", "TimeUS,Roll,Pitch,Yaw", "sddd", "FBBB")
    w.define(198, "EV", "QB", "TimeUS,Id", "s-", "F-")
    w.define(203, "ARM", "QBIBB", "TimeUS,ArmState,ArmChecks,Forced,Method", "s----", "F----")
    return w


def recording_to_bin(rec: Recording, source: str = "auto") -> bytes:
    """A recording as an ArduPilot dataflash log: its IMU source as ``IMU`` instance 0 (and
    ``MAG`` at the same times where it has a magnetometer), RCOU, ATT, and its arming and
    landed changes as ``ARM`` and ``EV`` records (each span's start written, so a log that
    starts armed or in the air says so)."""
    s = rec.imu(source)
    t, v = s.time_usec, s.values
    w = define_ardupilot(DataflashWriter())
    w.add(
        "IMU",
        TimeUS=t,
        I=np.zeros(len(t)),
        GyrX=v[:, 3],
        GyrY=v[:, 4],
        GyrZ=v[:, 5],
        AccX=v[:, 0],
        AccY=v[:, 1],
        AccZ=v[:, 2],
    )
    if np.any(v[:, 6:9] != 0):
        w.add("MAG", TimeUS=t, I=np.zeros(len(t)), MagX=v[:, 6], MagY=v[:, 7], MagZ=v[:, 8])
    if rec.motors is not None and rec.motors.unit == "pwm_us":
        m = rec.motors
        cols = {f"C{i + 1}": m.values[:, i] for i in range(min(14, m.values.shape[1]))}
        w.add("RCOU", TimeUS=m.time_usec, **cols)
    if rec.attitude is not None:
        a = rec.attitude
        deg = np.degrees(a.rpy_rad) * 100
        w.add("ATT", TimeUS=a.time_usec, Roll=deg[:, 0], Pitch=deg[:, 1], Yaw=deg[:, 2])
    for spans, on, off, kind in ((rec.armed, 1, 0, "ARM"), (rec.airborne, 28, 18, "EV")):
        ev_t, ev_v = [], []
        for a, b in spans or []:
            ev_t.append(max(a, int(t[0])))
            ev_v.append(on)
            if b is not None:
                ev_t.append(b)
                ev_v.append(off)
        if ev_t:
            col = "ArmState" if kind == "ARM" else "Id"
            w.add(kind, TimeUS=np.asarray(ev_t), **{col: np.asarray(ev_v)})
    return w.tobytes()


# --- ULog ------------------------------------------------------------------------------------
_ULOG_TYPES = {
    "<u8": "uint64_t",
    "<f4": "float",
    "|u1": "uint8_t",
    "<u2": "uint16_t",
    "<i4": "int32_t",
    "<i8": "int64_t",
    "|b1": "bool",
    "<f8": "double",
    "<u4": "uint32_t",
}


class UlogWriter:
    """Topics (one instance each) defined by numpy dtypes whose first field is ``timestamp``,
    data added as column arrays, the log written in time order."""

    def __init__(self, start_usec: int = 0) -> None:
        self.start_usec = start_usec
        self._topics: list[tuple[str, np.dtype]] = []
        self._rows: list[tuple[np.ndarray, np.ndarray]] = []
        self.params: dict[str, int | float] = {}

    def add(self, topic: str, dtype: np.dtype, **columns: np.ndarray) -> None:
        msg_id = len(self._topics)
        self._topics.append((topic, dtype))
        n = len(columns["timestamp"])
        rec = np.zeros(
            n, np.dtype([("size", "<u2"), ("type", "u1"), ("id", "<u2"), ("body", dtype)])
        )
        rec["size"], rec["type"], rec["id"] = 2 + dtype.itemsize, ord("D"), msg_id
        for c, v in columns.items():
            rec["body"][c] = v
        self._rows.append(
            (columns["timestamp"].astype(np.int64), rec.view(np.uint8).reshape(n, -1))
        )

    def tobytes(self) -> bytes:
        out = [b"ULog\x01\x12\x35\x01" + struct.pack("<Q", self.start_usec)]
        out.append(_umsg("B", bytes(40)))
        out.append(_umsg("I", _kv("char[3] sys_name", b"PX4")))
        for k, v in self.params.items():
            key = f"{'float' if isinstance(v, float) else 'int32_t'} {k}"
            out.append(_umsg("P", _kv(key, struct.pack("<f" if isinstance(v, float) else "<i", v))))
        for topic, dt in self._topics:
            fields = ";".join(_ufield(dt, f) for f in _base_fields(dt))
            out.append(_umsg("F", f"{topic}:{fields};".encode()))
        for k, (topic, _) in enumerate(self._topics):
            out.append(_umsg("A", struct.pack("<BH", 0, k) + topic.encode()))
        return b"".join(out) + _merge(self._rows)


def _umsg(kind: str, body: bytes) -> bytes:
    return struct.pack("<HB", len(body), ord(kind)) + body


def _kv(key: str, value: bytes) -> bytes:
    return bytes([len(key)]) + key.encode() + value


def _base_fields(dt: np.dtype) -> list[str]:
    """Field names of ``dt`` with ``name[k]`` columns folded into arrays."""
    out: list[str] = []
    for f in dt.names:
        base = f.split("[", 1)[0]
        if base not in out:
            out.append(base)
    return out


def _ufield(dt: np.dtype, base: str) -> str:
    names = [f for f in dt.names if f.split("[", 1)[0] == base]
    t = _ULOG_TYPES[dt[names[0]].str]
    return f"{t}[{len(names)}] {base}" if "[" in names[0] else f"{t} {base}"


def _vec_dtype(*fields: tuple[str, str, int]) -> np.dtype:
    cols: list[tuple[str, str]] = []
    for name, t, n in fields:
        cols += [(f"{name}[{k}]", t) for k in range(n)] if n > 1 else [(name, t)]
    return np.dtype(cols)


SENSOR_COMBINED = _vec_dtype(
    ("timestamp", "<u8", 1),
    ("gyro_rad", "<f4", 3),
    ("gyro_integral_dt", "<u4", 1),
    ("accelerometer_timestamp_relative", "<i4", 1),
    ("accelerometer_m_s2", "<f4", 3),
)
VEHICLE_STATUS = _vec_dtype(
    ("timestamp", "<u8", 1), ("nav_state", "u1", 1), ("arming_state", "u1", 1)
)
LAND_DETECTED = _vec_dtype(("timestamp", "<u8", 1), ("landed", "|b1", 1))
VEHICLE_MAG = _vec_dtype(
    ("timestamp", "<u8", 1), ("timestamp_sample", "<u8", 1), ("magnetometer_ga", "<f4", 3)
)
ACTUATOR_OUTPUTS = _vec_dtype(
    ("timestamp", "<u8", 1), ("noutputs", "<u4", 1), ("output", "<f4", 16)
)


def recording_to_ulg(rec: Recording, source: str = "auto") -> bytes:
    """A recording as a PX4 ULog: its IMU source as ``sensor_combined`` (the accelerometer at
    the gyro's time), ``vehicle_magnetometer`` at the same times where it has a magnetometer,
    its motor outputs in µs as ``actuator_outputs``, its arming as ``vehicle_status`` and
    landed state as ``vehicle_land_detected`` changes."""
    s = rec.imu(source)
    t, v = s.time_usec, s.values
    w = UlogWriter(int(t[0]))
    cols = {f"gyro_rad[{k}]": v[:, 3 + k] for k in range(3)}
    cols |= {f"accelerometer_m_s2[{k}]": v[:, k] for k in range(3)}
    w.add("sensor_combined", SENSOR_COMBINED, timestamp=t, **cols)
    if np.any(v[:, 6:9] != 0):
        mag = {f"magnetometer_ga[{k}]": v[:, 6 + k] for k in range(3)}
        w.add("vehicle_magnetometer", VEHICLE_MAG, timestamp=t, timestamp_sample=t, **mag)
    m = rec.motors
    if m is not None and m.unit == "pwm_us" and len(m.time_usec):  # PX4's outputs in µs
        n = min(16, m.values.shape[1])
        outs = {f"output[{k}]": m.values[:, k] for k in range(n)}
        outs |= {f"output[{k}]": np.zeros(len(m.time_usec)) for k in range(n, 16)}
        count = np.full(len(m.time_usec), n)
        w.add("actuator_outputs", ACTUATOR_OUTPUTS, timestamp=m.time_usec, noutputs=count, **outs)
    for spans, topic, dt, col, on, off in (
        (rec.armed, "vehicle_status", VEHICLE_STATUS, "arming_state", 2, 1),
        (rec.airborne, "vehicle_land_detected", LAND_DETECTED, "landed", 0, 1),
    ):
        if spans is None:
            continue
        ts, vs = [int(t[0])], [off]
        for a, b in spans:
            ts.append(max(a, int(t[0])))
            vs.append(on)
            if b is not None:
                ts.append(b)
                vs.append(off)
        if ts[1:2] == ts[:1]:  # the first span opens at the start: no "off" sample before it
            ts, vs = ts[1:], vs[1:]
        w.add(topic, dt, timestamp=np.asarray(ts), **{col: np.asarray(vs)})
    return w.tobytes()
