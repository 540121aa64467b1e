"""The trim trigger through a real (tiny) bundle: ``fdid train --thresholds-only`` adds it with
its threshold from normal flight; a partial loss the classifier does not name is named by it,
the daemon's replay and the batch evaluation at the same window."""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from fdid.bundle import MANIFEST, load_bundle
from fdid.cli import main

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


@pytest.fixture(scope="module")
def trim_bundle(tiny_campaign: Path, tiny_outputs_bundle: Path, tmp_path_factory) -> Path:
    recipe = (tiny_outputs_bundle.parent / "recipe.yaml").read_text()
    assert "decision: {detector_every: 2}" in recipe
    d = tmp_path_factory.mktemp("trim")
    (d / "trim.yaml").write_text(
        recipe.replace(
            "decision: {detector_every: 2}",
            "decision: {detector_every: 2, trim_trigger: true, trim_tau_s: 2.0}",
        )
    )
    out = d / "bundle"
    args = [
        "train",
        "--data",
        str(tiny_campaign),
        "--workers",
        "1",
        "--config",
        str(d / "trim.yaml"),
    ]
    assert main([*args, "--out", str(out), "--thresholds-only", str(tiny_outputs_bundle)]) == 0
    return out


def test_thresholds_only_adds_the_trim_trigger_from_normal_flight(
    trim_bundle: Path, tiny_outputs_bundle
):
    a = json.loads((tiny_outputs_bundle / MANIFEST).read_text())
    b = json.loads((trim_bundle / MANIFEST).read_text())
    assert b["decision"]["trim_trigger"] is True and b["decision"]["trim_tau_s"] == 2.0
    assert b["classifier"]["trim_threshold"] > 0
    assert b["classifier"]["trim_threshold_choice"]["alarms_at_threshold"] == 0
    assert "trim_threshold" not in a["classifier"]
    bundle = load_bundle(trim_bundle)
    assert bundle.trim_threshold == pytest.approx(b["classifier"]["trim_threshold"])
    # a manifest with the trigger on and no threshold is refused, saying so
    broken = trim_bundle.parent / "broken"
    shutil.copytree(trim_bundle, broken)
    m = json.loads((broken / MANIFEST).read_text())
    del m["classifier"]["trim_threshold"]
    (broken / MANIFEST).write_text(json.dumps(m))
    from fdid.errors import BundleError

    with pytest.raises(BundleError, match="trim_threshold"):
        load_bundle(broken)
    # a statistic this fdid does not know is refused, naming it
    m = json.loads((trim_bundle / MANIFEST).read_text())
    m["decision"]["trim_statistic"] = "yaw"
    (broken / MANIFEST).write_text(json.dumps(m))
    with pytest.raises(BundleError, match="unknown trim statistic 'yaw'"):
        load_bundle(broken)
    m["decision"]["trim_statistic"] = "roll_pitch"
    (broken / MANIFEST).write_text(json.dumps(m))
    assert load_bundle(broken).decision.trim_statistic == "roll_pitch"


def _with_trim_threshold(bundle: Path, dest: Path, value: float) -> Path:
    """A copy of ``bundle`` whose trim trigger fires at ``value`` and whose classifier never
    triggers (the tiny classifier is untrained: only the trim may decide)."""
    shutil.copytree(bundle, dest)
    m = json.loads((dest / MANIFEST).read_text())
    m["classifier"]["trim_threshold"] = value
    m["classifier"]["fault_threshold"] = m["classifier"]["slow_threshold"] = 1e9
    m["detector"]["threshold"] = 1e9
    m["classifier"].pop("gate", None)
    (dest / MANIFEST).write_text(json.dumps(m))
    return dest


def test_replay_and_eval_name_the_partial_loss_at_the_same_window(
    trim_bundle: Path, tiny_bundle: Path, tmp_path: Path
):
    from fdid.daemon import config
    from fdid.daemon.cli_replay import Replay
    from fdid.daemon.cli_run import load_pipeline
    from fdid.dataset import load_logs
    from fdid.evaluation.flights import evaluate_flight
    from firmware_sim.cli import main as sim_main

    tlog = tmp_path / "partial.tlog"
    args = ["fly", "--mission", "hover", "--duration", "9", "--seed", "7", "--partial", "3:0.5"]
    assert sim_main([*args, "--at", "4", "--outputs", "servo", "--record", str(tlog)]) == 0
    models = tmp_path / "models"
    shutil.copytree(tiny_bundle, models)
    _with_trim_threshold(trim_bundle, models / "outputs", 0.03)
    cfg = config.from_mapping({"models": str(models)})
    out = io.StringIO()
    Replay(cfg, load_pipeline(cfg), out).feed_file(tlog)
    streamed = [
        e for e in map(json.loads, out.getvalue().splitlines()) if e.get("event") == "fault"
    ]
    assert streamed, "the replay named no fault"
    first = streamed[0]
    assert first["motors"] == [3] and first["kind"] == "partial"
    assert first["detail"]["path"] == "outputs"
    onset_s = 4.0
    b = load_bundle(models / "outputs")
    flight = load_logs(str(tlog), b.rate_hz, workers=1, progress=False)[0]
    batch = [e for e in evaluate_flight(b, flight).events if e.event == "fault"]
    assert batch and batch[0].motors == (3,)
    boot = flight.time_usec[0]
    assert (batch[0].time_usec - boot) / 1e6 > onset_s
    # the daemon's outputs path takes over (its decision, and so the filter, starting afresh)
    # once the outputs come at the model's rate, a second into this recording (the simulator
    # streams them at 2 Hz until asked); the batch evaluation runs the outputs bundle from the
    # first window, its filter skipping the stale rows: a few rows more, a few windows sooner
    assert abs(batch[0].time_usec - first["time_usec"]) <= 10 * b.stride / b.rate_hz * 1e6
    assert np.isfinite(batch[0].confidence) and batch[0].confidence > 0.8


def test_trim_threshold_data_places_only_the_trim_threshold(
    trim_bundle: Path, tiny_campaign: Path, tiny_outputs_bundle: Path, tmp_path: Path
):
    from firmware_sim.campaign import CampaignSpec, run_campaign

    more = tmp_path / "more"  # normal flights for the trim's threshold alone
    run_campaign(CampaignSpec(flights=2, seed=4346, duration_s=10.0, kinds=("none",)), more,
                 workers=1, progress=False)  # fmt: skip
    recipe = trim_bundle.parent / "trim.yaml"
    out = tmp_path / "wide"
    args = ["train", "--data", str(tiny_campaign), "--workers", "1", "--config", str(recipe)]
    again = ["--thresholds-only", str(tiny_outputs_bundle), "--trim-threshold-data", str(more)]
    assert main([*args, "--out", str(out), *again]) == 0
    a = json.loads((trim_bundle / MANIFEST).read_text())
    b = json.loads((out / MANIFEST).read_text())
    for key in ("fault_threshold", "slow_threshold"):  # the networks' thresholds as they were
        assert b["classifier"][key] == a["classifier"][key]
    assert b["detector"]["threshold"] == a["detector"]["threshold"]
    ta, tb = a["classifier"]["trim_threshold_choice"], b["classifier"]["trim_threshold_choice"]
    assert tb["normal_hours"] > ta["normal_hours"] + 15 / 3600  # the new flights' hours added
    assert b["classifier"]["trim_threshold"] >= a["classifier"]["trim_threshold"]
    assert b["training"]["flights"]["trim_threshold"] == 2
    assert any("seed=4346" in d for d in b["training"]["data"])
    # a recipe without the trim trigger has no use for them: a usage error (exit 2)
    plain = tiny_outputs_bundle.parent / "recipe.yaml"
    bad = [
        "train",
        "--data",
        str(tiny_campaign),
        "--config",
        str(plain),
        "--out",
        str(tmp_path / "x"),
    ]
    assert main([*bad, *again]) == 2
    # the trim's own flights may later place every threshold (a known campaign joins them)
    every = ["--thresholds-only", str(out), "--threshold-data", str(more)]
    assert main([*args, "--out", str(tmp_path / "every"), *every]) == 0
    c = json.loads((tmp_path / "every" / MANIFEST).read_text())
    assert c["classifier"]["fault_threshold_choice"]["normal_hours"] > (
        b["classifier"]["fault_threshold_choice"]["normal_hours"] + 15 / 3600
    )
