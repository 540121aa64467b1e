"""The daemon as a process: READY and STATUS to a real notify socket, SIGHUP reopens the alert
log, SIGTERM stops it in order within 2 s, and user errors are one line and exit 2."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

# serve() with a stand-in pipeline: the same loop, signals and outputs as `fdid run`
SERVE = """
import logging, sys
from fdid.daemon import cli_run, config
from fdid.daemon.testing import FakePipeline
from fdid.events import Event
logging.basicConfig(level=logging.INFO, stream=sys.stderr)
cfg = config.load(None, {"connect": sys.argv[1], "alert_log": sys.argv[2],
                         "imu_source": "HIGHRES_IMU", "alert_only_airborne": False})
pipe = FakePipeline(script={250: [Event("fault", 0, 9.0, 3.0, "prop_loss", (2,), 0.9)]})
sys.exit(cli_run.serve(cfg, pipe))
"""


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(sock: socket.socket, prefix: str, timeout: float = 10.0) -> list[str]:
    seen = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        sock.settimeout(max(0.01, deadline - time.monotonic()))
        try:
            msg = sock.recv(4096).decode()
        except TimeoutError:
            break
        seen.append(msg)
        if msg.startswith(prefix) or f"\n{prefix}" in msg:
            return seen
    raise AssertionError(f"no {prefix!r} from the daemon; got {seen}")


def test_ready_status_sighup_and_sigterm(tmp_path: Path):
    from fdid.daemon.testing import VehiclePacker

    notify_path = tmp_path / "notify.sock"
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(str(notify_path))
    port = free_udp_port()
    alerts = tmp_path / "alerts.jsonl"
    env = dict(os.environ, NOTIFY_SOCKET=str(notify_path), WATCHDOG_USEC="400000")
    proc = subprocess.Popen(
        [sys.executable, "-c", SERVE, f"udpin:127.0.0.1:{port}", str(alerts)],
        env=env,
        stderr=subprocess.PIPE,
        text=True,
    )
    vehicle = VehiclePacker()
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        seen = wait_for(notify, "READY=1")
        assert any("STATUS=" in m for m in seen)
        for k in range(300):  # 1.5 s of a 200 Hz stream; the fake pipeline faults at 250
            if k % 40 == 0:
                out.sendto(vehicle.heartbeat(armed=False), ("127.0.0.1", port))
            out.sendto(vehicle.highres_imu(1_000_000 + 5000 * k), ("127.0.0.1", port))
            time.sleep(0.005)
        seen = wait_for(notify, "STATUS=alert")
        assert "WATCHDOG=1" in seen  # pinged at half of WATCHDOG_USEC
        deadline = time.monotonic() + 5
        while not alerts.exists() or not alerts.read_text():
            assert time.monotonic() < deadline
            time.sleep(0.02)
        rotated = tmp_path / "alerts.jsonl.1"
        alerts.rename(rotated)
        proc.send_signal(signal.SIGHUP)
        deadline = time.monotonic() + 5
        while not alerts.exists():  # reopened by name
            assert time.monotonic() < deadline
            time.sleep(0.02)
        assert json.loads(rotated.read_text())["motors"] == [2]
        t = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(5)
        took = time.monotonic() - t
        stderr = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
        out.close()
    assert rc == 0, stderr
    assert took < 2.0
    assert "STOPPING=1" in wait_for(notify, "STOPPING=1", 1.0)
    assert "stopped:" in stderr and "alert log" in stderr and "reopened" in stderr
    notify.close()


def run_fdid(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "fdid.cli", *args],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=cwd,
    )


def test_missing_models_is_a_clear_error(tmp_path: Path):
    r = run_fdid("run", "--connect", "udpin:127.0.0.1:0", "--models", str(tmp_path / "none"))
    assert r.returncode == 2
    (line,) = r.stderr.strip().splitlines()
    assert "model bundle" in line and "none" in line


def test_corrupt_bundle_is_a_clear_error(tmp_path: Path):
    (tmp_path / "manifest.json").write_text("{not json")
    r = run_fdid("run", "--connect", "udpin:127.0.0.1:0", "--models", str(tmp_path))
    assert r.returncode == 2 and "manifest" in r.stderr


def test_bad_config_names_the_key(tmp_path: Path):
    cfg = tmp_path / "fdid.yaml"
    cfg.write_text("connect: udpin:127.0.0.1:14550\nort_thread: 2\n")
    r = run_fdid("run", "--config", str(cfg))
    assert r.returncode == 2
    (line,) = r.stderr.strip().splitlines()
    assert "ort_thread" in line and "unknown key" in line


def test_no_connect_is_an_error():
    r = run_fdid("run")
    assert r.returncode == 2 and "connect" in r.stderr


def test_daemon_never_imports_torch():
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "import fdid.cli, fdid.daemon.cli_run, fdid.daemon.cli_replay, fdid.daemon.service\n"
        "import fdid.pipeline, fdid.bundle\n"
        "assert 'torch' not in {m for m, v in sys.modules.items() if v is not None}\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_fdid_run_with_the_shipped_bundle_stops_on_sigterm(repo_root: Path, tmp_path: Path):
    if not (repo_root / "models" / "manifest.json").is_file():
        pytest.skip("models/manifest.json absent: the shipped bundle is not trained yet")
    port = free_udp_port()
    notify_path = tmp_path / "notify.sock"
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(str(notify_path))
    t0 = time.monotonic()
    proc = subprocess.Popen(
        [sys.executable, "-m", "fdid.cli", "run", "--connect", f"udpin:127.0.0.1:{port}",
         "--alert-log", str(tmp_path / "alerts.jsonl")],
        env=dict(os.environ, NOTIFY_SOCKET=str(notify_path)),
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    try:
        wait_for(notify, "READY=1", 20)
        ready_s = time.monotonic() - t0
        t = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(5)
        took = time.monotonic() - t
    finally:
        if proc.poll() is None:
            proc.kill()
        notify.close()
    assert rc == 0, proc.stderr.read()
    assert took < 2.0
    assert ready_s < 10.0  # the ≤ 3 s target is measured in the benchmark, not here
