"""A restart costs at most one window: the state file keeps what was learnt about the vehicle and
its stream, and a daemon started again takes it up (fdid.daemon.statefile, Service.restore)."""

from __future__ import annotations

import json
import logging
from pathlib import Path

from fdid.daemon.config import DaemonConfig
from fdid.daemon.link import FakeTransport, Link
from fdid.daemon.service import Service, State
from fdid.daemon.statefile import Learnt, StateFile
from fdid.daemon.testing import FakePipeline, VehiclePacker
from fdid.events import Event

FAULT = Event("fault", 0, 9.0, 3.0, "prop_loss", (2, 3), 0.97)
HZ = 200.0
WALL0 = 1_800_000_000.0


def make(path: Path, wall: list[float], script=None) -> Service:
    t = FakeTransport("fake")
    link = Link("udpin:0.0.0.0:14550", opener=lambda url: t)
    link.poll(0.0)
    return Service(
        DaemonConfig(connect=link.url),
        FakePipeline(script=script or {}),
        link,
        wall_clock=lambda: wall[0],
        state_file=StateFile(path),
    )


def feed(svc, v, t0, seconds, wall, heartbeats=True, usec0=1_000_000):
    now = t0
    for k in range(round(seconds * HZ)):
        now = t0 + k / HZ
        wall[0] = WALL0 + now
        if heartbeats and k % 40 == 0:
            svc.handle_bytes(v.heartbeat(), now)
            svc.handle_bytes(v.landed(True), now)
        svc.handle_bytes(v.highres_imu(usec0 + round(now * 1e6)), now)
        svc.tick(now)
    return now


def learnt(**kw) -> Learnt:
    d = dict(url="udpin:0.0.0.0:14550", system_id=3, component_id=1, mav_type=2,
             autopilot=3, armed=True, landed_state=2, source="RAW_IMU", rate_hz=200.0,
             wall_time=WALL0)  # fmt: skip
    d.update(kw)
    return Learnt(**d)


def test_state_file_round_trip_and_refusals(tmp_path: Path, caplog):
    sf = StateFile(tmp_path / "s" / "state.json", max_age_s=60)
    assert sf.load("udpin:0.0.0.0:14550", WALL0) is None  # none yet
    assert sf.save(learnt(), 0.0)
    assert not sf.save(learnt(wall_time=WALL0 + 0.5, rate_hz=200.3), 2.0)  # nothing changed
    assert not sf.save(learnt(armed=False), 0.5)  # changed, but written less than 1 s ago
    assert sf.save(learnt(armed=False), 1.5)
    got = sf.load("udpin:0.0.0.0:14550", WALL0 + 10)
    assert got == learnt(armed=False)
    assert sf.load("udpin:0.0.0.0:14551", WALL0 + 10) is None  # another link
    assert sf.load("udpin:0.0.0.0:14550", WALL0 + 61) is None  # stale
    (tmp_path / "s" / "state.json").write_text("{not json")
    with caplog.at_level(logging.WARNING):
        assert sf.load("udpin:0.0.0.0:14550", WALL0) is None
    assert "unreadable" in caplog.text
    assert [p.name for p in (tmp_path / "s").iterdir()] == ["state.json"]  # no temporary left


def test_a_restarted_daemon_monitors_from_the_first_window(tmp_path: Path):
    path, wall = tmp_path / "state.json", [WALL0]
    v = VehiclePacker(3, 1)
    first = make(path, wall)
    now = feed(first, v, 0.0, 4.0, wall)
    assert first.state == State.MONITORING
    saved = json.loads(path.read_text())
    assert (saved["system_id"], saved["source"], saved["armed"]) == (3, "HIGHRES_IMU", True)
    assert saved["landed_state"] == 2 and abs(saved["rate_hz"] - 200) < 5
    # kill -9 and a restart 2 s later: the new daemon has heard nothing yet, and the vehicle's
    # next heartbeat is a second away; a fault shows 0.3 s into the stream
    wall[0] = WALL0 + now + 2.0
    second = make(path, wall, script={60: [FAULT]})
    t0 = now + 2.0
    assert second.restore(t0)
    assert second.tracker.vehicle.system_id == 3 and second.selector.source == "HIGHRES_IMU"
    end = feed(second, v, t0, 0.5, wall, heartbeats=False, usec0=1_000_000)
    # within half a second of the first sample: the stream trusted, the fault alerted
    assert second.stream.status == "ok" and second.state == State.ALERT
    faults = [e for e in second.events if e.event == "fault"]
    assert len(faults) == 1 and faults[0].detail.get("delayed_s", 0.0) == 0.0
    assert end - t0 < 0.5


def test_a_restored_vehicle_not_heard_from_is_forgotten(tmp_path: Path):
    path, wall = tmp_path / "state.json", [WALL0]
    StateFile(path).save(learnt(system_id=9), 0.0)
    svc = make(path, wall)
    assert svc.restore(0.0) and svc.tracker.vehicle.system_id == 9
    v = VehiclePacker(4, 1)  # another vehicle on the link
    for k in range(120):
        now = k * 0.05
        svc.handle_bytes(v.heartbeat(), now)
        svc.tick(now)
    assert svc.tracker.vehicle is not None and svc.tracker.vehicle.system_id == 4
