"""The live loop's wake-up plan: when the sample that completes the next window is due, and the
pipeline's own word for which sample that is."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fdid.bundle import load_bundle
from fdid.daemon.wakeplan import LATE_S, LEAK_S, MAX_BATCH, MAX_HOLD_S, WakePlan
from fdid.imu import ImuSample
from fdid.pipeline import Pipeline
from fdid.tlog import read_imu

REPO = Path(__file__).resolve().parents[1]
GOLDEN = REPO / "tests" / "data" / "golden" / "prop_loss_m13.tlog"


def _plan_of_stream(delay_s: float, batch: int = 2) -> WakePlan:
    """200 Hz samples arriving ``delay_s`` late, ``batch`` to a read (read at the newest)."""
    plan = WakePlan()
    for k in range(0, 400, batch):
        newest = (k + batch - 1) * 5000
        for j in range(batch):
            plan.observe((k + j) * 5000, newest * 1e-6 + delay_s)
    return plan


def test_offset_is_the_delay_of_the_freshest_sample_of_a_read():
    plan = _plan_of_stream(0.003, batch=4)
    assert plan.offset_s == pytest.approx(0.003)


def test_hold_wakes_just_after_the_due_sample_should_arrive():
    plan = _plan_of_stream(0.002)
    now = 2.0  # vehicle time 1.995 s arrived at 1.997 s; the next window needs t = 2.010 s
    assert plan.hold_s(2_010_000, now, last_batch=2) == pytest.approx(0.012 + LATE_S)
    assert plan.hold_s(1_990_000, now, last_batch=2) == 0.0  # already due: no sleep
    assert plan.hold_s(2_500_000, now, last_batch=2) == MAX_HOLD_S  # capped
    assert plan.hold_s(None, now, last_batch=2) == 0.0
    assert plan.hold_s(2_010_000, now, last_batch=MAX_BATCH + 1) == 0.0  # backlog: keep reading
    assert WakePlan().hold_s(2_010_000, now, last_batch=1) == 0.0  # nothing observed yet


def test_offset_follows_a_growing_delay_and_restarts_on_a_clock_jump():
    plan = _plan_of_stream(0.002, batch=1)
    plan.observe(2_000_000, 2.0 + 0.010)  # the link is 8 ms slower now
    assert plan.offset_s == pytest.approx(0.002 + LEAK_S)  # rises slowly, not at once
    for k in range(1, 1000):
        plan.observe(2_000_000 + 5000 * k, 2.0 + 0.005 * k + 0.010)
    assert plan.offset_s == pytest.approx(0.010)
    plan.observe(1_000, 7.0)  # the vehicle rebooted: its clock starts again
    assert plan.offset_s == pytest.approx(7.0 - 0.001)


def test_next_window_usec_names_the_sample_that_completes_each_window():
    """Before every push, a sample at or after ``next_window_usec`` produces a window, and an
    earlier one does not: across the first fill, the stride and a gap that restarts the grid."""
    if not (REPO / "models" / "manifest.json").is_file():
        pytest.skip("no model bundle in models/ (make models)")
    bundle = load_bundle(REPO / "models")
    series = read_imu(GOLDEN)
    keep = np.ones(len(series.time_usec), bool)
    keep[300:340] = False  # a 0.2 s gap
    t, v = series.time_usec[keep][:700], series.values[keep][:700]
    pipe = Pipeline(bundle)
    assert pipe.next_window_usec() is None
    checked = made_count = 0
    for tk, vk in zip(t.tolist(), v, strict=True):
        due = pipe.next_window_usec()
        generation, before = pipe.resampler.generation, pipe.stats["windows"]
        pipe.push(ImuSample(tk, tuple(vk[:3]), tuple(vk[3:6]), tuple(vk[6:]), series.source))
        if due is None or pipe.resampler.generation != generation:
            continue  # the first sample of a grid: nothing was due
        made = pipe.stats["windows"] > before
        assert made == (tk >= due), (tk, due)
        checked += 1
        made_count += made
    assert pipe.resampler.generation == 1  # the gap restarted the grid once
    assert checked > 600 and made_count > 20
