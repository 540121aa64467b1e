"""From a ``Vehicle`` to its physics: the inertia of its layout, its rotors (the bundled propeller's
tables at the vehicle's diameter, a motor chosen for the drawn thrust-to-weight and time constant),
its output stage and battery, its IMU and controller gains that fit it, as an autotune would.

The ``f450`` preset keeps the bundled numbers everywhere (``load_bundled``, Mass.xml's inertia,
``ControllerConfig()``), so its flights do not change.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from firmware_sim.controller import ControllerConfig
from firmware_sim.imu import ImuSpec
from firmware_sim.motors import MotorConfig
from firmware_sim.rotors import AIR_DENSITY_KGM3, RotorGeometry, RotorParams, load_bundled
from firmware_sim.vehicle import Vehicle

GRAVITY_MSS = 9.80665
F450_INERTIA_KGM2 = (0.019, 0.019, 0.0252)  # the bundled Mass.xml
F450_HUB_HEIGHT_M = 0.025
F450_TAU_S = 0.0637  # the bundled rotor's time constant about hover (rotors.time_constants_s)
CELL_FULL_V = 14.63 / 4  # the bundled motor's maxvolts per cell of a 4S pack
CELL_CURVE_V = 15.2 / 4  # the voltage the autopilot's thrust curve takes full thrust at
NO_LOAD_SHARE = 0.015  # no-load current / full-thrust current (the bundled motor: 1.5 %)
LIPO_DENSITY_KGM3 = 2000.0
LEAN_MARGIN = 0.9  # tilt is limited so that the lift needs at most this share of full thrust


@dataclass(frozen=True)
class VehicleModel:
    """Everything the flight needs that follows from a ``Vehicle``."""

    vehicle: Vehicle
    inertia_kgm2: tuple[float, float, float]
    geometry: RotorGeometry
    rotor: RotorParams
    hub_height_m: float
    controller: ControllerConfig

    def motor_config(self, base: MotorConfig) -> MotorConfig:
        """``base`` (the flight's ESC rate, spreads) with the vehicle's output stage and battery."""
        v = self.vehicle
        if v.bundled:
            return base
        return replace(
            base,
            pwm_min_us=v.pwm_min_us,
            pwm_max_us=v.pwm_max_us,
            thrust_expo=v.thrust_expo,
            spin_min=v.spin_min,
            nominal_voltage_v=round(CELL_CURVE_V * v.cells, 4),
            battery_cells=v.cells,
            battery_capacity_ah=v.battery_ah,
            # 15-30 mOhm for the bundled 4S 5 Ah: per cell, inversely with capacity
            battery_resistance_range_ohm=(
                round(0.019 * v.cells / v.battery_ah, 5),
                round(0.0375 * v.cells / v.battery_ah, 5),
            ),
        )

    def imu_spec(self) -> ImuSpec:
        v = self.vehicle
        return ImuSpec(
            accel_bias_mss=v.accel_bias_mss,
            gyro_bias_rads=v.gyro_bias_rads,
            accel_noise_mss=v.accel_noise_mss,
            gyro_noise_rads=v.gyro_noise_rads,
            vib_accel_mss=v.vib_accel_mss,
            vib_gyro_rads=v.vib_gyro_rads,
        )

    def as_dict(self) -> dict:
        """What the label says was derived."""
        r = self.rotor
        return {
            "inertia_kgm2": [round(x, 7) for x in self.inertia_kgm2],
            "rotor_x_m": [round(x, 5) for x in self.geometry.x_m],
            "rotor_y_m": [round(x, 5) for x in self.geometry.y_m],
            "hub_height_m": round(self.hub_height_m, 5),
            "prop_diameter_m": round(r.diameter_m, 5),
            "rotor_inertia_kgm2": float(f"{r.inertia_kgm2:.6g}"),
            "motor_kv_rpm_per_v": round(r.kv_rad_per_vs * 60.0 / (2.0 * math.pi), 2),
            "motor_resistance_ohm": round(r.resistance_ohm, 5),
            "motor_no_load_current_a": round(r.no_load_current_a, 4),
            "motor_max_volts_v": round(r.max_volts_v, 3),
            "rotor_drag_n_per_ms": round(r.drag_n_per_ms, 5),
            "yaw_damping_nms": float(f"{r.yaw_damping_nms:.5g}"),
            "controller": _controller_dict(self.controller),
        }


def _controller_dict(c: ControllerConfig) -> dict:
    out = {}
    for k, val in c.__dict__.items():
        if isinstance(val, tuple):
            out[k] = [round(float(x), 6) for x in val]
        elif isinstance(val, float):
            out[k] = round(val, 6)
        else:
            out[k] = val
    return out


def layout_inertia_kgm2(v: Vehicle) -> tuple[float, float, float]:
    """Ixx, Iyy, Izz of the layout: motors as point masses at the hubs (at hub height), arms as
    thin rods from the body's edge to the hubs, the battery and the rest of the body as boxes at
    the centre. The arms lie on the diagonals, so each contributes half its Izz to Ixx and Iyy."""
    m, arm = v.mass_kg, v.arm_m
    hub_h = hub_height_m(v)
    m_motor = v.motor_frac * m / 4.0
    m_arm = v.arm_frac * m / 4.0
    m_batt = v.battery_frac * m
    m_body = m - 4.0 * m_motor - 4.0 * m_arm - m_batt
    # motors: r^2 = arm^2 about z; y^2 = arm^2 / 2 about x, plus the hub height
    izz = 4.0 * m_motor * arm**2
    ixx = 4.0 * m_motor * (arm**2 / 2.0 + hub_h**2)
    # arms from r0 to arm: mean r^2 of a uniform rod
    r0 = min(0.5 * v.body_side_m, 0.9 * arm)
    mean_r2 = (arm**3 - r0**3) / (3.0 * (arm - r0))
    izz += 4.0 * m_arm * mean_r2
    ixx += 4.0 * m_arm * mean_r2 / 2.0
    # the central body: a box side x side x height
    s, h = v.body_side_m, v.body_height_m
    izz += m_body * (s * s + s * s) / 12.0
    ixx += m_body * (s * s + h * h) / 12.0
    # the battery: a box of its volume, 3 : 1.5 : 1, long side along x
    vol = m_batt / LIPO_DENSITY_KGM3
    c = (vol / 4.5) ** (1.0 / 3.0)
    bx, by, bz = 3.0 * c, 1.5 * c, c
    izz += m_batt * (bx * bx + by * by) / 12.0
    ixx_b = m_batt * (by * by + bz * bz) / 12.0
    iyy_b = m_batt * (bx * bx + bz * bz) / 12.0
    return (ixx + ixx_b, ixx + iyy_b, izz)


def hub_height_m(v: Vehicle) -> float:
    """Rotor plane above the CG: the F450's 25 mm, scaled with the arm."""
    return F450_HUB_HEIGHT_M * v.arm_m / 0.2335


def design_rotor(v: Vehicle, bundled: RotorParams) -> RotorParams:
    """The bundled propeller's tables at the vehicle's diameter, and a motor whose steady
    thrust at ``spin_max`` of the nominal voltage is the drawn thrust-to-weight: its velocity
    constant puts the back-EMF at ``motor_efficiency`` of the supply at full thrust, its
    resistance takes the rest, and its rotor inertia gives the drawn time constant at hover."""
    d = v.prop_m
    ct0, cp0 = bundled.ct_poly[-1], bundled.cp_poly[-1]
    kt = AIR_DENSITY_KGM3 * d**4 / (4.0 * math.pi**2)
    kq = AIR_DENSITY_KGM3 * d**5 / (8.0 * math.pi**3)
    spin_max = MotorConfig().spin_max
    v_full = spin_max * CELL_CURVE_V * v.cells
    t_full = v.thrust_to_weight * v.mass_kg * GRAVITY_MSS / 4.0
    w_full = math.sqrt(t_full / (ct0 * kt))
    q_full = cp0 * kq * w_full**2
    ke = v.motor_efficiency * v_full / w_full
    i_full = q_full / ke / (1.0 - NO_LOAD_SHARE)
    i0 = NO_LOAD_SHARE * i_full
    r_ohm = (v_full - ke * w_full) / i_full
    w_hover = math.sqrt(v.mass_kg * GRAVITY_MSS / 4.0 / (ct0 * kt))
    inertia = v.motor_tau_s * (ke * ke / r_ohm + 2.0 * kq * cp0 * w_hover)
    # rotor drag grows with the thrust carried and falls with tip speed; yaw damping with Izz
    tip, tip_f450 = w_hover * d / 2.0, 61.4
    return replace(
        bundled,
        diameter_m=d,
        inertia_kgm2=inertia,
        kv_rad_per_vs=1.0 / ke,
        resistance_ohm=r_ohm,
        no_load_current_a=i0,
        max_volts_v=CELL_FULL_V * v.cells,
        drag_n_per_ms=bundled.drag_n_per_ms * (v.mass_kg / 1.4) * (tip_f450 / tip),
        yaw_damping_nms=bundled.yaw_damping_nms,  # scaled with Izz in build()
    )


def tuned_controller(
    v: Vehicle, inertia: tuple[float, float, float], rotor: RotorParams, arm_xy_m: float
) -> ControllerConfig:
    """Gains as an autotune would leave them: the F450's rate loop scaled to the motor lag (P and
    I with 1/tau keep the loop's damping; D stays), the attitude loop and the input shaper with
    the square root of it, and the shaper's acceleration within a quarter of the authority."""
    base = ControllerConfig()
    s = F450_TAU_S / v.motor_tau_s
    rs = math.sqrt(s)
    t_hover = v.mass_kg * GRAVITY_MSS / 4.0
    t_full = v.thrust_to_weight * t_hover
    dt_max = min(t_hover, t_full - t_hover)  # two motors up, two down
    authority = 4.0 * dt_max * arm_xy_m / max(inertia[0], inertia[1])
    accel = min(0.25 * authority, base.att_accel_max_rads2 * s)
    return replace(
        base,
        nominal_mass_kg=v.mass_kg,
        inertia_kgm2=inertia,
        att_p=base.att_p * rs,
        att_input_tc_s=base.att_input_tc_s / rs,
        att_accel_max_rads2=max(5.0, accel),
        rate_p=tuple(k * s for k in base.rate_p),
        rate_i=tuple(k * s for k in base.rate_i),
        lean_margin=LEAN_MARGIN,
    )


def build(v: Vehicle) -> VehicleModel:
    """The physics of ``v``."""
    v.validate()
    geometry, bundled = load_bundled()
    if v.bundled:
        return VehicleModel(
            v, F450_INERTIA_KGM2, geometry, bundled, F450_HUB_HEIGHT_M, ControllerConfig()
        )
    inertia = layout_inertia_kgm2(v)
    rotor = design_rotor(v, bundled)
    rotor = replace(rotor, yaw_damping_nms=rotor.yaw_damping_nms * inertia[2] / 0.0252)
    xy = v.arm_m / math.sqrt(2.0)
    geometry = RotorGeometry(
        tuple(math.copysign(xy, x) for x in geometry.x_m),  # type: ignore[arg-type]
        tuple(math.copysign(xy, y) for y in geometry.y_m),  # type: ignore[arg-type]
        geometry.yaw_dir,
    )
    controller = tuned_controller(v, inertia, rotor, xy)
    return VehicleModel(v, inertia, geometry, rotor, hub_height_m(v), controller)
