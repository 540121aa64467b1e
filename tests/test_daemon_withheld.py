"""No event is dropped: what cannot be forwarded at once waits while the stream is being checked
and is sent as soon as it is trusted, or is written to the alert log with why it was withheld."""

from __future__ import annotations

import json
from pathlib import Path

from fdid.daemon.alertlog import AlertLog
from fdid.daemon.config import DaemonConfig
from fdid.daemon.link import FakeTransport, Link
from fdid.daemon.service import NOT_AIRBORNE_REASON, TOO_SLOW_REASON, Service
from fdid.daemon.testing import FakePipeline, VehiclePacker, decode_all
from fdid.events import Event

FAULT = Event("fault", 0, 9.0, 3.0, "prop_loss", (2, 3), 0.97)
CLEAR = Event("clear", 0, 1.0, 3.0)
HZ = 200.0


def make(tmp_path: Path, script: dict[int, list[Event]]):
    t = FakeTransport("fake")
    link = Link("fake", opener=lambda url: t)
    link.poll(0.0)
    sunk: list[Event] = []
    svc = Service(
        DaemonConfig(connect="fake"),
        FakePipeline(script=script),
        link,
        alert_log=AlertLog(tmp_path / "alerts.jsonl", fsync=False),
        event_sink=sunk.append,
    )
    return svc, t, sunk


def feed(svc, v, t0: float, seconds: float, hz: float = HZ, in_air: bool = True) -> float:
    """IMU at ``hz`` (heartbeats and landed state at 5 Hz) from ``t0``; returns the last time."""
    now = t0
    for k in range(round(seconds * hz)):
        now = t0 + k / hz
        if k % round(hz / 5) == 0:
            svc.handle_bytes(v.heartbeat(), now)
            svc.handle_bytes(v.landed(in_air), now)
        svc.handle_bytes(v.highres_imu(1_000_000 + round(now * 1e6)), now)
        svc.tick(now)
    return now


def silence(svc, v, t0: float, seconds: float) -> float:
    """Heartbeats only (the IMU stream is gone); returns the time the silence ends."""
    for k in range(round(seconds * 20)):
        now = t0 + k / 20
        if k % 4 == 0:
            svc.handle_bytes(v.heartbeat(), now)
        svc.tick(now)
    return t0 + seconds


def logged(tmp_path: Path) -> list[dict]:
    return [json.loads(x) for x in (tmp_path / "alerts.jsonl").read_text().splitlines()]


def test_fault_just_after_a_link_loss_is_reported(tmp_path):
    # 3 s monitoring (600 samples, the 1 s source probe included), a 3 s loss, then the fault
    # 0.25 s (50 samples) after the stream comes back
    v = VehiclePacker()
    svc, t, _ = make(tmp_path, {})
    now = feed(svc, v, 0.0, 3.0)
    n0 = len(svc.pipeline.samples)
    back = silence(svc, v, now + 1 / HZ, 3.0)
    assert [e.detail["status"] for e in svc.events] == ["lost"]
    svc.pipeline.script = {n0 + 50: [FAULT]}
    feed(svc, v, back, 1.0)
    faults = [e for e in svc.events if e.event == "fault"]
    assert len(faults) == 1, svc.events
    # sent within one sample of the data showing it (the stream is trusted once a quarter
    # second of it came at the model's rate), and the resumption said as well
    assert faults[0].detail.get("delayed_s", 0.0) <= 0.02
    assert [e.detail["status"] for e in svc.events if e.event == "stream"] == ["lost", "resumed"]
    texts = [m.text for m in decode_all(t.sent) if m.get_type() == "STATUSTEXT"]
    assert "FDID: PROP LOSS M2+3 (RL,FL) 97%" in texts
    assert [x["event"] for x in logged(tmp_path)] == ["stream", "fault", "stream"]


def test_event_while_the_stream_is_checked_waits_and_is_sent_once_trusted(tmp_path):
    v = VehiclePacker()
    svc, _, _ = make(tmp_path, {})
    now = feed(svc, v, 0.0, 3.0)
    n0 = len(svc.pipeline.samples)
    back = silence(svc, v, now + 1 / HZ, 2.0)
    svc.pipeline.script = {n0 + 10: [FAULT], n0 + 300: [CLEAR]}  # 50 ms after it returns
    feed(svc, v, back, 2.0)
    kinds = [e.event for e in svc.events]
    assert kinds[:1] == ["stream"] and "fault" in kinds and kinds[-1] == "clear"
    fault = next(e for e in svc.events if e.event == "fault")
    # waited for 100 ms of the returned stream at the rate the models need (the monitor's
    # default: the fake pipeline says no fresh_s), not for the whole check
    assert 0.03 <= fault.detail["delayed_s"] <= 0.07
    assert svc.counts["events_waited"] == 1 and not svc.withheld


def test_events_on_the_ground_are_withheld_with_the_reason(tmp_path):
    v = VehiclePacker()
    svc, t, sunk = make(tmp_path, {300: [FAULT], 500: [CLEAR]})
    feed(svc, v, 0.0, 4.0, in_air=False)
    assert svc.events == [] and svc.withheld == {NOT_AIRBORNE_REASON: 2}
    lines = logged(tmp_path)
    assert [x["event"] for x in lines] == ["fault", "clear"]
    assert all(x["detail"]["withheld"] == NOT_AIRBORNE_REASON for x in lines)
    assert lines[0]["motors"] == [2, 3] and lines[0]["wall_time"] is not None
    assert [e.event for e in sunk] == ["fault", "clear"]  # what replay --json prints
    sent = [m.get_type() for m in decode_all(t.sent)]
    assert "STATUSTEXT" not in sent and "FDID_FAULT" not in sent


def test_events_while_too_slow_are_withheld(tmp_path):
    v = VehiclePacker()
    svc, _, _ = make(tmp_path, {})
    feed(svc, v, 0.0, 6.0, hz=20.0)  # 20 Hz: requested, then too slow
    assert svc.stream.status == "too_slow"
    svc.pipeline.script = {len(svc.pipeline.samples) + 5: [FAULT]}
    feed(svc, v, 6.0, 1.0, hz=20.0)
    assert [e.event for e in svc.events] == ["stream"]
    assert svc.withheld == {TOO_SLOW_REASON: 1}
    assert logged(tmp_path)[-1]["detail"]["withheld"] == TOO_SLOW_REASON
