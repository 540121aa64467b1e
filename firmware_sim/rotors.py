"""Rotor and motor model of the F450, built from JSBSim's bundled engine and propeller files.

JSBSim's own thruster cannot lose its thrust at once (a cut motor spins down over ~50 ms) and has no
rotor drag or yaw damping, so the four rotors are integrated here and their net force and moment
are handed to JSBSim as external reactions (see ``aircraft/F450/NOTES.md``). The numbers come from
the bundled ``DJI_E305`` brushless motor and ``DJI_9450`` propeller files, and the geometry
(position and spin sense of each rotor) from the bundled ``Propulsion.xml``, read at start-up.

Axes: body FRD (x forward, y right, z down), SI units. Motor ``i`` (0-based) is Quad-X motor
``i + 1``.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from firmware_sim.motors import MotorSet

INCH_M = 0.0254
AIR_DENSITY_KGM3 = 1.225
HUB_HEIGHT_M = 0.025  # rotor plane above the CG (bundled Propulsion.xml)
MOTOR_ROTOR_INERTIA_KGM2 = 1.0e-5
TWO_PI = 2.0 * math.pi  # the motor bell, added to the propeller's own inertia


@dataclass(frozen=True)
class RotorGeometry:
    """Where the rotors are and which way they turn."""

    x_m: tuple[float, float, float, float]  # body x (forward) of each hub
    y_m: tuple[float, float, float, float]  # body y (right) of each hub
    yaw_dir: tuple[
        float, float, float, float
    ]  # +1: turns CCW seen from above (its drag yaws right)


@dataclass(frozen=True)
class RotorParams:
    """Motor, propeller and airframe-interaction coefficients (SI)."""

    diameter_m: float
    ct_poly: tuple[float, ...]  # thrust coefficient vs advance ratio J, highest power first
    cp_poly: tuple[float, ...]  # power coefficient vs J
    inertia_kgm2: float
    kv_rad_per_vs: float  # velocity constant in rad/s per volt
    resistance_ohm: float
    no_load_current_a: float
    max_volts_v: float
    drag_n_per_ms: float = 0.4  # rotor (H-force) drag of the whole vehicle at hover speed
    yaw_damping_nms: float = 0.012  # yaw moment per rad/s of body yaw rate


def _jsbsim_root() -> Path:
    import jsbsim

    return Path(jsbsim.get_default_root_dir())


def _table(el: ET.Element) -> np.ndarray:
    rows = [list(map(float, line.split())) for line in el.findtext("tableData", "").splitlines()]
    return np.array([r for r in rows if r])


def load_bundled(jsbsim_root: Path | None = None) -> tuple[RotorGeometry, RotorParams]:
    """Read rotor geometry and coefficients from JSBSim's bundled F450 files."""
    root = jsbsim_root or _jsbsim_root()
    prop_xml = ET.parse(root / "aircraft" / "F450" / "Propulsion.xml").getroot()
    xs, ys, dirs = [], [], []
    engine_file = thruster_file = ""
    for engine in prop_xml.findall("engine"):
        engine_file = engine.get("file", "")
        thruster = engine.find("thruster")
        assert thruster is not None
        thruster_file = thruster.get("file", "")
        loc = thruster.find("location")
        assert loc is not None
        scale = 1.0 if loc.get("unit") == "M" else INCH_M
        # JSBSim's structural frame has x aft and z up; body x is forward.
        xs.append(-float(loc.findtext("x", "0")) * scale)
        ys.append(float(loc.findtext("y", "0")) * scale)
        dirs.append(float(thruster.findtext("sense", "1")))
    if len(xs) != 4:
        raise ValueError(f"expected 4 engines in the bundled F450, found {len(xs)}")
    geometry = RotorGeometry(tuple(xs), tuple(ys), tuple(dirs))  # type: ignore[arg-type]

    motor = ET.parse(root / "engine" / f"{engine_file}.xml").getroot()
    prop = ET.parse(root / "engine" / f"{thruster_file}.xml").getroot()
    tables = {t.get("name"): _table(t) for t in prop.findall("table")}
    ct, cp = tables["C_THRUST"], tables["C_POWER"]
    kv_rpm = float(motor.findtext("velocityconstant", "0"))
    params = RotorParams(
        diameter_m=float(prop.findtext("diameter", "0")) * INCH_M,
        ct_poly=tuple(float(c) for c in np.polyfit(ct[:, 0], ct[:, 1], 3)),
        cp_poly=tuple(float(c) for c in np.polyfit(cp[:, 0], cp[:, 1], 3)),
        inertia_kgm2=float(prop.findtext("ixx", "0")) + MOTOR_ROTOR_INERTIA_KGM2,
        kv_rad_per_vs=kv_rpm * 2.0 * math.pi / 60.0,
        resistance_ohm=float(motor.findtext("coilresistance", "0")),
        no_load_current_a=float(motor.findtext("noloadcurrent", "0")),
        max_volts_v=float(motor.findtext("maxvolts", "0")),
    )
    return geometry, params


class Rotors:
    """Four brushless motors with fixed-pitch propellers, one state (speed) each.

    ``step`` advances the motor speeds by ``dt`` under the ESC duty cycles (0..1 of
    ``supply_v``, the battery's voltage, which the flight loop sets every step) and returns the
    net body force and moment. A lost propeller (``health`` 0) gives no thrust and no torque from
    the moment it is lost; a damaged one (0 < ``health`` < 1) gives that fraction of thrust and
    torque. ``motors`` says how each motor as built differs from nominal (thrust and torque
    coefficients, rotor inertia); the steady-state relations below are the nominal motor's.
    """

    def __init__(
        self,
        geometry: RotorGeometry,
        params: RotorParams,
        motors: MotorSet | None = None,
        nominal_mass_kg: float = 1.4,
        hub_height_m: float = HUB_HEIGHT_M,
    ) -> None:
        self.geometry = geometry
        self.hub_height_m = hub_height_m
        self.params = params
        self.motors = motors or MotorSet()
        p = params
        self._ke = 1.0 / p.kv_rad_per_vs  # V per rad/s, equal to the torque constant N·m/A
        d = p.diameter_m
        # thrust = ct * rho * n^2 * D^4, n in rev/s = w / 2pi; torque = cp * rho * n^2 * D^5 / 2pi
        self._kt_w2 = AIR_DENSITY_KGM3 * d**4 / (4.0 * math.pi**2)
        self._kq_w2 = AIR_DENSITY_KGM3 * d**5 / (8.0 * math.pi**3)
        self.ct0 = p.ct_poly[-1]
        self.cp0 = p.cp_poly[-1]
        self.speed_rads = [0.0, 0.0, 0.0, 0.0]
        self.thrust_n = [0.0, 0.0, 0.0, 0.0]
        self.current_a = [0.0, 0.0, 0.0, 0.0]
        self.health = [1.0, 1.0, 1.0, 1.0]
        self.phase_rad = [0.0, 0.0, 0.0, 0.0]  # blade angle of each propeller (vibration phase)
        self.supply_v = p.max_volts_v  # what a duty of 1 puts across the motor
        self.bus_current_a = 0.0  # the motors' draw from the battery (duty x motor current)
        m = self.motors
        self._kt_i = [f * self._kt_w2 for f in m.thrust_factor]
        self._kq_i = [f * self._kq_w2 for f in m.torque_factor]
        self.inertia_i = [f * p.inertia_kgm2 for f in m.inertia_factor]
        self._inv_inertia_i = [1.0 / j for j in self.inertia_i]
        dirs = geometry.yaw_dir
        self._spin_inertia_i = [d * j for d, j in zip(dirs, self.inertia_i, strict=True)]
        # steady-state command for a thrust T: A*T + B*sqrt(T) + C (see throttle_for_thrust)
        inv_k = 1.0 / (self.ct0 * self._kt_w2)
        vmax = p.max_volts_v
        self._thr_a = p.resistance_ohm * self.cp0 * self._kq_w2 / self._ke * inv_k / vmax
        self._thr_b = self._ke * math.sqrt(inv_k) / vmax
        self._thr_c = p.resistance_ohm * p.no_load_current_a / vmax
        self.hover_speed_rads = self.speed_for_thrust(nominal_mass_kg * 9.80665 / 4.0)

    # --- steady-state relations, used by the controller's thrust-to-throttle map --------------
    def speed_for_thrust(self, thrust_n: float) -> float:
        """Hover-air rotor speed that gives ``thrust_n``."""
        return math.sqrt(max(thrust_n, 0.0) / (self.ct0 * self._kt_w2))

    def throttle_for_thrust(self, thrust_n: float) -> float:
        """Steady-state ESC command that gives ``thrust_n`` in still air: the motor's voltage
        balance V = R (Q / kt + I0) + ke w with w and Q from the hover thrust and power laws."""
        t = thrust_n if thrust_n > 0.0 else 0.0
        return self._thr_a * t + self._thr_b * math.sqrt(t) + self._thr_c

    def throttle_coefficients(self) -> tuple[float, float, float]:
        """(A, B, C) of ``throttle_for_thrust``, A*T + B*sqrt(T) + C, for callers that inline it."""
        return self._thr_a, self._thr_b, self._thr_c

    def max_thrust_n(self) -> float:
        """Steady-state thrust of one healthy rotor at full command in still air."""
        return self.steady_thrust_n(self.params.max_volts_v)

    def steady_thrust_n(self, volts: float) -> float:
        """Steady-state thrust of the nominal rotor in still air with ``volts`` across it."""
        p = self.params
        a = p.resistance_ohm * self.cp0 * self._kq_w2 / self._ke
        b = self._ke
        c = p.resistance_ohm * p.no_load_current_a - volts
        if c >= 0.0:
            return 0.0
        w = (-b + math.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)
        return self.ct0 * self._kt_w2 * w * w

    def time_constants_s(self, speed_rads: float | None = None) -> list[float]:
        """Each motor's speed time constant about ``speed_rads`` (default: the nominal hover):
        its rotor inertia over d(drag torque - drive torque)/d(speed)."""
        w = self.hover_speed_rads if speed_rads is None else speed_rads
        back_emf = self._ke * self._ke / self.params.resistance_ohm
        return [
            j / (back_emf + 2.0 * kq * self.cp0 * w)
            for j, kq in zip(self.inertia_i, self._kq_i, strict=True)
        ]

    def set_hover(self, total_thrust_n: float) -> None:
        """Start the rotors at the speeds that carry ``total_thrust_n`` (an airborne start)."""
        t = max(total_thrust_n, 0.0) / 4.0
        self.speed_rads = [math.sqrt(t / (self.ct0 * k)) for k in self._kt_i]

    # --- dynamics ------------------------------------------------------------------------------
    def step(
        self,
        throttle: list[float],
        dt: float,
        air_body_ms: tuple[float, float, float],
        rate_body_rads: tuple[float, float, float],
    ) -> tuple[float, float, float, float, float, float]:
        """Advance by ``dt`` under the duty cycles ``throttle`` (0..1); return (fx, fy, fz, mx,
        my, mz), N and N·m about the CG, body axes."""
        p = self.params
        g = self.geometry
        ke = self._ke
        r_ohm = p.resistance_ohm
        i0 = p.no_load_current_a
        vmax = self.supply_v
        kt_i, kq_i, inv_inertia_i = self._kt_i, self._kq_i, self._inv_inertia_i
        healths, speeds, thrusts = self.health, self.speed_rads, self.thrust_n
        currents, phases = self.current_a, self.phase_rad
        xs, ys, dirs, spin_h = g.x_m, g.y_m, g.yaw_dir, self._spin_inertia_i
        bus = 0.0
        ct3, ct2, ct1, ct0 = p.ct_poly
        cp3, cp2, cp1, cp0 = p.cp_poly
        u, v, w_air = air_body_ms
        # axial inflow: air coming down through the rotor (climbing) raises the advance ratio
        inflow = -w_air if w_air < 0.0 else 0.0
        two_pi_over_d = 2.0 * math.pi / p.diameter_m
        fz = mx = my = mz = 0.0
        speed_sum = 0.0
        h_rotor = 0.0  # net rotor angular momentum about body z
        for i in range(4):
            health = healths[i]
            w = speeds[i]
            cmd = throttle[i]
            cmd = 0.0 if cmd < 0.0 else (1.0 if cmd > 1.0 else cmd)
            volts = cmd * vmax
            current = (volts - ke * w) / r_ohm
            if health <= 0.0:
                # propeller gone: no load, no thrust, no torque; the bare motor is not modelled
                speeds[i] = 0.0
                thrusts[i] = 0.0
                currents[i] = 0.0
                continue
            if inflow > 0.0 and w > 1.0:  # advance ratio J > 0: less thrust and power
                jr = inflow * two_pi_over_d / w
                ct = ((ct3 * jr + ct2) * jr + ct1) * jr + ct0
                cp = ((cp3 * jr + cp2) * jr + cp1) * jr + cp0
                if ct < 0.0:
                    ct = 0.0
            else:
                ct, cp = ct0, cp0
            w2 = w * w
            thrust = health * ct * kt_i[i] * w2
            drag_torque = health * cp * kq_i[i] * w2
            drive = ke * (current - (i0 if w > 0.0 else 0.0))
            w_new = w + dt * (drive - drag_torque) * inv_inertia_i[i]
            phases[i] = (phases[i] + w * dt) % TWO_PI
            speeds[i] = w_new if w_new > 0.0 else 0.0
            thrusts[i] = thrust
            if current > 0.0:
                currents[i] = current
                bus += cmd * current
            else:
                currents[i] = 0.0
            # thrust acts along -z at the hub: moment r x F with F = (0, 0, -T)
            fz -= thrust
            mx -= ys[i] * thrust
            my += xs[i] * thrust
            # the body feels the reaction of the motor's drive torque
            mz += dirs[i] * health * drive
            speed_sum += health * w
            h_rotor -= spin_h[i] * w
        self.bus_current_a = bus
        # rotor (H-force) drag against the in-plane airflow, at hub height above the CG
        drag_gain = p.drag_n_per_ms * speed_sum / (4.0 * self.hover_speed_rads)
        fx = -drag_gain * u
        fy = -drag_gain * v
        # moment of the drag at z = -HUB_HEIGHT: r x F = (-h) z-hat x (fx, fy, 0) = (h*fy, -h*fx, 0)
        hub_h = self.hub_height_m
        mx += hub_h * fy
        my -= hub_h * fx
        # gyroscopic moment of the spinning rotors: -omega x H, with H = (0, 0, h_rotor)
        p_rate, q_rate, r_rate = rate_body_rads
        mx -= q_rate * h_rotor
        my += p_rate * h_rotor
        mz -= p.yaw_damping_nms * r_rate
        return fx, fy, fz, mx, my, mz
