"""One simulated flight: JSBSim airframe, rotors, flight controller, mission, wind, two IMUs, an
optional fault and the MAVLink streamer, stepped together at a fixed physics rate.

Vehicle time (``time_usec`` since boot) is the clock of everything; the fault's truth is kept for
the label only and never reaches the MAVLink stream.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from firmware_sim import __version__
from firmware_sim.airframe import Airframe, AirframeSpec, TrueState
from firmware_sim.airframe_xml import fixed_mass_kg
from firmware_sim.controller import FlightController
from firmware_sim.design import VehicleModel, build
from firmware_sim.environment import Environment, WindField, turbulence_w20_ms
from firmware_sim.errors import ConfigError, SimulationError
from firmware_sim.faults import FaultSpec
from firmware_sim.imu import (
    EARTH_FIELD_NED_GAUSS,
    ImuModel,
    ImuSample,
    ImuSpec,
    body_from_ned,
    body_from_ned_block,
)
from firmware_sim.imu_vehicle import ImuTiming, VehicleImuModel
from firmware_sim.mavlink_out import Streamer, Telemetry
from firmware_sim.missions import Mission, make_mission
from firmware_sim.motors import AVIONICS_CURRENT_A, Battery, MotorConfig, MotorSet
from firmware_sim.rotors import Rotors
from firmware_sim.vehicle import Vehicle, resolve_vehicle

GRAVITY_MSS = 9.80665
IMU_HZ_RANGE = (25.0, 1000.0)
MAX_DURATION_S = 4 * 3600.0  # the daemon's soak tests fly an hour and more
SETTLE_S = 3.0  # hover/tracking statistics start after this much flight
POST_LOSS_S = 3.0  # a flight with a propeller loss ends this long after onset ...
POST_IMPACT_S = 0.3  # ... or this long after it hits the ground
POST_PARTIAL_S = 10.0
OUTER_LOOP_HZ = 100.0  # position/velocity loops; attitude, rate and mixer run every physics step
IMU_BLOCK = 1024  # IMU samples computed at once when nothing needs them live (a recording)
# MAVLink enums used in telemetry (common.xml)
LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 1, 2, 3, 4
MODE_STABILIZE, MODE_AUTO, MODE_LAND = 0, 3, 9  # ArduCopter's numbers, for familiarity


@dataclass(frozen=True)
class FlightConfig:
    """Everything that defines a flight; the same config and seed give the same samples."""

    mission: str = "hover"
    duration_s: float = 30.0
    fault: FaultSpec = field(default_factory=FaultSpec)
    seed: int = 0
    imu_hz: float | None = 200.0  # None: the vehicle's own rate (200 Hz for the f450)
    wind_ms: float | None = None  # None: drawn from the seed with turbulence and gusts
    environment: Environment | None = None  # overrides the drawn one entirely
    imu_spec: ImuSpec | None = None
    system_id: int = 1
    motor: MotorConfig = field(default_factory=MotorConfig)  # output stage, ESC, spreads
    boot_time_usec: int | None = None  # vehicle time at flight start; None: drawn (15-120 s)
    # a preset's name, "random" (drawn from the seed), "random:N" (family member N) or a Vehicle
    vehicle: str | Vehicle = "f450"

    def validate(self) -> None:
        lo, hi = IMU_HZ_RANGE
        if self.imu_hz is not None and not lo <= self.imu_hz <= hi:
            raise ConfigError(f"IMU rate {self.imu_hz:g} Hz: expected {lo:g}..{hi:g}")
        if not 0.5 <= self.duration_s <= MAX_DURATION_S:
            raise ConfigError(f"duration {self.duration_s:g} s: expected 0.5..{MAX_DURATION_S:g}")
        if self.wind_ms is not None and not 0.0 <= self.wind_ms <= 20.0:
            raise ConfigError(f"wind {self.wind_ms:g} m/s: expected 0..20")
        onset = self.fault.onset_s
        if onset is not None and not 0.0 <= onset < self.duration_s:
            raise ConfigError(f"fault onset {onset:g} s: must lie within the flight (0..duration)")
        if not 1 <= self.system_id <= 255:
            raise ConfigError("system id must be 1..255")
        if self.boot_time_usec is not None and not 0 <= self.boot_time_usec < 2**62:
            raise ConfigError(f"boot time {self.boot_time_usec} us: expected 0 or more")
        self.motor.validate()


def physics_rate_hz(imu_hz: float) -> float:
    """At least 400 Hz, and an integer multiple of the IMU rate."""
    return imu_hz * math.ceil(400.0 / imu_hz) if imu_hz < 400.0 else float(imu_hz)


@dataclass
class FlightStats:
    """What the flight did, for the label and the campaign's checks."""

    max_tilt_deg: float = 0.0
    max_track_err_m: float = 0.0
    sum_track_err_m: float = 0.0
    n_track: int = 0
    ground_contact_s: float | None = None  # first touch outside take-off and landing
    landed_s: float | None = None
    end_s: float = 0.0
    imu_samples: int = 0

    def as_dict(self) -> dict[str, Any]:
        mean = self.sum_track_err_m / self.n_track if self.n_track else 0.0
        return {
            "max_tilt_deg": round(self.max_tilt_deg, 3),
            "max_track_err_m": round(self.max_track_err_m, 4),
            "mean_track_err_m": round(mean, 4),
            "ground_contact_s": self.ground_contact_s,
            "landed_s": None if self.landed_s is None else round(self.landed_s, 4),
            "duration_s": round(self.end_s, 4),
            "imu_samples": self.imu_samples,
        }


SampleHook = Callable[[int, TrueState, ImuSample, ImuSample], None]


class Flight:
    """Build with a config, then ``run`` it into a streamer's sinks."""

    def __init__(self, config: FlightConfig) -> None:
        config.validate()
        self.config = config
        vehicle = config.vehicle
        if not isinstance(vehicle, Vehicle):
            vehicle = resolve_vehicle(vehicle, config.seed)
        self.vehicle = vehicle
        self.model: VehicleModel = build(vehicle)
        self.imu_hz = float(config.imu_hz or vehicle.imu_hz or 200.0)
        config = replace(config, imu_hz=self.imu_hz)
        config.validate()
        self.config = config
        seeds = np.random.SeedSequence(config.seed).spawn(8)
        rng = [np.random.default_rng(s) for s in seeds]
        nominal, payload = vehicle.mass_kg, vehicle.payload_range
        environment = config.environment or (
            Environment.draw(rng[0], config.wind_ms, nominal, payload)
            if config.wind_ms is None or config.wind_ms > 0
            else Environment.calm(0.0, round(nominal * float(rng[0].uniform(*payload)), 3))
        )
        if environment.mass_kg is None:
            environment = replace(environment, mass_kg=nominal)
        self.environment = environment
        self.mission: Mission = make_mission(config.mission, rng[1], config.duration_s)
        self.fault = self._onset(config.fault, rng[2])
        self.boot_usec = int(rng[3].integers(15_000_000, 120_000_000))
        if config.boot_time_usec is not None:
            self.boot_usec = config.boot_time_usec
        self.turbulence_seed = int(rng[3].integers(1, 2**31 - 1))
        self.physics_hz = physics_rate_hz(config.imu_hz)
        model = self.model
        self.motor_config = motor = model.motor_config(config.motor)
        motor.validate()
        # the motors as built and the battery: drawn from their own stream, so that adding them
        # left every other draw of a seed (environment, mission, fault, IMUs, wind) as it was
        self.motor_set = MotorSet.draw(rng[7], motor)
        self.battery = Battery.draw(rng[7], motor)
        self.rotors = Rotors(
            model.geometry, model.rotor, self.motor_set, vehicle.mass_kg, model.hub_height_m
        )
        self.controller = FlightController(self.rotors, model.controller, motor=motor)
        self._outputs_label: dict[str, Any] | None = None
        hover_w = self.rotors.speed_for_thrust(environment.mass_kg * GRAVITY_MSS / 4.0)
        self.imus = self._make_imus(rng[4], rng[5], hover_w)
        # the logger's time stamps: their own stream (none for the f450: no jitter, no drops)
        self.imu_timing = (
            ImuTiming(
                np.random.default_rng([config.seed, 0x1A7]),
                config.imu_hz,
                vehicle.imu_jitter_us,
                vehicle.imu_drop_rate,
            )
            if vehicle.imu_jitter_us or vehicle.imu_drop_rate
            else None
        )
        self.wind = WindField(self.environment, rng[6], config.duration_s)
        self.stats = FlightStats()

    def _make_imus(self, rng0: np.random.Generator, rng1: np.random.Generator, hover_w: float):
        """The two IMUs: the F450's model, or the vehicle's with filters and harmonics."""
        v, cfg = self.vehicle, self.config
        hz = cfg.imu_hz
        assert hz is not None
        spec = cfg.imu_spec if (cfg.imu_spec is not None or v.bundled) else self.model.imu_spec()
        if not v.imu_extras:
            return (
                ImuModel(rng0, hz, hover_w, spec, 35.0),
                ImuModel(rng1, hz, hover_w, spec, 38.0),
            )
        kw = {
            "scale_error": v.scale_error,
            "blade_pass_ratio": v.blade_pass_ratio,
            "frame_hz": v.frame_hz,
            "frame_damping": v.frame_damping,
            "gyro_filter_hz": v.gyro_filter_hz,
            "accel_filter_hz": v.accel_filter_hz,
        }
        spec = spec or ImuSpec()
        return (
            VehicleImuModel(rng0, hz, hover_w, spec, 35.0, **kw),
            VehicleImuModel(rng1, hz, hover_w, spec, 38.0, **kw),
        )

    def _onset(self, fault: FaultSpec, rng: np.random.Generator) -> FaultSpec:
        """Fix a random onset: airborne, at least 3 s in, in any phase of the mission."""
        if fault.kind == "none" or fault.onset_s is not None:
            return fault
        times = [
            t
            for t in np.arange(SETTLE_S, self.config.duration_s - 1.0, 0.05)
            if self.mission.phase(t) in ("takeoff", "mission", "land")
            and -self.mission.reference_pos(t)[2] > 2.0
        ]
        if not times:
            raise ConfigError("no airborne time in this flight to inject the fault; fly longer")
        onset = float(times[int(rng.integers(len(times)))]) + float(rng.uniform(0.0, 0.05))
        return FaultSpec(fault.kind, fault.motors, fault.thrust_factor, round(onset, 4))

    # --- the loop ------------------------------------------------------------------------------
    def run(
        self,
        streamer: Streamer,
        link: Any | None = None,
        realtime: bool = False,
        on_sample: SampleHook | None = None,
        should_stop: Callable[[], bool] | None = None,
    ) -> dict[str, Any]:
        """Fly to the end; return the label (truth) of the flight.

        With no link, no pacing and no ``on_sample`` nothing needs an IMU sample the moment it is
        taken, so the IMU inputs are gathered and the samples computed ``IMU_BLOCK`` at a time
        (``ImuModel.sample_block``); the streamer holds what follows them back until then, and
        the sinks get the same bytes in the same order."""
        cfg = self.config
        env = self.environment
        hz = self.physics_hz
        dt = 1.0 / hz
        v = self.vehicle
        spec = (
            AirframeSpec()
            if v.bundled
            else AirframeSpec(fixed_mass_kg(v), v.leg_m, v, self.model.inertia_kgm2)
        )
        af = Airframe(hz, env.mass_kg, self.turbulence_seed, spec)
        mission = self.mission
        af.initialise(0.0 if mission.on_ground else -mission.start_pos[2], mission.start_yaw)
        af.set_turbulence(turbulence_w20_ms(env.turbulence_severity, env.wind_speed_ms))
        rotors, fc, imu0, imu1 = self.rotors, self.controller, self.imus[0], self.imus[1]
        armed = not mission.on_ground
        if armed:
            rotors.set_hover(env.mass_kg * GRAVITY_MSS)
        fault = self.fault
        onset_s = fault.onset_s if fault.kind != "none" else None
        onset_step = math.inf if onset_s is None else math.ceil(onset_s * hz - 1e-9)
        fault_health = fault.health()
        stats = self.stats
        end_s = cfg.duration_s
        impact_s: float | None = None
        stop_hold = 0.0
        # the motor chain: the autopilot's PWM, the ESC's duty (taken at the ESC's own rate) and
        # the battery's voltage under the last step's load
        motor = self.motor_config
        pwm = fc.disarmed()
        pwm_lo = motor.pwm_min_us
        duty_per_us = 1.0 / (motor.pwm_max_us - motor.pwm_min_us)
        duty = [0.0, 0.0, 0.0, 0.0]
        esc_every_step = motor.esc_hz >= hz
        esc_period_usec = 1e6 / motor.esc_hz
        esc_next_usec = 0.0
        battery = self.battery
        ocv, r_batt = battery.open_circuit_v, battery.resistance_ohm
        bus_a = AVIONICS_CURRENT_A
        volts = ocv - r_batt * bus_a
        charge_as = 0.0
        output_rate_hz = streamer.output_rate_hz()
        state = af.state()
        wall0 = time.monotonic()
        step_usec = 1e6 / hz
        wind_every = max(1, round(hz / 100))
        poll_every = max(1, round(hz / 100))
        stat_every = max(1, round(hz / 50))
        telemetry_every = max(1, round(hz / 250))
        outer_every = max(1, round(hz / OUTER_LOOP_HZ))
        k = 0
        # hot-loop bindings: this loop runs at the physics rate in every campaign flight
        af_step, af_state, set_loads = af.step, af.state, af.set_rotor_loads
        rotor_step, imu_due, send_imu = rotors.step, streamer.imu_due, streamer.send_imu
        out_due, send_out = streamer.outputs_due, streamer.send_outputs
        fc_update = fc.update
        outer_dt = outer_every * dt
        boot_usec = self.boot_usec
        vib = _vib_gain(rotors.health)
        phase = mission.phase(0.0)
        timing = self.imu_timing
        block = None if (link is not None or realtime or on_sample is not None) else _ImuInputs()
        while True:
            t = k * dt
            if k >= onset_step:
                rotors.health = list(fault_health)  # enforced every step: nothing can undo it
                if k == onset_step:
                    vib = _vib_gain(rotors.health)
            outer = k % outer_every == 0
            if outer:
                phase = mission.phase(t)
            # arming, take-off and landing logic
            if not armed and phase == "takeoff":
                armed = True
                fc.reset()
            if phase == "ground":
                pwm = fc.idle() if (mission.on_ground and t > 0.5) else fc.disarmed()
                if mission.on_ground and t > 0.5:
                    armed = True
            elif armed:
                pwm = fc_update(
                    dt,
                    mission.setpoint(t) if outer else None,
                    state.pos_ned_m,
                    state.vel_ned_ms,
                    state.euler_rad,
                    state.rate_body_rads,
                    not state.on_ground or phase != "takeoff",
                    outer_dt,
                )
                if phase == "land" and state.on_ground and abs(state.vel_ned_ms[2]) < 0.3:
                    armed = False
                    stats.landed_s = t
                    pwm = fc.disarmed()
            else:
                pwm = fc.disarmed()
            if esc_every_step or k * step_usec >= esc_next_usec:
                p0, p1, p2, p3 = pwm  # the ESCs are calibrated to the autopilot's PWM range
                duty = [
                    (p0 - pwm_lo) * duty_per_us,
                    (p1 - pwm_lo) * duty_per_us,
                    (p2 - pwm_lo) * duty_per_us,
                    (p3 - pwm_lo) * duty_per_us,
                ]
                if not esc_every_step:
                    esc_next_usec += esc_period_usec
            bus_a = rotors.bus_current_a + AVIONICS_CURRENT_A
            volts = ocv - r_batt * bus_a
            rotors.supply_v = volts
            charge_as += bus_a * dt
            set_loads(rotor_step(duty, dt, state.air_body_ms, state.rate_body_rads))
            if k % wind_every == 0:
                af.set_wind_ned(self.wind.at(t))
            af_step()
            k += 1
            t = k * dt
            state = af_state()
            if impact_s is not None and not _plausible(state):
                break  # JSBSim's ground reactions after a hard crash: the flight is over
            t_usec = boot_usec + round(k * step_usec)
            if block is not None and imu_due(t_usec):
                if timing is None:
                    streamer.defer_imu(t_usec, block.n)
                    stats.imu_samples += 1
                else:
                    jitter_us, dropped = timing.next()
                    if dropped:
                        streamer.skip_imu(t_usec)
                    else:
                        streamer.defer_imu(t_usec, block.n, t_usec + jitter_us)
                        stats.imu_samples += 1
                block.add(state, rotors, vib)
                if block.n == IMU_BLOCK:
                    block.flush(imu0, imu1, streamer)
            elif imu_due(t_usec):
                field = body_from_ned(state.euler_rad, EARTH_FIELD_NED_GAUSS)
                sf, rate, speeds = (
                    state.specific_force_body_mss,
                    state.rate_body_rads,
                    rotors.speed_rads,
                )
                blade = rotors.phase_rad
                if timing is None:
                    s0 = imu0.sample(t_usec, sf, rate, field, speeds, blade, vib)
                    s1 = imu1.sample(t_usec, sf, rate, field, speeds, blade, vib)
                    send_imu(t_usec, s0, s1)
                    stats.imu_samples += 1
                    if on_sample is not None:
                        on_sample(t_usec, state, s0, s1)
                else:  # a logger's jittered stamps and dropped samples (the filters run on)
                    jitter_us, dropped = timing.next()
                    stamp = t_usec + jitter_us
                    s0 = imu0.sample(stamp, sf, rate, field, speeds, blade, vib)
                    s1 = imu1.sample(stamp, sf, rate, field, speeds, blade, vib)
                    if dropped:
                        streamer.skip_imu(t_usec)
                    else:
                        send_imu(t_usec, s0, s1, stamp)
                        stats.imu_samples += 1
                        if on_sample is not None:
                            on_sample(stamp, state, s0, s1)
            if out_due(t_usec):
                send_out(t_usec, pwm)
            if k % telemetry_every == 0 and streamer.telemetry_due(t_usec):
                tel = self._telemetry(state, phase, armed, volts, bus_a)
                streamer.send_telemetry(t_usec, tel)
            if k % stat_every == 0:
                battery.drain(charge_as)
                charge_as = 0.0
                ocv = battery.open_circuit_v
                if volts < battery.min_v:
                    battery.min_v = volts
                if not math.isfinite(state.pos_ned_m[2] + state.rate_body_rads[0]):
                    raise SimulationError(f"JSBSim state became non-finite at t={t:.3f} s")
                if k < onset_step:
                    self._track(state, phase, t)
            if link is not None and k % poll_every == 0:
                while (msg := link.recv_msg()) is not None:
                    streamer.handle(msg, t_usec)
            if realtime and k % poll_every == 0:
                lag = wall0 + t - time.monotonic()
                if lag > 0:
                    time.sleep(lag)
            # when to stop
            if k >= onset_step:
                post = POST_PARTIAL_S if fault.kind == "partial" else POST_LOSS_S
                end_s = min(end_s, (onset_s or 0.0) + post)
                if impact_s is None and state.on_ground:
                    impact_s = t
                    end_s = min(end_s, t + POST_IMPACT_S)
            if stats.landed_s is not None:
                stop_hold += dt
                if stop_hold >= 1.0:
                    break
            if t >= end_s - 1e-9 or (
                should_stop is not None and k % poll_every == 0 and should_stop()
            ):
                break
        if block is not None:
            block.flush(imu0, imu1, streamer)
        stats.end_s = t
        outputs = streamer.outputs_label()
        outputs["rate_hz_end"] = outputs["rate_hz"]  # rate requests may have changed it
        outputs["rate_hz"] = round(output_rate_hz, 6)
        self._outputs_label = outputs
        return self.label(impact_s)

    def _track(self, state: TrueState, phase: str, t: float) -> None:
        """Tilt and tracking statistics of normal flight (before any fault)."""
        stats = self.stats
        phi, theta, _ = state.euler_rad
        if phase == "ground":
            return
        if state.on_ground and phase == "mission" and stats.ground_contact_s is None:
            stats.ground_contact_s = round(t, 4)
        if t < SETTLE_S or phase != "mission":
            return
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(phi) * math.cos(theta)))))
        stats.max_tilt_deg = max(stats.max_tilt_deg, tilt)
        ref = self.mission.reference_pos(t)
        err = math.dist(ref, state.pos_ned_m)
        stats.max_track_err_m = max(stats.max_track_err_m, err)
        stats.sum_track_err_m += err
        stats.n_track += 1

    def _telemetry(
        self, state: TrueState, phase: str, armed: bool, volts: float, current_a: float
    ) -> Telemetry:
        landed = {
            "ground": LANDED_ON_GROUND,
            "landed": LANDED_ON_GROUND,
            "takeoff": LANDED_TAKEOFF,
            "land": LANDED_LANDING,
        }.get(phase, LANDED_IN_AIR)
        if phase == "land" and not armed:
            landed = LANDED_ON_GROUND
        mode = {"ground": MODE_STABILIZE, "land": MODE_LAND}.get(phase, MODE_AUTO)
        return Telemetry(
            armed=armed,
            mode=mode,
            landed_state=landed,
            pos_ned_m=state.pos_ned_m,
            vel_ned_ms=state.vel_ned_ms,
            euler_rad=state.euler_rad,
            rate_body_rads=state.rate_body_rads,
            battery_v=volts,
            battery_a=current_a,
            battery_pct=100.0 * self.battery.soc,
        )

    def motors_label(self) -> dict[str, Any]:
        """The output stage's parameters and each motor's drawn coefficients (motor 1 first)."""
        m = self.motor_set
        stage = {
            k: v for k, v in self.motor_config.as_dict().items() if not k.startswith("battery")
        }
        return {
            **stage,
            "nominal_max_thrust_n": round(self.controller.curve.max_thrust_n, 5),
            "thrust_factor": list(m.thrust_factor),
            "torque_factor": list(m.torque_factor),
            "inertia_factor": list(m.inertia_factor),
            "time_constant_s": [round(x, 6) for x in self.rotors.time_constants_s()],
        }

    def imu_label(self) -> dict[str, Any]:
        """The IMUs as flown: rate, the logger's jitter and drops, filters, and each IMU's draws."""
        v, t = self.vehicle, self.imu_timing
        imus = []
        for imu in self.imus:
            d = (
                imu.label()
                if isinstance(imu, VehicleImuModel)
                else {
                    "accel_bias_mss": [round(x, 5) for x in imu.accel_bias],
                    "gyro_bias_rads": [round(x, 6) for x in imu.gyro_bias],
                    "imbalance": [round(x, 4) for x in imu.imbalance],
                }
            )
            imus.append(d)
        spec = self.imus[0].spec
        return {
            "rate_hz": self.imu_hz,
            "jitter_us": v.imu_jitter_us if t else 0.0,
            "drop_rate": v.imu_drop_rate if t else 0.0,
            "dropped": t.dropped if t else 0,
            "gyro_filter_hz": v.gyro_filter_hz,
            "accel_filter_hz": v.accel_filter_hz,
            "accel_noise_mss": spec.accel_noise_mss,
            "gyro_noise_rads": spec.gyro_noise_rads,
            "vib_accel_mss": spec.vib_accel_mss,
            "vib_gyro_rads": spec.vib_gyro_rads,
            "units": imus,
        }

    def label(self, impact_s: float | None = None) -> dict[str, Any]:
        """The flight's truth: fault, onset (vehicle time), mission, environment, seed, versions."""
        f = self.fault
        onset_usec = (
            None
            if f.kind == "none" or f.onset_s is None
            else self.boot_usec
            + round(math.ceil(f.onset_s * self.physics_hz - 1e-9) * 1e6 / self.physics_hz)
        )
        return {
            "format": "fdid-flight-label/1",
            "fault": {
                "kind": f.kind,
                "motors": list(f.motors),
                "thrust_factor": f.thrust_factor
                if f.kind == "partial"
                else (0.0 if f.kind == "prop_loss" else 1.0),
                "onset_s": f.onset_s,
                "onset_time_usec": onset_usec,
                "label": f.label,
            },
            "mission": self.mission.name,
            "duration_s": self.config.duration_s,
            "environment": self.environment.as_dict(),
            "wind_ms": self.environment.wind_speed_ms,
            "mass_kg": self.environment.mass_kg,
            "seed": self.config.seed,
            "imu_hz": self.config.imu_hz,
            "physics_hz": self.physics_hz,
            "boot_time_usec": self.boot_usec,
            "system_id": self.config.system_id,
            "impact_s": None if impact_s is None else round(impact_s, 4),
            "outputs": self._outputs_label,
            "motors": self.motors_label(),
            "battery": {
                "soc_range": list(self.motor_config.battery_soc_range),
                "resistance_range_ohm": list(self.motor_config.battery_resistance_range_ohm),
                **self.battery.as_dict(),
            },
            "vehicle": {**self.vehicle.as_dict(), "derived": self.model.as_dict()},
            "imu": self.imu_label(),
            "stats": self.stats.as_dict(),
            "simulator": {"firmware_sim": __version__, "jsbsim": _jsbsim_version()},
        }


class _ImuInputs:
    """What the IMUs read at each instant of a block, gathered as flat lists until ``flush``."""

    def __init__(self) -> None:
        self._clear()

    def _clear(self) -> None:
        self.n = 0
        self._sf: list[float] = []
        self._rate: list[float] = []
        self._euler: list[float] = []
        self._speed: list[float] = []
        self._phase: list[float] = []
        self._vib: list[float] = []

    def add(self, state: TrueState, rotors: Rotors, vib: list[float]) -> None:
        self._sf.extend(state.specific_force_body_mss)
        self._rate.extend(state.rate_body_rads)
        self._euler.extend(state.euler_rad)
        self._speed.extend(rotors.speed_rads)
        self._phase.extend(rotors.phase_rad)
        self._vib.extend(vib)
        self.n += 1

    def flush(self, imu0: ImuModel, imu1: ImuModel, streamer: Streamer) -> None:
        """Both IMUs' samples of the block, and the streamer's held messages written."""
        if self.n:
            n = self.n
            sf = np.array(self._sf).reshape(n, 3)
            rate = np.array(self._rate).reshape(n, 3)
            field = body_from_ned_block(np.array(self._euler).reshape(n, 3), EARTH_FIELD_NED_GAUSS)
            speed = np.array(self._speed).reshape(n, 4)
            phase = np.array(self._phase).reshape(n, 4)
            vib = np.array(self._vib).reshape(n, 4)
            s0 = imu0.sample_block(sf, rate, field, speed, phase, vib)
            s1 = imu1.sample_block(sf, rate, field, speed, phase, vib)
            streamer.flush_imu(s0, s1)
        self._clear()


def _plausible(state: TrueState) -> bool:
    """Rates and speeds a wrecked airframe can still have; beyond them JSBSim's contact model
    has broken down after an impact and nothing more is worth recording."""
    return (
        max(abs(v) for v in state.rate_body_rads) < 30.0
        and max(abs(v) for v in state.vel_ned_ms) < 60.0
        and max(abs(v) for v in state.specific_force_body_mss) < 400.0
    )


def _vib_gain(health: list[float]) -> list[float]:
    """A damaged propeller shakes more; a lost one not at all."""
    return [0.0 if h <= 0.0 else (1.0 if h >= 1.0 else 1.0 + 6.0 * (1.0 - h)) for h in health]


def _jsbsim_version() -> str:
    import jsbsim

    return str(jsbsim.__version__)
