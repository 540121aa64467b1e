"""Bad input over real loopback UDP against the running service: random bytes, CRC-bad and
truncated frames, MAVLink 1, NaN/inf/out-of-range IMU values, IMU from another system and a flood
of other messages. Nothing crashes, nothing alerts, and every intact IMU sample arrives."""

from __future__ import annotations

import math
import random
import socket
import threading
import time
from pathlib import Path

from fdid.daemon.alertlog import AlertLog
from fdid.daemon.config import DaemonConfig
from fdid.daemon.link import Link
from fdid.daemon.service import RunFlags, Service
from fdid.daemon.testing import FakePipeline, VehiclePacker


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_bad_input_is_counted_never_fed_never_fatal(tmp_path: Path):
    port = free_udp_port()
    cfg = DaemonConfig(connect=f"udpin:127.0.0.1:{port}", imu_source="HIGHRES_IMU")
    pipe = FakePipeline()
    link = Link(cfg.connect, rcvbuf_bytes=cfg.udp_rcvbuf_bytes)
    svc = Service(cfg, pipe, link, alert_log=AlertLog(tmp_path / "alerts.jsonl"))
    flags = RunFlags()
    thread = threading.Thread(target=svc.run, args=(flags,), daemon=True)
    thread.start()

    rng = random.Random(4)
    v, other, old = VehiclePacker(1, 1), VehiclePacker(2, 1), VehiclePacker(3, 1)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    dest = ("127.0.0.1", port)
    sent_times: list[int] = []
    n_rejected = n_flood = 0
    try:
        deadline = time.monotonic() + 5
        while not link.is_open:  # the service binds the port
            assert time.monotonic() < deadline
            time.sleep(0.01)
        sock.sendto(v.heartbeat() + v.landed(), dest)
        time.sleep(0.05)
        t0 = time.monotonic()
        for k in range(400):  # 2 s at 200 Hz
            t_usec = 10_000_000 + k * 5000
            if k % 40 == 0:
                sock.sendto(v.heartbeat(), dest)
                sock.sendto(v.landed(), dest)
            good = v.highres_imu(t_usec)
            sock.sendto(good, dest)
            sent_times.append(t_usec)
            step = k % 8
            if step == 0:  # random bytes, with many would-be frame starts
                junk = bytes(rng.choice((0xFD, 0xFE, rng.randrange(256))) for _ in range(300))
                sock.sendto(junk, dest)
            elif step == 1:  # CRC-bad and truncated copies of a real IMU frame
                bad = bytearray(v.highres_imu(t_usec + 1))
                bad[20] ^= 0xFF
                sock.sendto(bytes(bad), dest)
                sock.sendto(v.highres_imu(t_usec + 2)[:30], dest)
            elif step == 2:  # MAVLink 1 from another autopilot and from ours
                sock.sendto(old.heartbeat(mavlink1=True), dest)
                sock.sendto(v.attitude(k, mavlink1=True), dest)
            elif step == 3:  # NaN, infinity, out of range: rejected, counted
                for value in (math.nan, math.inf, 1e6):
                    sock.sendto(v.highres_imu(t_usec + 3, accel=(value, 0.0, -9.8)), dest)
                    n_rejected += 1
            elif step == 4:  # IMU from another system
                sock.sendto(other.heartbeat() + other.highres_imu(t_usec), dest)
            elif step == 5:  # junk glued in front of an intact frame in one datagram
                sock.sendto(b"\xfd\xff\x00\x01" + v.attitude(k), dest)
            for j in range(50):  # the flood: 10,000 other messages a second
                sock.sendto(v.attitude(k * 50 + j), dest)
                n_flood += 1
            pause = t0 + (k + 1) * 0.005 - time.monotonic()
            if pause > 0:
                time.sleep(pause)
        time.sleep(0.5)
    finally:
        flags.stop = True
        thread.join(5)
        sock.close()
    assert not thread.is_alive()
    got = [s.time_usec for s in pipe.samples]
    assert got == sent_times  # every intact IMU sample, in order, nothing else
    for s in pipe.samples:
        assert s.system_id == 1 and all(math.isfinite(x) for x in s.values())
    assert svc.events == [] and svc.counts["events"] == 0
    assert (tmp_path / "alerts.jsonl").read_text() == ""
    bad = svc.bad_counts()
    assert bad["imu_rejected"] == n_rejected
    assert bad["bad_crc"] + bad["truncated"] + bad["bad_header"] + bad["unknown_id"] > 0
    assert bad["junk_bytes"] > 10_000
    assert bad["imu_other_system"] >= 50 and bad["mavlink1"] >= 100
    # the flood was read, not dropped by the kernel (counted unchecked once HIGHRES_IMU is chosen)
    assert svc.counts["other"] + svc.scanner.stats.unchecked >= n_flood
    assert svc.tracker.vehicle.system_id == 1
