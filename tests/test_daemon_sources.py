"""IMU sources as an ArduPilot sends them: fields the models do not read never reject a sample,
a source that keeps being rejected gives way to the next, a refused rate is taken as it is."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from fdid import dialect
from fdid.daemon.config import DaemonConfig
from fdid.daemon.link import FakeTransport, Link
from fdid.daemon.service import Service
from fdid.daemon.testing import FakePipeline, VehiclePacker, decode_all
from fdid.errors import DataError
from fdid.imu import FrameImuDecoder, ImuDecodeError, required_groups
from fdid.tlog import read_imu

ARDUPILOT_MAG = (224015.5, -1200.0, 3000.0)  # what ArduCopter SITL put in HIGHRES_IMU's mag
ACCEL_GYRO = (0, 1, 2, 3, 4, 5)


def make(channels=ACCEL_GYRO, **cfg):
    t = FakeTransport("fake")
    link = Link("fake", opener=lambda url: t)
    link.poll(0.0)
    pipe = FakePipeline(channels=channels)
    return Service(DaemonConfig(connect="fake", **cfg), pipe, link), pipe, t


def stream(svc, v, seconds, hz=200.0, t0=0.0, highres=None, raw=False, usec0=1_000_000):
    """Heartbeats and landed state at 5 Hz, HIGHRES_IMU (``highres``: its keyword arguments, or
    None for none) and RAW_IMU (``raw``) at ``hz``."""
    now = t0
    for k in range(round(seconds * hz)):
        now = t0 + k / hz
        usec = usec0 + round(now * 1e6)
        if k % round(hz / 5) == 0:
            svc.handle_bytes(v.heartbeat(), now)
            svc.handle_bytes(v.landed(True), now)
        if highres is not None:
            svc.handle_bytes(v.highres_imu(usec, **highres), now)
        if raw:
            svc.handle_bytes(v.raw_imu(usec), now)
        svc.tick(now)
    return now


def test_required_groups():
    assert required_groups(None) == (True, True, True)
    assert required_groups(ACCEL_GYRO) == (True, True, False)
    assert required_groups([3, 4, 5]) == (False, True, False)
    assert required_groups(range(9)) == (True, True, True)


def test_decoder_keeps_a_sample_whose_unused_mag_is_implausible():
    v = VehiclePacker()
    frame = v.highres_imu(5_000, mag=ARDUPILOT_MAG)
    m = dialect.module().mavlink_map
    with pytest.raises(ImuDecodeError, match=r"magnetic field 224015\.5"):
        FrameImuDecoder(m).decode(frame, 105, False)  # a model that reads the magnetometer
    dec = FrameImuDecoder(m, ACCEL_GYRO)
    s = dec.decode(frame, 105, False)
    assert s is not None and s.time_usec == 5_000 and s.accel_mss[2] == pytest.approx(-9.81)
    assert dec.suspect == {"HIGHRES_IMU magnetic field": 1}
    assert "224015.5" in dec.suspect_notes["HIGHRES_IMU magnetic field"]
    # a bad value in a sensor the models read still rejects the sample
    with pytest.raises(ImuDecodeError, match="acceleration"):
        dec.decode(v.highres_imu(10_000, accel=(float("nan"), 0.0, -9.8)), 105, False)


def test_ardupilot_highres_imu_is_monitored_and_said_once(caplog):
    svc, pipe, _ = make()
    v = VehiclePacker()
    with caplog.at_level(logging.WARNING, logger="fdid.daemon.service"):
        stream(svc, v, 3.0, highres={"mag": ARDUPILOT_MAG})
    assert svc.selector.source == "HIGHRES_IMU"
    assert len(pipe.samples) > 350 and svc.counts["imu_rejected"] == 0  # after the 1 s probe
    assert svc.counts["imu_suspect"] == len(pipe.samples)
    said = [r for r in caplog.records if "magnetic field" in r.getMessage()]
    assert len(said) == 1 and "not read by the models" in said[0].getMessage()
    assert svc.stream.status == "ok"


def test_source_that_keeps_being_rejected_gives_way_to_the_next_once():
    # a model that reads the magnetometer: ArduPilot's HIGHRES_IMU is rejected, RAW_IMU is fine
    svc, pipe, t = make(channels=None)
    v = VehiclePacker()
    stream(svc, v, 4.0, highres={"mag": ARDUPILOT_MAG}, raw=True)
    assert svc.selector.source == "RAW_IMU"
    assert svc.selector.failed == ["HIGHRES_IMU"]
    changed = [e for e in svc.events if e.event == "stream"]
    assert [e.detail["status"] for e in changed] == ["source_changed"]
    assert changed[0].detail["from"] == "HIGHRES_IMU"
    assert "magnetic field" in changed[0].detail["reason"]
    assert 20 <= svc.counts["imu_rejected"] <= 25  # gave up after 20 in a row, not later
    assert {s.source for s in pipe.samples} == {"RAW_IMU"} and len(pipe.samples) > 400
    texts = [m.text for m in decode_all(t.sent) if m.get_type() == "STATUSTEXT"]
    assert texts == ["FDID: HIGHRES_IMU BAD, USING RAW_IMU"]
    assert svc.stream.status == "ok"


def test_no_other_source_keeps_the_chosen_one_and_says_so_once(caplog):
    svc, pipe, _ = make(channels=None)
    v = VehiclePacker()
    with caplog.at_level(logging.ERROR, logger="fdid.daemon.service"):
        stream(svc, v, 2.0, highres={"mag": ARDUPILOT_MAG})
    assert svc.selector.source == "HIGHRES_IMU" and not pipe.samples
    said = [r for r in caplog.records if "no other IMU message" in r.getMessage()]
    assert len(said) == 1


def test_refused_rate_is_taken_as_it_is_with_the_vehicles_reason(caplog):
    svc, _, t = make()
    v = VehiclePacker()
    with caplog.at_level(logging.WARNING, logger="fdid.daemon.service"):
        now = stream(svc, v, 2.5, hz=50.0, highres={})  # too slow: a rate request goes out
        requests = [m for m in decode_all(t.sent) if m.get_type() == "COMMAND_LONG"]
        assert requests and requests[0].command == 511
        svc.handle_bytes(v.command_ack(511, 2), now)  # MAV_RESULT_DENIED
        svc.handle_bytes(v.statustext("Requested rate too fast. Increase SCHED_LOOP_RATE"), now)
        stream(svc, v, 5.0, hz=50.0, t0=now + 0.02, highres={})
    assert svc.counts["rate_refused"] == 1
    assert svc.refusal_reason == "Requested rate too fast. Increase SCHED_LOOP_RATE"
    slow = [e for e in svc.events if e.event == "stream" and e.detail["status"] == "too_slow"]
    assert len(slow) == 1 and slow[0].detail["vehicle_says"] == svc.refusal_reason
    assert sum("SCHED_LOOP_RATE" in r.getMessage() for r in caplog.records) >= 1


def _tlog(path, frames):
    with open(path, "wb") as f:
        for k, buf in enumerate(frames):
            f.write((1_700_000_000_000_000 + k * 1000).to_bytes(8, "big") + buf)
    return path


def test_tlog_auto_falls_back_from_a_mostly_rejected_source(tmp_path):
    v = VehiclePacker()
    frames = []
    for k in range(50):
        frames.append(v.highres_imu(k * 5000, accel=(float("nan"), 0.0, -9.8)))
        frames.append(v.raw_imu(k * 5000))
    path = _tlog(tmp_path / "f.tlog", frames)
    s = read_imu(path)
    assert s.source == "RAW_IMU" and len(s.time_usec) == 50
    with pytest.raises(DataError, match="no usable HIGHRES_IMU"):
        read_imu(path, "HIGHRES_IMU")
    # the models' channels decide what may reject a sample, as in the daemon
    frames = [v.highres_imu(k * 5000, mag=ARDUPILOT_MAG) for k in range(20)]
    path = _tlog(tmp_path / "g.tlog", frames)
    s = read_imu(path, "HIGHRES_IMU", channels=ACCEL_GYRO)
    assert s.rejected == 0 and len(s.time_usec) == 20
    np.testing.assert_allclose(s.values[:, 2], -9.81, rtol=1e-6)
