"""The live loop's read pacer (fdid.daemon.pacer): when it sleeps, what it learns, and a
simulated vehicle's bursts read once a window, none later than the margin allows."""

from __future__ import annotations

import random

import pytest

from fdid.daemon.pacer import PacerConfig, ReadPacer

PERIOD_S = 0.02  # a window every 20 ms (stride 2 at 100 Hz)
LINK_S = 0.003  # vehicle time → arrival, in these tests


def window_read(p: ReadPacer, k: int, waited_s: float = 0.005, late_s: float = 0.0) -> float:
    """Window ``k`` (vehicle time k periods) read at its arrival plus ``late_s``."""
    now = k * PERIOD_S + LINK_S + late_s
    p.done(now, waited_s, round(k * PERIOD_S * 1e6), PERIOD_S, 3)
    return now


def test_no_sleep_until_enough_arrivals_are_measured_then_just_after_the_earliest():
    p = ReadPacer(PacerConfig(min_measured=3, margin_s=0.001))
    for k in (1, 2):
        now = window_read(p, k)
        assert p.sleep_s(now) == 0.0
    now = window_read(p, 3)
    # the next window (4) comes at 4 periods + the link's delay: wake 1 ms after it
    assert p.sleep_s(now) == pytest.approx(PERIOD_S + 0.001)
    assert p.sleep_s(now + PERIOD_S + 0.001) == 0.0  # at the wake time nothing more to sleep


def test_a_read_that_found_the_data_buffered_is_not_an_arrival():
    p = ReadPacer(PacerConfig(min_measured=3))
    for k in (1, 2, 3):
        window_read(p, k, waited_s=0.0)  # the loop was busy: data came earlier than read
    assert p.counts["measured"] == 0
    assert p.sleep_s(3 * PERIOD_S + LINK_S) == 0.0


def test_the_earliest_recent_arrival_sets_the_wake():
    p = ReadPacer(PacerConfig(min_measured=3, margin_s=0.0))
    window_read(p, 1, late_s=0.004)
    window_read(p, 2, late_s=0.0)  # the earliest
    now = window_read(p, 3, late_s=0.006)
    assert p.sleep_s(now) == pytest.approx(4 * PERIOD_S + LINK_S - now)


def test_one_window_in_probe_every_is_waited_for_not_slept_towards():
    p = ReadPacer(PacerConfig(min_measured=1, probe_every=5))
    sleeps = []
    for k in range(1, 21):
        now = window_read(p, k)
        sleeps.append(p.sleep_s(now) > 0)
    assert sleeps.count(False) == 4 and p.counts["probes"] == 4


def test_a_missed_plan_waits_for_the_window_and_measures_its_arrival():
    p = ReadPacer(PacerConfig(min_measured=3, margin_s=0.001))
    for k in (1, 2, 3):
        now = window_read(p, k)
    wake = now + p.sleep_s(now)
    # woke: only the burst before the window was there (no new window)
    p.done(wake, 0.0, int(3 * PERIOD_S * 1e6), PERIOD_S, 2)
    assert p.counts["missed"] == 1
    assert p.sleep_s(wake) == 0.0  # wait for it
    window_read(p, 4, waited_s=0.004, late_s=0.004)
    assert p.counts["measured"] == 4


def test_a_backlog_is_read_before_sleeping_again():
    p = ReadPacer(PacerConfig(min_measured=1, backlog_reads=64))
    now = window_read(p, 1)
    assert p.sleep_s(now) > 0
    now = 2 * PERIOD_S + LINK_S
    p.done(now, 0.005, int(2 * PERIOD_S * 1e6), PERIOD_S, 64)
    assert p.sleep_s(now) == 0.0


def test_a_clock_step_back_forgets_the_old_track():
    p = ReadPacer(PacerConfig(min_measured=2))
    for k in (100, 101):
        now = window_read(p, k)
    assert p.sleep_s(now) > 0
    p.done(now + 0.02, 0.005, 20_000, PERIOD_S, 3)  # a reboot: vehicle time from zero
    assert p.sleep_s(now + 0.02) == 0.0 and p.arrivals == 1  # only the new track's


def test_arrivals_older_than_keep_s_are_forgotten():
    p = ReadPacer(PacerConfig(min_measured=1, margin_s=0.0, keep_s=1.0, probe_every=10**6))
    window_read(p, 1, late_s=-0.002)  # early, long ago
    for k in range(2, 100):
        now = window_read(p, k, waited_s=0.0)  # never measured again
    assert p.counts["measured"] == 1
    assert p.sleep_s(now) == 0.0  # nothing measured within the last second: no plan


def test_no_window_for_three_periods_means_no_plan_and_sleep_is_capped():
    p = ReadPacer(PacerConfig(min_measured=1, max_sleep_s=0.01))
    now = window_read(p, 1)
    assert p.sleep_s(now) == pytest.approx(0.01)  # capped
    later = now + 4 * PERIOD_S
    p.done(later, 0.05, int(PERIOD_S * 1e6), PERIOD_S, 1)  # data, but no new window: a gap
    assert p.sleep_s(later) == 0.0


def test_a_simulated_vehicle_is_read_once_a_window_and_never_late_by_more_than_the_margin():
    """Bursts every 10 ms (two IMU samples each, a window completed every other burst), the
    link's delay 2-3 ms with rare 6 ms tails, an event loop as the daemon's: sleep as planned,
    then wait until something is there, read everything that came."""
    rng = random.Random(7)
    margin = 0.001
    p = ReadPacer(PacerConfig(margin_s=margin))
    bursts = []  # (arrival s, window usec or None)
    for i in range(1, 1001):
        tail = 0.006 if rng.random() < 0.02 else rng.uniform(0.002, 0.003)
        bursts.append((i * 0.01 + tail, i * 10_000 if i % 2 == 0 else None))
    bursts.sort()
    now, i, window, wakes, late = 0.0, 0, None, 0, []
    while i < len(bursts):
        now += p.sleep_s(now)
        waited = max(0.0, bursts[i][0] - now)  # wait for the next datagram if none is there
        now += waited
        wakes += 1
        n = 0
        while i < len(bursts) and bursts[i][0] <= now:
            if bursts[i][1] is not None:
                window = bursts[i][1]
                late.append(now - bursts[i][0])
            i, n = i + 1, n + 1
        p.done(now, waited, window, PERIOD_S, n)
    windows = sum(1 for _, w in bursts if w is not None)
    assert wakes < 1.3 * windows  # per datagram it would be 2 a window
    assert max(late) <= margin + 0.002 + 1e-9  # the link's spread (2-3 ms) plus the margin
    assert sorted(late)[len(late) // 2] <= margin
