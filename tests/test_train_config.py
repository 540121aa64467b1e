"""``fdid train --config``: a recipe's keys are checked against the defaults' types, optional
numbers included (null, or a number of the field's kind)."""

from __future__ import annotations

from pathlib import Path

import pytest

from fdid.errors import ConfigError
from fdid.learn.config import TrainConfig, from_dict, load_config

RECIPES = Path(__file__).resolve().parents[1] / "docs" / "recipes"


def test_optional_numbers_take_null_or_their_kind():
    assert from_dict(TrainConfig, {"torch_seed": 3}).torch_seed == 3
    assert from_dict(TrainConfig, {"torch_seed": None}).torch_seed is None
    d = from_dict(TrainConfig, {"decision": {"revise_confidence": 0.7}}).decision
    assert d.revise_confidence == 0.7
    assert (
        from_dict(TrainConfig, {"decision": {"revise_confidence": 1}}).decision.revise_confidence
        == 1.0
    )
    with pytest.raises(ConfigError, match=r"torch_seed.*integer or null"):
        from_dict(TrainConfig, {"torch_seed": 1.5})
    with pytest.raises(ConfigError, match=r"revise_confidence.*number or null"):
        from_dict(TrainConfig, {"decision": {"revise_confidence": "high"}})
    with pytest.raises(ConfigError, match="revise_confidence"):
        from_dict(TrainConfig, {"decision": {"revise_confidence": True}})


@pytest.mark.parametrize("recipe", sorted(RECIPES.glob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_recipe_loads(recipe: Path):
    assert isinstance(load_config(recipe), TrainConfig)
