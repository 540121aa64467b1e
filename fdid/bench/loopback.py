"""One flight through the whole chain on loopback, as separate processes:

    vehicle (``python -m fdid.bench.vehicle``, real time) --UDP--> ``fdid run`` --UDP--> listener

The listener here is a ground station: pymavlink with the fdid dialect (so FDID_FAULT decodes),
taking the daemon's STATUSTEXT, FDID_FAULT and HEARTBEAT with their arrival times. The daemon is
started with a ``NOTIFY_SOCKET`` of ours, so its READY and STATUS= are seen as systemd sees them,
and its CPU time and memory are read from ``/proc``.

Latency is measured on one clock (``time.time()``, shared by the processes): the STATUSTEXT's
arrival at the listener minus the wall time of the onset, which the vehicle gives as the departure
of its first faulty IMU sample less the vehicle time from the onset to it
(:func:`fdid.bench.vehicle.onset_wall`).
"""

from __future__ import annotations

import contextlib
import json
import os
import random
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fdid.bench.vehicle import departure

ALERT_EVENTS = ("anomaly", "fault")
READY_TIMEOUT_S = 60.0  # generous: a loaded 2-core machine; the target (3 s) is judged apart
STOP_TIMEOUT_S = 5.0
LINGER_S = 0.5  # after the vehicle ends, for alerts still on their way
CLK_TCK = os.sysconf("SC_CLK_TCK")


class ChainError(RuntimeError):
    """A part of the chain failed; the message says which and why, in one line."""


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def motors_text(motors: list[int] | tuple[int, ...]) -> str:
    """``M1+3 (FR,FL)``."""
    from fdid.classes import MOTOR_NAMES

    if not motors:
        return "none"
    names = ",".join(MOTOR_NAMES.get(m, "?") for m in motors)
    return "M" + "+".join(map(str, motors)) + f" ({names})"


@contextlib.contextmanager
def interruptible() -> Any:
    """SIGINT, SIGTERM and SIGHUP raise KeyboardInterrupt here (main thread only), so the
    ``finally`` blocks stop every process the chain started, however this one is stopped."""

    def raise_interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    sigs = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
    saved = {s: signal.getsignal(s) for s in sigs}
    for s in sigs:
        signal.signal(s, raise_interrupt)
    try:
        yield
    finally:
        for s, h in saved.items():
            signal.signal(s, h)


# --- /proc -----------------------------------------------------------------------------------
def terminate(proc: subprocess.Popen) -> None:
    """SIGTERM, then SIGKILL if it has not exited within STOP_TIMEOUT_S."""
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (all its threads), in seconds."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime, stime (fields 14, 15)


def memory_mb(pid: int) -> dict[str, float]:
    """VmRSS (now) and VmHWM (peak) of a process, in MB (10^6 bytes)."""
    out: dict[str, float] = {}
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            key, _, rest = line.partition(":")
            if key in ("VmRSS", "VmHWM"):
                out[key] = int(rest.split()[0]) * 1024 / 1e6
    return out


# --- parts -----------------------------------------------------------------------------------
class NotifySocket:
    """A systemd-style notification socket: records every datagram (READY=1, STATUS=…)."""

    def __init__(self, path: Path, on_status: Callable[[str], None] | None = None) -> None:
        self.path = path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        if path.is_socket():  # a socket left by an earlier run into the same --keep folder
            path.unlink()
        self.sock.bind(str(path))
        self.sock.settimeout(0.1)
        self.messages: list[tuple[float, str]] = []
        self.ready_wall: float | None = None
        self.ready = threading.Event()
        self.on_status = on_status
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop:
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            now = time.time()
            for line in data.decode(errors="replace").splitlines():
                self.messages.append((now, line))
                if line == "READY=1" and self.ready_wall is None:
                    self.ready_wall = now
                    self.ready.set()
                elif line.startswith("STATUS=") and self.on_status is not None:
                    self.on_status(line[7:])

    def close(self) -> None:
        self._stop = True
        self._thread.join(1.0)
        self.sock.close()


@dataclass
class Received:
    """One message at the ground station."""

    wall: float
    type: str
    text: str = ""
    severity: int | None = None
    fault: dict[str, Any] | None = None
    src: tuple[int, int] = (0, 0)


class Listener:
    """The ground station: a pymavlink ``udpin`` connection with the fdid dialect, on a thread."""

    def __init__(self, port: int, on_message: Callable[[Received], None] | None = None) -> None:
        from fdid import dialect
        from fdid.mav import mavutil

        self.url = f"udpin:127.0.0.1:{port}"
        self.conn = dialect.attach(mavutil().mavlink_connection(self.url))
        self.received: list[Received] = []
        self.on_message = on_message
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        from fdid.daemon.listener import WANTED, fault_dict

        seen: set[tuple[int, int]] = set()
        while not self._stop:
            try:
                msg = self.conn.recv_match(type=WANTED, blocking=True, timeout=0.1)
            except OSError:
                return
            if msg is None:
                continue
            now = time.time()
            kind = msg.get_type()
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            if kind == "HEARTBEAT":
                if msg.type != 18 or src in seen:  # MAV_TYPE_ONBOARD_CONTROLLER, first only
                    continue
                seen.add(src)
                r = Received(now, kind, src=src)
            elif kind == "STATUSTEXT":
                if not msg.text.startswith("FDID:"):
                    continue
                r = Received(now, kind, msg.text, int(msg.severity), src=src)
            elif kind == "TUNNEL":
                continue  # FDID_FAULT's copy for autopilots that route only known ids
            else:
                r = Received(now, kind, fault=fault_dict(msg), src=src)
            self.received.append(r)
            if self.on_message is not None:
                self.on_message(r)

    def close(self) -> None:
        self._stop = True
        self._thread.join(2.0)
        self.conn.close()


class Daemon:
    """``fdid run`` as a subprocess, with our notify socket; stderr goes to a file."""

    def __init__(
        self,
        models: Path,
        port_in: int,
        gcs_port: int,
        workdir: Path,
        on_status: Callable[[str], None] | None = None,
        extra: list[str] | None = None,
    ) -> None:
        self.workdir = workdir
        self.alert_log = workdir / "alerts.jsonl"
        self.stderr_path = workdir / "fdid-run.log"
        self.notify = NotifySocket(workdir / "notify.sock", on_status)
        cmd = [sys.executable, "-m", "fdid.cli", "run", "--connect", f"udpin:127.0.0.1:{port_in}"]
        cmd += ["--alerts-to", f"udpout:127.0.0.1:{gcs_port}", "--models", str(models)]
        cmd += ["--alert-log", str(self.alert_log), *(extra or [])]
        env = dict(os.environ, NOTIFY_SOCKET=str(self.notify.path), PYTHONUNBUFFERED="1")
        env.pop("WATCHDOG_USEC", None)
        self._stderr = open(self.stderr_path, "w")  # noqa: SIM115 - closed in stop()
        self.start_wall = time.time()
        self.proc = subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=self._stderr, stderr=self._stderr, env=env
        )
        self.pid = self.proc.pid
        self.stop_s: float | None = None
        self.peak: dict[str, float] = {}

    def wait_ready(self, timeout_s: float = READY_TIMEOUT_S) -> float:
        """Seconds from the start to READY=1; a ChainError if it exits or never gets there."""
        deadline = time.monotonic() + timeout_s
        while not self.notify.ready.wait(0.05):
            if self.proc.poll() is not None:
                raise ChainError(f"fdid run exited with status {self.proc.returncode}: "
                                 f"{self.last_error()}")  # fmt: skip
            if time.monotonic() > deadline:
                raise ChainError(f"fdid run was not READY within {timeout_s:g} s")
        assert self.notify.ready_wall is not None
        return self.notify.ready_wall - self.start_wall

    @property
    def ready_s(self) -> float | None:
        w = self.notify.ready_wall
        return None if w is None else w - self.start_wall

    def last_error(self) -> str:
        self._stderr.flush()
        lines = [ln for ln in self.stderr_path.read_text(errors="replace").splitlines() if ln]
        errors = [ln for ln in lines if "error" in ln.lower()]
        return (errors or lines or ["(no output)"])[-1].strip()

    def cpu_seconds(self) -> float:
        return cpu_seconds(self.pid)

    def memory(self) -> dict[str, float]:
        m = memory_mb(self.pid)
        self.peak = m
        return m

    def stop(self) -> int:
        """SIGTERM, then SIGKILL after STOP_TIMEOUT_S; returns the exit status."""
        if self.proc.poll() is None:
            with contextlib.suppress(OSError):
                self.peak = memory_mb(self.pid)
            t0 = time.monotonic()
            terminate(self.proc)
            self.stop_s = time.monotonic() - t0
        self.notify.close()
        self._stderr.close()
        return int(self.proc.returncode)

    def events(self) -> list[dict[str, Any]]:
        """The daemon's own alert log (JSON Lines)."""
        if not self.alert_log.is_file():
            return []
        text = self.alert_log.read_text()
        return [json.loads(line) for line in text.splitlines() if line.strip()]


class Vehicle:
    """The simulator (``python -m fdid.bench.vehicle``) as a subprocess; its JSON lines are read
    on a thread and handed to ``on_line``."""

    def __init__(
        self,
        args: list[str],
        workdir: Path,
        on_line: Callable[[dict[str, Any]], None] | None = None,
    ) -> None:
        self.report_path = workdir / "vehicle.json"
        self.stderr_path = workdir / "vehicle.log"
        cmd = [sys.executable, "-m", "fdid.bench.vehicle", *args, "--report", str(self.report_path)]
        self._stderr = open(self.stderr_path, "w")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=self._stderr, text=True
        )
        self.lines: list[dict[str, Any]] = []
        self.on_line = on_line
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for raw in self.proc.stdout:
            try:
                obj = json.loads(raw)
            except json.JSONDecodeError:
                continue
            self.lines.append(obj)
            if self.on_line is not None:
                self.on_line(obj)

    def line(self, event: str) -> dict[str, Any] | None:
        return next((x for x in self.lines if x.get("event") == event), None)

    def wait(self, timeout_s: float) -> int:
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            raise ChainError(f"the vehicle did not finish within {timeout_s:g} s") from None
        self._thread.join(2.0)
        if self.proc.returncode != 0:
            self._stderr.flush()
            tail = self.stderr_path.read_text(errors="replace").strip().splitlines()[-1:]
            raise ChainError(f"the vehicle exited with status {self.proc.returncode}: {tail}")
        return 0

    def stop(self) -> None:
        if self.proc.poll() is None:
            terminate(self.proc)
        self._thread.join(2.0)
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        self._stderr.close()

    def report(self) -> dict[str, Any]:
        return json.loads(self.report_path.read_text())


# --- one flight --------------------------------------------------------------------------------
@dataclass(frozen=True)
class FlightSpec:
    """A flight of the chain: a propeller loss of ``motors`` at ``at`` s (None: no fault)."""

    seed: int
    motors: tuple[int, ...] | None
    at: float = 4.5
    mission: str = "hover"
    wind_ms: float = 0.0
    imu_hz: float = 200.0
    duration_s: float | None = None  # default: 3.5 s after the onset (a loss ends it at +3 s)
    realtime: bool = True

    @property
    def duration(self) -> float:
        if self.duration_s is not None:
            return self.duration_s
        return self.at + 3.5 if self.motors else 10.0

    def vehicle_args(self, port: int, record: Path | None = None) -> list[str]:
        a = ["--connect", f"udpout:127.0.0.1:{port}", "--seed", str(self.seed)]
        a += ["--mission", self.mission, "--wind", f"{self.wind_ms:g}"]
        a += ["--imu-hz", f"{self.imu_hz:g}", "--duration", f"{self.duration:g}"]
        if self.motors:
            a += ["--fault", "+".join(map(str, self.motors)), "--at", f"{self.at:g}"]
        if self.realtime:
            a.append("--realtime")
        if record is not None:
            a += ["--record", str(record)]
        return a

    @staticmethod
    def random(seed: int, motors: tuple[int, ...] | None = None) -> FlightSpec:
        """The demo's and the benchmark's flight for a seed: a random propeller loss (or the
        one given) at 4–5 s of a hover, waypoints or velocity mission in 0–4 m/s of wind."""
        from firmware_sim.faults import PROP_LOSS_CLASSES

        rnd = random.Random(seed)
        drawn = tuple(rnd.choice(PROP_LOSS_CLASSES))
        return FlightSpec(
            seed=seed,
            motors=tuple(motors) if motors else drawn,
            at=round(rnd.uniform(4.0, 5.0), 2),
            mission=rnd.choice(["hover", "waypoints", "velocity"]),
            wind_ms=round(rnd.uniform(0.0, 4.0), 1),
        )


@dataclass
class Alert:
    """An anomaly/fault event as the ground station got it: the STATUSTEXT and its FDID_FAULT."""

    arrival: float  # wall time the STATUSTEXT arrived
    text: str
    severity: int | None
    fault: dict[str, Any] | None  # the FDID_FAULT that followed it (event, kind, motors, …)

    @property
    def event(self) -> str | None:
        return None if self.fault is None else self.fault["event"]

    @property
    def motors(self) -> list[int]:
        return [] if self.fault is None else list(self.fault["motors"])


@dataclass
class FlightResult:
    spec: FlightSpec
    truth: list[int]
    onset_time_usec: int | None
    onset_wall: float | None
    alerts: list[Alert]
    received: list[Received]
    events: list[dict[str, Any]]  # the daemon's alert log
    ready_s: float | None
    memory_mb: dict[str, float]
    daemon_cpu_s: float
    daemon_rc: int
    daemon_stop_s: float | None
    label: dict[str, Any]
    departures: tuple[np.ndarray, np.ndarray] = field(repr=False)
    tlog: Path | None = None

    @property
    def first_alert(self) -> Alert | None:
        return self.alerts[0] if self.alerts else None

    @property
    def early_alerts(self) -> list[Alert]:
        """Alerts about data from before the onset (false alarms), or arriving before it."""
        on, w = self.onset_time_usec, self.onset_wall
        if on is None or w is None:
            return list(self.alerts)
        return [
            a
            for a in self.alerts
            if a.arrival < w or (a.fault is not None and a.fault["time_usec"] < on)
        ]

    @property
    def latency_ms(self) -> float | None:
        """Fault onset (vehicle time) → first alert STATUSTEXT at the listener, as a vehicle
        whose IMU keeps real time gives it: the vehicle time from the onset to the end of the
        window that decided, plus the wall time from that window's last sample leaving the
        vehicle to the STATUSTEXT arriving. (The onset's wall time is read off the departure of
        the deciding sample, so the simulator falling behind real time between the onset and
        the decision, a stall of a loaded machine, does not count; any wait in the daemon does.)
        Falls back to :attr:`latency_direct_ms` when the alert's FDID_FAULT was not received."""
        parts = self.latency_parts_ms
        return parts["total_ms"] if parts else self.latency_direct_ms

    @property
    def latency_direct_ms(self) -> float | None:
        """The same with the onset's wall time read off the departure of the first faulty sample
        instead: it includes the simulator's own lag behind real time between the two."""
        a = self.first_alert
        if a is None or self.onset_wall is None:
            return None
        return (a.arrival - self.onset_wall) * 1e3

    @property
    def simulator_lag_ms(self) -> float | None:
        """How much later than real time the deciding sample left, relative to the onset."""
        d, t = self.latency_direct_ms, self.latency_parts_ms
        return None if d is None or t is None else d - t["total_ms"]

    @property
    def latency_parts_ms(self) -> dict[str, float] | None:
        """:attr:`latency_ms` in its two parts: ``model_ms``, the vehicle time from the onset to
        the end of the window that decided (the model's delay), and ``wire_ms``, the wall time
        from that window's last sample leaving the vehicle to the STATUSTEXT arriving (transport,
        the daemon, the listener)."""
        a = self.first_alert
        if a is None or a.fault is None or self.onset_time_usec is None:
            return None
        t = int(a.fault["time_usec"])
        dep = departure(t, *self.departures)
        if dep is None:
            return None
        model = (t - self.onset_time_usec) / 1e3
        wire = (a.arrival - dep) * 1e3
        return {"model_ms": model, "wire_ms": wire, "total_ms": model + wire}

    @property
    def identified(self) -> list[int]:
        """The last identification (a fault event may revise the first)."""
        named = [a.motors for a in self.alerts if a.event == "fault" and a.motors]
        return named[-1] if named else []

    @property
    def first_identified(self) -> list[int]:
        named = [a.motors for a in self.alerts if a.event == "fault" and a.motors]
        return named[0] if named else []

    @property
    def right(self) -> bool:
        return bool(self.truth) and self.identified == self.truth

    def as_dict(self) -> dict[str, Any]:
        first = self.first_alert
        return {
            "seed": self.spec.seed,
            "mission": self.spec.mission,
            "wind_ms": self.spec.wind_ms,
            "imu_hz": self.spec.imu_hz,
            "fault": self.truth,
            "onset_time_usec": self.onset_time_usec,
            "latency_ms": _r(self.latency_ms),
            "latency_direct_ms": _r(self.latency_direct_ms),
            "simulator_lag_ms": _r(self.simulator_lag_ms),
            "latency_parts_ms": {k: _r(v) for k, v in (self.latency_parts_ms or {}).items()},
            "first_alert": None if first is None else first.text,
            "identified": self.identified,
            "first_identified": self.first_identified,
            "right": self.right,
            "early_alerts": len(self.early_alerts),
            "alerts": [
                {
                    "text": a.text,
                    "arrival_after_onset_ms": _r(_after(a.arrival, self.onset_wall)),
                    "fdid_fault": a.fault,
                }
                for a in self.alerts
            ],
            "ready_s": _r(self.ready_s, 3),
            "memory_mb": {k: _r(v, 1) for k, v in self.memory_mb.items()},
            "daemon_cpu_s": _r(self.daemon_cpu_s, 2),
            "daemon_exit": self.daemon_rc,
            "daemon_stop_s": _r(self.daemon_stop_s, 3),
            "impact_s": self.label.get("impact_s"),
        }


def _r(v: float | None, nd: int = 1) -> float | None:
    return None if v is None else round(float(v), nd)


def _after(wall: float, onset_wall: float | None) -> float | None:
    return None if onset_wall is None else (wall - onset_wall) * 1e3


def alerts_of(received: list[Received]) -> list[Alert]:
    """Pair every STATUSTEXT with the FDID_FAULT sent right after it; keep anomaly/fault events."""
    out: list[Alert] = []
    pending: Received | None = None
    for r in received:
        if r.type == "STATUSTEXT":
            pending = r
        elif r.type == "FDID_FAULT" and pending is not None:
            assert r.fault is not None
            if r.fault["event"] in ALERT_EVENTS:
                out.append(Alert(pending.wall, pending.text, pending.severity, r.fault))
            pending = None
    return out


def fly(
    spec: FlightSpec,
    models: Path,
    workdir: Path,
    on_message: Callable[[Received], None] | None = None,
    on_vehicle: Callable[[dict[str, Any]], None] | None = None,
    on_status: Callable[[str], None] | None = None,
    on_ready: Callable[[float], None] | None = None,
    record: bool = False,
    during: Callable[[Daemon, Vehicle], None] | None = None,
    ports: tuple[int, int] | None = None,
    daemon_args: list[str] | None = None,
) -> FlightResult:
    """Fly ``spec`` through the chain; everything started here is stopped before it returns.
    ``ports``: (ground station, vehicle link) UDP ports on 127.0.0.1; default: free ones;
    ``daemon_args``: more arguments for ``fdid run``."""
    workdir.mkdir(parents=True, exist_ok=True)
    gcs_port, vehicle_port = ports or (free_udp_port(), free_udp_port())
    listener = Listener(gcs_port, on_message)
    daemon: Daemon | None = None
    vehicle: Vehicle | None = None
    tlog = workdir / "flight.tlog" if record else None
    try:
        daemon = Daemon(models, vehicle_port, gcs_port, workdir, on_status, daemon_args)
        ready = daemon.wait_ready()
        if on_ready is not None:
            on_ready(ready)
        vehicle = Vehicle(spec.vehicle_args(vehicle_port, tlog), workdir, on_vehicle)
        if during is not None:
            during(daemon, vehicle)
        vehicle.wait(spec.duration * (1.0 if spec.realtime else 0.2) + 60.0)
        time.sleep(LINGER_S)
        if daemon.proc.poll() is not None:
            raise ChainError(f"fdid run died during the flight: {daemon.last_error()}")
        cpu = daemon.cpu_seconds()
    finally:
        if vehicle is not None:
            vehicle.stop()
        rc = daemon.stop() if daemon is not None else -1
        listener.close()
    if rc != 0:
        raise ChainError(f"fdid run exited with status {rc} on SIGTERM: {daemon.last_error()}")
    report = vehicle.report()
    times = np.asarray(report["times_usec"], np.int64)
    walls = np.asarray(report["walls"], np.float64)
    label = report["label"]
    onset_usec = label["fault"]["onset_time_usec"]
    from fdid.bench.vehicle import onset_wall

    return FlightResult(
        spec=spec,
        truth=list(label["fault"]["motors"]),
        onset_time_usec=onset_usec,
        onset_wall=None if onset_usec is None else onset_wall(onset_usec, times, walls),
        alerts=alerts_of(listener.received),
        received=list(listener.received),
        events=daemon.events(),
        ready_s=daemon.ready_s,
        memory_mb=dict(daemon.peak),
        daemon_cpu_s=cpu,
        daemon_rc=rc,
        daemon_stop_s=daemon.stop_s,
        label=label,
        departures=(times, walls),
        tlog=tlog,
    )
