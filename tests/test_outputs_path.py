"""The motor-outputs path end to end with real (tiny, untrained) bundles: a models folder with an
IMU-only bundle and an outputs bundle in ``outputs/``; the daemon's choice between them as the
outputs come and go (each change said once, the IMU path never waiting); bad output messages
counted and ignored; an outputs bundle refused where nothing could give it its input."""

from __future__ import annotations

import io
import json
import logging
import shutil
import socket
import struct
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from conftest import split_tlog

from fdid.bundles import load_models
from fdid.daemon import config
from fdid.daemon.cli_replay import Replay
from fdid.daemon.testing import VehiclePacker
from fdid.errors import BundleError

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")
SERVO_OUTPUT_RAW = 36


@pytest.fixture(scope="session")
def tiny_models(tiny_bundle: Path, tiny_outputs_bundle: Path, tmp_path_factory) -> Path:
    """A models folder: the IMU-only tiny bundle, the outputs one in ``outputs/``."""
    d = tmp_path_factory.mktemp("models") / "models"
    shutil.copytree(tiny_bundle, d)
    shutil.copytree(tiny_outputs_bundle, d / "outputs")
    return d


def test_the_outputs_bundle_says_its_inputs_and_the_folder_loads_both(tiny_models: Path):
    m = json.loads((tiny_models / "outputs" / "manifest.json").read_text())
    assert m["input"]["inputs"] == ["imu", "outputs"]
    assert m["input"]["channels"] == ["accel", "gyro", "outputs"]
    assert json.loads((tiny_models / "manifest.json").read_text())["input"]["inputs"] == ["imu"]
    models = load_models(tiny_models)
    assert models.outputs is not None and models.outputs.channels[-4:] == [9, 10, 11, 12]
    assert models.imu.channels == [0, 1, 2, 3, 4, 5]
    assert load_models(tiny_models, use_outputs=False).outputs is None


def test_an_outputs_bundle_alone_is_refused_with_what_to_do(
    tiny_outputs_bundle: Path, tiny_bundle: Path, tmp_path: Path
):
    with pytest.raises(BundleError, match=r"reads the motor outputs.*IMU-only bundle"):
        load_models(tiny_outputs_bundle)
    d = tmp_path / "models"  # an IMU-only bundle where the outputs one belongs
    shutil.copytree(tiny_bundle, d)
    shutil.copytree(tiny_bundle, d / "outputs")
    with pytest.raises(BundleError, match="must read the motor outputs"):
        load_models(d)


def test_replay_of_an_imu_only_recording_with_an_outputs_bundle_alone_exits_2(
    tiny_outputs_bundle: Path, tmp_path: Path, capsys
):
    from fdid.cli import main

    tlog = _fly_tlog(tmp_path, outputs="none")
    rc = main(["replay", "--models", str(tiny_outputs_bundle), str(tlog)])
    assert rc == 2
    err = capsys.readouterr().err
    assert "motor outputs" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def _fly_tlog(tmp_path: Path, outputs: str = "servo", fault: str = "2", seconds: float = 9) -> Path:
    from firmware_sim.cli import main as sim_main

    out = tmp_path / f"flight-{outputs}.tlog"
    args = ["fly", "--mission", "hover", "--duration", str(seconds), "--seed", "5"]
    args += ["--fault", fault, "--at", "6", "--outputs", outputs, "--record", str(out)]
    assert sim_main(args) == 0
    return out


def _new_replay(models: Path) -> tuple[Replay, io.StringIO]:
    """A replay of the models folder, not fed yet, and where its ``--json`` lines go."""
    from fdid.daemon.cli_run import load_pipeline

    cfg = config.from_mapping({"models": str(models)})
    out = io.StringIO()
    return Replay(cfg, load_pipeline(cfg), out), out


def _replay(models: Path, tlog: Path) -> tuple[Replay, list[dict]]:
    replay, out = _new_replay(models)
    replay.feed_file(tlog)
    return replay, [json.loads(line) for line in out.getvalue().splitlines()]


def _cut_tlog(tlog: Path, out: Path, drop: Callable[[float, int], bool]) -> Path:
    """``tlog`` without the records that ``drop(seconds since its first record, msgid)`` says."""
    records = split_tlog(tlog.read_bytes())
    first = records[0][0]
    with out.open("wb") as f:
        for ts, frame in records:
            msgid = frame[7] | (frame[8] << 8) | (frame[9] << 16)
            if not drop((ts - first) / 1e6, msgid):
                f.write(struct.pack(">Q", ts) + frame)
    return out


def _outputs_events(events: list[dict]) -> list[dict]:
    return [e["detail"]["outputs"] for e in events if e["detail"].get("status") == "outputs"]


def test_with_outputs_the_outputs_path_decides(tiny_models: Path, tmp_path: Path, caplog):
    replay, events = _replay(tiny_models, _fly_tlog(tmp_path))
    said = _outputs_events(events)
    assert [(s["status"], s["path"]) for s in said] == [("in_use", "outputs")]
    assert said[0]["source"] == "SERVO_OUTPUT_RAW" and said[0]["rate_hz"] >= 190
    pipe = replay.service.pipeline
    assert pipe.path == "outputs" and pipe.stats["outputs_windows"] > 100
    # the IMU path kept its window and ran no model, but for its first (partial) window while
    # the outputs path waited for its own first outputs
    assert pipe.stats["windows"] <= 1
    assert all(e["detail"]["path"] == "outputs" for e in events if e["event"] != "stream")
    with caplog.at_level(logging.INFO, logger="fdid.daemon.service"):
        replay.service.close()
    stop = next(r.getMessage() for r in caplog.records if r.getMessage().startswith("stopped:"))
    n = pipe.stats["windows"] + pipe.stats["outputs_windows"]
    assert f"; {n} windows, " in stop  # the last line counts both paths' windows


def test_replay_runs_the_outputs_windows_that_training_and_eval_build(
    tiny_models: Path, tmp_path: Path
):
    """Every whole window the outputs path ran in a replay is, to float precision, one that the
    batch path (training, ``fdid eval``) builds from the same recording. The simulator sends
    each SERVO_OUTPUT_RAW just after the IMU samples stamped with its time: the daemon holds a
    sample until its outputs are in (or the next sample comes), and the batch path pairs a tlog
    the same way, in arrival order."""
    from fdid.daemon.cli_run import load_pipeline
    from fdid.dataset import load_logs

    tlog = _fly_tlog(tmp_path)
    cfg = config.from_mapping({"models": str(tiny_models), "model_gate": False})
    pipe = load_pipeline(cfg)
    b = pipe.outputs.bundle
    seen: list[np.ndarray] = []
    log_probs = b.log_probabilities
    b.log_probabilities = lambda x: (seen.append(x[0].copy()), log_probs(x))[1]  # type: ignore[method-assign]
    Replay(cfg, pipe, io.StringIO()).feed_file(tlog)
    flight = load_logs(str(tlog), b.rate_hz, workers=1, progress=False)[0]
    x, _ = flight.windows(b.window, b.stride, b.channels)
    flat = b.normaliser.apply(x).reshape(len(x), -1)
    whole = [w for w in seen if not (w[0] == w[1]).all()]  # not padded
    assert len(whole) > 300
    off = [float(np.abs(flat - w.reshape(-1)).max(axis=1).min()) for w in whole[::5]]
    assert max(off) < 1e-5, f"a streamed window is {max(off):.2e} off every batch window"


def test_without_outputs_the_imu_path_decides_and_says_so_once(tiny_models: Path, tmp_path):
    replay, events = _replay(tiny_models, _fly_tlog(tmp_path, outputs="none"))
    said = _outputs_events(events)
    assert [(s["status"], s["path"]) for s in said] == [("absent", "imu")]
    pipe = replay.service.pipeline
    assert pipe.path == "imu" and pipe.stats["windows"] > 100
    assert pipe.stats["outputs_windows"] == 0
    assert all(e["detail"]["path"] == "imu" for e in events if e["event"] != "stream")


def test_outputs_lost_and_back_switch_paths_once_each_and_lose_no_imu_sample(
    tiny_models: Path, tmp_path: Path
):
    """SERVO_OUTPUT_RAW cut from 3.0 to 4.0 s of flight: the IMU path takes over at the first
    sample without fresh outputs and hands back a window after they return."""
    cut = _cut_tlog(
        _fly_tlog(tmp_path),
        tmp_path / "cut.tlog",
        lambda s, msgid: msgid == SERVO_OUTPUT_RAW and 3.0 <= s < 4.0,
    )
    replay, events = _replay(tiny_models, cut)
    said = _outputs_events(events)
    assert [(s["status"], s["path"]) for s in said] == [
        ("in_use", "outputs"),
        ("lost", "imu"),
        ("in_use", "outputs"),
    ]
    stream = [e for e in events if e["detail"].get("status") == "outputs"]
    gap_s = (stream[2]["time_usec"] - stream[1]["time_usec"]) / 1e6
    assert 0.9 < gap_s < 1.0 + 0.25 + 0.15  # the cut, a window to refill, the stale limit
    pipe = replay.service.pipeline
    # both paths saw every IMU sample; the IMU path ran its models only while it decided
    assert (
        pipe.imu.stats["samples"] == pipe.outputs.stats["samples"] + pipe.counts["outputs_missing"]
    )
    assert 0 < pipe.stats["windows"] < pipe.stats["outputs_windows"]


def test_bad_output_messages_are_counted_and_never_used(tiny_models: Path):
    """Another system's outputs, pulses out of range, NaN actuator values: counted, ignored."""
    from fdid.daemon.cli_run import load_pipeline
    from fdid.daemon.service import Service

    cfg = config.from_mapping({"models": str(tiny_models), "alert_log": None})
    svc = Service(cfg, load_pipeline(cfg))
    car = VehiclePacker(system_id=1, component_id=1)
    other = VehiclePacker(system_id=7, component_id=1)
    m = car.m
    now = 0.0
    svc.handle_bytes(car.heartbeat(), now)
    svc.handle_bytes(car.landed(True), now)
    rng = np.random.default_rng(0)
    t0 = 10_000_000
    for k in range(600):
        t = t0 + k * 5_000
        now = k * 0.005
        svc.handle_bytes(car.highres_imu(t, accel=(0, 0, -9.81 + rng.normal(0, 0.05))), now)
        pulses = [1500 + int(rng.integers(-5, 5)) for _ in range(4)] + [0] * 12
        if k < 300:
            svc.handle_bytes(car.pack(m.MAVLink_servo_output_raw_message(t, 0, *pulses)), now)
        else:  # only bad ones from here on: the IMU path takes over
            svc.handle_bytes(other.pack(m.MAVLink_servo_output_raw_message(t, 0, *pulses)), now)
            svc.handle_bytes(
                car.pack(m.MAVLink_servo_output_raw_message(t, 0, 3000, *pulses[1:])), now
            )
            nan = [float("nan")] * 4 + [0.0] * 28
            svc.handle_bytes(car.pack(m.MAVLink_actuator_output_status_message(t, 4, nan)), now)
        svc.tick(now)
    assert svc.counts["outputs_other_system"] == 300
    assert svc.counts["outputs_rejected"] == 300  # the 3000 µs pulse; ACTUATOR_OUTPUT_STATUS unused
    assert svc.motor_feed.counts["outputs_unused"] == 300
    said = [e.detail["outputs"] for e in svc.events if e.detail.get("status") == "outputs"]
    assert [(s["status"], s["path"]) for s in said] == [("in_use", "outputs"), ("lost", "imu")]
    assert not [e for e in svc.events if e.event in ("fault", "anomaly")]


def test_a_bin_log_with_rcou_replays_on_the_outputs_path(tiny_models: Path, tmp_path: Path):
    """The sim flight as an ArduPilot .bin (RCOU in µs): replay streams RCOU as
    SERVO_OUTPUT_RAW, so the outputs bundle decides as it did on the tlog."""
    from fdid.recording import open_recording
    from fdid.recording.writers import recording_to_bin

    tlog = _fly_tlog(tmp_path)
    rec = open_recording(tlog)
    assert rec.motors is not None and rec.motors.unit == "pwm_us"
    binlog = tmp_path / "flight.bin"
    binlog.write_bytes(recording_to_bin(rec))
    replay, events = _replay(tiny_models, binlog)
    said = _outputs_events(events)
    assert [(s["status"], s["path"]) for s in said] == [("in_use", "outputs")]
    assert replay.service.pipeline.stats["outputs_windows"] > 100


def test_live_the_daemon_asks_for_the_outputs_and_the_outputs_path_takes_over(tiny_models, caplog):
    """The simulated autopilot streams SERVO_OUTPUT_RAW at its own default (2 Hz, as
    ArduPilot's RC_CHAN group); the daemon asks for the model's rate over UDP, gets it, and
    the outputs bundle decides."""
    import subprocess
    import sys
    import threading
    import time

    caplog.set_level(logging.INFO, logger="fdid.daemon.service")

    from fdid.daemon.cli_run import load_pipeline
    from fdid.daemon.link import Link
    from fdid.daemon.service import RunFlags, Service

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # a free UDP port
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cfg = config.from_mapping(
        {"models": str(tiny_models), "connect": f"udpin:127.0.0.1:{port}", "alert_log": None}
    )
    svc = Service(cfg, load_pipeline(cfg), Link(cfg.connect))
    flags = RunFlags()
    thread = threading.Thread(target=svc.run, args=(flags,), daemon=True)
    thread.start()
    sim = subprocess.Popen(
        [sys.executable, "-m", "firmware_sim.cli", "fly", "--mission", "hover", "--duration",
         "12", "--output-hz", "0", "--realtime", "--connect", f"udpout:127.0.0.1:{port}"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 40
        while time.monotonic() < deadline and sim.poll() is None:
            if svc.pipeline.path == "outputs":
                break
            time.sleep(0.05)
    finally:
        flags.stop = True
        thread.join(5)
        if sim.poll() is None:
            sim.terminate()
        sim.wait(10)
    assert svc.counts["output_requests"] >= 1
    assert svc.pipeline.path == "outputs", f"outputs path never in use; {sim.stderr.read()}"
    assert svc.motor_feed.rate_hz > 90
    # read at the windows' pace (fdid.daemon.pacer), with nothing lost to it
    assert svc.pacer is not None and svc.pacer.counts["slept"] > 0
    assert any(r.getMessage().startswith("reads paced to the windows") for r in caplog.records)
    assert svc.scanner.stats.bad_total() == 0 and svc.counts["outputs_rejected"] == 0
    said = [
        e.detail["outputs"]["status"] for e in svc.events if e.detail.get("status") == "outputs"
    ]
    assert said[-1] == "in_use" and said.count("in_use") == 1


def test_a_restart_does_not_say_the_outputs_were_lost(tiny_models: Path, tmp_path: Path):
    """A take-off or clock jump restarts both pipelines: the IMU path decides until a window of
    outputs is in again, and nothing is said, since the outputs never stopped."""
    from fdid.bundles import load_models
    from fdid.dataset import load_campaign
    from fdid.imu import ImuSample

    tlog = _fly_tlog(tmp_path)
    (flight,) = load_campaign(tlog, 100.0, workers=1, progress=False)
    pipe = load_models(tiny_models).pipeline()
    for k, t in enumerate(flight.time_usec.tolist()):
        if k == 400:
            pipe.reset()
            assert pipe.path == "imu"
        v = flight.values[k]
        s = ImuSample(int(t), tuple(v[:3]), tuple(v[3:6]), tuple(v[6:9]), "HIGHRES_IMU", 1)
        pipe.push(s, tuple(float(m) for m in flight.outputs[k]))
    said = [(c.status, c.path) for c in pipe.take_changes()]
    assert said == [("in_use", "outputs")] and pipe.path == "outputs"


def test_after_a_link_loss_the_outputs_path_decides_from_the_first_fresh_samples(
    tiny_models: Path, tmp_path: Path
):
    """Every frame cut from 3.0 to 5.0 s of flight (a link loss): the first window after the
    return runs on its first few samples (the rest of the window the first sample repeated), on
    the outputs path, which takes over at that sample and decides from the window it
    completed."""
    cut = _cut_tlog(_fly_tlog(tmp_path), tmp_path / "loss.tlog", lambda s, _: 3.0 <= s < 5.0)
    replay, out = _new_replay(tiny_models)
    pipe = replay.service.pipeline
    ran: list[tuple[int, int]] = []  # (time_usec, fresh rows) of each outputs window
    window = pipe.outputs._window

    def recorded(t_usec: int, n: int) -> list:
        ran.append((t_usec, pipe.outputs._rows))
        return window(t_usec, n)

    pipe.outputs._window = recorded  # type: ignore[method-assign]
    replay.feed_file(cut)
    events = [json.loads(line) for line in out.getvalue().splitlines()]
    said = [e for e in events if e["detail"].get("status") == "outputs"]
    assert [e["detail"]["outputs"]["status"] for e in said] == ["in_use", "lost", "in_use"]
    back_usec = said[1]["time_usec"]  # the first IMU sample after the return (outputs stale)
    in_use = said[2]
    assert in_use["detail"]["outputs"]["reason"] == "the fresh part of a window of motor outputs"
    fresh_s = pipe.outputs.fresh_s  # the fresh data the first window after a gap reads
    assert 0 < fresh_s < 0.25
    # within the fresh part, the first outputs after the first IMU sample, and a stride
    assert fresh_s <= (in_use["time_usec"] - back_usec) / 1e6 <= fresh_s + 0.05
    after = [(t, rows) for t, rows in ran if t >= in_use["time_usec"]]
    rate = pipe.outputs.rate_hz
    assert after[0][0] == in_use["time_usec"]  # a window at the take-over sample itself
    assert round(fresh_s * rate) <= after[0][1] < pipe.outputs.bundle.window  # a partial one
    assert pipe.outputs.stats["partial"] > 0
