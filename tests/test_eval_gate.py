"""Evaluation applies the daemon's default gate: alerts only while the recording says armed and
airborne (HEARTBEAT, EXTENDED_SYS_STATE), the decision starting afresh at each take-off, and one
false alarm per alert episode."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from fdid.airborne import airborne_spans, gate_windows

pytest.importorskip("jsbsim")


@pytest.fixture(scope="module")
def takeoff_land(sim):
    from firmware_sim.flight import FlightConfig

    return sim(FlightConfig(mission="takeoff_land", duration_s=40.0, seed=4), tlog=True)


def test_the_gate_opens_at_take_off_and_closes_at_disarm(takeoff_land):
    run = takeoff_land
    boot = run.label["boot_time_usec"]
    spans = airborne_spans(run.tlog)
    assert len(spans) == 1
    start, end = spans[0]
    liftoff = next(t for t, s, *_ in run.samples if -s.pos_ned_m[2] > 0.2)
    assert boot + 0.5e6 < start < liftoff  # armed on the ground first (ON_GROUND), then TAKEOFF
    landed = boot + run.flight.stats.landed_s * 1e6
    assert end is not None and landed <= end <= landed + 0.2e6  # disarmed on touch-down


def test_gate_windows_is_plain_interval_arithmetic():
    spans = [(1_000_000, 3_000_000), (5_000_000, None)]
    ends = np.array([1_100_000, 1_300_000, 3_000_000, 3_100_000, 5_200_000, 9_000_000])
    # a 0.24 s window must lie wholly inside: ending at 1.1 s it starts before the span
    assert gate_windows(spans, ends, 0.24).tolist() == [-1, 0, 0, -1, -1, 1]


def test_eval_holds_alerts_outside_the_gate_and_counts_episodes(
    takeoff_land, tiny_bundle: Path, tmp_path: Path
):
    """A classifier that says "M1" everywhere alerts at once; gated, the first alert comes a
    window after the take-off and none after the disarm, and its updates are one episode."""
    from fdid.bundle import load_bundle
    from fdid.classes import parse_class
    from fdid.dataset import load_campaign
    from fdid.evaluation.flights import evaluate_flight

    camp = tmp_path / "campaign"
    camp.mkdir()
    shutil.copy(takeoff_land.tlog, camp / "flight_00000.tlog")
    (camp / "flight_00000.json").write_text(json.dumps(takeoff_land.label))
    b = load_bundle(tiny_bundle)
    m1 = b.classes.index(parse_class("M1"))

    def says_m1(x: np.ndarray) -> np.ndarray:
        lp = np.full((len(x), len(b.classes)), -40.0, np.float32)
        lp[:, m1] = 0.0
        return lp

    b.log_probabilities = says_m1  # type: ignore[method-assign]
    (flight,) = load_campaign(camp, b.rate_hz, progress=False)
    # the spans decoded (and cached) with the flight are the recording's own
    assert flight.airborne_spans() == airborne_spans(flight.tlog)
    (again,) = load_campaign(camp, b.rate_hz, progress=False)  # from the cache
    assert again.airborne_spans() == airborne_spans(flight.tlog)
    (start, end), boot = airborne_spans(flight.tlog)[0], flight.label["boot_time_usec"]
    ungated = evaluate_flight(b, flight, gate=False)
    gated = evaluate_flight(b, flight)
    assert ungated.events[0].time_usec < start  # on the ground, armed: the daemon holds these
    alerts = [e for e in gated.events if e.event in ("fault", "anomaly")]
    assert alerts and all(start < e.time_usec <= end for e in gated.events)
    window_us = (b.window - 1) / b.rate_hz * 1e6
    assert alerts[0].time_usec >= start + window_us  # the decision starts afresh at take-off
    assert gated.false_alarms == 1  # one episode, whatever its updates
    airborne_s = (end - max(start, boot + 1e6)) / 1e6
    assert gated.normal_hours * 3600 == pytest.approx(airborne_s, abs=0.05)
    assert ungated.normal_hours > gated.normal_hours
