"""Every training recipe under docs/recipes loads: a recipe the docs point at must not fail at
the start of an hour of training."""

from __future__ import annotations

from pathlib import Path

import pytest

from fdid.errors import ConfigError
from fdid.learn.config import load_config

RECIPE_DIR = Path(__file__).resolve().parents[1] / "docs" / "recipes"
RECIPES = sorted(RECIPE_DIR.glob("*.yaml"))


def test_there_are_recipes() -> None:
    assert len(RECIPES) >= 10


@pytest.mark.parametrize("path", RECIPES, ids=lambda p: p.name)
def test_recipe_loads(path: Path) -> None:
    cfg = load_config(path)
    assert cfg.dclnn.channels == cfg.autoenc.channels >= 6


def test_family_imu_recipe_reads_the_imu_only() -> None:
    cfg = load_config(RECIPE_DIR / "family-imu-negatives.yaml")
    assert cfg.data.channels == ("accel", "gyro")
    assert cfg.hard_negatives.count == 3000
    assert cfg.decision.revise_loss_to_partial is False


def test_a_misspelt_key_is_refused(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("hard_negative:\n  count: 10\n")
    with pytest.raises(ConfigError):
        load_config(bad)
