"""Reading IMU samples from a .tlog (fdid.tlog): a small tlog written here with pymavlink (an 8-byte
big-endian µs stamp before each MAVLink 2 frame), with garbage between frames, a CRC-corrupted
frame and messages that are not IMU."""

import math
import struct
from pathlib import Path

import numpy as np
import pytest

from fdid import mav
from fdid.errors import DataError
from fdid.imu import IMU_MSG_IDS
from fdid.tlog import read_imu, scan_frames

G = 9.80665
SYSID = 17
N = 40
BOOT_USEC = 3_000_000
WALL_USEC = 1_700_000_000_000_000
GARBAGE = b"\x00\x13\x37\xa5"  # no MAVLink start byte in it


def _stamp(i: int) -> bytes:
    """A tlog stamp with no 0xFD/0xFE byte, so a resync over garbage cannot start inside it."""
    t = WALL_USEC + i * 10_000
    while any(b in (0xFD, 0xFE) for b in struct.pack(">Q", t)):
        t += 1
    return struct.pack(">Q", t)


def _highres(i: int):
    t = BOOT_USEC + i * 10_000
    return mav.common().MAVLink_highres_imu_message(
        t, 0.01 * i, -0.02 * i, -9.8, 0.001 * i, 0.0, -0.5, 0.2, 0.0, 0.4, 1000.0, 0.0, 0.0, 20.0, 0
    )


def _raw(i: int):
    t = BOOT_USEC + i * 10_000
    return mav.common().MAVLink_raw_imu_message(t, i, -2 * i, -1000, 3 * i, 0, -500, 200, 0, 400)


def _heartbeat():
    return mav.common().MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3)


def _write(path: Path, msgs, garbage_after=(), corrupt=()) -> Path:
    """One record per message; garbage after the records in ``garbage_after``; a flipped payload
    byte (so a CRC error) in the records in ``corrupt``."""
    sender = mav.common().MAVLink(None, srcSystem=SYSID, srcComponent=1)
    out = bytearray()
    for k, m in enumerate(msgs):
        frame = bytearray(m.pack(sender))
        assert frame[0] == 0xFD
        if k in corrupt:
            frame[10] ^= 0x5A  # first payload byte
        out += _stamp(k) + frame
        if k in garbage_after:
            out += GARBAGE
    path.write_bytes(bytes(out))
    return path


def _mixed():
    """HIGHRES_IMU and RAW_IMU at each step, a HEARTBEAT every tenth step."""
    msgs = []
    for i in range(N):
        if i % 10 == 0:
            msgs.append(_heartbeat())
        msgs += [_highres(i), _raw(i)]
    return msgs


@pytest.fixture
def tlog(tmp_path: Path) -> Path:
    msgs = _mixed()
    return _write(tmp_path / "flight.tlog", msgs, garbage_after=range(0, len(msgs), 7))


def test_scan_finds_every_frame_across_garbage(tlog):
    frames = scan_frames(tlog.read_bytes())
    ids = [f[0] for f in frames]
    assert ids == [m.get_msgId() for m in _mixed()]
    assert ids.count(IMU_MSG_IDS["HIGHRES_IMU"]) == N and ids.count(0) == N // 10


def test_auto_picks_highres_imu(tlog):
    s = read_imu(tlog)
    assert s.source == "HIGHRES_IMU"
    assert s.rejected == 0
    assert s.system_id == SYSID
    i = np.arange(N)
    np.testing.assert_array_equal(s.time_usec, BOOT_USEC + i * 10_000)
    assert s.values.shape == (N, 9)
    np.testing.assert_allclose(s.values[:, 0], 0.01 * i, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(s.values[:, 1], -0.02 * i, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(s.values[:, 2], -9.8, rtol=1e-6)
    np.testing.assert_allclose(s.values[:, 5], -0.5, rtol=1e-6)
    np.testing.assert_allclose(s.values[:, 8], 0.4, rtol=1e-6)


def test_raw_imu_on_request(tlog):
    s = read_imu(tlog, "RAW_IMU")
    assert s.source == "RAW_IMU"
    assert s.rejected == 0 and s.system_id == SYSID
    i = np.arange(N)
    np.testing.assert_array_equal(s.time_usec, BOOT_USEC + i * 10_000)
    np.testing.assert_allclose(s.values[:, 0], i * G / 1000, rtol=1e-12)
    np.testing.assert_allclose(s.values[:, 1], -2 * i * G / 1000, rtol=1e-12)
    np.testing.assert_allclose(s.values[:, 2], -G, rtol=1e-12)
    np.testing.assert_allclose(s.values[:, 3], 3 * i / 1000, rtol=1e-12)
    np.testing.assert_allclose(s.values[:, 5], -0.5, rtol=1e-12)
    np.testing.assert_allclose(s.values[:, 6:], np.tile([0.2, 0.0, 0.4], (N, 1)), rtol=1e-12)


def test_auto_falls_back_to_raw_imu(tmp_path):
    path = _write(tmp_path / "raw.tlog", [_heartbeat(), *(_raw(i) for i in range(5))])
    s = read_imu(path)
    assert s.source == "RAW_IMU" and len(s.time_usec) == 5


def test_a_crc_corrupted_imu_frame_is_rejected(tmp_path):
    msgs = _mixed()
    hi = [k for k, m in enumerate(msgs) if m.get_type() == "HIGHRES_IMU"]
    raw = [k for k, m in enumerate(msgs) if m.get_type() == "RAW_IMU"]
    path = _write(tmp_path / "bad.tlog", msgs, garbage_after=(3,), corrupt=(hi[5], raw[9]))
    s = read_imu(path)
    assert s.source == "HIGHRES_IMU"
    assert s.rejected == 1
    assert len(s.time_usec) == N - 1
    assert BOOT_USEC + 5 * 10_000 not in s.time_usec
    r = read_imu(path, "RAW_IMU")
    assert r.rejected == 1 and len(r.time_usec) == N - 1
    assert BOOT_USEC + 9 * 10_000 not in r.time_usec


def test_an_implausible_imu_sample_is_rejected(tmp_path):
    msgs = [_highres(i) for i in range(6)]
    msgs[2].zacc = math.nan
    msgs[4].xgyro = 100.0
    s = read_imu(_write(tmp_path / "nan.tlog", msgs))
    assert s.rejected == 2
    np.testing.assert_array_equal(s.time_usec, BOOT_USEC + np.array([0, 1, 3, 5]) * 10_000)


def test_a_truncated_last_frame_is_ignored(tmp_path):
    path = _write(tmp_path / "cut.tlog", [_highres(i) for i in range(5)])
    path.write_bytes(path.read_bytes()[:-7])
    s = read_imu(path)
    assert len(s.time_usec) == 4 and s.rejected == 0


def test_a_file_without_imu_is_a_data_error(tmp_path):
    path = _write(tmp_path / "hb.tlog", [_heartbeat() for _ in range(5)])
    with pytest.raises(DataError, match="no IMU"):
        read_imu(path)
    with pytest.raises(DataError):
        read_imu(path, "HIGHRES_IMU")
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    with pytest.raises(DataError):
        read_imu(empty)


def test_a_requested_source_that_is_absent_or_unknown_is_a_data_error(tlog):
    with pytest.raises(DataError):
        read_imu(tlog, "SCALED_IMU2")
    with pytest.raises(DataError, match="unknown IMU source"):
        read_imu(tlog, "ATTITUDE")


def test_a_missing_file_is_a_data_error(tmp_path):
    with pytest.raises(DataError, match="cannot read"):
        read_imu(tmp_path / "nope.tlog")
    with pytest.raises(DataError):
        read_imu(tmp_path)  # a folder
