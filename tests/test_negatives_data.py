"""``fdid train --negatives-data``: normal flights of hard manoeuvres join only the classifier's
"no fault" examples and the hard negatives' search; the detector and the split do not see them,
and a campaign with a fault is refused."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from fdid.cli import main

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


@pytest.fixture(scope="module")
def aggressive(tmp_path_factory) -> Path:
    pytest.importorskip("jsbsim")
    from firmware_sim.campaign import CampaignSpec, run_campaign

    out = tmp_path_factory.mktemp("aggressive")
    spec = CampaignSpec(
        flights=2, seed=4347, duration_s=10.0, kinds=("none",), missions=("aggressive",)
    )
    run_campaign(spec, out, workers=1, progress=False)
    return out


def test_the_negatives_train_the_classifier_alone(
    tiny_campaign: Path, tiny_checkpoint: Path, aggressive: Path, tmp_path: Path
) -> None:
    labels = [json.loads(p.read_text()) for p in sorted(aggressive.glob("flight_*.json"))]
    assert [lab["mission"] for lab in labels] == ["aggressive", "aggressive"]
    recipe = tiny_checkpoint.parent / "recipe.yaml"
    out = tmp_path / "ckpt"
    args = ["train", "--data", str(tiny_campaign), "--config", str(recipe), "--workers", "1"]
    assert main([*args, "--negatives-data", str(aggressive), "--out", str(out)]) == 0
    base = json.loads((tiny_checkpoint / "state.json").read_text())
    state = json.loads((out / "state.json").read_text())
    assert len(state["flights"]["negatives"]) == 2
    # the detector's normalisation and the split are those of the training campaign alone
    assert state["normalisation"] == base["normalisation"]
    assert state["flights"]["train"] == base["flights"]["train"]
    assert state["flights"]["validation"] == base["flights"]["validation"]
    assert any("seed=4347" in d for d in state["meta"]["data"])


def test_a_campaign_with_faults_is_refused_as_negatives(
    tiny_campaign: Path, tiny_checkpoint: Path, tmp_path: Path
) -> None:
    recipe = tiny_checkpoint.parent / "recipe.yaml"
    args = ["train", "--data", str(tiny_campaign), "--config", str(recipe), "--workers", "1"]
    out = tmp_path / "x"
    assert main([*args, "--negatives-data", str(tiny_campaign), "--out", str(out)]) == 2
    assert not out.exists()


def test_a_campaign_of_chosen_missions_deals_only_those() -> None:
    from firmware_sim.campaign import CampaignSpec, plan
    from firmware_sim.cli import main as sim_main

    spec = CampaignSpec(flights=10, seed=5, kinds=("none",), missions=("aggressive", "velocity"))
    assert {p.mission for p in plan(spec)} == {"aggressive", "velocity"}
    args = ["campaign", "--flights", "1", "--seed", "1", "--out", "/nonexistent/x"]
    assert sim_main([*args, "--missions", "aggressive,loops"]) == 2
