"""The chaos bench's rows and one row's run: the simulated vehicle's fault flight through the
chaos relay into a real ``fdid run`` (real UDP, the shipped models), and what came of it.

    vehicle --UDP--> relay (a disturbance) --UDP--> fdid run --UDP--> ground station (listener)

Every row flies the same flight (a hover, propeller loss M1+3 at 6 s of flight time, 8.5 s in
all), so the undisturbed row's delay is the reference of the others. Delay is measured as the
loopback bench measures it (:mod:`fdid.bench.loopback`): vehicle time from the onset to the end
of the deciding window (mapped back to the vehicle's own clock where the relay restamped it),
plus wall time from that window's last sample leaving the vehicle to the STATUSTEXT arriving, so
an alert the daemon held back (an untrusted stream) counts as late as it really was.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fdid.bench import chaos_disturb as cd
from fdid.bench.chaos_relay import Relay
from fdid.bench.loopback import (
    LINGER_S,
    ChainError,
    Daemon,
    FlightSpec,
    Listener,
    Received,
    Vehicle,
    alerts_of,
    free_udp_port,
)
from fdid.bench.vehicle import departure, onset_wall

log = logging.getLogger(__name__)
ONSET_S = 6.0
FLIGHT_S = 8.5
SEED = 18
MOTORS = (1, 3)
DELAY_SLACK_MS = 20.0  # the target: within the undisturbed delay + 20 ms
RETURN_SLACK_MS = 50.0  # after a link loss: within 50 ms of the stream's return
MONITOR_AFTER_RESTART_S = 0.5


class GroundStation(Listener):
    """The loopback bench's listener, taking only STATUSTEXT, FDID_FAULT and HEARTBEAT (what
    this bench judges), so a message of another kind never stops it."""

    def _run(self) -> None:
        from fdid.daemon.listener import fault_dict

        seen: set[tuple[int, int]] = set()
        while not self._stop:
            try:
                msg = self.conn.recv_match(type=WANTED, blocking=True, timeout=0.1)
            except OSError:
                return
            if msg is None:
                continue
            now, kind = time.time(), msg.get_type()
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            if kind == "HEARTBEAT":
                if msg.type != 18 or src in seen:  # MAV_TYPE_ONBOARD_CONTROLLER, first only
                    continue
                seen.add(src)
                self.received.append(Received(now, kind, src=src))
            elif kind == "STATUSTEXT" and str(msg.text).startswith("FDID:"):
                self.received.append(Received(now, kind, msg.text, int(msg.severity), src=src))
            elif kind == "FDID_FAULT":
                self.received.append(Received(now, kind, fault=fault_dict(msg), src=src))


WANTED = ["STATUSTEXT", "FDID_FAULT", "HEARTBEAT"]


@dataclass(frozen=True)
class Row:
    """One disturbance. ``make(imu_hz)`` builds it fresh; ``expect``: the ``stream`` statuses
    (``clock`` with its reason as ``clock:reason``) it should make the daemon say, once each;
    ``loss_end_s``: where a link loss ends (its "return"); ``restart_at_s``: kill -9 the daemon
    then and start it again on the same state file."""

    name: str
    make: Callable[[float], cd.Disturbance]
    expect: tuple[str, ...] = ()
    sign: bool = False
    loss_end_s: float | None = None
    restart_at_s: float | None = None
    quick: bool = False
    silent: bool = False  # the daemon should say nothing at all (no stream event)


def rows() -> list[Row]:
    """Every row of the bench, in order (the first is the reference)."""
    out = [Row("undisturbed", lambda hz: cd.Disturbance(), quick=True, silent=True)]
    for off in (-0.1, 0.1, 0.25, 0.5, 1.0):  # -0.1: the fault comes during the loss
        end = ONSET_S - off
        when = f"{off:g} s before the onset" if off > 0 else f"{-off:g} s after the onset"
        out.append(
            Row(
                f"link loss 3 s, ends {when}",
                lambda hz, e=end: cd.LinkLoss(e - 3.0, e),
                ("lost", "resumed"),
                loss_end_s=end,
                quick=off == 0.25,
            )
        )
    at = ONSET_S - 2.0
    out += [
        Row("vehicle reboot (time back to 3 s, sequence from 0)",
            lambda hz: cd.Restamp(at, restart_seq=True, reboot_to_usec=3_000_000),
            ("clock:reboot",), quick=True),
        Row("clock step back 0.5 s", lambda hz: cd.Restamp(at, 500_000), ("clock:step_back",)),
        Row("clock step forward 2 s", lambda hz: cd.Restamp(at, -2_000_000),
            ("clock:step_forward",)),
        Row("stray IMU frames near zero, 11/s", lambda hz: cd.StrayFrames(hz),
            ("clock:outliers",), quick=True),
        Row("duplicated stream (every frame twice)", lambda hz: cd.Duplicate(),
            ("order:frames received twice",)),
        Row("reordered frames (10 % of samples swapped)", lambda hz: cd.Reorder(),
            ("order:frames out of order",)),
        Row("flood: 10,000 other messages/s", lambda hz: cd.Flood(hz)),
        Row("random bytes from rotating ports (1000/s)", lambda hz: cd.RandomPorts(hz)),
        Row("impostor, unsigned link", lambda hz: cd.Impostor(), ("conflict",)),
        Row("impostor, signing required", lambda hz: cd.Impostor(), sign=True, quick=True,
            silent=True),
        Row("restart: kill -9 at 4 s, state file", lambda hz: cd.Disturbance(),
            restart_at_s=ONSET_S - 2.0, quick=True),
    ]  # fmt: skip
    return out


@dataclass
class RowResult:
    """What one row measured."""

    name: str
    alive: bool
    detected: bool
    right: bool
    delay_ms: float | None
    false_alarms: int
    said: dict[str, int]
    gcs_said: list[str]
    withheld: int
    expect: tuple[str, ...]
    relay: dict[str, Any]
    return_delay_ms: float | None = None  # after a link loss: alert arrival − stream's return
    loss_end_after_onset_ms: float | None = None
    monitoring_after_s: float | None = None  # restart row: first IMU sample → monitoring
    identified: list[int] = field(default_factory=list)
    silent: bool = False
    restart: bool = False
    error: str | None = None
    wall_s: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _key(ev: dict[str, Any]) -> str:
    d = ev.get("detail") or {}
    status = str(d.get("status", "?"))
    keyed = status in ("clock", "order") and "reason" in d  # which kind of time or order trouble
    return f"{status}:{d['reason']}" if keyed else status


def _disturbance(ev: dict[str, Any]) -> bool:
    """A ``stream`` event that says something about the stream, not which models decide (the
    motor-outputs path's changes, ``status: outputs``, follow the outputs, not a disturbance)."""
    return ev.get("event") == "stream" and (ev.get("detail") or {}).get("status") != "outputs"


def _stream_texts(received: list[Any]) -> list[str]:
    """The STATUSTEXTs the ground station got with a ``stream`` FDID_FAULT after them."""
    out, pending = [], None
    for r in received:
        if r.type == "STATUSTEXT":
            pending = r
        elif r.type == "FDID_FAULT" and pending is not None:
            if r.fault and r.fault.get("event") == "stream":
                out.append(pending.text)
            pending = None
    return out


def _bound(port: int) -> bool:
    """Whether a UDP socket is bound to ``port`` on this machine (``/proc/net/udp``)."""
    tag = f":{port:04X} "
    with contextlib.suppress(OSError), open("/proc/net/udp") as f:
        return any(tag in line.split("rem_address")[0][:40] for line in f)
    return False


def _signing_config(work: Path) -> list[str]:
    """A 32-byte key (mode 600) and a config requiring signing; ``--config`` for ``fdid run``."""
    key = os.urandom(32)
    key_path = work / "signing.key"
    key_path.write_bytes(key)
    key_path.chmod(0o600)
    cfg = work / "fdid.yaml"
    cfg.write_text(f"signing:\n  key_file: {key_path}\n  require: true\n")
    return ["--config", str(cfg)]


def run_row(row: Row, models: Path, work: Path, ref_delay_ms: float | None) -> RowResult:
    """Fly the row's fault flight through its disturbance; everything started is stopped."""
    t_start = time.monotonic()
    work.mkdir(parents=True, exist_ok=True)
    spec = FlightSpec(seed=SEED, motors=MOTORS, at=ONSET_S, duration_s=FLIGHT_S)
    dist = row.make(spec.imu_hz)
    extra = _signing_config(work) if row.sign else []
    key = (work / "signing.key").read_bytes() if row.sign else None
    if row.restart_at_s is not None:
        extra += ["--state-file", str(work / "state.json")]
    gcs_port, daemon_port = free_udp_port(), free_udp_port()
    listener = GroundStation(gcs_port)
    daemons: list[Daemon] = []
    relay: Relay | None = None
    vehicle: Vehicle | None = None
    alive, error = False, None
    bind_wall: float | None = None
    try:
        daemons.append(Daemon(models, daemon_port, gcs_port, work, extra=extra))
        daemons[0].wait_ready()
        relay = Relay(daemon_port, dist, key)
        vehicle = Vehicle(spec.vehicle_args(relay.port), work)
        if row.restart_at_s is not None:
            ports = (daemon_port, gcs_port)
            bind_wall = _restart(row, relay, vehicle, daemons, models, ports, work, extra)
        vehicle.wait(spec.duration + 60.0)
        time.sleep(LINGER_S)
        alive = daemons[-1].proc.poll() is None
    except ChainError as e:
        error = str(e)
    finally:
        if vehicle is not None:
            vehicle.stop()
        rcs = [d.stop() for d in daemons]
        if relay is not None:
            relay.close()
        listener.close()
    if daemons and rcs[-1] != 0 and error is None:
        error = f"fdid run exited {rcs[-1]} on SIGTERM: {daemons[-1].last_error()}"
    events = [e for d in daemons for e in d.events()]
    res = _measure(row, dist, listener.received, events, vehicle, relay, ref_delay_ms)
    res.alive = alive and error is None
    res.silent, res.restart = row.silent, row.restart_at_s is not None
    res.error = error
    if row.restart_at_s is not None and bind_wall is not None and relay is not None:
        res.monitoring_after_s = _monitoring_after(daemons[-1], relay, bind_wall)
    res.wall_s = round(time.monotonic() - t_start, 1)
    return res


def _restart(
    row: Row,
    relay: Relay,
    vehicle: Vehicle,
    daemons: list[Daemon],
    models: Path,
    ports: tuple[int, int],
    work: Path,
    extra: list[str],
) -> float | None:
    """kill -9 the daemon at the row's flight time and start it again on the same state file;
    returns the wall time its UDP port was bound again."""
    assert row.restart_at_s is not None
    while relay.t_s < row.restart_at_s and vehicle.proc.poll() is None:
        time.sleep(0.002)
    first = daemons[0]
    os.kill(first.pid, signal.SIGKILL)
    first.proc.wait(5)
    daemon_port, gcs_port = ports
    (work / "restarted").mkdir(exist_ok=True)
    again = Daemon(models, daemon_port, gcs_port, work / "restarted", extra=extra)
    daemons.append(again)
    bind_wall = None
    while again.proc.poll() is None and time.time() - again.start_wall < 30:
        if _bound(daemon_port):
            bind_wall = time.time()
            break
        time.sleep(0.002)
    again.wait_ready()
    return bind_wall


def _monitoring_after(d: Daemon, relay: Relay, bind_wall: float) -> float | None:
    first = relay.first_sample_after(wall=bind_wall)
    mon = next((w for w, m in d.notify.messages if m.startswith("STATUS=monitoring")), None)
    return None if first is None or mon is None else round(mon - first[1], 3)


def _measure(row: Row, dist: cd.Disturbance, received: list[Any], events: list[dict[str, Any]],
             vehicle: Vehicle | None, relay: Relay | None,
             ref_delay_ms: float | None) -> RowResult:  # fmt: skip
    said = Counter(_key(e) for e in events if _disturbance(e))
    withheld = sum(1 for e in events if (e.get("detail") or {}).get("withheld"))
    base = RowResult(row.name, False, False, False, None, 0, dict(said), _stream_texts(received),
                     withheld, row.expect, dict(relay.counts) if relay else {})  # fmt: skip
    if relay is not None:
        base.relay["distinct_ports"] = len(relay.ports)
    try:
        report = vehicle.report() if vehicle is not None else None
    except (OSError, ValueError):
        report = None
    if report is None:
        return base
    times = np.asarray(report["times_usec"], np.int64)
    walls = np.asarray(report["walls"], np.float64)
    onset = report["label"]["fault"]["onset_time_usec"]
    ow = onset_wall(onset, times, walls)
    alerts = alerts_of(received)
    late, early = [], 0
    for a in alerts:
        t = dist.to_vehicle_usec(int(a.fault["time_usec"])) if a.fault else None
        if (t is not None and t < onset) or (ow is not None and a.arrival < ow):
            early += 1
        else:
            late.append((a, t))
    base.false_alarms = early
    base.detected = bool(late)
    named = [a.motors for a, _ in late if a.event == "fault" and a.motors]
    base.identified = named[-1] if named else []
    base.right = base.identified == list(report["label"]["fault"]["motors"])
    if late:
        a, t = late[0]
        dep = departure(t, times, walls) if t is not None else None
        if t is not None and dep is not None:
            base.delay_ms = round((t - onset) / 1e3 + (a.arrival - dep) * 1e3, 1)
        elif ow is not None:
            base.delay_ms = round((a.arrival - ow) * 1e3, 1)
        if row.loss_end_s is not None and relay is not None:
            back = relay.first_sample_after(flight_s=row.loss_end_s)
            if back is not None:
                base.return_delay_ms = round((a.arrival - back[1]) * 1e3, 1)
            if ow is not None and relay.boot_usec is not None:
                end_usec = relay.boot_usec + row.loss_end_s * 1e6
                base.loss_end_after_onset_ms = round((end_usec - onset) / 1e3, 1)
    return base


def verdict(r: RowResult, ref_delay_ms: float | None) -> list[str]:
    """What the row missed against the issue's targets (empty: met)."""
    miss = []
    if not r.alive:
        miss.append("daemon not alive" + (f" ({r.error})" if r.error else ""))
    if not r.detected:
        miss.append("fault not detected")
    elif not r.right:
        miss.append("motors wrong")
    if r.false_alarms:
        miss.append(f"{r.false_alarms} false alarm(s)")
    if r.delay_ms is not None and ref_delay_ms is not None:
        limit = ref_delay_ms + DELAY_SLACK_MS
        if r.loss_end_after_onset_ms is not None:
            limit = max(limit, r.loss_end_after_onset_ms + RETURN_SLACK_MS)
        if r.delay_ms > limit:
            miss.append(f"late ({r.delay_ms:.0f} > {limit:.0f} ms)")
    for k in r.expect:
        if r.said.get(k, 0) != 1:
            miss.append(f"{k} said {r.said.get(k, 0)}×, not once")
    for k, n in r.said.items():
        if k not in r.expect and n > 1:
            miss.append(f"{k} said {n}×")
    if r.silent and r.said:
        miss.append("said something (expected nothing)")
    if r.monitoring_after_s is not None and r.monitoring_after_s > MONITOR_AFTER_RESTART_S:
        miss.append(f"monitoring {r.monitoring_after_s:.2f} s after the first sample")
    if r.restart and r.monitoring_after_s is None:
        miss.append("monitoring after restart not seen")
    return miss
