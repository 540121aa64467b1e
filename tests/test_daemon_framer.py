"""The frame scanner: every intact frame found, bad ones counted; the short path for a datagram
that is one frame, and frames of unused ids counted without a CRC check only where nothing could
hide inside them."""

from __future__ import annotations

import random

from fdid.daemon.framer import FrameScanner
from fdid.daemon.testing import VehiclePacker

HIGHRES, ATTITUDE, HEARTBEAT = 105, 30, 0


def test_whole_datagram_frames_are_checked_and_returned():
    v = VehiclePacker(3, 1)
    sc = FrameScanner()
    imu = v.highres_imu(1000)
    (f,) = sc.feed(imu, datagram=True)
    assert (f.msg_id, f.system_id, f.component_id, f.mavlink1) == (HIGHRES, 3, 1, False)
    assert f.data == imu
    (f,) = sc.feed(v.attitude(5, mavlink1=True), datagram=True)
    assert f.msg_id == ATTITUDE and f.mavlink1 and f.system_id == 3
    bad = bytearray(v.highres_imu(2000))
    bad[20] ^= 0xFF
    assert sc.feed(bytes(bad), datagram=True) == []
    assert sc.stats.bad_crc == 1 and sc.stats.frames == 2 and sc.stats.mavlink1 == 1


def test_the_short_path_finds_what_the_byte_scanner_finds():
    rng = random.Random(1)
    v = VehiclePacker(1, 1)
    for k in range(300):
        frames = [v.highres_imu(k), v.attitude(k), v.heartbeat(), v.raw_imu(k, mavlink1=k % 2 == 0)]
        data = bytearray(rng.choice(frames))
        if k % 3 == 0:
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        if k % 5 == 0:
            data = data[: rng.randrange(1, len(data))]
        fast, slow = FrameScanner(), FrameScanner()
        got = fast.feed(bytes(data), datagram=True)
        slow._whole = lambda d: None  # type: ignore[method-assign]
        want = slow.feed(bytes(data), datagram=True)
        assert got == want and fast.stats == slow.stats


def test_unused_ids_are_counted_unchecked_once_the_used_ones_are_known():
    v = VehiclePacker(1, 1)
    sc = FrameScanner()
    sc.used_ids = frozenset((HEARTBEAT, HIGHRES))
    n_unchecked = 0
    for k in range(200):
        att = v.attitude(k)
        got = sc.feed(att, datagram=True)
        if b"\xfd" in att[1:] or b"\xfe" in att[1:]:  # something could hide inside: checked
            assert [f.msg_id for f in got] == [ATTITUDE]
        else:
            assert got == []
            n_unchecked += 1
        assert [f.msg_id for f in sc.feed(v.highres_imu(k), datagram=True)] == [HIGHRES]
    assert sc.stats.unchecked == n_unchecked > 100
    assert sc.stats.frames == 400 - n_unchecked


def test_an_intact_imu_frame_inside_a_corrupt_unused_frame_is_found():
    v = VehiclePacker(1, 1)
    sc = FrameScanner()
    sc.used_ids = frozenset((HEARTBEAT, HIGHRES))
    imu = v.highres_imu(42)
    att = bytearray(v.attitude(7))
    # the attitude frame's length byte corrupted so that it seems to span the IMU frame behind it
    att[1] = len(att) - 12 + len(imu)
    got = sc.feed(bytes(att) + imu, datagram=True)
    assert [(f.msg_id, f.data) for f in got] == [(HIGHRES, imu)]
    assert sc.stats.bad_crc >= 1 and sc.stats.unchecked == 0
