"""MAVLink 2 signing (fdid.daemon.signing): the key file, a signed vehicle and an unsigned
impostor, replayed and forged frames, and the daemon's own frames signed."""

from __future__ import annotations

import io
import json
import struct
from pathlib import Path

import pytest

from fdid import dialect
from fdid.daemon import config, signing
from fdid.daemon.cli_replay import Replay
from fdid.daemon.cli_run import load_pipeline
from fdid.daemon.config import DaemonConfig
from fdid.daemon.link import FakeTransport, Link
from fdid.daemon.service import Service
from fdid.daemon.testing import FakePipeline, VehiclePacker, sign_frame
from fdid.errors import ConfigError
from fdid.tlog import scan_frames

REPO = Path(__file__).resolve().parent.parent
GOLDEN = REPO / "tests" / "data" / "golden" / "prop_loss_m13.tlog"
KEY = bytes(range(1, 33))
WALL0 = 1_800_000_000.0


def key_file(tmp_path: Path, data: bytes = KEY.hex().encode() + b"\n", mode: int = 0o600):
    p = tmp_path / "signing.key"
    p.write_bytes(data)
    p.chmod(mode)
    return p


def test_key_file_forms_and_refusals(tmp_path: Path):
    assert signing.load_key(key_file(tmp_path)) == KEY
    assert signing.load_key(key_file(tmp_path, KEY)) == KEY  # 32 raw bytes
    with pytest.raises(ConfigError, match="chmod 600"):
        signing.load_key(key_file(tmp_path, mode=0o644))
    with pytest.raises(ConfigError, match="32 bytes or 64 hex digits"):
        signing.load_key(key_file(tmp_path, b"abcd\n"))
    with pytest.raises(ConfigError, match="cannot read"):
        signing.load_key(tmp_path / "none")
    made = signing.write_key(tmp_path / "new.key")
    assert signing.load_key(tmp_path / "new.key") == made and len(made) == 32
    with pytest.raises(ConfigError, match=r"needs signing\.key_file"):
        config.from_mapping({"signing": {"require": True}}).validate()
    cfg = config.from_mapping({"signing": {"key_file": "k", "require": True, "link_id": 7}})
    assert (cfg.signing_key_file, cfg.signing_require, cfg.signing_link_id) == ("k", True, 7)


def make(tmp_path: Path, require: bool):
    t = FakeTransport("fake")
    link = Link("fake", opener=lambda url: t)
    link.poll(0.0)
    cfg = DaemonConfig(
        connect="fake", signing_key_file=str(key_file(tmp_path)), signing_require=require
    )
    svc = Service(cfg, FakePipeline(), link, wall_clock=lambda: WALL0)
    return svc, t


def stream(svc, packers, seconds=2.0, hz=200.0):
    for k in range(round(seconds * hz)):
        now = k / hz
        for p in packers:
            if k % 40 == 0:
                svc.handle_bytes(p.heartbeat(), now)
                svc.handle_bytes(p.landed(True), now)
            svc.handle_bytes(p.highres_imu(1_000_000 + k * 5000, accel=p.accel), now)
        svc.tick(now)


def packer(key: bytes | None, accel=(0.0, 0.0, -9.81), stamp_s: float = WALL0):
    p = VehiclePacker(1, 1, key, signing.timestamp_now(stamp_s))
    p.accel = accel
    return p


def test_with_signing_required_an_unsigned_impostor_has_no_effect(tmp_path: Path):
    svc, t = make(tmp_path, require=True)
    vehicle, impostor = packer(KEY), packer(None, accel=(30.0, -20.0, 0.0))
    stream(svc, [vehicle, impostor])
    samples = svc.pipeline.samples
    assert samples and all(s.accel_mss[2] == pytest.approx(-9.81) for s in samples)
    assert svc.counts[signing.UNSIGNED] >= 400 and svc.counts["frames_other_sender"] == 0
    assert not [e for e in svc.events if e.detail.get("status") == "conflict"]
    # what the daemon sends is signed with the key, and a pymavlink peer with it accepts it
    gcs = dialect.new_mavlink()
    gcs.signing.secret_key = KEY
    got = [m for buf in t.sent for m in (gcs.parse_buffer(buf) or [])]
    assert got and all(m.get_type() != "BAD_DATA" for m in got)
    assert gcs.signing.goodsig_count == len(got) and gcs.signing.badsig_count == 0


def test_forged_replayed_and_stale_frames_are_dropped(tmp_path: Path):
    svc, _ = make(tmp_path, require=True)
    v = packer(KEY)
    svc.handle_bytes(v.heartbeat(), 0.0)
    good = v.highres_imu(1_000_000)
    forged = bytearray(v.highres_imu(1_005_000))
    forged[-1] ^= 0xFF
    older = packer(KEY, stamp_s=WALL0 - 120).highres_imu(1_010_000)  # the same stream, older
    for buf in (good, good, bytes(forged), older):
        svc.handle_bytes(buf, 0.01)
    # the copy and the older stamp are replays of the stream; the forged one fails its signature
    assert svc.counts[signing.REPLAYED] == 2 and svc.counts[signing.BAD_SIGNATURE] == 1
    assert svc.counts[signing.STALE] == 0
    other = VehiclePacker(1, 2, KEY, signing.timestamp_now(WALL0 - 120))  # a new, old stream
    svc.handle_bytes(other.heartbeat(), 0.02)
    assert svc.counts[signing.STALE] == 1


def test_without_require_unsigned_frames_pass_and_signed_ones_are_checked(tmp_path: Path):
    svc, _ = make(tmp_path, require=False)
    v = packer(None)
    stream(svc, [v], seconds=1.5)
    assert svc.pipeline.samples and svc.counts[signing.UNSIGNED] == 0
    bad = bytearray(packer(KEY).highres_imu(9_000_000))
    bad[-2] ^= 0x55
    svc.handle_bytes(bytes(bad), 2.0)
    assert svc.counts[signing.BAD_SIGNATURE] == 1


def _signed_with_impostor(src: Path, dst: Path) -> int:
    """The golden flight signed with KEY (stamped at its tlog times), and an unsigned impostor
    interleaving violent IMU frames with the vehicle's ids."""
    data = src.read_bytes()
    fake = VehiclePacker(1, 1)
    m = fake.m
    out = bytearray()
    n = 0
    for mid, start, end in scan_frames(data):
        (stamp,) = struct.unpack_from(">Q", data, start - 8)
        frame = data[start:end]
        if frame[0] == 0xFD:
            frame = sign_frame(frame, KEY, signing.timestamp_now(stamp / 1e6))
        out += struct.pack(">Q", stamp) + frame
        if mid == 105:
            (t_usec,) = struct.unpack_from("<Q", data, start + 10)
            msg = m.MAVLink_highres_imu_message(
                t_usec + 2_500, 0.0, 0.0, -9.8, 6.0, -6.0, 3.0, 0.2, 0.0, 0.4,
                1000.0, 0.0, 0.0, 25.0, 0x1FFF, 0,
            )  # fmt: skip
            out += struct.pack(">Q", stamp) + fake.pack(msg)
            n += 1
    dst.write_bytes(bytes(out))
    return n


@pytest.mark.skipif(not (REPO / "models" / "manifest.json").is_file(), reason="no shipped bundle")
def test_a_signed_flight_with_an_unsigned_impostor_replays_as_the_clean_flight(tmp_path: Path):
    def replay(path: Path, **keys) -> list[dict]:
        cfg = config.load(None, {"models": str(REPO / "models"), **keys})
        out = io.StringIO()
        Replay(cfg, load_pipeline(cfg), out).feed_file(path)
        return [json.loads(x) for x in out.getvalue().splitlines()]

    def alerts(events: list[dict]) -> list[tuple]:
        return [(e["event"], e["time_usec"], e["motors"]) for e in events if e["event"] != "stream"]

    clean = replay(GOLDEN)
    n = _signed_with_impostor(GOLDEN, tmp_path / "signed.tlog")
    assert n > 500
    kf = str(key_file(tmp_path))
    got = replay(tmp_path / "signed.tlog", signing_key_file=kf, signing_require=True)
    # nothing said about the stream (the motor-outputs path's "absent" is said in both)
    said = [e for e in got if e["event"] == "stream" and e["detail"].get("status") != "outputs"]
    assert alerts(got) == alerts(clean) and said == []


def test_signing_cli_makes_a_key_and_sends_it_with_setup_signing(tmp_path: Path, capsys):
    import socket
    import threading

    from fdid.cli import main

    kf = tmp_path / "k.key"
    assert main(["signing", "keygen", str(kf)]) == 0
    assert (kf.stat().st_mode & 0o777) == 0o600
    key = signing.load_key(kf)
    assert main(["signing", "keygen", str(kf)]) == 2  # never overwrites a key
    assert "not overwritten" in capsys.readouterr().err
    # a stand-in autopilot on UDP: heartbeats to the tool, which answers with SETUP_SIGNING
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    ap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ap.settimeout(0.1)
    got: list = []
    stop = threading.Event()

    def autopilot() -> None:
        v, parser = VehiclePacker(5, 1), dialect.new_mavlink()
        while not stop.is_set() and not got:
            ap.sendto(v.heartbeat(), ("127.0.0.1", port))
            try:
                data = ap.recv(300)
            except TimeoutError:
                continue
            got.extend(
                m for m in parser.parse_buffer(data) or [] if m.get_type() == "SETUP_SIGNING"
            )

    t = threading.Thread(target=autopilot)
    t.start()
    try:
        assert main(["signing", "send-key", str(kf), "--connect", f"udpin:127.0.0.1:{port}"]) == 0
    finally:
        stop.set()
        t.join(5)
        ap.close()
    assert got and bytes(got[0].secret_key) == key and got[0].target_system == 5
    assert abs(got[0].initial_timestamp - signing.timestamp_now(__import__("time").time())) < 1e6
