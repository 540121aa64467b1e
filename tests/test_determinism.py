"""The same config and seed give the same flight, byte for byte; another seed gives another."""

import pytest

from firmware_sim.flight import Flight, FlightConfig
from firmware_sim.mavlink_out import Streamer, TlogWriter


def _record(path, seed, duration_s=4.0, **kw):
    cfg = FlightConfig(mission="velocity", duration_s=duration_s, seed=seed, wind_ms=None, **kw)
    flight = Flight(cfg)
    streamer = Streamer(cfg.imu_hz, flight.physics_hz)
    writer = TlogWriter(path)
    streamer.sinks.append(writer)
    try:
        label = flight.run(streamer)
    finally:
        writer.close()
    return path.read_bytes(), label


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    d = tmp_path_factory.mktemp("determinism")
    return {
        "a": _record(d / "a.tlog", 11),
        "b": _record(d / "b.tlog", 11),
        "c": _record(d / "c.tlog", 12),
    }


def test_same_seed_same_bytes(flights):
    (a, label_a), (b, label_b) = flights["a"], flights["b"]
    assert len(a) > 10_000
    assert a == b
    assert label_a == label_b


def test_drawn_environment_is_not_calm(flights):
    """wind_ms=None draws the wind (and the mass) from the seed: the flights differ in their air."""
    env_a = flights["a"][1]["environment"]
    env_c = flights["c"][1]["environment"]
    assert env_a != env_c
    assert flights["a"][1]["boot_time_usec"] != flights["c"][1]["boot_time_usec"]


def test_other_seed_other_bytes(flights):
    a, c = flights["a"][0], flights["c"][0]
    assert a != c
    # not just the boot time: the IMU payloads differ too (compare past the first records)
    assert a[len(a) // 2 : len(a) // 2 + 4096] != c[len(c) // 2 : len(c) // 2 + 4096]


def test_fault_flights_are_deterministic(tmp_path):
    from firmware_sim.faults import parse_prop_loss

    fault = parse_prop_loss("2+4")  # random onset, drawn from the seed
    a, la = _record(tmp_path / "a.tlog", 5, 6.0, fault=fault)
    b, lb = _record(tmp_path / "b.tlog", 5, 6.0, fault=fault)
    assert a == b
    assert la == lb
    assert la["fault"]["onset_s"] is not None
