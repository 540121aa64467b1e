"""Normal flight: the controller holds a hover at every payload and follows its missions."""

import math

import pytest

from firmware_sim.environment import Environment
from firmware_sim.flight import SETTLE_S, FlightConfig

HOVER_POS_M = 0.5
HOVER_TILT_DEG = 2.0


def _tilt_deg(state) -> float:
    phi, theta, _ = state.euler_rad
    return math.degrees(math.acos(max(-1.0, min(1.0, math.cos(phi) * math.cos(theta)))))


def _settled(run):
    """Samples after the settling time, with the mission's reference at that instant."""
    boot = run.label["boot_time_usec"]
    mission = run.flight.mission
    out = []
    for t_usec, state, *_ in run.samples:
        t = (t_usec - boot) / 1e6
        if t >= SETTLE_S:
            out.append((t, state, mission.reference_pos(t)))
    return out


@pytest.mark.parametrize("mass_kg", [1.4, 1.82, 0.98])
def test_calm_hover_holds_position_and_level(sim, mass_kg):
    cfg = FlightConfig(mission="hover", duration_s=15.0, environment=Environment(mass_kg=mass_kg))
    run = sim(cfg)
    stats = run.flight.stats
    assert run.label["mass_kg"] == mass_kg
    assert stats.end_s == pytest.approx(15.0)
    assert stats.ground_contact_s is None
    assert stats.max_track_err_m <= HOVER_POS_M
    assert stats.max_tilt_deg <= HOVER_TILT_DEG
    # the same, from the truth at every IMU sample (the statistics sample at 50 Hz only)
    settled = _settled(run)
    assert len(settled) >= 11 * 200
    worst_err = max(math.dist(ref, s.pos_ned_m) for _, s, ref in settled)
    worst_tilt = max(_tilt_deg(s) for _, s, _ in settled)
    assert worst_err <= HOVER_POS_M, f"hover position error {worst_err:.3f} m"
    assert worst_tilt <= HOVER_TILT_DEG, f"hover tilt {worst_tilt:.2f} deg"
    # and it is a hover: the vehicle stays airborne the whole time
    assert all(not s.on_ground and s.height_agl_m > 3.0 for _, s, *_ in run.samples)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_velocity_mission_flies_with_bounded_tilt(sim, seed):
    cfg = FlightConfig(mission="velocity", duration_s=20.0, seed=seed)  # drawn wind and mass
    run = sim(cfg)
    stats = run.flight.stats
    assert stats.end_s == pytest.approx(20.0)
    assert stats.n_track > 0
    assert stats.ground_contact_s is None
    assert stats.max_tilt_deg < 45.0
    # it really flew somewhere: the reference and the vehicle both moved several metres
    start = run.samples[0][1].pos_ned_m
    travelled = max(
        math.hypot(s.pos_ned_m[0] - start[0], s.pos_ned_m[1] - start[1]) for _, s, *_ in run.samples
    )
    assert travelled > 5.0
    # and the hook's truth agrees with the statistics (the hook sees every IMU sample)
    worst_tilt = max(_tilt_deg(s) for _, s, _ in _settled(run))
    assert worst_tilt < 45.0


WAYPOINT_SEEDS = [0, 1, 2, 3]


@pytest.mark.parametrize("seed", WAYPOINT_SEEDS)
def test_waypoints_in_wind_and_turbulence_track_within_2m(sim, seed):
    env = Environment(wind_speed_ms=8.0, turbulence_severity=2)  # moderate, as the issue asks
    cfg = FlightConfig(mission="waypoints", duration_s=30.0, seed=seed, environment=env)
    run = sim(cfg)
    stats = run.flight.stats
    assert stats.end_s == pytest.approx(30.0)
    assert stats.ground_contact_s is None
    assert stats.max_track_err_m <= 2.0, f"max tracking error {stats.max_track_err_m:.2f} m"


@pytest.mark.parametrize("severity", [-1, 4])
def test_unknown_turbulence_level_is_a_config_error(severity):
    from firmware_sim.errors import ConfigError
    from firmware_sim.flight import Flight
    from firmware_sim.mavlink_out import Streamer

    with pytest.raises(ConfigError):
        cfg = FlightConfig(duration_s=1.0, environment=Environment(turbulence_severity=severity))
        flight = Flight(cfg)
        flight.run(Streamer(cfg.imu_hz, flight.physics_hz))


def test_aggressive_mission_banks_hard_without_overshooting_45_degrees(sim):
    """Hard accelerations, reversals and yaw changes bank the vehicle to its 40° limit; the shaped
    attitude target keeps the overshoot small (before the shaping, this flight reached 55.6°)."""
    env = Environment(wind_speed_ms=8.0, wind_from_deg=180.0, turbulence_severity=2)
    cfg = FlightConfig(mission="aggressive", duration_s=30.0, seed=2, environment=env)
    run = sim(cfg)
    stats = run.flight.stats
    assert stats.ground_contact_s is None
    assert 30.0 < stats.max_tilt_deg < 45.0, f"max tilt {stats.max_tilt_deg:.1f} deg"


@pytest.mark.parametrize("seed", [4, 6])
def test_takeoff_land_touches_down_within_the_flight(sim, seed):
    cfg = FlightConfig(mission="takeoff_land", duration_s=40.0, seed=seed)  # drawn wind and mass
    run = sim(cfg)
    stats = run.flight.stats
    assert stats.ground_contact_s is None
    assert stats.landed_s is not None and stats.landed_s < 40.0 - 1.0
    assert stats.end_s == pytest.approx(stats.landed_s + 1.0, abs=0.01)  # it stops 1 s after
    assert max(-s.pos_ned_m[2] for _, s, *_ in run.samples) > 4.0  # it really flew


@pytest.mark.parametrize("mission", ["velocity", "aggressive"])
def test_velocity_missions_level_off_at_the_floor(mission):
    """A velocity leg aimed below ``MIN_ALT_M`` is braked and levelled off there (before, about
    one velocity mission in 100 had its reference under the ground, and family members of low
    thrust-to-weight touched down in normal flight)."""
    import numpy as np

    from firmware_sim.missions import MIN_ALT_M, make_mission

    lowest = []
    for seed in range(150):
        m = make_mission(mission, np.random.default_rng(seed), 120.0)
        lowest.append(float((-m.reference[:, 2]).min()))
    assert min(lowest) >= MIN_ALT_M - 0.01
    assert sum(h < MIN_ALT_M + 0.5 for h in lowest) >= 3  # the floor was reached, not avoided
