"""Missions: a seeded list of commands, turned into a smooth reference trajectory (position,
velocity, yaw and phase against flight time) by a small kinematic generator with acceleration and
speed limits. The controller follows the reference; the distance to it is the tracking error.

Every mission but ``takeoff_land`` starts in a hover at a few metres; ``takeoff_land`` starts on the
ground, arms, takes off, flies and lands.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from firmware_sim.controller import Setpoint, wrap_pi
from firmware_sim.errors import ConfigError

REF_HZ = 100.0
PHASES = ("ground", "takeoff", "mission", "land", "landed")
MIN_ALT_M = 4.0
MAX_ALT_M = 30.0
MAX_RANGE_M = 60.0
MAX_VERTICAL_ACCEL_MSS = 2.5
# landing as on ArduCopter: descend fast (LAND_SPEED_HIGH) to a few metres, then slowly (LAND_SPEED)
LAND_FAST_MS = 1.5
LAND_SLOW_BELOW_M = 3.0
LAND_MARGIN_S = 4.0  # takeoff_land plans its reference to touch down this long before the end


@dataclass(frozen=True)
class Command:
    """One step of a mission; fields unused by a kind are ignored."""

    kind: str  # "hold" | "goto" | "vel" | "yaw_rate" | "takeoff" | "land" | "idle"
    duration_s: float = 0.0
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)  # NED metres (goto), NED m/s (vel)
    speed_ms: float = 2.0
    yaw_rad: float | None = None  # None: keep; "goto" faces its direction of travel
    yaw_rate_rads: float = 0.0
    accel_mss: float = 2.5


class Mission:
    """A reference trajectory sampled at ``REF_HZ``: ``setpoint(t)`` and ``phase(t)``."""

    def __init__(
        self,
        name: str,
        commands: list[Command],
        start_pos: tuple[float, float, float],
        start_yaw: float,
        on_ground: bool,
        duration_s: float,
    ) -> None:
        self.name = name
        self.commands = commands
        self.start_pos = start_pos
        self.start_yaw = start_yaw
        self.on_ground = on_ground
        self.duration_s = duration_s
        self._build()

    def _build(self) -> None:
        dt = 1.0 / REF_HZ
        p = list(self.start_pos)
        v = [0.0, 0.0, 0.0]
        yaw = self.start_yaw
        pos, vel, yaws, rates, phases = [], [], [], [], []
        phase = PHASES.index("ground" if self.on_ground else "mission")
        mission_phase = PHASES.index("mission")

        def push(yaw_rate: float) -> None:
            pos.append(tuple(p))
            vel.append(tuple(v))
            yaws.append(yaw)
            rates.append(yaw_rate)
            phases.append(phase)

        total = round(self.duration_s * REF_HZ)
        for cmd in self.commands:
            if len(pos) >= total:
                break
            if cmd.kind in ("takeoff", "land"):
                phase = PHASES.index(cmd.kind)
            elif cmd.kind == "idle":
                phase = PHASES.index("ground")
            elif phase == PHASES.index("takeoff"):
                phase = PHASES.index("mission")
            steps = round(cmd.duration_s * REF_HZ) if cmd.duration_s else 10**9
            target = cmd.target
            for _ in range(steps):
                if len(pos) >= total:
                    break
                yaw_rate = 0.0
                if cmd.kind == "goto" or cmd.kind == "takeoff":
                    d = [target[i] - p[i] for i in range(3)]
                    dist = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
                    if dist < 0.05 and math.sqrt(sum(x * x for x in v)) < 0.05:
                        break
                    s = min(cmd.speed_ms, math.sqrt(2.0 * 0.8 * cmd.accel_mss * dist))
                    want = [x / dist * s for x in d] if dist > 1e-6 else [0.0, 0.0, 0.0]
                    if cmd.kind == "goto" and math.hypot(d[0], d[1]) > 2.0:
                        want_yaw = math.atan2(d[1], d[0])
                        yaw_step = max(-1.0 * dt, min(1.0 * dt, wrap_pi(want_yaw - yaw)))
                        yaw = wrap_pi(yaw + yaw_step)
                        yaw_rate = yaw_step / dt
                elif cmd.kind == "vel":
                    want = list(target)
                elif cmd.kind == "land":
                    fast = p[2] < -LAND_SLOW_BELOW_M and cmd.speed_ms < LAND_FAST_MS
                    want = [0.0, 0.0, LAND_FAST_MS if fast else cmd.speed_ms]
                else:  # hold, yaw_rate, idle
                    want = [0.0, 0.0, 0.0]
                if cmd.kind == "yaw_rate":
                    yaw = wrap_pi(yaw + cmd.yaw_rate_rads * dt)
                    yaw_rate = cmd.yaw_rate_rads
                elif cmd.yaw_rad is not None and cmd.kind != "goto":
                    yaw_step = max(-1.5 * dt, min(1.5 * dt, wrap_pi(cmd.yaw_rad - yaw)))
                    yaw = wrap_pi(yaw + yaw_step)
                    yaw_rate = yaw_step / dt
                dv = [want[i] - v[i] for i in range(3)]
                n = math.sqrt(dv[0] ** 2 + dv[1] ** 2 + dv[2] ** 2)
                lim = cmd.accel_mss * dt
                if n > lim:
                    dv = [x / n * lim for x in dv]
                vlim = MAX_VERTICAL_ACCEL_MSS * dt  # vertical demand stays gentle, as on AP/PX4
                dv[2] = vlim if dv[2] > vlim else (-vlim if dv[2] < -vlim else dv[2])
                if phase == mission_phase:  # brake for the floor
                    floor = _floor_speed(p[2])
                    if v[2] + dv[2] > floor:
                        dv[2] = max(floor - v[2], -vlim)
                v = [v[i] + dv[i] for i in range(3)]
                p = [p[i] + v[i] * dt for i in range(3)]
                if phase == PHASES.index("land") and p[2] > 0.3:
                    p[2] = 0.3  # aim a little below the ground so the gear settles
                push(yaw_rate)
        while len(pos) < total:  # pad with a hold
            v = [0.0, 0.0, 0.0]
            push(0.0)
        self._pos = pos
        self._vel = vel
        acc = [
            tuple((b - a) * REF_HZ for a, b in zip(v0, v1, strict=True))
            for v0, v1 in itertools.pairwise(vel)
        ]
        self._acc = [*acc, (0.0, 0.0, 0.0)]
        self._yaw = yaws
        self._rate = rates
        self._phase = phases

    def _index(self, t_s: float) -> int:
        k = int(t_s * REF_HZ)
        return 0 if k < 0 else (k if k < len(self._pos) else len(self._pos) - 1)

    def setpoint(self, t_s: float) -> Setpoint:
        k = self._index(t_s)
        return Setpoint(self._pos[k], self._vel[k], self._yaw[k], self._rate[k], None, self._acc[k])

    def phase(self, t_s: float) -> str:
        return PHASES[self._phase[self._index(t_s)]]

    def reference_pos(self, t_s: float) -> tuple[float, float, float]:
        return self._pos[self._index(t_s)]

    @property
    def reference(self) -> np.ndarray:
        """The whole reference, shape (n, 3), NED metres at ``REF_HZ``."""
        return np.asarray(self._pos)


def _floor_speed(z_ned: float) -> float:
    """The fastest descent (m/s, NED down) from ``z_ned`` that can still stop at ``MIN_ALT_M``
    braking at 0.8 of the reference's vertical acceleration: a leg that would take the vehicle
    lower is levelled off there, as an autopilot's altitude fence brakes."""
    height = -z_ned - MIN_ALT_M
    return math.sqrt(2.0 * 0.8 * MAX_VERTICAL_ACCEL_MSS * height) if height > 0.0 else 0.0


def _altitude_ok(z_ned: float) -> bool:
    return -MAX_ALT_M <= z_ned <= -MIN_ALT_M


def _draw_velocity(rng, here, max_speed, max_vz):
    """A random velocity that keeps the vehicle inside the flying box."""
    for _ in range(20):
        heading = float(rng.uniform(-math.pi, math.pi))
        dist = math.hypot(here[0], here[1])
        if dist > MAX_RANGE_M * 0.6:  # head back toward home
            heading = math.atan2(-here[1], -here[0]) + float(rng.uniform(-0.6, 0.6))
        speed = float(rng.uniform(0.5, max_speed))
        vz = float(rng.uniform(-max_vz, max_vz))
        if here[2] + vz * 4.0 > -MIN_ALT_M - 1.0:
            vz = -abs(vz)
        if here[2] + vz * 4.0 < -MAX_ALT_M + 2.0:
            vz = abs(vz)
        return (speed * math.cos(heading), speed * math.sin(heading), vz)
    return (0.0, 0.0, 0.0)


def _advance(here, vel, seconds):
    return tuple(here[i] + vel[i] * seconds for i in range(3))


def make_mission(name: str, rng: np.random.Generator, duration_s: float) -> Mission:
    """Build a named mission for ``duration_s`` of flight from ``rng``."""
    if name not in MISSIONS:
        raise ConfigError(f"unknown mission {name!r}; choose from {', '.join(MISSIONS)}")
    if duration_s <= 0:
        raise ConfigError("duration must be positive")
    return MISSIONS[name](rng, duration_s)


def _hover(rng, duration_s):
    alt = float(rng.uniform(6.0, 15.0))
    yaw = float(rng.uniform(-math.pi, math.pi))
    cmds = []
    t = 0.0
    while t < duration_s:
        hold = float(rng.uniform(5.0, 15.0))
        cmds.append(Command("hold", hold, yaw_rad=yaw))
        t += hold
        yaw = wrap_pi(yaw + float(rng.uniform(-1.5, 1.5)))
    return Mission("hover", cmds, (0.0, 0.0, -alt), cmds[0].yaw_rad or 0.0, False, duration_s)


def _waypoints(rng, duration_s):
    alt = float(rng.uniform(6.0, 15.0))
    cmds = [Command("hold", 2.0)]
    for _ in range(int(duration_s / 5) + 2):
        target = (
            float(rng.uniform(-40.0, 40.0)),
            float(rng.uniform(-40.0, 40.0)),
            -float(rng.uniform(MIN_ALT_M + 2.0, 20.0)),
        )
        cmds.append(Command("goto", target=target, speed_ms=float(rng.uniform(2.0, 5.0))))
        cmds.append(Command("hold", float(rng.uniform(0.5, 3.0))))
    return Mission(
        "waypoints", cmds, (0.0, 0.0, -alt), float(rng.uniform(-3, 3)), False, duration_s
    )


def _velocity(rng, duration_s, aggressive=False):
    alt = float(rng.uniform(8.0, 18.0))
    here = (0.0, 0.0, -alt)
    cmds = [Command("hold", 2.0)]
    t = 2.0
    while t < duration_s:
        seconds = float(rng.uniform(1.5, 4.0) if aggressive else rng.uniform(2.0, 6.0))
        if aggressive and rng.uniform() < 0.25:
            rate = float(rng.choice([-1, 1]) * rng.uniform(1.5, 3.5))  # a yaw spin, from rest
            cmds.append(Command("vel", 1.5, target=(0.0, 0.0, 0.0), accel_mss=4.0))
            cmds.append(Command("yaw_rate", seconds, yaw_rate_rads=rate))
        else:
            vel = _draw_velocity(rng, here, 5.0, 3.0 if aggressive else 1.5)
            accel = float(rng.uniform(3.5, 5.5) if aggressive else rng.uniform(1.5, 3.0))
            yaw = float(rng.uniform(-math.pi, math.pi)) if rng.uniform() < 0.5 else None
            cmds.append(Command("vel", seconds, target=vel, accel_mss=accel, yaw_rad=yaw))
            here = _advance(here, vel, seconds)
        t += seconds
    name = "aggressive" if aggressive else "velocity"
    return Mission(name, cmds, (0.0, 0.0, -alt), float(rng.uniform(-3, 3)), False, duration_s)


def _aggressive(rng, duration_s):
    return _velocity(rng, duration_s, aggressive=True)


def _goto_s(dist_m: float, speed_ms: float, accel_mss: float = 2.5) -> float:
    """About how long the reference takes for a ``goto`` of ``dist_m`` (as ``Mission._build``:
    speed up at ``accel``, brake at 0.8 ``accel``), plus a little for the final approach."""
    a_up, a_down = accel_mss, 0.8 * accel_mss
    ramps_m = speed_ms**2 / (2.0 * a_up) + speed_ms**2 / (2.0 * a_down)
    if dist_m >= ramps_m:
        return speed_ms / a_up + speed_ms / a_down + (dist_m - ramps_m) / speed_ms + 0.5
    peak = math.sqrt(2.0 * dist_m / (1.0 / a_up + 1.0 / a_down))
    return peak / a_up + peak / a_down + 0.5


def _land_s(alt_m: float, slow_ms: float) -> float:
    """About how long the reference takes to land from ``alt_m`` (fast, then slow)."""
    fast_m = max(alt_m - LAND_SLOW_BELOW_M, 0.0)
    return fast_m / LAND_FAST_MS + (alt_m - fast_m) / slow_ms + LAND_FAST_MS / 2.5 + 1.0


def _takeoff_land(rng, duration_s):
    """Idle, take off, fly legs, come home and land; the legs are as many as leave time to touch
    down ``LAND_MARGIN_S`` before the end of the flight (in a short flight the first leg is
    shortened, or there is none)."""
    alt = float(rng.uniform(5.0, 15.0))
    cmds = [Command("idle", 1.5), Command("takeoff", target=(0.0, 0.0, -alt), speed_ms=1.5)]
    land_speed = 0.7
    t = 1.5 + _goto_s(alt, 1.5, MAX_VERTICAL_ACCEL_MSS)
    here = (0.0, 0.0)
    for i in range(8):
        target = (float(rng.uniform(-20, 20)), float(rng.uniform(-20, 20)), -alt)
        speed = float(rng.uniform(1.5, 4.0))
        leg = _goto_s(math.dist(here, target[:2]), speed) + 2.0
        home = _goto_s(math.hypot(target[0], target[1]), 3.0) + _land_s(alt, land_speed)
        while i == 0 and t + leg + home > duration_s - LAND_MARGIN_S and leg > 3.0:
            target = (0.7 * target[0], 0.7 * target[1], -alt)  # a shorter first leg
            leg = _goto_s(math.hypot(target[0], target[1]), speed) + 2.0
            home = _goto_s(math.hypot(target[0], target[1]), 3.0) + _land_s(alt, land_speed)
        if t + leg + home > duration_s - LAND_MARGIN_S:
            break
        cmds.append(Command("goto", target=target, speed_ms=speed))
        cmds.append(Command("hold", 2.0))
        t += leg
        here = target[:2]
    cmds.append(Command("goto", target=(0.0, 0.0, -alt), speed_ms=3.0))
    cmds.append(Command("land", speed_ms=land_speed))
    return Mission(
        "takeoff_land", cmds, (0.0, 0.0, 0.0), float(rng.uniform(-3, 3)), True, duration_s
    )


MISSIONS = {
    "hover": _hover,
    "waypoints": _waypoints,
    "velocity": _velocity,
    "aggressive": _aggressive,
    "takeoff_land": _takeoff_land,
}
