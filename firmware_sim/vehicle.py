"""The vehicles firmware_sim flies: one table of named quad-X presets and a seeded family of random
airframes that covers what people fly with a companion computer (0.5-5 kg, 5-18" propellers).

A ``Vehicle`` holds only what is chosen or drawn (sizes, masses, ratios, the IMU's character);
``design.py`` derives the physics from it (inertia from the layout, motor and propeller
coefficients, controller gains) and ``airframe_xml.py`` the JSBSim aircraft. The ``f450`` preset is
JSBSim's bundled F450 as shipped (``airframe="F450"``): its numbers here are the bundled ones and
its flights are those of firmware_sim 0.2.0, sample for sample.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from firmware_sim.errors import ConfigError

FAMILY_TAG = 0x7E41  # seeds a family member's draw: np.random.default_rng([member, FAMILY_TAG])
RANDOM_PREFIX = "random:"
# IMU rates real loggers show (ArduPilot stream rates, PX4's 222 Hz, raw logs), and how often
IMU_RATES_HZ = (100.0, 150.0, 200.0, 222.0, 250.0, 300.0, 400.0, 500.0, 800.0, 1000.0)
IMU_RATE_WEIGHTS = (0.10, 0.06, 0.20, 0.10, 0.12, 0.08, 0.14, 0.08, 0.05, 0.07)
CELL_CHOICES = (3, 4, 6, 8, 12)
LIPO_WH_PER_KG = 160.0
CELL_NOMINAL_V = 3.7


@dataclass(frozen=True)
class Vehicle:
    """One quad-X airframe, its motors, battery, frame vibration and IMU (SI; angles in rad)."""

    name: str
    airframe: str = "designed"  # "designed": built from these numbers; "F450": JSBSim's bundled
    mass_kg: float = 1.4  # nominal take-off mass (flights vary the payload, see payload_range)
    arm_m: float = 0.2335  # centre to each motor hub
    prop_in: float = 9.4  # propeller diameter, inches (the DJI 9450's tables, scaled)
    thrust_to_weight: float = 4.49  # full thrust of the four (spin_max, nominal volts) / weight
    motor_tau_s: float = 0.064  # rotor speed time constant about hover
    motor_efficiency: float = 0.75  # back-EMF / supply voltage at full thrust (sets KV and R)
    cells: int = 4  # LiPo cells in series
    battery_ah: float = 5.0
    # the layout that gives the inertia: shares of the mass (the rest is the central body)
    motor_frac: float = 0.2  # four motors with propellers, point masses at the hubs
    arm_frac: float = 0.08  # four arms, rods from the centre to the hubs
    battery_frac: float = 0.3  # a box at the centre
    body_side_m: float = 0.14  # the central body: a square box ...
    body_height_m: float = 0.05  # ... this tall
    leg_m: float = 0.1524  # gear below the CG
    payload_range: tuple[float, float] = (0.7, 1.3)  # take-off mass / nominal, drawn per flight
    # frame vibration at hover: each propeller's imbalance shakes the frame at 1x its speed and,
    # with blade_pass_ratio of that, at 2x; a frame resonance at frame_hz (0: rigid) with
    # frame_damping makes both grow or shrink with rotor speed
    vib_accel_mss: float = 0.6
    vib_gyro_rads: float = math.radians(1.5)
    blade_pass_ratio: float = 0.0
    frame_hz: float = 0.0
    frame_damping: float = 0.1
    # the IMU: rate (None: the flight's --imu-hz), time-stamp jitter (1-sigma), dropped share,
    # on-board low-pass filters (0: none; ArduPilot INS_GYRO_FILTER / INS_ACCEL_FILTER-like),
    # white noise (per sample at 200 Hz), per-flight bias (1-sigma) and scale error (1-sigma)
    imu_hz: float | None = None
    imu_jitter_us: float = 0.0
    imu_drop_rate: float = 0.0
    gyro_filter_hz: float = 0.0
    accel_filter_hz: float = 0.0
    accel_noise_mss: float = 0.04
    gyro_noise_rads: float = math.radians(0.12)
    accel_bias_mss: float = 0.08
    gyro_bias_rads: float = math.radians(0.4)
    scale_error: float = 0.0
    # the output stage (MOT_* as in motors.MotorConfig): the F450's unless a vehicle says otherwise
    pwm_min_us: int = 1000
    pwm_max_us: int = 2000
    thrust_expo: float = 0.65
    spin_min: float = 0.05

    @property
    def bundled(self) -> bool:
        """JSBSim's F450 as shipped (aircraft folder, motor and propeller files, gains)."""
        return self.airframe == "F450"

    @property
    def imu_extras(self) -> bool:
        """Whether the IMU has more than the F450's model (filters, scale error, harmonics,
        frame resonance, jitter, drops)."""
        return bool(
            self.gyro_filter_hz
            or self.accel_filter_hz
            or self.scale_error
            or self.blade_pass_ratio
            or self.frame_hz
            or self.imu_jitter_us
            or self.imu_drop_rate
        )

    @property
    def prop_m(self) -> float:
        return self.prop_in * 0.0254

    def validate(self) -> None:
        """The family's bounds (a preset may sit at, not beyond, them)."""
        checks = (
            ("mass_kg", 0.3, 6.0),
            ("arm_m", 0.08, 0.5),
            ("prop_in", 4.0, 20.0),
            ("thrust_to_weight", 1.3, 6.0),
            ("motor_tau_s", 0.015, 0.15),
            ("motor_efficiency", 0.5, 0.95),
            ("leg_m", 0.02, 0.5),
        )
        for name, lo, hi in checks:
            value = getattr(self, name)
            if not lo <= value <= hi:
                raise ConfigError(f"vehicle {self.name}: {name} {value:g} outside {lo:g}..{hi:g}")
        if self.arm_m * math.sqrt(2.0) < 1.02 * self.prop_m and not self.bundled:
            raise ConfigError(f"vehicle {self.name}: {self.prop_in:g} in propellers overlap")
        if self.motor_frac + self.arm_frac + self.battery_frac > 0.85:
            raise ConfigError(f"vehicle {self.name}: mass shares leave no central body")
        if self.imu_hz is not None and not 25.0 <= self.imu_hz <= 1000.0:
            raise ConfigError(f"vehicle {self.name}: IMU rate {self.imu_hz:g} Hz outside 25..1000")
        lo, hi = self.payload_range
        if not 0.5 <= lo <= 1.0 <= hi <= 1.5:
            raise ConfigError(f"vehicle {self.name}: payload range {lo:g}..{hi:g}")

    def as_dict(self) -> dict:
        d = asdict(self)
        d["payload_range"] = list(self.payload_range)
        return d

    @staticmethod
    def from_dict(d: dict) -> Vehicle:
        """A vehicle back from a label's ``vehicle`` entry (derived entries are ignored)."""
        names = {f.name for f in fields(Vehicle)}
        kw = {k: v for k, v in d.items() if k in names}
        if "payload_range" in kw:
            kw["payload_range"] = tuple(kw["payload_range"])
        return Vehicle(**kw)


PRESETS: dict[str, Vehicle] = {
    # JSBSim's bundled F450: 1.4 kg, DJI E305 motors (960 KV, 14.63 V), 9.4" DJI 9450 propellers,
    # Ixx = Iyy = 0.019, Izz = 0.0252 kg m^2 from its Mass.xml; the IMU of firmware_sim 0.2.0
    "f450": Vehicle(name="f450", airframe="F450"),
    # a 250 mm 5" racer-class quad: 4S 1.3 Ah, stiff carbon frame, fast motors, 500 Hz logging
    "racer250": Vehicle(
        name="racer250",
        mass_kg=0.6,
        arm_m=0.125,
        prop_in=5.0,
        thrust_to_weight=4.0,
        motor_tau_s=0.025,
        motor_efficiency=0.72,
        cells=4,
        battery_ah=1.3,
        motor_frac=0.25,
        arm_frac=0.1,
        battery_frac=0.27,
        body_side_m=0.07,
        body_height_m=0.035,
        leg_m=0.035,
        vib_accel_mss=1.8,
        vib_gyro_rads=math.radians(4.0),
        blade_pass_ratio=0.5,
        frame_hz=320.0,
        frame_damping=0.12,
        imu_hz=500.0,
        imu_jitter_us=40.0,
        imu_drop_rate=0.002,
        gyro_filter_hz=80.0,
        accel_filter_hz=30.0,
        accel_noise_mss=0.05,
        gyro_noise_rads=math.radians(0.15),
        scale_error=0.01,
    ),
    # a 2 kg camera quad with 14" propellers on 6S (like the real udesa quad)
    "camera14": Vehicle(
        name="camera14",
        mass_kg=2.0,
        arm_m=0.32,
        prop_in=14.0,
        thrust_to_weight=2.4,
        motor_tau_s=0.085,
        motor_efficiency=0.78,
        cells=6,
        battery_ah=3.6,
        motor_frac=0.2,
        arm_frac=0.08,
        battery_frac=0.3,
        body_side_m=0.16,
        body_height_m=0.07,
        leg_m=0.2,
        vib_accel_mss=0.8,
        vib_gyro_rads=math.radians(1.5),
        blade_pass_ratio=0.3,
        frame_hz=90.0,
        frame_damping=0.15,
        imu_hz=200.0,
        imu_jitter_us=150.0,
        imu_drop_rate=0.001,
        gyro_filter_hz=40.0,
        accel_filter_hz=20.0,
        scale_error=0.005,
    ),
    # a 4.5 kg heavy lifter with 18" propellers on 6S 10 Ah, a softer frame, 400 Hz logging
    "heavy18": Vehicle(
        name="heavy18",
        mass_kg=4.5,
        arm_m=0.42,
        prop_in=18.0,
        thrust_to_weight=2.0,
        motor_tau_s=0.115,
        motor_efficiency=0.8,
        cells=6,
        battery_ah=10.0,
        motor_frac=0.2,
        arm_frac=0.09,
        battery_frac=0.3,
        body_side_m=0.22,
        body_height_m=0.1,
        leg_m=0.28,
        payload_range=(0.7, 1.2),
        vib_accel_mss=0.5,
        vib_gyro_rads=math.radians(1.0),
        blade_pass_ratio=0.25,
        frame_hz=45.0,
        frame_damping=0.12,
        imu_hz=400.0,
        imu_jitter_us=100.0,
        imu_drop_rate=0.0005,
        gyro_filter_hz=20.0,
        accel_filter_hz=10.0,
        scale_error=0.005,
    ),
}


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def draw_vehicle(member: int) -> Vehicle:
    """Family member ``member``: a quad-X drawn from its own seed, so the number names it."""
    rng = np.random.default_rng([member, FAMILY_TAG])
    r3 = lambda x: round(float(x), 3)  # noqa: E731 - labels carry what was drawn, rounded
    mass = _log_uniform(rng, 0.5, 5.0)
    # propeller from the mass (about 9.4" at 1.4 kg), arm long enough that propellers clear
    prop_in = min(18.0, max(5.0, 9.4 * (mass / 1.4) ** 0.45 * _log_uniform(rng, 0.8, 1.25)))
    clear_m = 1.05 * prop_in * 0.0254 / math.sqrt(2.0)
    arm = min(0.45, max(0.1, clear_m * float(rng.uniform(1.0, 1.3))))
    prop_in = min(prop_in, arm * math.sqrt(2.0) / (1.05 * 0.0254))  # arm capped: prop shrinks
    tw = float(rng.uniform(1.6, 4.0))
    tau = min(0.12, max(0.02, 0.064 * (prop_in / 9.4) * _log_uniform(rng, 0.75, 1.33)))
    base_cells = 4.0 * (mass / 1.4) ** 0.35
    idx = int(np.argmin([abs(c - base_cells) for c in CELL_CHOICES]))
    idx = min(len(CELL_CHOICES) - 1, max(0, idx + int(rng.integers(-1, 2))))
    cells = CELL_CHOICES[idx]
    battery_frac = float(rng.uniform(0.2, 0.35))
    battery_ah = battery_frac * mass * LIPO_WH_PER_KG / (CELL_NOMINAL_V * cells)
    body_side = arm * float(rng.uniform(0.45, 0.65))
    imu_hz = float(rng.choice(IMU_RATES_HZ, p=IMU_RATE_WEIGHTS))
    vib_a = _log_uniform(rng, 0.2, 3.0)
    v = Vehicle(
        name=f"{RANDOM_PREFIX}{member}",
        mass_kg=r3(mass),
        arm_m=r3(arm),
        prop_in=round(prop_in, 2),
        thrust_to_weight=r3(tw),
        motor_tau_s=round(tau, 4),
        motor_efficiency=r3(rng.uniform(0.7, 0.82)),
        cells=cells,
        battery_ah=round(battery_ah, 2),
        motor_frac=r3(rng.uniform(0.15, 0.25)),
        arm_frac=r3(rng.uniform(0.06, 0.12)),
        battery_frac=r3(battery_frac),
        body_side_m=r3(body_side),
        body_height_m=r3(body_side * rng.uniform(0.25, 0.45)),
        leg_m=r3(min(0.35, max(0.03, arm * rng.uniform(0.25, 0.7)))),
        payload_range=(0.7, r3(min(1.3, tw / 1.4))),
        vib_accel_mss=r3(vib_a),
        vib_gyro_rads=round(math.radians(1.5) / 0.6 * vib_a * _log_uniform(rng, 0.5, 2.0), 5),
        blade_pass_ratio=r3(rng.uniform(0.1, 0.8)),
        frame_hz=round(120.0 * (0.2335 / arm) * _log_uniform(rng, 0.7, 1.4), 1),
        frame_damping=r3(rng.uniform(0.1, 0.25)),
        imu_hz=imu_hz,
        imu_jitter_us=round(1e6 / imu_hz * _log_uniform(rng, 0.002, 0.1), 2),
        imu_drop_rate=round(_log_uniform(rng, 1e-4, 0.02), 5),
        gyro_filter_hz=round(float(rng.uniform(20.0, 80.0)), 1),
        accel_filter_hz=round(float(rng.uniform(10.0, 40.0)), 1),
        accel_noise_mss=round(_log_uniform(rng, 0.02, 0.08), 4),
        gyro_noise_rads=round(math.radians(_log_uniform(rng, 0.05, 0.25)), 6),
        accel_bias_mss=round(_log_uniform(rng, 0.03, 0.15), 4),
        gyro_bias_rads=round(math.radians(_log_uniform(rng, 0.1, 0.8)), 6),
        scale_error=round(float(rng.uniform(0.0, 0.02)), 4),
    )
    v.validate()
    return v


def member_for_seed(seed: int) -> int:
    """The family member a flight with ``--vehicle random`` and this seed flies."""
    return int(np.random.SeedSequence([seed, FAMILY_TAG]).generate_state(1)[0])


def resolve_vehicle(name: str, seed: int = 0) -> Vehicle:
    """``f450`` or another preset, ``random`` (a member drawn from the flight's seed) or
    ``random:N`` (family member N)."""
    key = name.strip().lower()
    if key in PRESETS:
        return PRESETS[key]
    if key == "random":
        return draw_vehicle(member_for_seed(seed))
    if key.startswith(RANDOM_PREFIX):
        try:
            member = int(key[len(RANDOM_PREFIX) :])
        except ValueError:
            member = -1
        if member >= 0:
            return draw_vehicle(member)
    names = ", ".join(PRESETS)
    raise ConfigError(f"vehicle {name!r}: expected one of {names}, random or random:N")
