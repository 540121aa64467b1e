"""The shipped bundle for vehicles other than the F450 (``models-family/``, issue "Any
vehicle"): it loads, says what it reads and what it was trained on, and names a motor loss of a
vehicle no training flight came from (the 4.5 kg heavy18 preset) through the outputs path."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest

from fdid.bundle import MANIFEST, load_bundle
from fdid.windows import needs_outputs

ROOT = Path(__file__).resolve().parents[1]
FAMILY = ROOT / "models-family"
FAMILY_SEEDS = {"seed=6000", "seed=6001", "seed=6002"}  # fam-train, fam-val-normal, negatives


def test_the_family_folder_loads_and_says_what_it_reads():
    imu, outputs = load_bundle(FAMILY), load_bundle(FAMILY / "outputs")
    assert not needs_outputs(imu.channels) and needs_outputs(outputs.channels)
    m = json.loads((FAMILY / "outputs" / MANIFEST).read_text())
    assert m["input"]["channels"] == ["accel", "gyro", "hover"]
    assert set(m["training"]["data"]) == FAMILY_SEEDS
    assert m["training"]["flights"]["negatives"] > 0
    # the trim reads roll and pitch moments (a held yaw is not a weak motor), its threshold
    # chosen again on the family's validation flights
    assert outputs.decision.trim_statistic == "roll_pitch"
    assert outputs.trim_threshold is not None
    # a full loss of one motor named is not revised to a partial loss of it (§32)
    assert outputs.decision.revise_loss_to_partial is False
    assert m["training"]["thresholds_only"]["before"]["trim_threshold"] > outputs.trim_threshold
    # the IMU-only path is the F450's (no IMU-only bundle travels yet): the same files
    shipped = json.loads((ROOT / "models" / MANIFEST).read_text())["files"]
    assert json.loads((FAMILY / MANIFEST).read_text())["files"] == shipped


@pytest.mark.parametrize("motor", [2, 3])
def test_a_heavy_lifters_motor_loss_is_named_by_the_outputs_path(motor: int, tmp_path: Path):
    from fdid.daemon import config
    from fdid.daemon.cli_replay import Replay
    from fdid.daemon.cli_run import load_pipeline
    from firmware_sim.cli import main as sim_main

    tlog = tmp_path / "loss.tlog"
    args = ["fly", "--vehicle", "heavy18", "--mission", "hover", "--duration", "9"]
    args += ["--seed", str(motor), "--fault", str(motor), "--at", "5", "--record", str(tlog)]
    assert sim_main(args) == 0
    onset_usec = json.loads(tlog.with_suffix(".json").read_text())["fault"]["onset_time_usec"]
    cfg = config.from_mapping({"models": str(FAMILY)})
    out = io.StringIO()
    Replay(cfg, load_pipeline(cfg), out).feed_file(tlog)
    events = [json.loads(line) for line in out.getvalue().splitlines()]
    faults = [e for e in events if e.get("event") == "fault"]
    assert faults, f"no fault named; events: {[e.get('event') for e in events]}"
    first = faults[0]  # the first alert may say a partial loss of the motor, then revise it
    assert first["motors"] == [motor] and first["detail"]["path"] == "outputs"
    assert 0 < (first["time_usec"] - onset_usec) / 1e3 < 300
    by_300ms = [e for e in faults if e["time_usec"] - onset_usec <= 300_000]
    assert by_300ms[-1]["kind"] == "prop_loss" and by_300ms[-1]["motors"] == [motor], by_300ms
