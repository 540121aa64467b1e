"""The live path end to end with the simulated vehicle over loopback UDP: the daemon picks the
vehicle and its IMU message, finds the 50 Hz stream too slow for the 100 Hz model, asks for
100 Hz with MAV_CMD_SET_MESSAGE_INTERVAL, gets it (COMMAND_ACK) and monitors."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time

from fdid.daemon.config import DaemonConfig
from fdid.daemon.link import Link
from fdid.daemon.service import RunFlags, Service, State
from fdid.daemon.testing import FakePipeline


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_rate_request_to_the_simulator_over_udp():
    port = free_udp_port()
    cfg = DaemonConfig(connect=f"udpin:127.0.0.1:{port}", rate_grace_s=4.0)
    pipe = FakePipeline(rate_hz=100.0)
    svc = Service(cfg, pipe, Link(cfg.connect))
    flags = RunFlags()
    thread = threading.Thread(target=svc.run, args=(flags,), daemon=True)
    thread.start()
    sim = subprocess.Popen(
        [sys.executable, "-m", "firmware_sim.cli", "fly", "--mission", "hover", "--duration",
         "9", "--imu-hz", "50", "--realtime", "--connect", f"udpout:127.0.0.1:{port}"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    states = set()
    monitoring = False
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and sim.poll() is None:
            states.add(svc.state)
            if svc.state == State.MONITORING and svc.stream.last_rate > 95:
                monitoring = True
                break
            time.sleep(0.05)
    finally:
        flags.stop = True
        thread.join(5)
        if sim.poll() is None:
            sim.terminate()
        sim.wait(10)
    assert svc.tracker.vehicle is not None and svc.tracker.vehicle.system_id == 1
    assert svc.selector.source == "HIGHRES_IMU"
    assert State.WAITING_IMU in states  # 50 Hz: not monitoring until the request took effect
    assert svc.counts["rate_requests"] >= 1
    assert svc._pending_ack is None  # the simulator acknowledged it
    assert monitoring, f"never monitored at 100 Hz; states {states}; {sim.stderr.read()}"
    assert [e for e in svc.events if e.event == "stream"] == []  # fixed before it was "too slow"
    assert svc._flying and len(pipe.samples) > 100
