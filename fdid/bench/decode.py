"""Decoding speed of fdid's log readers against the libraries' plain iteration.

``python -m fdid.bench.decode [--minutes 10] [--imu-hz 400]`` synthesises an ArduPilot dataflash
log (3 IMU instances, RCOU, ATT and a filler EKF-like message at the IMU rate, MAG at 100 Hz) and
a PX4 ULog (sensor_combined, vehicle_attitude and actuator_outputs at the IMU rate), then times,
on one core: fdid's reader (:func:`fdid.recording.open_recording`, everything decoded), pymavlink's
DFReader (reading every message; and ``recv_match(type='IMU')``) and pyulog (``ULog(file)``).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from fdid.recording import open_recording
from fdid.recording.writers import SENSOR_COMBINED, DataflashWriter, UlogWriter, _vec_dtype


def synth_bin(path: Path, minutes: float, imu_hz: float) -> int:
    """Write the dataflash log; returns its number of records."""
    rng = np.random.default_rng(0)
    t = 60_000_000 + np.round(np.arange(0, minutes * 60, 1 / imu_hz) * 1e6).astype(np.int64)
    n = len(t)
    w = DataflashWriter()
    w.define(
        162, "IMU", "QBffffff", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ", "s#EEEooo", "F-000000"
    )
    w.define(117, "MAG", "QBhhh", "TimeUS,I,MagX,MagY,MagZ", "s#GGG", "F-CCC")
    w.define(
        94,
        "RCOU",
        "QHHHHHHHHHHHHHH",
        "TimeUS," + ",".join(f"C{i}" for i in range(1, 15)),
        "s" + "Y" * 14,
        "F" + "-" * 14,
    )
    w.define(
        100,
        "ATT",
        "QccccCCCCB",
        "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw,AEKF",
        "sddddhhdh-",
        "FBBBBBBBB-",
    )
    w.define(
        120,
        "XKF1",
        "QBccCfffffffccce",
        "TimeUS,C,Roll,Pitch,Yaw,VN,VE,VD,dPD,PN,PE,PD,GX,GY,GZ,OH",
        "s#ddhnnnnmmmkkkm",
        "F-BBB0000000BBBB",
    )
    for inst in range(3):
        v = rng.normal(0, 0.1, (n, 6)).astype(np.float32)
        w.add(
            "IMU",
            TimeUS=t + inst,
            I=np.full(n, inst),
            GyrX=v[:, 0],
            GyrY=v[:, 1],
            GyrZ=v[:, 2],
            AccX=v[:, 3],
            AccY=v[:, 4],
            AccZ=v[:, 5] - 9.8,
        )
    tm = t[:: max(1, round(imu_hz / 100))]
    w.add(
        "MAG",
        TimeUS=tm,
        I=np.zeros(len(tm)),
        MagX=np.full(len(tm), 200),
        MagY=np.zeros(len(tm)),
        MagZ=np.full(len(tm), -400),
    )
    w.add("RCOU", TimeUS=t + 5, **{f"C{i}": np.full(n, 1500) for i in range(1, 5)})
    w.add("ATT", TimeUS=t + 6, Roll=rng.normal(0, 300, n), Pitch=rng.normal(0, 300, n))
    w.add("XKF1", TimeUS=t + 7, Roll=rng.normal(0, 300, n), VN=rng.normal(0, 1, n))
    path.write_bytes(w.tobytes())
    return 3 * n + len(tm) + 3 * n


def synth_ulg(path: Path, minutes: float, imu_hz: float) -> int:
    rng = np.random.default_rng(1)
    t = 60_000_000 + np.round(np.arange(0, minutes * 60, 1 / imu_hz) * 1e6).astype(np.int64)
    n = len(t)
    w = UlogWriter(int(t[0]))
    v = rng.normal(0, 0.1, (n, 6)).astype(np.float32)
    cols = {f"gyro_rad[{k}]": v[:, k] for k in range(3)}
    cols |= {f"accelerometer_m_s2[{k}]": v[:, 3 + k] for k in range(3)}
    w.add("sensor_combined", SENSOR_COMBINED, timestamp=t, **cols)
    att = _vec_dtype(("timestamp", "<u8", 1), ("q", "<f4", 4))
    w.add("vehicle_attitude", att, timestamp=t + 1, **{"q[0]": np.ones(n)})
    out = _vec_dtype(("timestamp", "<u8", 1), ("noutputs", "<u4", 1), ("output", "<f4", 16))
    w.add(
        "actuator_outputs",
        out,
        timestamp=t + 2,
        noutputs=np.full(n, 4),
        **{f"output[{k}]": np.full(n, 1500.0) for k in range(4)},
    )
    path.write_bytes(w.tobytes())
    return 3 * n


def _time(fn) -> float:
    t0 = time.process_time()
    fn()
    return time.process_time() - t0


def _dfreader_all(path: Path) -> int:
    from pymavlink import DFReader

    r, n = DFReader.DFReader_binary(str(path)), 0
    while r.recv_msg() is not None:
        n += 1
    return n


def _dfreader_imu(path: Path) -> int:
    from pymavlink import DFReader

    r, n = DFReader.DFReader_binary(str(path)), 0
    while r.recv_match(type="IMU") is not None:
        n += 1
    return n


def _pyulog(path: Path) -> None:
    from pyulog import ULog

    ULog(str(path))


def _ours(path: Path) -> None:
    rec = open_recording(path)
    for s in rec.sources:
        rec.imu(s)


def _row(what: str, fn) -> None:
    print(f"  {what:50s} {_time(fn):6.2f} s")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m fdid.bench.decode", description=__doc__)
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument("--imu-hz", type=float, default=400.0)
    p.add_argument("--skip-dfreader-all", action="store_true", help="its full iteration is slow")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        b, u = Path(tmp) / "synth.bin", Path(tmp) / "synth.ulg"
        nb, nu = synth_bin(b, args.minutes, args.imu_hz), synth_ulg(u, args.minutes, args.imu_hz)
        print(f"{args.minutes:g} min at {args.imu_hz:g} Hz IMU, CPU seconds on one core")
        print(f".bin: {b.stat().st_size / 1e6:.1f} MB, {nb} records")
        _row("fdid.recording (every IMU source, RCOU, ATT, ...)", lambda: _ours(b))
        _row("pymavlink DFReader recv_match(type='IMU')", lambda: _dfreader_imu(b))
        if not args.skip_dfreader_all:
            _row("pymavlink DFReader, every message", lambda: _dfreader_all(b))
        print(f".ulg: {u.stat().st_size / 1e6:.1f} MB, {nu} data messages")
        _row("fdid.recording (pyulog, our topics only)", lambda: _ours(u))
        _row("pyulog ULog(file), every topic", lambda: _pyulog(u))
    return 0


if __name__ == "__main__":
    sys.exit(main())
