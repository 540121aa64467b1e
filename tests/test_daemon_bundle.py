"""The daemon with a real (tiny, untrained) ONNX bundle and the real pipeline: ``fdid run`` comes
up READY and stops on SIGTERM within 2 s; ``fdid replay --json`` prints alert-log objects."""

from __future__ import annotations

import io
import json
import os
import signal
import socket
import subprocess
import sys
import time
from contextlib import redirect_stdout
from pathlib import Path

import pytest

pytest.importorskip("torch", reason="the tiny bundle is trained and exported with torch")


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_fdid_run_ready_then_sigterm(tiny_bundle: Path, tmp_path: Path):
    notify_path = tmp_path / "notify.sock"
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(str(notify_path))
    notify.settimeout(20)
    port = free_udp_port()
    t0 = time.monotonic()
    proc = subprocess.Popen(
        [sys.executable, "-m", "fdid.cli", "run", "--connect", f"udpin:127.0.0.1:{port}",
         "--models", str(tiny_bundle), "--alert-log", str(tmp_path / "alerts.jsonl")],
        env=dict(os.environ, NOTIFY_SOCKET=str(notify_path)),
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    try:
        msgs = []
        while not any(m.startswith("READY=1") for m in msgs):
            msgs.append(notify.recv(4096).decode())
        ready_s = time.monotonic() - t0
        t = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(5)
        took = time.monotonic() - t
    finally:
        if proc.poll() is None:
            proc.kill()
        notify.close()
    stderr = proc.stderr.read()
    assert rc == 0, stderr
    assert took < 2.0
    assert ready_s < 10.0, f"READY after {ready_s:.1f} s"  # the 3 s target: see the benchmark
    assert "model rate 100 Hz" in stderr


def test_fdid_replay_json_with_the_real_pipeline(tiny_bundle: Path, sim):
    from fdid.cli import main
    from firmware_sim.faults import parse_prop_loss
    from firmware_sim.flight import FlightConfig

    cfg = FlightConfig(
        mission="hover", duration_s=6.0, seed=5, wind_ms=0.0, fault=parse_prop_loss("1+3", 3.0)
    )
    run = sim(cfg, tlog=True)
    out = io.StringIO()
    with redirect_stdout(out):
        rc = main(["replay", str(run.tlog), "--json", "--models", str(tiny_bundle)])
    assert rc == 0
    for line in out.getvalue().splitlines():  # whatever an untrained model says, it says it so
        obj = json.loads(line)
        assert {"time_usec", "wall_time", "event", "score", "threshold", "kind", "motors",
                "confidence"} <= obj.keys()  # fmt: skip
        assert obj["event"] in ("anomaly", "fault", "clear", "stream")
    summary = io.StringIO()
    with redirect_stdout(summary):
        assert main(["replay", str(run.tlog), "--models", str(tiny_bundle)]) == 0
    assert "HIGHRES_IMU" in summary.getvalue() and "vehicle: system 1" in summary.getvalue()
