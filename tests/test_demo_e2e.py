"""The chain end to end over loopback UDP, as ``make demo`` runs it: the simulator in real time
(a few seconds) → ``fdid run`` (a subprocess, READY on our notify socket) → a ground-station
listener (pymavlink with the fdid dialect). With the shipped bundle in ``models/`` the motors are
asserted. Without it the tiny untrained bundle is used, with its threshold moved to the middle of
the scores it gives this (seeded) flight before and after the onset, computed offline first (its
own threshold is above every score an untrained detector gives); then only what is certain is
asserted: an alert arrives after the onset, none before, and the daemon stops cleanly."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from fdid.bench.loopback import FlightSpec, fly, free_udp_port

REPO = Path(__file__).resolve().parent.parent
SHIPPED = REPO / "models"
HAVE_SHIPPED = (SHIPPED / "manifest.json").is_file()
# a triple loss: the vehicle tumbles, the largest anomaly short of a free fall
SPEC = FlightSpec(seed=5, motors=(1, 2, 3), at=3.0, mission="hover", duration_s=4.6)


def _alerting_copy(tiny: Path, tmp: Path) -> Path:
    """The tiny bundle with its threshold between this flight's pre- and post-onset scores."""
    from fdid.bundle import load_bundle
    from fdid.imu import ImuSample
    from fdid.pipeline import Pipeline
    from fdid.tlog import read_imu

    tlog = tmp / "offline.tlog"
    args = SPEC.vehicle_args(0)[2:]  # the same flight, without the link and not in real time
    args = [a for a in args if a != "--realtime"]
    subprocess.run(
        [sys.executable, "-m", "firmware_sim.cli", "fly", *args, "--record", str(tlog)],
        check=True,
        capture_output=True,
        timeout=120,
    )
    onset = json.loads(tlog.with_suffix(".json").read_text())["fault"]["onset_time_usec"]
    pipe = Pipeline(load_bundle(tiny))
    pre, post = [0.0], [0.0]
    s = read_imu(tlog, "HIGHRES_IMU")
    for t, v in zip(s.time_usec, s.values, strict=True):
        pipe.push(ImuSample(int(t), tuple(v[:3]), tuple(v[3:6]), tuple(v[6:]), "HIGHRES_IMU"))
        if pipe.last_score is not None:
            (pre if t <= onset else post).append(pipe.last_score)
    if max(post) < 1.5 * max(pre):
        pytest.skip(f"the tiny bundle does not separate this flight (scores {max(pre):.3g} "
                    f"before the onset, {max(post):.3g} after)")  # fmt: skip
    out = tmp / "tiny-alerting"
    shutil.copytree(tiny, out)
    m = json.loads((out / "manifest.json").read_text())
    m["detector"]["threshold"] = (max(pre) + max(post)) / 2
    (out / "manifest.json").write_text(json.dumps(m))
    return out


@pytest.fixture(scope="module")
def bundle(request, tmp_path_factory) -> tuple[Path, bool]:
    """(bundle folder, whether it is the shipped, trained one)."""
    pytest.importorskip("jsbsim")
    if HAVE_SHIPPED:
        return SHIPPED, True
    tiny = request.getfixturevalue("tiny_bundle")
    return _alerting_copy(tiny, tmp_path_factory.mktemp("e2e_bundle")), False


def test_chain_over_loopback_udp(bundle: tuple[Path, bool], tmp_path: Path):
    models, trained = bundle
    r = fly(SPEC, models, tmp_path)
    assert r.truth == [1, 2, 3] and r.onset_wall is not None
    kinds = [m.type for m in r.received]
    assert "HEARTBEAT" in kinds, "the daemon's own HEARTBEAT never reached the ground station"
    assert r.alerts, f"no alert reached the ground station; it got {kinds}"
    assert not r.early_alerts, f"alerts before the onset: {[a.text for a in r.early_alerts]}"
    first = r.alerts[0]
    assert first.arrival > r.onset_wall and first.fault["time_usec"] > r.onset_time_usec
    assert first.text.startswith("FDID: ") and len(first.text) <= 50
    assert all(a.event in ("anomaly", "fault") for a in r.alerts)
    # the daemon's alert log holds the same events the ground station decoded
    alerts = ("anomaly", "fault")
    logged = [(e["time_usec"], e["event"], e["motors"]) for e in r.events if e["event"] in alerts]
    sent = [(a.fault["time_usec"], a.event, a.motors) for a in r.alerts]
    assert logged == sent
    assert r.daemon_rc == 0 and r.daemon_stop_s is not None and r.daemon_stop_s < 2.0
    assert r.ready_s is not None and r.ready_s < 30
    if trained:
        assert r.identified == [1, 2, 3], [a.text for a in r.alerts]
        assert r.latency_ms is not None and r.latency_ms < 1000


def test_demo_without_a_bundle_says_how_to_make_one(tmp_path: Path):
    p = subprocess.run(
        [sys.executable, "-m", "firmware_sim.cli", "demo", "--models", str(tmp_path / "none")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2
    err = p.stderr.strip()
    assert len(err.splitlines()) == 1 and "no model bundle" in err
    assert "fdid export" in err and "--models" in err


def test_demo_rejects_a_bad_motor_set():
    p = subprocess.run(
        [sys.executable, "-m", "firmware_sim.cli", "demo", "--fault", "1+5"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2 and "motors are numbered 1..4" in p.stderr


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_SHIPPED, reason="the full demo needs the shipped bundle in models/")
def test_make_demo_runs_the_chain_and_names_the_motors():
    port = free_udp_port()
    p = subprocess.run(
        [sys.executable, "-m", "firmware_sim.cli", "demo", "--seed", "3", "--fault", "2",
         "--port", str(port)],
        capture_output=True,
        text=True,
        timeout=120,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    out = p.stdout
    assert "STATUSTEXT EMERGENCY: FDID: PROP LOSS M2 (RL)" in out
    assert "FDID_FAULT fault prop_loss M2" in out and "fdid online" in out
    assert "identified as  : M2 (RL)" in out and "RIGHT" in out
