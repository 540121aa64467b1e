"""What the daemon knows about the vehicle it watches: which one it is, whether it is armed and
airborne, which IMU message it monitors, and whether that stream is fast enough."""

from __future__ import annotations

import logging
from collections import deque
from dataclasses import dataclass
from typing import Any

from fdid.imu import IMU_SOURCES

log = logging.getLogger(__name__)

MAV_AUTOPILOT_INVALID = 8
MAV_TYPE_GCS = 6
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_LANDED_STATE_UNDEFINED = 0
AIRBORNE_LANDED_STATES = (2, 3, 4)  # IN_AIR, TAKEOFF, LANDING


@dataclass
class Vehicle:
    """The watched autopilot: ids, armed flag, landed state (None until one is reported)."""

    system_id: int
    component_id: int
    mav_type: int
    autopilot: int
    armed: bool = False
    landed_state: int | None = None
    last_heartbeat: float = 0.0
    picked_at: float = 0.0

    def flying(self, now: float, landed_wait_s: float = 2.0) -> bool:
        """Armed and airborne by EXTENDED_SYS_STATE's landed state. An autopilot that reports
        none within ``landed_wait_s`` of being picked (or reports UNDEFINED) counts as airborne
        while armed."""
        if not self.armed:
            return False
        state = self.landed_state
        if state is None:
            return now - self.picked_at >= landed_wait_s
        if state == MAV_LANDED_STATE_UNDEFINED:
            return True
        return state in AIRBORNE_LANDED_STATES


class VehicleTracker:
    """Picks the vehicle (the first autopilot HEARTBEAT, or the configured system id) and keeps
    its armed and landed state."""

    def __init__(self, system_id: int | None, own_ids: tuple[int, int] | None = None) -> None:
        self.wanted = system_id
        self.own_ids = own_ids
        self.vehicle: Vehicle | None = None

    def on_heartbeat(self, msg: Any, now: float) -> bool:
        """Returns True when this heartbeat picked the vehicle."""
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        v = self.vehicle
        if v is not None:
            if sysid == v.system_id and compid == v.component_id:
                armed = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
                if armed != v.armed:
                    log.info("vehicle %d: %s", sysid, "armed" if armed else "disarmed")
                v.armed = armed
                v.last_heartbeat = now
            return False
        if (sysid, compid) == self.own_ids or not self._is_autopilot(msg):
            return False
        if self.wanted is not None and sysid != self.wanted:
            return False
        self.vehicle = Vehicle(
            sysid,
            compid,
            msg.type,
            msg.autopilot,
            bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED),
            None,
            now,
            now,
        )
        log.info(
            "vehicle: system %d component %d (MAV_TYPE %d, MAV_AUTOPILOT %d)%s",
            sysid,
            compid,
            msg.type,
            msg.autopilot,
            ", armed" if self.vehicle.armed else "",
        )
        return True

    @staticmethod
    def _is_autopilot(msg: Any) -> bool:
        return msg.autopilot != MAV_AUTOPILOT_INVALID and msg.type not in (
            MAV_TYPE_GCS,
            MAV_TYPE_ONBOARD_CONTROLLER,
        )

    def on_extended_sys_state(self, msg: Any) -> None:
        v = self.vehicle
        if v is None or msg.get_srcSystem() != v.system_id:
            return
        state = int(msg.landed_state)
        if state != v.landed_state:
            log.info("vehicle %d: landed state %d", v.system_id, state)
        v.landed_state = state


class ImuSelector:
    """The IMU message to monitor: the configured one, or (``auto``) the best of those the
    vehicle sends (order of :data:`fdid.imu.IMU_SOURCES`) after watching for ``probe_s``.

    When the vehicle sends none, ``poll`` asks for one to be requested, in preference order. A
    chosen source whose samples keep being rejected (:meth:`rejected`: ``reject_after`` in a row,
    or every one for ``reject_after_s``) gives way to the next one the vehicle sends
    (:meth:`fall_back`), configured or not: a daemon that watches nothing is no use."""

    def __init__(
        self,
        configured: str = "auto",
        probe_s: float = 1.0,
        reject_after: int = 20,
        reject_after_s: float = 1.0,
    ) -> None:
        self.configured = configured
        self.probe_s = probe_s
        self.reject_after = reject_after
        self.reject_after_s = reject_after_s
        self.source: str | None = None if configured == "auto" else configured
        self.seen: dict[str, int] = {}
        self.failed: list[str] = []  # sources given up, in order
        self.reject_note = ""  # why the latest one was given up
        self.exhausted_said = False
        self._rejects = 0  # in a row
        self._first_reject = 0.0
        self._since: float | None = None
        self._next_request = 0

    def start(self, now: float) -> None:
        """The vehicle is known: start watching."""
        self._since = now

    def saw(self, name: str) -> None:
        self.seen[name] = self.seen.get(name, 0) + 1

    def accepted(self) -> None:
        """A sample of the chosen source was usable."""
        self._rejects = 0

    def rejected(self, now: float, note: str) -> bool:
        """A sample of the chosen source was rejected; True when it is time to fall back."""
        if self._rejects == 0:
            self._first_reject = now
        self._rejects += 1
        self.reject_note = note
        return self._rejects >= self.reject_after or (
            self._rejects >= 3 and now - self._first_reject >= self.reject_after_s
        )

    def fall_back(self) -> str | None:
        """Give up the chosen source for the best other one seen from the vehicle (None, and
        the source kept, when there is none)."""
        cur = self.source
        others = [s for s in IMU_SOURCES if self.seen.get(s) and s != cur and s not in self.failed]
        self._rejects = 0
        if not others:
            return None
        if cur is not None:
            self.failed.append(cur)
        self.source = others[0]
        return self.source

    def poll(self, now: float) -> tuple[str, str] | None:
        """``("choose", name)`` once a source is chosen, ``("request", name)`` when the vehicle
        should be asked for one, else None."""
        if self.source is not None or self._since is None or now - self._since < self.probe_s:
            return None
        present = [s for s in IMU_SOURCES if self.seen.get(s)]
        if present:
            self.source = present[0]
            return ("choose", self.source)
        name = IMU_SOURCES[self._next_request % len(IMU_SOURCES)]
        self._next_request += 1
        self._since = now  # watch again for as long
        return ("request", name)


# stream statuses
NONE, CHECKING, REQUESTED, OK, TOO_SLOW = "none", "checking", "requested", "ok", "too_slow"


class StreamMonitor:
    """The received rate of the monitored IMU message against the rate the model needs.

    ``sample(now)`` per message; ``poll(now)`` returns what to do: ``request`` (ask the vehicle
    for the rate), ``too_slow`` (say so: once per episode), ``resumed`` (fast enough again after
    a report), ``lost`` (no sample for a while, said once), ``ok`` (first found fast enough)."""

    def __init__(
        self,
        min_rate_hz: float,
        window_s: float = 2.0,
        grace_s: float = 3.0,
        timeout_s: float = 1.0,
        check_s: float = 0.5,
        provisional_s: float = 0.1,
    ) -> None:
        self.min_rate_hz = min_rate_hz
        self.window_s = window_s
        self.grace_s = max(grace_s, window_s)
        self.timeout_s = timeout_s
        self.check_s = min(check_s, window_s)
        self.provisional_s = provisional_s
        self.status = NONE
        self._arrivals: deque[float] = deque()
        self._t0 = 0.0
        self._deadline = 0.0
        self._last = 0.0
        self._n_at_last = 0
        self._rate = 0.0
        self.slow_reported = False
        self.lost_reported = False

    def sample(self, now: float) -> None:
        a = self._arrivals
        a.append(now)
        if self.status == NONE:
            self.status = CHECKING
            self._t0 = now
        start = now - self.window_s
        while a[0] < start:
            a.popleft()
        self._n_at_last = len(a)
        self._last = now

    def _lost_after(self) -> float:
        """Silence that means the stream is lost: ``timeout_s``, or five typical gaps of a slow
        stream (its rate over the window up to the last message), whichever is longer."""
        return max(self.timeout_s, 5.0 * self.window_s / max(1, self._n_at_last))

    def rate(self, now: float) -> float:
        """Messages per second over the last window (or since the first, when shorter)."""
        a = self._arrivals
        start = now - self.window_s
        while a and a[0] < start:
            a.popleft()
        span = min(self.window_s, now - self._t0) if self.status != NONE else self.window_s
        self._rate = len(a) / span if span > 0 else 0.0
        return self._rate

    def provisional_ok(self, now: float) -> bool:
        """While still checking: the samples so far, over at least ``provisional_s`` (or half
        the check, if shorter), came at the minimum rate or faster, so an event need not wait
        for the check to end. The daemon passes what the models' first window after a gap
        reads (:attr:`fdid.pipeline.Pipeline.fresh_s`): a stream as fast as that window needs."""
        a = self._arrivals
        if self.status != CHECKING or len(a) < 2:
            return False
        span = a[-1] - a[0]
        need = min(self.provisional_s, self.check_s / 2)
        return span >= need - 1e-9 and (len(a) - 1) / span >= self.min_rate_hz

    @property
    def last_rate(self) -> float:
        return self._rate

    def poll(self, now: float) -> list[str]:
        if self.status == NONE:
            return []
        out: list[str] = []
        rate = self.rate(now)
        quiet = now - self._last
        if quiet > self._lost_after():
            self.status = NONE
            self._arrivals.clear()
            self._rate = 0.0
            if not self.lost_reported:
                self.lost_reported = True
                out.append("lost")
            return out
        fast = rate >= self.min_rate_hz
        st = self.status
        if st == CHECKING:
            if now - self._t0 < self.check_s:
                return out
            if fast:
                out += self._ok()
            else:
                self.status = REQUESTED
                self._deadline = now + self.grace_s
                out.append("request")
        elif st == REQUESTED:
            if fast:
                out += self._ok()
            elif now >= self._deadline:
                self.status = TOO_SLOW
                if not self.slow_reported:
                    self.slow_reported = True
                    out.append("too_slow")
        elif st == OK:
            if not fast and now - self._t0 >= self.window_s:
                self.status = REQUESTED
                self._deadline = now + self.grace_s
                out.append("request")
        elif st == TOO_SLOW and fast:
            out += self._ok()
        return out

    def _ok(self) -> list[str]:
        self.status = OK
        if self.slow_reported or self.lost_reported:
            self.slow_reported = self.lost_reported = False
            return ["resumed"]
        return ["ok"]
