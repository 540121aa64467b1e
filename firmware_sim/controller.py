"""The simulated vehicle's flight controller: cascaded position → velocity → attitude → rate loops
with a thrust mixer for Quad-X, written as lean scalar Python because it runs at ≥ 250 Hz inside
campaigns that must go at ≥ 50× real time.

Roll and pitch follow an input-shaped attitude target (bounded angular rate and acceleration, its
rate and acceleration fed forward), so that stepped set-points do not overshoot through the motors'
lag; yaw acts about the body z axis only, so a heading demand never turns into roll or pitch.

The controller knows only the nominal mass; payload changes are taken up by the vertical-velocity
integrator, as on a real autopilot. It reads true state (no estimator is simulated).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from firmware_sim.motors import MotorConfig, ThrustCurve
from firmware_sim.rotors import Rotors

GRAVITY_MSS = 9.80665
YAW_HEADROOM = 0.2  # share of a motor's full thrust that yaw may move it by
MIN_LEAN_RAD = math.radians(10.0)  # the thrust-headroom lean limit never goes below this


@dataclass(frozen=True)
class ControllerConfig:
    """Gains and limits (SI; rates in rad/s)."""

    nominal_mass_kg: float = 1.4
    inertia_kgm2: tuple[float, float, float] = (0.019, 0.019, 0.0252)
    pos_p: float = 2.0
    vel_xy_p: float = 3.5
    vel_xy_i: float = 1.5
    vel_z_p: float = 4.0
    vel_z_i: float = 2.0
    max_speed_xy_ms: float = 6.0
    max_speed_z_ms: float = 3.0
    max_tilt_rad: float = math.radians(40.0)
    att_p: float = 6.0  # P on (attitude target - attitude), 1/s
    # input shaping of the roll/pitch set-point (ArduPilot's square-root controller): the attitude
    # target follows the set-point with this time constant near it, and with angular acceleration
    # bounded by att_accel_max farther out, so that a stepped set-point (a reversed horizontal
    # demand) becomes a smooth manoeuvre the motors (~60 ms lag) can fly without overshoot
    att_input_tc_s: float = 0.15
    att_accel_max_rads2: float = 30.0
    yaw_p: float = 3.0
    max_rate_rp_rads: float = math.radians(250.0)
    max_rate_yaw_rads: float = math.radians(220.0)
    # rate loop: P and I on the rate error, D on the angular acceleration (rad/s² per rad/s²); with
    # ~60 ms of motor lag, P 25 and D 0.5 give a damping ratio near 0.6
    rate_p: tuple[float, float, float] = (25.0, 25.0, 8.0)
    rate_i: tuple[float, float, float] = (6.0, 6.0, 3.0)
    rate_d: tuple[float, float, float] = (0.5, 0.5, 0.0)
    rate_i_limit: float = 2.0  # rad/s-equivalent cap on the rate integrators
    # lean-angle limit from thrust headroom (ArduPilot's althold lean angle): the tilt stays where
    # the lift needs at most this share of the four rotors' full thrust; 0 turns it off (the F450,
    # whose thrust-to-weight of 4.5 never reaches it)
    lean_margin: float = 0.0


@dataclass
class Setpoint:
    """What the mission asks for now (NED, metres, m/s, radians)."""

    pos_ned_m: tuple[float, float, float] | None
    vel_ned_ms: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rad: float | None = 0.0
    yaw_rate_rads: float = 0.0
    max_tilt_rad: float | None = None
    acc_ned_mss: tuple[float, float, float] = (0.0, 0.0, 0.0)  # feed-forward of the reference


def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


class Mixer:
    """Quad-X mixer: collective thrust and body torques to four motor thrusts; yaw yields first.
    It knows the nominal rotors only (their geometry, yaw-to-thrust ratio and full thrust)."""

    def __init__(self, rotors: Rotors, max_thrust_n: float | None = None) -> None:
        g = rotors.geometry
        k_yaw = rotors.cp0 * rotors._kq_w2 / (rotors.ct0 * rotors._kt_w2)  # yaw N·m per N of thrust
        a = np.array(
            [
                [1.0, 1.0, 1.0, 1.0],
                [-y for y in g.y_m],
                list(g.x_m),
                [d * k_yaw for d in g.yaw_dir],
            ]
        )
        inv = np.linalg.inv(a)
        self._inv = [[float(v) for v in row] for row in inv]
        self.max_thrust_n = rotors.max_thrust_n() if max_thrust_n is None else max_thrust_n

    def mix(self, thrust_n: float, tx: float, ty: float, tz: float) -> list[float]:
        """Per-motor thrusts within [0, max]; roll/pitch keep priority over collective, and yaw
        gets only what is left (written out per motor: this runs at the physics rate)."""
        (a0, a1, a2, a3), (b0, b1, b2, b3), (c0, c1, c2, c3), (d0, d1, d2, d3) = self._inv
        tmax = self.max_thrust_n
        m0 = a0 * thrust_n + a1 * tx + a2 * ty
        m1 = b0 * thrust_n + b1 * tx + b2 * ty
        m2 = c0 * thrust_n + c1 * tx + c2 * ty
        m3 = d0 * thrust_n + d1 * tx + d2 * ty
        lo = min(m0, m1, m2, m3)
        hi = max(m0, m1, m2, m3)
        if hi - lo > tmax:  # attitude demand alone exceeds the range: shrink it about the mean
            mean = 0.25 * (m0 + m1 + m2 + m3)
            k = tmax / (hi - lo)
            m0, m1, m2, m3 = (
                mean + k * (m0 - mean),
                mean + k * (m1 - mean),
                mean + k * (m2 - mean),
                mean + k * (m3 - mean),
            )
            lo = min(m0, m1, m2, m3)
            hi = max(m0, m1, m2, m3)
        shift = -lo if lo < 0.0 else (tmax - hi if hi > tmax else 0.0)
        base = (m0 + shift, m1 + shift, m2 + shift, m3 + shift)
        # yaw gets what is left, as on ArduPilot: never more than a fixed headroom per motor, and
        # never cutting a motor below half its thrust, so yaw cannot starve lift or attitude
        yaw = (a3 * tz, b3 * tz, c3 * tz, d3 * tz)
        s = 1.0
        head = YAW_HEADROOM * tmax
        for i in range(4):
            y = yaw[i]
            b = base[i]
            if y > 0.0:
                room = tmax - b
                room = head if head < room else room
                if y > room:
                    s = min(s, room / y)
            elif y < 0.0:
                room = 0.5 * b
                room = head if head < room else room
                if -y > room:
                    s = min(s, -room / y)
        if s < 0.0:
            s = 0.0
        out = [
            base[0] + s * yaw[0],
            base[1] + s * yaw[1],
            base[2] + s * yaw[2],
            base[3] + s * yaw[3],
        ]
        for i in range(4):
            t = out[i]
            if t < 0.0:
                out[i] = 0.0
            elif t > tmax:
                out[i] = tmax
        return out


def nominal_curve(rotors: Rotors, motor: MotorConfig) -> ThrustCurve:
    """The autopilot's thrust curve: full thrust is the nominal rotor's steady thrust at
    ``spin_max`` of the nominal battery voltage."""
    full = rotors.steady_thrust_n(motor.spin_max * motor.nominal_voltage_v)
    return ThrustCurve(motor, full)


class FlightController:
    """Cascaded controller; ``update`` returns the four motor outputs in PWM µs (integers), the
    mixer's thrusts through the inverse of the *nominal* thrust curve, as an autopilot does."""

    def __init__(
        self,
        rotors: Rotors,
        config: ControllerConfig | None = None,
        motor: MotorConfig | None = None,
    ) -> None:
        self.cfg = config or ControllerConfig()
        self.rotors = rotors
        self.motor = motor or MotorConfig()
        self.curve = nominal_curve(rotors, self.motor)
        self.mixer = Mixer(rotors, self.curve.max_thrust_n)
        self._pwm = self.curve.coefficients
        self.pwm_arm_us = self.motor.pwm_for_actuator(self.motor.spin_arm)
        self.pwm_off_us = self.motor.pwm_min_us
        # the input shaper's constants: gain, acceleration and the edge of its linear region
        k = 1.0 / self.cfg.att_input_tc_s
        acc = self.cfg.att_accel_max_rads2
        self._shape_k, self._shape_acc, self._shape_lin = k, acc, acc / (k * k)
        self.reset()

    def reset(self) -> None:
        """Zero the integrators (at arming and takeoff)."""
        self._vel_i = [0.0, 0.0, 0.0]
        self._rate_i = [0.0, 0.0, 0.0]
        self._prev_rate = [0.0, 0.0, 0.0]
        self.attitude_sp = (0.0, 0.0, 0.0)
        # roll/pitch target of the input shaper and its Euler rates (the vehicle starts level)
        self._phi_t = self._theta_t = 0.0
        self._phid_t = self._thetad_t = 0.0
        self.thrust_sp_n = 0.0
        self._lift = GRAVITY_MSS
        self._yaw_hold = False
        self._yaw_rate_ff = 0.0

    def idle(self) -> list[int]:
        """Armed on the ground: motors at ``spin_arm``."""
        c = self.pwm_arm_us
        return [c, c, c, c]

    def disarmed(self) -> list[int]:
        """Disarmed: the PWM minimum (the ESCs stop)."""
        c = self.pwm_off_us
        return [c, c, c, c]

    def update(
        self,
        dt: float,
        sp: Setpoint | None,
        pos_ned_m: tuple[float, float, float],
        vel_ned_ms: tuple[float, float, float],
        euler_rad: tuple[float, float, float],
        rate_body_rads: tuple[float, float, float],
        integrate: bool = True,
        outer_dt: float | None = None,
    ) -> list[int]:
        """One control step from the true state; returns the motor outputs (PWM µs).

        The position and velocity loops run only when ``sp`` is given (every ``outer_dt``, like an
        autopilot's slower navigation loop); attitude, rate and mixer run every call.
        ``integrate`` False freezes the integrators (on the ground).
        """
        if sp is not None:
            self._outer(outer_dt or dt, sp, pos_ned_m, vel_ned_ms, euler_rad, integrate)
        return self._inner(dt, euler_rad, rate_body_rads, integrate)

    def _outer(self, dt, sp, pos_ned_m, vel_ned_ms, euler_rad, integrate) -> None:
        c = self.cfg
        _phi, _theta, psi = euler_rad
        # position -> velocity
        vx, vy, vz = sp.vel_ned_ms
        if sp.pos_ned_m is not None:
            vx += c.pos_p * (sp.pos_ned_m[0] - pos_ned_m[0])
            vy += c.pos_p * (sp.pos_ned_m[1] - pos_ned_m[1])
            vz += c.pos_p * (sp.pos_ned_m[2] - pos_ned_m[2])
        sxy = math.hypot(vx, vy)
        if sxy > c.max_speed_xy_ms:
            k = c.max_speed_xy_ms / sxy
            vx, vy = vx * k, vy * k
        vz = _clip(vz, c.max_speed_z_ms)
        # velocity -> acceleration (NED)
        ex, ey, ez = vx - vel_ned_ms[0], vy - vel_ned_ms[1], vz - vel_ned_ms[2]
        vi = self._vel_i
        if integrate:
            vi[0] = _clip(vi[0] + ex * dt * c.vel_xy_i, 3.0)
            vi[1] = _clip(vi[1] + ey * dt * c.vel_xy_i, 3.0)
            vi[2] = _clip(vi[2] + ez * dt * c.vel_z_i, 6.0)
        ff = sp.acc_ned_mss
        ax = c.vel_xy_p * ex + vi[0] + ff[0]
        ay = c.vel_xy_p * ey + vi[1] + ff[1]
        az = _clip(c.vel_z_p * ez + vi[2] + ff[2], 0.8 * GRAVITY_MSS)
        lift = GRAVITY_MSS - az  # upward specific force wanted
        # tilt from the horizontal demand against at least 0.7 g of lift, so that a fast descent
        # (little lift) does not turn a modest horizontal demand into a steep bank
        lift_t = lift if lift > 0.7 * GRAVITY_MSS else 0.7 * GRAVITY_MSS
        max_tilt = sp.max_tilt_rad if sp.max_tilt_rad is not None else c.max_tilt_rad
        if c.lean_margin > 0.0:
            cos_min = c.nominal_mass_kg * lift_t / (c.lean_margin * 4.0 * self.mixer.max_thrust_n)
            lean = math.acos(cos_min) if cos_min < 1.0 else 0.0
            lean = lean if lean > MIN_LEAN_RAD else MIN_LEAN_RAD
            max_tilt = lean if lean < max_tilt else max_tilt
        axy_max = lift_t * math.tan(max_tilt)
        axy = math.hypot(ax, ay)
        if axy > axy_max:
            k = axy_max / axy
            ax, ay = ax * k, ay * k
        # acceleration -> attitude, in the heading frame
        cpsi, spsi = math.cos(psi), math.sin(psi)
        a_fwd = cpsi * ax + spsi * ay
        a_right = -spsi * ax + cpsi * ay
        theta_sp = -math.atan2(a_fwd, lift_t)
        phi_sp = math.atan2(a_right * math.cos(theta_sp), lift_t)
        psi_sp = psi if sp.yaw_rad is None else sp.yaw_rad
        self.attitude_sp = (phi_sp, theta_sp, psi_sp)
        self._yaw_hold = sp.yaw_rad is not None
        self._yaw_rate_ff = sp.yaw_rate_rads
        self._lift = lift

    def _inner(self, dt, euler_rad, rate_body_rads, integrate) -> list[int]:
        c = self.cfg
        phi, theta, psi = euler_rad
        phi_sp, theta_sp, psi_sp = self.attitude_sp
        cphi, sphi = math.cos(phi), math.sin(phi)
        ctheta, stheta = math.cos(theta), math.sin(theta)
        tilt_cos = cphi * ctheta
        if tilt_cos < 0.5:
            tilt_cos = 0.5
        thrust = c.nominal_mass_kg * self._lift / tilt_cos
        self.thrust_sp_n = thrust
        p, q, r = rate_body_rads
        sec_phi = 1.0 / cphi if cphi > 0.2 else 5.0  # (a tumbling vehicle: keep the map bounded)
        tan_theta = stheta / ctheta if ctheta > 0.2 else (5.0 if stheta > 0.0 else -5.0)
        # The roll/pitch target is a thrust direction fixed in the world. Yawing about the body z
        # axis leaves that direction alone but changes its Euler angles (phid = tan(theta)
        # cos(phi) r, thetad = -sin(phi) r with p = q = 0), so the target is carried along by the
        # measured r, and the body rates p, q below serve roll and pitch only: heading acts
        # through r alone, and a heading demand the motors cannot meet (yaw has the lowest
        # priority in the mixer) does not turn into roll or pitch.
        phi_t = self._phi_t + tan_theta * cphi * r * dt
        theta_t = self._theta_t - sphi * r * dt
        # Input shaping: the target moves toward the set-point at a bounded rate and angular
        # acceleration; its rate and acceleration are fed forward, P acts on (target - attitude).
        k_sh, acc, lin = self._shape_k, self._shape_acc, self._shape_lin
        dv = acc * dt
        mrp = c.max_rate_rp_rads
        phid_t0, thetad_t0 = self._phid_t, self._thetad_t
        phid_t = _shape(phi_sp - phi_t, phid_t0, k_sh, acc, lin, dv, mrp)
        thetad_t = _shape(theta_sp - theta_t, thetad_t0, k_sh, acc, lin, dv, mrp)
        phi_t += phid_t * dt
        theta_t += thetad_t * dt
        self._phi_t, self._theta_t, self._phid_t, self._thetad_t = phi_t, theta_t, phid_t, thetad_t
        inv_dt = 1.0 / dt
        # attitude -> body rates through the Euler kinematics with r = 0 (phid = p + tan(theta)
        # sin(phi) q, thetad = cos(phi) q); r then gives the heading rate psid = (sin(phi) q +
        # cos(phi) r) / cos(theta)
        e_phi, e_theta = phi_t - phi, theta_t - theta
        if not (-math.pi < e_phi < math.pi and -math.pi < e_theta < math.pi):  # (tumbling)
            e_phi, e_theta = wrap_pi(e_phi), wrap_pi(e_theta)
        phid = phid_t + c.att_p * e_phi
        thetad = thetad_t + c.att_p * e_theta
        psid = self._yaw_rate_ff
        if self._yaw_hold:
            psid += c.yaw_p * wrap_pi(psi_sp - psi)
        # (the clips to +-limit below are _clip written out: this runs at the physics rate)
        mr = c.max_rate_yaw_rads
        psid = mr if psid > mr else (-mr if psid < -mr else psid)
        q_sp = thetad * sec_phi
        p_sp = phid - tan_theta * sphi * q_sp
        p_sp = mrp if p_sp > mrp else (-mrp if p_sp < -mrp else p_sp)
        q_sp = mrp if q_sp > mrp else (-mrp if q_sp < -mrp else q_sp)
        r_sp = (ctheta * psid - sphi * q_sp) * sec_phi
        r_sp = mr if r_sp > mr else (-mr if r_sp < -mr else r_sp)
        # the target's angular acceleration, in body axes the same way, is fed forward as torque
        fq = (thetad_t - thetad_t0) * inv_dt * sec_phi
        fp = (phid_t - phid_t0) * inv_dt - tan_theta * sphi * fq
        fr = -sphi * sec_phi * fq
        # rates -> torques (PID, derivative on the measurement)
        ri, prev = self._rate_i, self._prev_rate
        kp, ki, kd, inertia = c.rate_p, c.rate_i, c.rate_d, c.inertia_kgm2
        lim = c.rate_i_limit
        ep, eq, er = p_sp - p, q_sp - q, r_sp - r
        if integrate:
            i0 = ri[0] + ep * dt * ki[0]
            i1 = ri[1] + eq * dt * ki[1]
            i2 = ri[2] + er * dt * ki[2]
            ri[0] = lim if i0 > lim else (-lim if i0 < -lim else i0)
            ri[1] = lim if i1 > lim else (-lim if i1 < -lim else i1)
            ri[2] = lim if i2 > lim else (-lim if i2 < -lim else i2)
        # the D term damps the measured angular acceleration against the fed-forward one (not
        # against zero), so that it does not cancel part of the feed-forward
        tx = inertia[0] * (kp[0] * ep + ri[0] + kd[0] * (fp - (p - prev[0]) * inv_dt) + fp)
        ty = inertia[1] * (kp[1] * eq + ri[1] + kd[1] * (fq - (q - prev[1]) * inv_dt) + fq)
        tz = inertia[2] * (kp[2] * er + ri[2] + kd[2] * (fr - (r - prev[2]) * inv_dt) + fr)
        self._prev_rate = [p, q, r]
        t0, t1, t2, t3 = self.mixer.mix(thrust, tx, ty, tz)
        # the nominal thrust curve's PWM for each thrust (ThrustCurve.pwm_for_thrust, inline;
        # the mixer keeps every thrust within 0..max, so no clipping is needed)
        c0, c1, k1, k2, k3 = self._pwm
        sqrt = math.sqrt
        return [
            int(c0 + c1 * (sqrt(k1 + k2 * t0) + k3 * t0) + 0.5),
            int(c0 + c1 * (sqrt(k1 + k2 * t1) + k3 * t1) + 0.5),
            int(c0 + c1 * (sqrt(k1 + k2 * t2) + k3 * t2) + 0.5),
            int(c0 + c1 * (sqrt(k1 + k2 * t3) + k3 * t3) + 0.5),
        ]


def _shape(
    err: float, rate: float, k: float, acc: float, lin: float, dv: float, max_rate: float
) -> float:
    """One step of the input shaper: the target rate that closes ``err`` (set-point - target) by a
    square-root controller (linear ``k * err`` near, ``sqrt(2 acc |err|)``-like far, so that the
    target can stop at the set-point at deceleration ``acc``), reached from ``rate`` by at most
    ``dv`` (``acc * dt``) and capped at ``max_rate``; ``lin`` is ``acc / k**2``."""
    if err > lin:
        want = math.sqrt(2.0 * acc * (err - 0.5 * lin))
    elif err < -lin:
        want = -math.sqrt(2.0 * acc * (-err - 0.5 * lin))
    else:
        want = k * err
    if want > rate + dv:
        want = rate + dv
    elif want < rate - dv:
        want = rate - dv
    return max_rate if want > max_rate else (-max_rate if want < -max_rate else want)


def _clip(value: float, limit: float) -> float:
    """Clip to [-limit, limit]."""
    return limit if value > limit else (-limit if value < -limit else value)
