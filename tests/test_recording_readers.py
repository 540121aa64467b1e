"""fdid.recording's readers: the real logs in ../shared/data/real (ArduPilot .bin, PX4 .ulg,
tlogs), and small logs written here (units from FMT/UNIT/MULT/FMTU, instances, time order,
armed and landed spans, truncation, bad files), and the same flight as .tlog, .bin and .ulg."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from pymavlink import DFReader

from fdid.errors import DataError
from fdid.recording import open_recording
from fdid.recording.dataflash import read_dataflash
from fdid.recording.rates import too_slow
from fdid.recording.writers import (
    DataflashWriter,
    define_ardupilot,
    recording_to_bin,
    recording_to_ulg,
)

REPO = Path(__file__).resolve().parent.parent
GOLDEN = sorted((REPO / "tests" / "data" / "golden").glob("*.tlog"))
BINS = (
    "arducopter-4.1.3-quadx-hover-good-prop.bin",
    "arducopter-4.1.3-quadx-hover-20mm-cut-prop.bin",
    "arducopter-sitl-quadx-motor1-loss.bin",
)


# --- real logs -------------------------------------------------------------------------------
@pytest.mark.parametrize("name", BINS)
def test_real_bin_matches_dfreader(shared_real_dir: Path, name: str) -> None:
    path = shared_real_dir / "ardupilot-bin" / name
    rec = open_recording(path)
    ref = DFReader.DFReader_binary(str(path))
    imu = {}
    while (m := ref.recv_match(type=["IMU"])) is not None:
        imu.setdefault(m.I, []).append((m.TimeUS, m.AccX, m.AccY, m.AccZ, m.GyrX, m.GyrY, m.GyrZ))
    assert set(rec.sources) == {f"IMU[{i}]" for i in imu}
    for i, rows in imu.items():
        s = rec.imu(f"IMU[{i}]")
        want = np.asarray(rows)
        assert np.array_equal(s.time_usec, want[:, 0].astype(np.int64))
        assert np.allclose(s.values[:, :6], want[:, 1:], rtol=0, atol=1e-6)
        assert np.all(np.diff(s.time_usec) >= 0)
    assert 20 < rec.rate_hz() < 30  # ArduPilot's default 25 Hz dataflash IMU
    assert rec.motors.source == "RCOU" and rec.motors.unit == "pwm_us"
    assert 900 <= np.median(rec.motors.values[:, 0]) <= 2100
    assert rec.attitude is not None and np.all(np.abs(rec.attitude.rpy_rad[:, :2]) < math.pi)
    assert rec.armed and rec.airborne and rec.modes and rec.truncated  # each is cut at its end
    msg = too_slow(rec, 90.0)
    assert msg is not None and "LOG_BITMASK" in msg and "Fast IMU" in msg


def test_real_bin_spans_and_messages(shared_real_dir: Path) -> None:
    good = open_recording(shared_real_dir / "ardupilot-bin" / BINS[0])
    (a0, a1), (f0, f1) = good.armed[0], good.airborne[0]
    assert a0 < f0 < f1 < a1  # armed, took off (EV 28), landed (EV 18), disarmed (ARM 0)
    sitl = open_recording(shared_real_dir / "ardupilot-bin" / BINS[2])
    assert sitl.armed[0][1] is None and sitl.airborne[0][1] is None  # crashed armed, in the air
    assert any("Potential Thrust Loss (1)" in t for _, t in sitl.messages)


def test_real_ulogs(shared_real_dir: Path) -> None:
    damaged = open_recording(shared_real_dir / "px4-ulg" / "px4-fmuv3-damaged-prop-13.ulg")
    assert damaged.preferred == "sensor_combined" and 215 < damaged.rate_hz() < 230
    assert damaged.armed is None and damaged.motors is None  # the log has neither
    s = damaged.imu()
    assert np.all(np.diff(s.time_usec) > 0) and abs(np.median(s.values[:, 2]) + 9.8) < 1.0
    assert too_slow(damaged, 90.0) is None
    sample = open_recording(shared_real_dir / "px4-sample.ulg")
    assert sample.armed == [] and sample.motors.source == "actuator_outputs"
    assert np.any(sample.imu().values[:, 6:9] != 0)  # old PX4: magnetometer in sensor_combined
    assert sample.attitude is not None and len(sample.attitude.time_usec) > 1000


def test_real_tlogs_are_read_as_fdid_tlog_reads_them(shared_real_dir: Path) -> None:
    from fdid.tlog import read_imu

    for path in sorted(shared_real_dir.glob("*.tlog")):
        rec = open_recording(path)
        want = read_imu(path)
        got = rec.imu()
        assert got.source == want.source == "RAW_IMU"
        assert np.array_equal(got.values, want.values)
        assert rec.autopilot == "ArduPilot" and rec.armed


# --- the same flight as .tlog, .bin and .ulg -------------------------------------------------
# the SITL cut starts in the air: written as a log, its airborne span starts 3.5 s later than
# the tlog's (at the first landed-state change the reader sees, not at the first sample)
_CUT_IN_AIR = pytest.mark.xfail(reason="a recording cut in the air: the written span starts late")
CONVERTED = [pytest.param(p, marks=_CUT_IN_AIR) if p.stem.startswith("sitl") else p for p in GOLDEN]


@pytest.mark.parametrize("tlog", CONVERTED, ids=[p.stem for p in GOLDEN])
@pytest.mark.parametrize("writer", [recording_to_bin, recording_to_ulg])
def test_same_flight_same_samples_and_gate(tlog: Path, writer, tmp_path: Path) -> None:
    rec = open_recording(tlog)
    out = tmp_path / ("flight.bin" if writer is recording_to_bin else "flight.ulg")
    out.write_bytes(writer(rec))
    other = open_recording(out)
    a, b = rec.imu(), other.imu()
    assert np.array_equal(a.time_usec, b.time_usec)
    assert np.array_equal(a.values[:, :6], b.values[:, :6])  # float32 on both sides
    # the magnetometer too, where it is plausible (ArduCopter SITL's is not: zeros in the log
    # read back, which no longer rejects the samples)
    plausible = np.all(np.abs(a.values[:, 6:]) <= 8.0, axis=1)
    assert np.array_equal(a.values[plausible, 6:], b.values[plausible, 6:])
    assert not np.any(b.values[~plausible, 6:])
    assert other.gate_spans() == rec.gate_spans()


def test_bin_replayed_stream_carries_the_same_samples(tmp_path: Path) -> None:
    from fdid.recording.mavlink_stream import to_tlog_bytes
    from fdid.tlog import imu_of_frames, scan_frames

    rec = open_recording(GOLDEN[0])
    (tmp_path / "f.bin").write_bytes(recording_to_bin(rec))
    data = to_tlog_bytes(open_recording(tmp_path / "f.bin"))
    frames = scan_frames(data)
    s = imu_of_frames(data, frames, "HIGHRES_IMU")
    assert s.rejected == 0 and np.array_equal(s.values, rec.imu().values)


# --- small logs written here -----------------------------------------------------------------
def _log(tmp_path: Path, gyro_unit: str = "E", n: int = 400, extra=None) -> Path:
    w = DataflashWriter()
    w.define(
        162,
        "IMU",
        "QBffffff",
        "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ",
        f"s#{gyro_unit * 3}ooo",
        "F-000000",
    )
    w.define(117, "MAG", "QBhhh", "TimeUS,I,MagX,MagY,MagZ", "s#GGG", "F-CCC")
    w.define(100, "ATT", "Qccc", "TimeUS,Roll,Pitch,Yaw", "sddd", "FBBB")
    w.define(198, "EV", "QB", "TimeUS,Id", "s-", "F-")
    w.define(203, "ARM", "QBIBB", "TimeUS,ArmState,ArmChecks,Forced,Method", "s----", "F----")
    t = 1_000_000 + np.arange(n) * 2500  # 400 Hz
    for inst, rate_div in ((0, 1), (1, 4)):  # instance 1 at 100 Hz
        tt = t[::rate_div]
        w.add(
            "IMU",
            TimeUS=tt,
            I=np.full(len(tt), inst),
            GyrX=np.full(len(tt), 10.0),
            GyrY=np.zeros(len(tt)),
            GyrZ=np.zeros(len(tt)),
            AccX=np.full(len(tt), 1.5),
            AccY=np.zeros(len(tt)),
            AccZ=np.full(len(tt), -9.8),
        )
    w.add(
        "MAG",
        TimeUS=t[::20],
        I=np.zeros(len(t[::20])),
        MagX=np.full(len(t[::20]), 250),
        MagY=np.zeros(len(t[::20])),
        MagZ=np.full(len(t[::20]), -400),
    )
    w.add("ATT", TimeUS=t[:2], Roll=np.array([4500, 4500]), Pitch=np.zeros(2), Yaw=np.zeros(2))
    w.add("ARM", TimeUS=np.array([t[0], t[300]]), ArmState=np.array([1, 0]))
    w.add("EV", TimeUS=np.array([t[100], t[200]]), Id=np.array([28, 18]))
    if extra:
        extra(w)
    path = tmp_path / "small.bin"
    path.write_bytes(w.tobytes())
    return path


def test_units_from_the_log(tmp_path: Path) -> None:
    rad = open_recording(_log(tmp_path, "E"))
    deg = open_recording(_log(tmp_path, "k"))  # FMTU says deg/s: converted to rad/s
    assert rad.imu().values[0, 3] == pytest.approx(10.0)
    assert deg.imu().values[0, 3] == pytest.approx(math.radians(10.0))
    s = rad.imu("IMU[0]")
    assert s.values[0, 6] == pytest.approx(0.25) and s.values[0, 8] == pytest.approx(-0.4)  # mG
    assert rad.attitude.rpy_rad[0, 0] == pytest.approx(math.radians(45.0))  # c: deg × 100


def test_instances_rates_and_spans(tmp_path: Path) -> None:
    rec = open_recording(_log(tmp_path))
    assert rec.sources.keys() == {"IMU[0]", "IMU[1]"} and rec.preferred == "IMU[0]"
    assert rec.sources["IMU[0]"] == pytest.approx(400.0) and rec.sources["IMU[1]"] == pytest.approx(
        100.0
    )
    t = 1_000_000 + np.arange(400) * 2500
    assert rec.armed == [(int(t[0]), int(t[300]))]
    assert rec.airborne == [(int(t[100]), int(t[200]))]
    assert rec.gate_spans() == [(int(t[100]), int(t[199]))]
    assert too_slow(rec, 90.0) is None and too_slow(rec, 90.0, "IMU[1]") is None
    assert "LOG_BITMASK" in too_slow(rec, 200.0, "IMU[1]")


def test_acc_gyr_paired_and_best_rate(tmp_path: Path) -> None:
    def fast(w: DataflashWriter) -> None:
        w.define(160, "ACC", "QBQfff", "TimeUS,I,SampleUS,AccX,AccY,AccZ", "s#sooo", "F-F000")
        w.define(161, "GYR", "QBQfff", "TimeUS,I,SampleUS,GyrX,GyrY,GyrZ", "s#sEEE", "F-F000")
        ts = 1_000_000 + np.arange(1000) * 1000  # 1 kHz
        z = np.zeros(len(ts))
        w.add("ACC", TimeUS=ts, I=z, SampleUS=ts, AccX=z + 2.0, AccY=z, AccZ=z - 9.8)
        w.add("GYR", TimeUS=ts, I=z, SampleUS=ts, GyrX=z + 0.5, GyrY=z, GyrZ=z)

    rec = open_recording(_log(tmp_path, extra=fast))
    assert rec.preferred == "ACC/GYR[0]" and rec.rate_hz() == pytest.approx(1000.0)
    s = rec.imu()
    assert np.allclose(s.values[:, 0], 2.0) and np.allclose(s.values[:, 3], 0.5)


def test_truncated_log_is_read_up_to_the_cut(tmp_path: Path) -> None:
    path = _log(tmp_path)
    whole = open_recording(path)
    cut = tmp_path / "cut.bin"
    cut.write_bytes(path.read_bytes()[:-20])
    rec = open_recording(cut)
    assert rec.truncated and not whole.truncated
    assert 0 < len(whole.imu().time_usec) - len(rec.imu().time_usec) <= 1


def test_junk_inside_a_log_is_skipped(tmp_path: Path) -> None:
    data = _log(tmp_path).read_bytes()
    k = len(data) // 2
    junk = b"\xa3\x95\xa2" + bytes(range(40))  # a stray IMU header, then garbage
    df = read_dataflash(_write(tmp_path / "junk.bin", data[:k] + junk + data[k:]))
    ref = read_dataflash(tmp_path / "small.bin")
    assert 0 <= ref.count("IMU") - df.count("IMU") <= 1 and df.junk_bytes >= len(junk) - 3


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


@pytest.mark.parametrize(
    ("name", "data"),
    [
        ("random.bin", bytes(range(256)) * 10),
        ("empty.ulg", b""),
        ("random.ulg", b"ULog\x01\x12\x35\x01" + b"\xff" * 30),
        ("notes.txt", b"hello"),
        ("nothing.tlog", b"\x00" * 100),
    ],
)
def test_bad_files_are_one_data_error(tmp_path: Path, name: str, data: bytes) -> None:
    with pytest.raises(DataError) as e:
        open_recording(_write(tmp_path / name, data)).imu()
    assert "\n" not in str(e.value)


def test_a_foreign_file_with_a_log_suffix(tmp_path: Path, shared_real_dir: Path) -> None:
    ulg_as_bin = _write(tmp_path / "x.bin", (shared_real_dir / "px4-sample.ulg").read_bytes())
    assert open_recording(ulg_as_bin).kind == "ulg"  # the file says what it is
    with pytest.raises(DataError, match="dataflash"):
        open_recording(_write(tmp_path / "y.bin", b"\xa3\x95\x80" + bytes(200)))


def test_ardupilot_units_when_fmtu_is_missing(tmp_path: Path) -> None:
    w = define_ardupilot(DataflashWriter())
    t = np.arange(10) * 10_000
    z = np.zeros(10)
    w.add("IMU", TimeUS=t, I=z, GyrX=z + 1, GyrY=z, GyrZ=z, AccX=z, AccY=z, AccZ=z - 9.8)
    data = w.tobytes()
    # drop the FMTU records: the reader falls back to ArduPilot's own units, and says so
    fmtu = bytes([0xA3, 0x95, 0x83])
    parts = data.split(fmtu)
    stripped = parts[0] + b"".join(p[8 + 1 + 16 + 16 :] for p in parts[1:])
    rec = open_recording(_write(tmp_path / "old.bin", stripped))
    assert rec.imu().values[0, 3] == pytest.approx(1.0)
    assert any("FMTU" in n for n in rec.notes)
