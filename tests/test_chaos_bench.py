"""The chaos bench (issue 18): each relay disturbance does what it says, on real frames and a real
UDP relay; the kill -9 harness on the real alert-log writer; two short rows end to end (a real
``fdid run``, the simulated vehicle, the shipped models)."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import pytest

from fdid import dialect
from fdid.bench import chaos_disturb as cd
from fdid.bench.chaos_frames import Frame, sign
from fdid.bench.chaos_relay import Relay
from fdid.daemon.signing import SignatureCheck as Signer
from fdid.daemon.testing import VehiclePacker, sign_frame

IMU_HZ = 200.0


class Collect:
    """A stand-in Injector that keeps what a disturbance injects."""

    def __init__(self) -> None:
        self.injected: list[bytes] = []
        self.new_port: list[bytes] = []

    def inject(self, data: bytes) -> None:
        self.injected.append(data)

    def from_new_port(self, data: bytes) -> None:
        self.new_port.append(data)


def decode(data: bytes):
    msgs = [m for m in dialect.new_mavlink().parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]
    assert len(msgs) == 1, f"not one valid frame: {msgs}"
    return msgs[0]


def imu(packer: VehiclePacker, t_usec: int) -> tuple[bytes, Frame]:
    data = packer.highres_imu(t_usec)
    f = Frame.parse(data)
    assert f is not None
    return data, f


def test_frame_round_trip_and_edits():
    p = VehiclePacker()
    data, f = imu(p, 30_000_000)
    assert f.pack() == data
    assert f.time_usec == 30_000_000 and f.sysid == 1 and f.compid == 1
    m = decode(f.with_time_usec(1234).with_seq(200).with_gyro_rads((6.0, -6.0, 6.0)).pack())
    assert m.time_usec == 1234 and m.get_seq() == 200
    assert (m.xgyro, m.ygyro, m.zgyro) == (6.0, -6.0, 6.0)
    scaled = Frame.parse(p.attitude(5000))
    assert scaled is not None and scaled.time_usec == 5_000_000  # time_boot_ms in µs
    assert decode(scaled.with_time_usec(7_000_000).pack()).time_boot_ms == 7000
    assert Frame.parse(b"\x00garbage") is None


def test_sign_is_what_the_daemon_checks():
    key = bytes(range(32))
    data = VehiclePacker().highres_imu(1_000_000)
    stamp = 10**11
    assert sign(data, key, stamp) == sign_frame(data, key, stamp)
    signer = Signer(key, True, stamp)
    assert signer.check(sign(data, key, stamp + 1), False) is None
    assert signer.check(data, False) is not None  # unsigned: refused when required


def test_link_loss_drops_both_ways_in_its_window():
    p, out = VehiclePacker(), Collect()
    d = cd.LinkLoss(2.0, 5.0)
    data, f = imu(p, 1)
    assert d.vehicle(data, f, 1.9, out) == [data] and d.back(1.9)
    assert d.vehicle(data, f, 2.0, out) == [] and not d.back(4.99)
    assert d.vehicle(data, f, 5.0, out) == [data] and d.back(5.0)
    assert d.dropped == 1


def test_restamp_reboot_and_steps():
    p, out = VehiclePacker(), Collect()
    reboot = cd.Restamp(4.0, restart_seq=True, reboot_to_usec=3_000_000)
    data, f = imu(p, 40_000_000)
    assert reboot.vehicle(data, f, 3.9, out) == [data]
    first = [decode(reboot.vehicle(*imu(p, t), 4.0 + i * 0.005, out)[0])
             for i, t in enumerate((40_005_000, 40_010_000))]  # fmt: skip
    assert [m.time_usec for m in first] == [3_000_000, 3_005_000]
    assert [m.get_seq() for m in first] == [0, 1]
    assert reboot.to_vehicle_usec(3_100_000) == 40_105_000
    assert reboot.to_vehicle_usec(40_000_000) == 40_000_000 + reboot.shift_usec  # after the switch
    back = cd.Restamp(4.0, 500_000)
    data, f = imu(p, 40_000_000)
    m = decode(back.vehicle(data, f, 4.0, out)[0])
    assert m.time_usec == 39_500_000 and m.get_seq() == f.seq  # a clock step keeps the sequence
    assert back.to_vehicle_usec(39_600_000) == 40_100_000
    fwd = cd.Restamp(4.0, -2_000_000)
    assert decode(fwd.vehicle(data, f, 4.1, out)[0]).time_usec == 42_000_000


def test_stray_frames_about_11_a_second_near_zero():
    p, out = VehiclePacker(), Collect()
    d = cd.StrayFrames(IMU_HZ, from_s=0.0)
    for k in range(200):  # one second
        data, f = imu(p, 20_000_000 + 5000 * k)
        assert d.vehicle(data, f, k / IMU_HZ, out) == [data]
    assert 10 <= len(out.injected) <= 12
    strays = [decode(x) for x in out.injected]
    assert all(m.time_usec < 100_000 for m in strays)
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in strays} == {(1, 1)}


def test_duplicate_reorder_flood_random_impostor():
    p, out = VehiclePacker(), Collect()
    data, f = imu(p, 10_000_000)
    assert cd.Duplicate().vehicle(data, f, 1.0, out) == [data, data]
    r = cd.Reorder(p=1.0)
    a, fa = imu(p, 10_005_000)
    b, fb = imu(p, 10_010_000)
    assert r.vehicle(a, fa, 1.0, out) == []
    assert r.vehicle(b, fb, 1.0, out) == [b, a]  # the held sample after the next
    flood = cd.Flood(IMU_HZ, from_s=0.0)
    flood.vehicle(data, f, 1.0, out)
    assert len(out.injected) == 50  # 10,000/s at 200 samples/s
    assert decode(out.injected[0]).get_srcSystem() == 2
    out.injected.clear()
    rnd = cd.RandomPorts(IMU_HZ, from_s=0.0)
    rnd.vehicle(data, f, 1.0, out)
    assert len(out.new_port) == 5
    imp = cd.Impostor(from_s=0.0)
    assert imp.vehicle(data, f, 1.0, out) == [data]
    fake = decode(out.injected[0])
    assert fake.time_usec == 10_002_500 and fake.xgyro == 6.0
    assert (fake.get_srcSystem(), fake.get_srcComponent()) == (1, 1)
    assert fake.get_seq() != f.seq


def test_cycle_takes_turns():
    out, p = Collect(), VehiclePacker()
    c = cd.Cycle([cd.LinkLoss(0, 1e9), cd.Duplicate()], on_s=1.0, off_s=1.0)
    data, f = imu(p, 1)
    assert c.vehicle(data, f, 0.5, out) == [] and not c.back(0.5)
    assert c.vehicle(data, f, 1.5, out) == [data]
    assert c.vehicle(data, f, 2.5, out) == [data, data]


def _sock() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(2.0)
    return s


def test_relay_over_real_sockets_signs_and_sends_from_new_ports():
    daemon, vehicle = _sock(), _sock()
    key = bytes(range(32))
    relay = Relay(daemon.getsockname()[1], cd.RandomPorts(IMU_HZ, from_s=0.0), sign_key=key)
    try:
        p = VehiclePacker()
        for k in range(3):
            vehicle.sendto(p.highres_imu(20_000_000 + 5000 * k), ("127.0.0.1", relay.port))
        got: list[tuple[bytes, int]] = []
        deadline = time.monotonic() + 3.0
        while len(got) < 18 and time.monotonic() < deadline:
            data, addr = daemon.recvfrom(4096)
            got.append((data, addr[1]))
        signer = Signer(key, True, 0)
        signed = [d for d, _ in got if d[0] == 0xFD and d[2] & 0x01]
        assert len(signed) == 3 and all(signer.check(d, False) is None for d in signed)
        assert len({port for d, port in got if d not in signed}) == 15  # each from a new port
        # the daemon's reply goes back to the vehicle
        back_port = next(port for d, port in got if d in signed)
        daemon.sendto(b"reply", ("127.0.0.1", back_port))
        assert vehicle.recvfrom(4096)[0] == b"reply"
        assert relay.counts["in"] == 3 and len(relay.imu_sent) == 3
    finally:
        relay.close()
        daemon.close()
        vehicle.close()


def test_kill_harness_every_complete_line_valid(tmp_path: Path):
    from fdid.bench.chaos import kill_row

    r = kill_row(tmp_path, 40)
    assert r["ok"], r
    assert r["kills"] == 40 and r["bad_lines"] == 0 and r["valid"] > 40


def _models() -> Path:
    from firmware_sim.demo import check_models, default_models

    models = default_models()
    if check_models(models):
        pytest.skip(f"no model bundle: {check_models(models)}")
    return models.resolve()


def test_two_rows_end_to_end(tmp_path: Path):
    """The reference flight and an impostor with signing required: alive, the fault named right,
    no false alarm, nothing said, not held back."""
    from fdid.bench import chaos_rows as cr

    models = _models()
    rows = {r.name: r for r in cr.rows()}
    ref = cr.run_row(rows["undisturbed"], models, tmp_path / "ref", None)
    if not ref.detected:  # once more: seen once in a full suite with a 1000 Hz soak running beside
        ref = cr.run_row(rows["undisturbed"], models, tmp_path / "ref2", None)
    assert ref.alive and ref.detected and ref.right and ref.false_alarms == 0, ref
    assert not ref.said and ref.delay_ms is not None
    signed = cr.run_row(rows["impostor, signing required"], models, tmp_path / "imp", ref.delay_ms)
    assert signed.relay["injected"] > 500  # the impostor did send
    # the bench judges the delay to 20 ms; here, on a CI machine that may be busy, only that
    # the impostor did not hold the alert back (the wire part of the delay moves with load)
    misses = [m for m in cr.verdict(signed, ref.delay_ms) if not m.startswith("late")]
    assert misses == [], signed
    assert signed.delay_ms is not None and signed.delay_ms < ref.delay_ms + 150.0, signed


def test_soak_that_streams_nothing_is_an_error(tmp_path: Path):
    """A soak whose vehicle cannot fly (here: longer than the simulator flies) is a ChainError
    saying why, never a report of a daemon that was alive with nothing to read."""
    from fdid.bench import chaos
    from fdid.bench.loopback import ChainError
    from firmware_sim.flight import MAX_DURATION_S

    with pytest.raises(ChainError, match=r"vehicle exited.*duration"):
        chaos.soak(_models(), tmp_path, MAX_DURATION_S + 10.0)
