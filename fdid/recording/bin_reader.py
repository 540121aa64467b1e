"""ArduPilot dataflash logs (``.bin``) as a :class:`~fdid.recording.model.Recording`.

IMU sources: ``IMU[i]`` (the ``IMU`` message per instance ``I``; ``IMU2``/``IMU3`` in old logs),
``ACC/GYR[i]`` (sensor-rate ``ACC`` and ``GYR``, paired), ``ISB[i]`` (the batch sampler's
``ISBH``/``ISBD``, where accel and gyro batches overlap); ``auto`` is the fastest (then the
order just given). Magnetometer: ``MAG`` of the same instance (else 0), held between its samples.
Motor outputs ``RCOU`` (PWM µs), attitude ``ATT``, armed from ``ARM`` and ``EV``, airborne from
``EV`` (take-off, land complete), modes ``MODE``, text ``MSG``, parameters ``PARM``. Units and
scales come from the log's ``FMT``/``UNIT``/``MULT``/``FMTU`` (:mod:`fdid.recording.dataflash`).
"""

from __future__ import annotations

import logging
import math
import re
from pathlib import Path

import numpy as np

from fdid.errors import DataError
from fdid.recording import imu_build
from fdid.recording.dataflash import DataflashLog, read_dataflash
from fdid.recording.model import Attitude, MotorOutputs, Recording, rate_of
from fdid.recording.spans import initial_state, spans_of_changes
from fdid.tlog import ImuSeries

log = logging.getLogger(__name__)

# AP_Logger LogEvent ids (libraries/AP_Logger/AP_Logger.h)
EV_ARMED, EV_DISARMED = 10, 11
EV_TAKEOFF = 16  # older ArduCopter
EV_LAND_COMPLETE = 18
EV_NOT_LANDED = 28
# to SI from the units UNIT labels
_ANGLE = {"rad": 1.0, "deg": math.pi / 180, "degheading": math.pi / 180}
_RATE = {"rad/s": 1.0, "deg/s": math.pi / 180}
_ACCEL = {"m/s/s": 1.0}
_MAG = {"Gauss": 1.0}
# when a log has no FMTU: ArduPilot's own units for these columns
_DEFAULT_UNITS = {"Acc": "m/s/s", "Gyr": "rad/s", "Mag": "Gauss"}
_DEFAULT_SCALE = {"Mag": 1e-3}  # MAG's int16 fields are milligauss
_KIND_ORDER = {"IMU": 0, "ACC/GYR": 1, "ISB": 2}


def read_bin(path: str | Path) -> Recording:
    """Read an ArduPilot dataflash log; foreign or corrupt files are a DataError, a truncated
    one is read up to the cut (with a warning)."""
    p = Path(path)
    df = read_dataflash(p)
    notes: list[str] = []
    if df.truncated:
        log.warning("%s: the log is cut inside its last record: read up to there", p)
        notes.append("truncated: read up to the cut")
    if df.count("FMTU") == 0:
        notes.append("no FMTU units in the log: ArduPilot's own units assumed for IMU and MAG")
    streams = _imu_streams(df, notes)
    if not streams:
        raise DataError(f"{p}: no IMU data (IMU, ACC/GYR or ISBH/ISBD messages)")
    sources = {name: rate_of(s.time_usec) for name, s in streams.items()}
    preferred = max(sources, key=lambda n: (sources[n], -_rank(n)))
    t0 = _start_usec(df)
    params = _params(df)
    armed_changes = _armed_changes(df)
    armed = spans_of_changes(
        armed_changes,
        initial_state(armed_changes, params.get("LOG_DISARMED", 0.0) != 1.0),
        t0,
    )
    if not armed_changes:
        notes.append("no arming events: armed " + ("throughout" if armed else "never"))
    air_changes = _airborne_changes(df)
    airborne = (
        spans_of_changes(air_changes, initial_state(air_changes, False), t0)
        if air_changes
        else None
    )
    return Recording(
        path=p,
        kind="bin",
        autopilot="ArduPilot",
        sources=sources,
        preferred=preferred,
        load_imu=streams.__getitem__,
        motors=_motors(df),
        armed=armed,
        airborne=airborne,
        attitude=_attitude(df),
        modes=_modes(df),
        messages=_messages(df),
        params=params,
        truncated=df.truncated,
        notes=notes,
        _imu=dict(streams),
    )


def _rank(name: str) -> float:
    kind, inst = re.fullmatch(r"(.+)\[(\d+)\]", name).groups()  # type: ignore[union-attr]
    return _KIND_ORDER.get(kind, 9) * 100 + int(inst)


def _si(
    df: DataflashLog,
    msg: str,
    col: str,
    recs: np.ndarray,
    table: dict[str, float],
    notes: list[str],
) -> np.ndarray:
    """A column in SI by the log's unit for it; a unit fdid cannot convert is a DataError."""
    unit = df.unit(msg, col)
    scale = df.scale(msg, col)
    if unit is None:
        key = col[:3]
        unit = _DEFAULT_UNITS.get(key)
        if unit is None:
            raise DataError(f"{df.name}: {msg}.{col} has no unit in the log")
        if not df.formats[df.by_name[msg].type].unit_ids:
            scale = _DEFAULT_SCALE.get(key, scale)
    if unit not in table:
        raise DataError(
            f"{df.name}: {msg}.{col} is in {unit!r}, which fdid cannot convert "
            f"(expected {' or '.join(table)})"
        )
    return recs[col].astype(np.float64) * (scale * table[unit])


def _by_instance(df: DataflashLog, base: str) -> list[tuple[str, int, np.ndarray]]:
    """(message name, instance, records) of ``base`` per instance: the ``I`` field of newer
    logs, or the numbered messages of older ones (IMU2 → 1; ACC1 → 0)."""
    out = []
    recs = df.records(base)
    if recs is not None:
        if "I" in recs.dtype.names:
            for i in np.unique(recs["I"]):
                out.append((base, int(i), recs[recs["I"] == i]))
        else:
            out.append((base, 0, recs))
    numbered = {
        "IMU": ((2, 1), (3, 2)),
        "ACC": ((1, 0), (2, 1), (3, 2)),
        "GYR": ((1, 0), (2, 1), (3, 2)),
        "MAG": ((2, 1), (3, 2)),
    }
    for suffix, inst in numbered.get(base, ()):
        r = df.records(f"{base}{suffix}")
        if r is not None and all(inst != o[1] for o in out):
            out.append((f"{base}{suffix}", inst, r))
    return out


def _xyz(df, msg, recs, prefix, table, notes) -> np.ndarray:
    return np.stack([_si(df, msg, f"{prefix}{a}", recs, table, notes) for a in "XYZ"], axis=1)


def _imu_streams(df: DataflashLog, notes: list[str]) -> dict[str, ImuSeries]:
    mags = {}
    for msg, inst, r in _by_instance(df, "MAG"):
        mags[inst] = (df.time_usec(msg, r), _xyz(df, msg, r, "Mag", _MAG, notes))
    mag0 = mags.get(0)

    def mag_at(inst: int, t: np.ndarray) -> np.ndarray:
        m = mags.get(inst, mag0)
        return imu_build.hold(m[0], m[1], t) if m is not None else np.zeros((len(t), 3))

    out: dict[str, ImuSeries] = {}
    for msg, inst, r in _by_instance(df, "IMU"):
        t = df.time_usec(msg, r, "SampleUS" if "SampleUS" in r.dtype.names else None)
        acc = _xyz(df, msg, r, "Acc", _ACCEL, notes)
        gyr = _xyz(df, msg, r, "Gyr", _RATE, notes)
        name = f"IMU[{inst}]"
        out[name] = imu_build.series(name, t, acc, gyr, mag_at(inst, t))
    accs = {i: (m, r) for m, i, r in _by_instance(df, "ACC")}
    for msg, inst, r in _by_instance(df, "GYR"):
        if inst not in accs:
            continue
        amsg, ar = accs[inst]
        col = "SampleUS" if "SampleUS" in ar.dtype.names else None
        ta, tg = df.time_usec(amsg, ar, col), df.time_usec(msg, r, col)
        acc, gyr = _xyz(df, amsg, ar, "Acc", _ACCEL, notes), _xyz(df, msg, r, "Gyr", _RATE, notes)
        t, a, g = imu_build.pair_streams(ta, acc, tg, gyr, 2.5 * _median_dt(tg))
        if len(t):
            name = f"ACC/GYR[{inst}]"
            out[name] = imu_build.series(name, t, a, g, mag_at(inst, t))
    for inst, (t, a, g) in _batches(df).items():
        name = f"ISB[{inst}]"
        out[name] = imu_build.series(name, t, a, g, mag_at(inst, t))
    return {k: v for k, v in out.items() if len(v.time_usec)}


def _median_dt(t: np.ndarray) -> float:
    d = np.diff(np.sort(t))
    d = d[d > 0]
    return float(np.median(d)) if len(d) else 1e4


def _batches(df: DataflashLog) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The batch sampler's samples per instance where its accel and gyro batches overlap.

    Each ISBD (32 samples of x, y, z) belongs to the last ISBH before it with its ``N``; a
    sample's value is raw / ``mul`` in m/s² (``type`` 0) or rad/s (``type`` 1), its time
    ``SampleUS`` + k / ``smp_rate``. (ISBD's FMTU says m/s/s for both, so the type decides.)"""
    head, data = df.records("ISBH"), df.records("ISBD")
    if head is None or data is None:
        return {}
    h_off, d_off = df.offsets("ISBH"), df.offsets("ISBD")
    order = np.argsort(h_off)
    h_off, head = h_off[order], head[order]
    d_order = np.argsort(d_off)
    d_off, data = d_off[d_order], data[d_order]
    hi = np.searchsorted(h_off, d_off) - 1
    ok = (hi >= 0) & (head["N"][np.clip(hi, 0, None)] == data["N"])
    data, hi = data[ok], hi[ok]
    h = head[hi]
    k = data["seqno"].astype(np.int64)[:, None] * 32 + np.arange(32)
    rate = h["smp_rate"].astype(np.float64)
    valid = (k < h["smp_cnt"][:, None]) & (rate[:, None] > 0)
    t = h["SampleUS"].astype(np.int64)[:, None] + np.round(
        k * 1e6 / np.where(rate > 0, rate, 1.0)[:, None]
    ).astype(np.int64)
    mul = np.where(h["mul"] > 0, h["mul"], 1).astype(np.float64)[:, None]
    xyz = np.stack([data[a].astype(np.float64) / mul for a in "xyz"], axis=-1)
    per: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
    for typ in (0, 1):
        for inst in np.unique(h["instance"]):
            rows = (h["type"] == typ) & (h["instance"] == inst)
            m = valid & rows[:, None]
            if m.any():
                per[(typ, int(inst))] = (t[m], xyz[m])
    out = {}
    for (typ, inst), (ta, a) in per.items():
        if typ != 0 or (1, inst) not in per:
            continue
        tg, g = per[(1, inst)]
        tt, aa, gg = imu_build.pair_streams(ta, a, tg, g, 2.5 * _median_dt(tg))
        if len(tt):
            out[inst] = (tt, aa, gg)
    return out


def _start_usec(df: DataflashLog) -> int:
    """The log's first time stamp (the start of what it records)."""
    firsts = []
    for name in ("IMU", "ACC", "RCOU", "ATT", "MODE", "EV", "ARM"):
        r = df.records(name)
        if r is not None and len(r):
            firsts.append(int(df.time_usec(name, r[:1])[0]))
    return min(firsts) if firsts else 0


def _params(df: DataflashLog) -> dict[str, float]:
    r = df.records("PARM")
    if r is None:
        return {}
    return {
        n.split(b"\0", 1)[0].decode("ascii", "replace"): float(v)
        for n, v in zip(r["Name"], r["Value"], strict=True)
    }


def _events(df: DataflashLog) -> list[tuple[int, int]]:
    r = df.records("EV")
    if r is None:
        return []
    return list(zip(df.time_usec("EV", r).tolist(), r["Id"].astype(int).tolist(), strict=True))


def _armed_changes(df: DataflashLog) -> list[tuple[int, bool]]:
    changes = [(t, i == EV_ARMED) for t, i in _events(df) if i in (EV_ARMED, EV_DISARMED)]
    r = df.records("ARM")
    if r is not None:
        t = df.time_usec("ARM", r).tolist()
        changes += [(a, bool(s)) for a, s in zip(t, r["ArmState"].tolist(), strict=True)]
    return sorted(changes)


def _airborne_changes(df: DataflashLog) -> list[tuple[int, bool]]:
    air = (EV_NOT_LANDED, EV_TAKEOFF)
    return [(t, i in air) for t, i in _events(df) if i in (*air, EV_LAND_COMPLETE)]


def _motors(df: DataflashLog) -> MotorOutputs | None:
    r = df.records("RCOU")
    if r is None:
        return None
    cols = [c for c in r.dtype.names if re.fullmatch(r"C\d+", c)]
    vals = np.stack([df.column("RCOU", c, r) for c in cols], axis=1)
    t = df.time_usec("RCOU", r)
    o = np.argsort(t, kind="stable")
    return MotorOutputs("RCOU", "pwm_us", t[o], vals[o], tuple(cols))


def _attitude(df: DataflashLog) -> Attitude | None:
    r = df.records("ATT")
    if r is None:
        return None
    try:
        rpy = np.stack([_si(df, "ATT", c, r, _ANGLE, []) for c in ("Roll", "Pitch", "Yaw")], 1)
    except DataError as e:  # attitude is an extra: a unit we cannot read leaves it out
        log.warning("%s", e)
        return None
    t = df.time_usec("ATT", r)
    o = np.argsort(t, kind="stable")
    return Attitude("ATT", t[o], rpy[o])


def _modes(df: DataflashLog) -> list[tuple[int, str]]:
    r = df.records("MODE")
    if r is None:
        return []
    from pymavlink import mavutil

    names = mavutil.mode_mapping_bynumber(2) or {}  # MAV_TYPE_QUADROTOR: ArduCopter's modes
    col = "ModeNum" if "ModeNum" in r.dtype.names else "Mode"
    t = df.time_usec("MODE", r).tolist()
    return [
        (a, names.get(int(m), f"mode {int(m)}")) for a, m in zip(t, r[col].tolist(), strict=True)
    ]


def _messages(df: DataflashLog) -> list[tuple[int, str]]:
    r = df.records("MSG")
    if r is None:
        return []
    t = df.time_usec("MSG", r).tolist()
    texts = [m.split(b"\0", 1)[0].decode("ascii", "replace") for m in r["Message"]]
    return sorted(zip(t, texts, strict=True))
