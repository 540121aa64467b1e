"""The service's message handling and decisions, over a fake transport and a fake pipeline."""

from __future__ import annotations

import pytest

from fdid import dialect
from fdid.daemon.config import DaemonConfig
from fdid.daemon.link import FakeTransport, Link
from fdid.daemon.service import Service, State
from fdid.daemon.testing import FakePipeline, VehiclePacker
from fdid.events import Event

FAULT = Event("fault", 0, 9.0, 3.0, "prop_loss", (1, 3), 0.97)
CLEAR = Event("clear", 0, 1.0, 3.0)


def decode_all(chunks: list[bytes]) -> list:
    mav = dialect.new_mavlink()
    out = []
    for c in chunks:
        out.extend(mav.parse_buffer(c) or [])
    return [m for m in out if m.get_type() != "BAD_DATA"]


def make(cfg: DaemonConfig | None = None, pipeline: FakePipeline | None = None):
    t = FakeTransport("fake")
    link = Link("fake", opener=lambda url: t)
    link.poll(0.0)
    svc = Service(cfg or DaemonConfig(connect="fake"), pipeline or FakePipeline(), link)
    return svc, t


def fly(svc: Service, v: VehiclePacker, seconds: float, hz: float, t0: float = 0.0,
        in_air: bool = True, armed: bool = True, start_usec: int = 1_000_000) -> float:  # fmt: skip
    """Feed heartbeats, landed state and HIGHRES_IMU at ``hz`` for ``seconds``; returns the time."""
    n = round(seconds * hz)
    now = t0
    for k in range(n):
        now = t0 + k / hz
        if k % max(1, round(hz / 5)) == 0:
            svc.handle_bytes(v.heartbeat(armed), now)
            svc.handle_bytes(v.landed(in_air), now)
        svc.handle_bytes(v.highres_imu(start_usec + round(now * 1e6)), now)
        svc.tick(now)
    return now


def test_picks_vehicle_and_best_source_and_monitors():
    svc, t = make()
    v = VehiclePacker(7, 1)
    for k in range(400):  # RAW_IMU and HIGHRES_IMU both at 200 Hz: HIGHRES_IMU is preferred
        now = k / 200
        if k % 40 == 0:
            svc.handle_bytes(v.heartbeat(), now)
        svc.handle_bytes(v.raw_imu(k * 5000), now)
        svc.handle_bytes(v.highres_imu(k * 5000), now)
        svc.tick(now)
    assert svc.tracker.vehicle.system_id == 7
    assert svc.selector.source == "HIGHRES_IMU"
    assert svc.state == State.MONITORING
    assert svc.outputs.mav.srcSystem == 7  # own_system_id auto: the vehicle's
    kinds = [m.get_type() for m in decode_all(t.sent)]
    assert "HEARTBEAT" in kinds and "COMMAND_LONG" not in kinds  # fast enough: no request


def test_too_slow_requests_rate_then_says_so_once():
    svc, t = make()
    v = VehiclePacker(1, 1)
    fly(svc, v, 8.0, 20.0)  # 20 Hz, the model needs 90
    msgs = decode_all(t.sent)
    requests = [m for m in msgs if m.get_type() == "COMMAND_LONG"]
    assert requests and requests[0].command == 511
    assert requests[0].param1 == 105 and requests[0].param2 == pytest.approx(10_000)
    assert svc.state == State.TOO_SLOW
    streams = [e for e in svc.events if e.event == "stream"]
    assert [e.detail["status"] for e in streams] == ["too_slow"]
    texts = [m.text for m in msgs if m.get_type() == "STATUSTEXT"]
    assert texts == ["FDID: IMU 20Hz < 90Hz, NOT MONITORING"]
    # the vehicle answers the request late: the stream becomes fast enough, said once
    fly(svc, v, 3.0, 200.0, t0=8.05)
    assert [e.detail["status"] for e in svc.events if e.event == "stream"] == [
        "too_slow",
        "resumed",
    ]
    assert svc.state == State.MONITORING


def test_alerts_only_while_armed_and_airborne():
    pipe = FakePipeline(script={300: [FAULT]})
    svc, t = make(pipeline=pipe)
    v = VehiclePacker()
    fly(svc, v, 3.0, 200.0, in_air=False)  # on the ground: the fault at sample 300 is held
    assert svc.events == [] and svc.counts["events_held"] == 1
    assert pipe.resets == 0
    pipe.samples.clear()
    pipe.script = {400: [FAULT], 500: [CLEAR]}
    fly(svc, v, 3.0, 200.0, t0=3.0, in_air=True)  # vehicle time goes on
    assert pipe.resets == 1  # becoming airborne starts the pipeline afresh
    assert [e.event for e in svc.events] == ["fault", "clear"]
    assert svc.events[0].wall_time is not None
    msgs = decode_all(t.sent)
    texts = [(m.severity, m.text) for m in msgs if m.get_type() == "STATUSTEXT"]
    assert texts[0] == (0, "FDID: PROP LOSS M1+3 (FR,FL) 97%")
    faults = [m for m in msgs if m.get_type() == "FDID_FAULT"]
    assert [f.event for f in faults] == [2, 3] and faults[0].motors == 0b101
    assert faults[0].target_system == 1 and faults[0].kind == 1


def test_alert_on_ground_when_configured():
    pipe = FakePipeline(script={300: [FAULT]})
    svc, _ = make(DaemonConfig(connect="fake", alert_only_airborne=False), pipe)
    fly(svc, VehiclePacker(), 3.0, 200.0, in_air=False, armed=False)
    assert [e.event for e in svc.events] == ["fault"]
    assert svc.state == State.ALERT


def test_configured_system_and_source():
    cfg = DaemonConfig(connect="fake", system_id=2, imu_source="RAW_IMU")
    pipe = FakePipeline()
    svc, _ = make(cfg, pipe)
    one, two = VehiclePacker(1, 1), VehiclePacker(2, 1)
    for k in range(100):
        svc.handle_bytes(one.heartbeat(), k / 100)
        svc.handle_bytes(two.heartbeat(), k / 100)
        for p in (one, two):
            svc.handle_bytes(p.raw_imu(k * 10_000), k / 100)
            svc.handle_bytes(p.highres_imu(k * 10_000), k / 100)
        svc.tick(k / 100)
    assert svc.tracker.vehicle.system_id == 2
    assert {s.source for s in pipe.samples} == {"RAW_IMU"}
    assert {s.system_id for s in pipe.samples} == {2}
    assert len(pipe.samples) == 100
    assert svc.counts["imu_other_system"] >= 100


def test_stream_lost_and_link_lost():
    svc, t = make()
    v = VehiclePacker()
    now = fly(svc, v, 2.0, 200.0)
    assert svc.state == State.MONITORING
    for k in range(30):
        svc.tick(now + 0.1 * (k + 1))
    assert [e.detail["status"] for e in svc.events] == ["lost"]
    assert svc.state == State.WAITING_IMU
    t.lose = "peer closed"
    svc.link.read(now + 3.5)
    svc.tick(now + 3.6)
    assert svc.state == State.WAITING_LINK


def test_no_ack_falls_back_to_request_data_stream():
    svc, t = make()
    v = VehiclePacker()
    fly(svc, v, 4.0, 20.0)
    kinds = [m.get_type() for m in decode_all(t.sent)]
    assert "COMMAND_LONG" in kinds and "REQUEST_DATA_STREAM" in kinds


def test_accepted_ack_needs_no_fallback():
    svc, t = make()
    v = VehiclePacker()
    now = fly(svc, v, 1.0, 20.0)
    svc.handle_bytes(v.command_ack(511, 0), now)
    fly(svc, v, 1.0, 20.0, t0=now + 0.05, start_usec=3_000_000)
    kinds = [m.get_type() for m in decode_all(t.sent)]
    assert "COMMAND_LONG" in kinds and "REQUEST_DATA_STREAM" not in kinds
