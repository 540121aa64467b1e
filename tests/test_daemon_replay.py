"""``fdid replay``'s path (the service's own message handling fed from a tlog) over the real
ArduCopter logs and over a flight recorded by our simulator, with a stand-in pipeline."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest

from fdid.daemon import config
from fdid.daemon.cli_replay import Replay, summary
from fdid.daemon.testing import FakePipeline

REAL = ("arducopter-3.5.7-pixhawk-flight-a.tlog", "arducopter-3.5.7-pixhawk-flight-b.tlog")


@pytest.mark.parametrize("name", REAL)
def test_real_arducopter_log_is_ingested_and_the_slow_stream_reported(
    shared_real_dir: Path, name: str
):
    out = io.StringIO()
    pipe = FakePipeline()
    replay = Replay(config.load(None), pipe, out)
    frames = replay.feed_file(shared_real_dir / name)
    svc = replay.service
    assert frames > 25_000
    assert svc.tracker.vehicle.system_id == 1 and svc.tracker.vehicle.autopilot == 3
    assert svc.selector.source == "RAW_IMU"  # the best of RAW_IMU, SCALED_IMU2, SCALED_IMU3
    assert len(pipe.samples) > 700  # ~1 Hz for the whole log, all of it decoded
    bad = svc.bad_counts()
    assert bad["mavlink1"] > 25_000  # ArduCopter 3.5.7 telemetry is MAVLink 1
    assert bad["bad_crc"] == 0 and bad["imu_rejected"] == 0 and bad["decode_errors"] == 0
    events = [json.loads(line) for line in out.getvalue().splitlines()]
    assert events == [e.as_dict() for e in svc.events]  # printed exactly as logged
    assert {e["event"] for e in events} == {"stream"}  # no fault alert, ever
    slow = [e for e in events if e["detail"]["status"] == "too_slow"]
    assert len(slow) == 1  # said once, clearly
    assert slow[0]["detail"]["source"] == "RAW_IMU" and slow[0]["detail"]["rate_hz"] < 5
    assert slow[0]["wall_time"] > 1.5e9  # the tlog's own wall clock
    text = summary(replay, shared_real_dir / name, frames)
    assert "RAW_IMU" in text and "NOT MONITORING" in text


def test_simulated_flight_is_monitored_without_stream_events(sim, tmp_path: Path):
    from firmware_sim.flight import FlightConfig

    run = sim(FlightConfig(mission="hover", duration_s=4.0, seed=3, wind_ms=0.0), tlog=True)
    pipe = FakePipeline()
    replay = Replay(config.load(None), pipe)
    replay.feed_file(run.tlog)
    svc = replay.service
    assert svc.selector.source == "HIGHRES_IMU"
    assert svc.stream.status == "ok" and svc.events == []
    assert svc._flying  # armed and in the air (EXTENDED_SYS_STATE)
    # every HIGHRES_IMU sample after the source was chosen reached the pipeline, in order
    times = [s.time_usec for s in pipe.samples]
    assert times == sorted(times) and len(times) > 0.7 * 4.0 * 200
    assert sum(svc.bad_counts().values()) == 0
