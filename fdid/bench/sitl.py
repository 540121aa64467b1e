"""ArduCopter SITL as the vehicle: ArduPilot's own firmware (``../shared/tools/ardupilot-sitl``),
a ground station on its SERIAL0 (TCP 5760) and ``fdid run`` on its SERIAL1 (TCP 5762), as a
companion computer on a Pixhawk's TELEM2. What fdid says reaches the ground station through
ArduPilot's MAVLink routing: HEARTBEAT and STATUSTEXT as they are, FDID_FAULT inside a TUNNEL
(ArduPilot drops message ids it does not know), and only once the ground station has sent a
frame on its link (it sends a HEARTBEAT every second, as ground stations do).

``python -m fdid.bench.sitl fly --motor 2`` flies one motor failure and prints what the ground
station received; ``make demo-ardupilot`` runs it at real speed.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fdid import dialect
from fdid.mav import mavutil

log = logging.getLogger(__name__)
SITL_DIR_NAME = Path("tools") / "ardupilot-sitl"
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_MODE_FLAG_SAFETY_ARMED = 128
GLOBAL_POSITION_INT, RAW_IMU = 33, 27


class SitlError(RuntimeError):
    """The SITL run did not go as expected (named what was waited for)."""


def find_sitl(repo: Path | None = None) -> Path | None:
    """The folder with the ``arducopter`` binary: ``$FDID_SITL_DIR``, or ``../shared`` beside the
    repository; None when absent."""
    env = os.environ.get("FDID_SITL_DIR")
    candidates = [Path(env)] if env else []
    root = repo or Path(__file__).resolve().parents[2]
    candidates.append(root.parent / "shared" / SITL_DIR_NAME)
    return next((d for d in candidates if (d / "arducopter").is_file()), None)


@dataclass
class Flight:
    """What one SITL motor-failure flight gave: the failure's vehicle time and what the ground
    station received from fdid (wall time of receipt, message)."""

    motor: int
    onset_usec: int | None = None
    fail_wall: float | None = None
    received: list[tuple[float, Any]] = field(default_factory=list)
    autopilot_texts: list[str] = field(default_factory=list)
    alerts: list[dict[str, Any]] = field(default_factory=list)  # fdid's alert log

    def routing_delay_s(self) -> float | None:
        """From fdid's first fault (its alert log's wall time, taken as it sends) to the ground
        station receiving the STATUSTEXT through the autopilot."""
        first = self.first_alert()
        sent = next((a["wall_time"] for a in self.alerts if a["event"] == "fault"), None)
        return None if first is None or sent is None else first[0] - sent

    def first_alert(self) -> tuple[float, Any] | None:
        for t, m in self.received:
            if m.get_type() == "STATUSTEXT" and "LOSS" in m.text:
                return t, m
        return None

    def faults(self) -> list[Any]:
        """The FDID_FAULT alerts received (anomaly, fault, clear; not the stream events)."""
        from fdid import dialect

        stream = dialect.module().FDID_EVENT_STREAM
        return [m for _, m in self.received if m.get_type() == "FDID_FAULT" and m.event != stream]


class Sitl:
    """The SITL binary in a folder of its own (it writes eeprom.bin and logs there)."""

    def __init__(self, sitl_dir: Path, speedup: int = 1, instance: int = 0) -> None:
        self.sitl_dir = sitl_dir
        self.speedup = speedup
        self.instance = instance
        self.port0 = 5760 + 10 * instance
        self.port1 = 5762 + 10 * instance
        self._tmp = tempfile.TemporaryDirectory(prefix="fdid-sitl-")
        self.rundir = Path(self._tmp.name)
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self, params: list[str] | None = None) -> None:
        """Start the binary; ``params``: more "NAME VALUE" lines for its defaults."""
        d = self.sitl_dir
        extra = self.rundir / "fdid.parm"
        lines = ["SIM_ENGINE_FAIL 0", "SIM_ENGINE_MUL 1", "SCHED_LOOP_RATE 400", *(params or [])]
        extra.write_text("\n".join(lines) + "\n")
        defaults = ",".join(str(d / n) for n in ("copter.parm", "copter-X.parm")) + f",{extra}"
        cmd = [str(d / "arducopter"), "--model", "x", "--speedup", str(self.speedup),
               f"-I{self.instance}", "-w", "--sim-address=127.0.0.1",
               "--defaults", defaults]  # fmt: skip
        out = open(self.rundir / "sitl.log", "wb")  # noqa: SIM115 (lives as long as the process)
        self.proc = subprocess.Popen(
            cmd, cwd=self.rundir, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
        )
        log.info("SITL started (pid %d, speedup %d)", self.proc.pid, self.speedup)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        self._tmp.cleanup()


class GroundStation:
    """A ground station on SITL's SERIAL0: flies the vehicle and keeps what fdid sends."""

    def __init__(self, port: int, flight: Flight, wait_s: float = 30.0) -> None:
        deadline = time.monotonic() + wait_s
        while True:
            try:
                conn = mavutil().mavlink_connection(
                    f"tcp:127.0.0.1:{port}", source_system=255, source_component=190,
                    autoreconnect=False,
                )  # fmt: skip
                break
            except OSError as e:
                if time.monotonic() > deadline:
                    raise SitlError(f"SITL's port {port} did not open in {wait_s:g} s") from e
                time.sleep(0.2)
        self.conn = dialect.attach(conn)
        self.flight = flight
        self.armed = False
        self.rel_alt_m = 0.0
        self.imu_usec = 0
        self._next_hb = 0.0
        hb = self.conn.wait_heartbeat(timeout=wait_s)
        if hb is None:
            raise SitlError(f"no HEARTBEAT from SITL within {wait_s:g} s")
        self.target = (hb.get_srcSystem(), hb.get_srcComponent())
        for msg_id, hz in ((GLOBAL_POSITION_INT, 10), (RAW_IMU, 50)):
            self.command(MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)

    def command(self, cmd: int, *params: float) -> None:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(*self.target, cmd, 0, *p)

    def pump(self, seconds: float) -> None:
        """Read for ``seconds`` (wall), sending a HEARTBEAT every second."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if time.monotonic() >= self._next_hb:
                self._next_hb = time.monotonic() + 1.0
                self.conn.mav.heartbeat_send(6, 8, 0, 0, 4, 3)
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is not None:
                self._on(msg)

    def _on(self, msg: Any) -> None:
        kind = msg.get_type()
        ids = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "TUNNEL":
            msg = dialect.fault_from_tunnel(msg)
            if msg is None:
                return
            kind = "FDID_FAULT"
        if ids[1] == 191 and kind in ("HEARTBEAT", "STATUSTEXT", "FDID_FAULT"):
            if kind != "HEARTBEAT" or not any(
                m.get_type() == "HEARTBEAT" for _, m in self.flight.received
            ):
                self.flight.received.append((time.time(), msg))
            return
        if ids != self.target:
            return
        if kind == "HEARTBEAT":
            self.armed = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == "GLOBAL_POSITION_INT":
            self.rel_alt_m = msg.relative_alt / 1000.0
        elif kind == "RAW_IMU":
            self.imu_usec = int(msg.time_usec)
        elif kind == "STATUSTEXT":
            self.flight.autopilot_texts.append(str(msg.text))
        elif (
            kind == "PARAM_VALUE"
            and msg.param_id == "SIM_ENGINE_FAIL"
            and msg.param_value
            and self.flight.onset_usec is None
        ):
            self.pump_one_imu()

    def pump_one_imu(self) -> None:
        """The failure is applied: its onset is the next IMU sample's time (vehicle clock)."""
        before = self.imu_usec
        end = time.monotonic() + 2.0
        while self.imu_usec == before and time.monotonic() < end:
            msg = self.conn.recv_match(type="RAW_IMU", blocking=True, timeout=0.05)
            if msg is not None:
                self.imu_usec = int(msg.time_usec)
        self.flight.onset_usec = self.imu_usec

    def wait(self, what: str, cond: Any, timeout_s: float) -> None:
        end = time.monotonic() + timeout_s
        while not cond():
            if time.monotonic() > end:
                raise SitlError(f"SITL: {what} did not happen within {timeout_s:g} s")
            self.pump(0.1)

    def arm_and_take_off(self, alt_m: float, timeout_s: float) -> None:
        """GUIDED, armed (retried until the EKF allows it), then up to ``alt_m``."""
        end = time.monotonic() + timeout_s
        while not self.armed:
            if time.monotonic() > end:
                raise SitlError(f"SITL would not arm within {timeout_s:g} s")
            self.conn.set_mode("GUIDED")
            self.conn.arducopter_arm()
            self.pump(1.0)
        self.command(MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m)
        self.wait(f"the climb to {alt_m:g} m", lambda: self.rel_alt_m > alt_m - 1.0, timeout_s)

    def fail_motor(self, motor: int, mul: float = 0.0) -> None:
        self.conn.param_set_send("SIM_ENGINE_MUL", mul)
        self.pump(0.05)
        self.flight.fail_wall = time.time()
        self.conn.param_set_send("SIM_ENGINE_FAIL", float(1 << (motor - 1)))

    def close(self) -> None:
        self.conn.close()


def fly(
    sitl_dir: Path,
    motor: int = 2,
    speedup: int = 1,
    hover_s: float = 3.0,
    post_s: float = 3.0,
    fdid_args: list[str] | None = None,
    instance: int = 0,
) -> Flight:
    """One motor failure with ``fdid run`` on SERIAL1; returns what the ground station got."""
    flight = Flight(motor)
    sitl = Sitl(sitl_dir, speedup, instance)
    daemon: subprocess.Popen[bytes] | None = None
    gcs: GroundStation | None = None
    try:
        sitl.start()
        gcs = GroundStation(sitl.port0, flight)  # SITL waits for SERIAL0 before it runs
        alert_log = sitl.rundir / "alerts.jsonl"
        fdid_bin = str(Path(sys.executable).with_name("fdid"))  # the venv's, beside python
        cmd = [fdid_bin, "run", "--connect", f"tcp:127.0.0.1:{sitl.port1}",
               "--alert-log", str(alert_log), *(fdid_args or [])]  # fmt: skip
        daemon = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=open(  # noqa: SIM115
            sitl.rundir / "fdid.log", "wb"))  # fmt: skip
        gcs.arm_and_take_off(10.0, 240.0 / speedup + 30.0)
        gcs.pump(hover_s / speedup)
        gcs.fail_motor(motor)
        gcs.pump(post_s / speedup)
        if alert_log.is_file():
            flight.alerts = [json.loads(x) for x in alert_log.read_text().splitlines() if x]
    finally:
        if gcs is not None:
            gcs.close()
        if daemon is not None:
            daemon.send_signal(signal.SIGTERM)
            try:
                daemon.wait(5)
            except subprocess.TimeoutExpired:
                daemon.kill()
        sitl.stop()
    return flight


def summary(flight: Flight) -> list[str]:
    """The story a person reads: when the motor failed, when the ground station heard it."""
    lines = [f"motor {flight.motor} failed (SIM_ENGINE_FAIL) at vehicle time "
             f"{(flight.onset_usec or 0) / 1e6:.3f} s"]  # fmt: skip
    hb = next((t for t, m in flight.received if m.get_type() == "HEARTBEAT"), None)
    lines.append("fdid's HEARTBEAT reached the ground station" if hb else "no fdid HEARTBEAT seen")
    first = flight.first_alert()
    if first is None:
        lines.append("no alert reached the ground station")
    else:
        t, m = first
        lines.append(f"ground station got {m.text!r} {1000 * (t - (flight.fail_wall or t)):.0f} ms "
                     "(wall) after the failure was commanded")  # fmt: skip
        routed = flight.routing_delay_s()
        if routed is not None:
            lines.append(f"  {1000 * routed:.1f} ms (wall) after fdid sent it, through ArduPilot")
    for f in flight.faults()[:1]:
        motors = [n for n in range(1, 9) if f.motors & (1 << (n - 1))]
        delay = (f.time_usec - (flight.onset_usec or f.time_usec)) / 1000
        right = "RIGHT" if motors == [flight.motor] else "WRONG"
        lines.append(f"FDID_FAULT (through the autopilot, in a TUNNEL): motors {motors} {right}, "
                     f"{delay:+.0f} ms in vehicle time after the onset")  # fmt: skip
    texts = [t for t in flight.autopilot_texts if "Thrust" in t or "thrust" in t]
    if texts:
        lines.append(f"ArduCopter itself said: {texts[0]!r}")
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m fdid.bench.sitl", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    sub = p.add_subparsers(dest="action", required=True)
    f = sub.add_parser("fly", help="one motor failure, fdid on SERIAL1, a ground station on 0")
    f.add_argument("--motor", type=int, default=2, choices=(1, 2, 3, 4))
    f.add_argument("--speedup", type=int, default=1)
    f.add_argument("--json", action="store_true", help="the received FDID_FAULTs as JSON")
    sub.add_parser(
        "campaign",
        add_help=False,
        help="labelled flights on several SITL instances (campaign --help: its options; "
        "the same as python -m fdid.bench.sitl_campaign)",
    )
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["campaign"]:  # its own parser (fdid.bench.sitl_campaign)
        from fdid.bench import sitl_campaign

        return sitl_campaign.main(argv[1:])
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    sitl_dir = find_sitl()
    if sitl_dir is None:
        print("no ArduCopter SITL binary (../shared/tools/ardupilot-sitl/arducopter, or "
              "$FDID_SITL_DIR)", file=sys.stderr)  # fmt: skip
        return 2
    try:
        flight = fly(sitl_dir, args.motor, args.speedup)
    except SitlError as e:
        print(f"fdid.bench.sitl: {e}", file=sys.stderr)
        return 1
    from fdid.daemon.listener import fault_dict

    if args.json:
        for m in flight.faults():
            print(json.dumps(fault_dict(m)))
    else:
        print("\n".join(summary(flight)))
    return 0 if flight.first_alert() else 1


if __name__ == "__main__":
    sys.exit(main())
