"""The physics of a propeller loss, in the first few hundred milliseconds: each lost motor tips and
yaws the vehicle the right way (Quad-X 1 FR, 2 RL, 3 FL, 4 RR; body FRD; motors 1 and 2 turn CCW),
and a lost propeller gives no thrust from its onset on."""

import statistics

import pytest

from firmware_sim.environment import Environment
from firmware_sim.faults import PROP_LOSS_CLASSES, parse_partial, parse_prop_loss
from firmware_sim.flight import FlightConfig

ONSET_S = 5.0


@pytest.fixture(scope="module")
def loss(sim, ideal_imu):
    """``loss("1+3")``: a calm 1.4 kg hover that loses those propellers at 5 s (ideal IMU)."""

    def fly(motors: str):
        cfg = FlightConfig(
            mission="hover",
            duration_s=10.0,
            fault=parse_prop_loss(motors, onset_s=ONSET_S),
            environment=Environment(),
            imu_spec=ideal_imu,
        )
        return sim(cfg)

    return fly


def _mean(samples, pick):
    assert samples, "no samples in the window"
    return statistics.fmean(pick(s) for s in samples)


def _truth_rate(i):
    return lambda s: s[1].rate_body_rads[i]


def _imu_rate(i):
    return lambda s: s[2].gyro_rads[i]


# sign of the roll rate p and the pitch rate q in the first 60 ms (FRD: p > 0 rolls right,
# q > 0 pitches nose up). A lost right motor drops the right side; a lost front motor the nose.
SINGLE = {1: (+1, -1), 2: (-1, +1), 3: (-1, -1), 4: (+1, +1)}


@pytest.mark.parametrize("motor", [1, 2, 3, 4])
def test_single_loss_rolls_and_pitches_toward_the_lost_motor(loss, motor):
    run = loss(str(motor))
    early = run.window(0.0, 0.060)
    assert len(early) >= 10
    want_p, want_q = SINGLE[motor]
    for source in (_truth_rate, _imu_rate):
        p = _mean(early, source(0))
        q = _mean(early, source(1))
        assert p * want_p > 0.05, f"M{motor} ({source.__name__}): roll rate {p:+.3f} rad/s"
        assert q * want_q > 0.05, f"M{motor} ({source.__name__}): pitch rate {q:+.3f} rad/s"
    # before the onset the vehicle was level and still
    before = run.window(-0.2, 0.0)
    assert abs(_mean(before, _truth_rate(0))) < 0.01
    assert abs(_mean(before, _truth_rate(1))) < 0.01


# motors 1 and 2 turn CCW: their drag torque yaws the body right, so losing one yaws it left (r < 0)
YAW = {1: -1, 2: -1, 3: +1, 4: +1}


@pytest.mark.parametrize("motor", [1, 2, 3, 4])
def test_single_loss_yaws_against_the_lost_rotor(loss, motor):
    run = loss(str(motor))
    around_300ms = run.window(0.25, 0.35)
    for source in (_truth_rate, _imu_rate):
        r = _mean(around_300ms, source(2))
        assert r * YAW[motor] > 0.3, f"M{motor} ({source.__name__}): yaw rate {r:+.3f} rad/s"


def _accel_z(s):
    return s[1].specific_force_body_mss[2]


@pytest.mark.parametrize("motors", ["1+2", "3+4"])
def test_diagonal_pair_loss_stays_level_but_drops(loss, motors):
    run = loss(motors)
    hover_az = _mean(run.window(-0.1, 0.0), _accel_z)
    assert hover_az == pytest.approx(-9.80665, abs=0.1)
    first_200ms = run.window(0.0, 0.2)
    for _, state, *_ in first_200ms:
        phi, theta, _ = state.euler_rad
        assert abs(phi) < 0.035 and abs(theta) < 0.035  # 2°
    first_100ms = run.window(0.0, 0.1)
    rise = max(_accel_z(s) for s in first_100ms) - hover_az
    assert rise > 3.0, f"M{motors}: vertical specific force rose only {rise:.2f} m/s^2 in 100 ms"
    # and the IMU (ideal: quantisation only) reads the same
    imu_rise = max(s[2].accel_mss[2] for s in first_100ms) - hover_az
    assert imu_rise > 3.0
    # a diagonal pair turns the same way: the remaining pair's drag yaws the vehicle
    r = _mean(run.window(0.25, 0.35), _truth_rate(2))
    assert r * (-1 if motors == "1+2" else +1) > 0.3


def test_total_loss_is_free_fall(loss):
    run = loss("1+2+3+4")
    hover_az = _mean(run.window(-0.1, 0.0), _accel_z)
    assert hover_az == pytest.approx(-9.80665, abs=0.1)
    by_100ms = run.window(0.0, 0.1)
    assert min(abs(_accel_z(s)) for s in by_100ms) < 2.0
    # it stays in free fall (only body drag) until well before the ground
    for s in run.window(0.1, 0.3):
        assert abs(_accel_z(s)) < 2.0
        assert abs(s[2].accel_mss[2]) < 2.0
    # the vehicle falls: down velocity grows
    assert run.window(0.3, 0.31)[0][1].vel_ned_ms[2] > 2.0


@pytest.mark.parametrize("motors", PROP_LOSS_CLASSES, ids=lambda m: "M" + "+".join(map(str, m)))
def test_lost_rotor_gives_no_thrust_from_onset_on(sim, ideal_imu, motors):
    """At every IMU sample (the hook) and at every physics step (a wrapper around ``Rotors.step``):
    the lost motors' thrust is exactly 0 from the label's onset on, and not before."""
    from firmware_sim.flight import Flight
    from firmware_sim.mavlink_out import Streamer

    cfg = FlightConfig(
        mission="hover",
        duration_s=10.0,
        fault=parse_prop_loss("+".join(map(str, motors)), onset_s=ONSET_S),
        environment=Environment(),
        imu_spec=ideal_imu,
    )
    flight = Flight(cfg)
    rotors = flight.rotors
    real_step = rotors.step
    steps: list[tuple[float, ...]] = []

    def step(*args, **kwargs):
        loads = real_step(*args, **kwargs)
        steps.append(tuple(rotors.thrust_n))
        return loads

    rotors.step = step  # instance attribute: the flight loop looks it up on each step
    hook_rows = []

    def hook(t_usec, state, s0, s1):
        hook_rows.append((t_usec, tuple(rotors.thrust_n), tuple(rotors.health)))

    label = flight.run(Streamer(cfg.imu_hz, flight.physics_hz), on_sample=hook)
    onset_usec = label["fault"]["onset_time_usec"]
    onset_step = round(ONSET_S * flight.physics_hz)
    lost = [m - 1 for m in motors]
    assert len(steps) > onset_step + 100
    for k, thrust in enumerate(steps):
        for i in lost:
            if k >= onset_step:
                assert thrust[i] == 0.0, f"step {k}: motor {i + 1} thrust {thrust[i]}"
            else:
                assert thrust[i] > 0.5, f"step {k}: motor {i + 1} thrust {thrust[i]} before onset"
    after = [r for r in hook_rows if r[0] > onset_usec]
    assert len(after) > 100
    for t_usec, thrust, health in after:
        assert all(thrust[i] == 0.0 for i in lost), t_usec
        assert list(health) == cfg.fault.health()
    before = [r for r in hook_rows if r[0] <= onset_usec]
    assert before and all(r[2] == (1.0, 1.0, 1.0, 1.0) for r in before)
    assert all(r[1][i] > 0.5 for r in before for i in lost)


def test_partial_loss_scales_that_motor(sim, ideal_imu):
    cfg = FlightConfig(
        mission="hover",
        duration_s=8.0,
        fault=parse_partial("2:0.5", onset_s=ONSET_S),
        environment=Environment(),
        imu_spec=ideal_imu,
    )
    run = sim(cfg)
    assert run.label["fault"]["kind"] == "partial"
    after = [s for s in run.samples if s[0] > run.onset_usec]
    assert after and all(s[5] == (1.0, 0.5, 1.0, 1.0) for s in after)
    # a half-thrust rear-left rotor: the vehicle first rolls left and pitches up, then recovers
    early = run.window(0.0, 0.06)
    assert _mean(early, _truth_rate(0)) < 0.0
    assert _mean(early, _truth_rate(1)) > 0.0
    assert run.label["impact_s"] is None
    assert not any(s[1].on_ground for s in run.samples)
