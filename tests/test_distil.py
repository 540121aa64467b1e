"""Distillation (``fdid train --teacher``): the loss is the labels' cross-entropy and the
teacher's, weighted by class as without a teacher; a teacher of other inputs is refused; the
checkpoint names its teacher."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("torch")

import torch

from fdid.cli import main
from fdid.errors import BundleError
from fdid.learn.config import DistilConfig, load_config
from fdid.learn.distil import DistilLoss, Teacher


def _targets(y: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    return torch.cat([y[:, None].float(), p], dim=1)


def test_loss_is_the_weighted_mix_of_label_and_teacher_cross_entropy():
    g = torch.Generator().manual_seed(0)
    logits = torch.randn(32, 5, generator=g)
    y = torch.randint(0, 5, (32,), generator=g)
    w = torch.tensor([0.5, 1.0, 2.0, 1.5, 0.7])
    p = torch.softmax(torch.randn(32, 5, generator=g), dim=1)
    ce = torch.nn.CrossEntropyLoss(weight=w)
    # no teacher share: the classifier's loss without a teacher, exactly
    got0 = DistilLoss(w, DistilConfig(weight=0.0))(logits, _targets(y, p))
    assert torch.allclose(got0, ce(logits, y))
    # a teacher that is sure of the label is the label
    onehot = torch.nn.functional.one_hot(y, 5).float()
    got1 = DistilLoss(w, DistilConfig(weight=1.0))(logits, _targets(y, onehot))
    assert torch.allclose(got1, ce(logits, y))
    # a soft teacher: the weighted mean of each window's cross-entropy to its probabilities
    soft = -(p * torch.log_softmax(logits, dim=1)).sum(1)
    want = 0.3 * ce(logits, y) + 0.7 * (w[y] * soft).sum() / w[y].sum()
    got = DistilLoss(w, DistilConfig(weight=0.7))(logits, _targets(y, p))
    assert torch.allclose(got, want)


def test_the_loss_pulls_the_student_to_the_teachers_probabilities():
    p = torch.tensor([[0.7, 0.2, 0.1]])
    logits = torch.zeros(1, 3, requires_grad=True)
    loss = DistilLoss(torch.ones(3), DistilConfig(weight=1.0, temperature=2.0))
    opt = torch.optim.SGD([logits], lr=0.5)
    for _ in range(500):
        opt.zero_grad()
        loss(logits, _targets(torch.tensor([0]), p)).backward()
        opt.step()
    assert torch.allclose(torch.softmax(logits.detach() / 2.0, dim=1), p, atol=1e-3)


def test_a_teacher_of_other_channels_is_refused(tiny_outputs_bundle: Path):
    cfg = load_config(None)  # accel and gyro only
    with pytest.raises(BundleError, match="channels"):
        Teacher(tiny_outputs_bundle, cfg)


def test_train_with_a_teacher_names_it_and_learns_otherwise(
    tiny_campaign: Path, tiny_checkpoint: Path, tiny_bundle: Path, tmp_path: Path
):
    recipe = tiny_checkpoint.parent / "recipe.yaml"  # the one the tiny bundle was trained with
    out = tmp_path / "student"
    args = ["train", "--data", str(tiny_campaign), "--out", str(out), "--config", str(recipe)]
    assert main([*args, "--workers", "1", "--teacher", str(tiny_bundle)]) == 0
    a = json.loads((tiny_checkpoint / "state.json").read_text())
    b = json.loads((out / "state.json").read_text())
    assert (
        b["teacher"]["bundle"] == str(tiny_bundle) and len(b["teacher"]["classifier_sha256"]) == 64
    )
    assert "teacher" not in a
    # the detector as without a teacher, seed for seed; the classifier trained on other targets
    assert a["mahalanobis_mean"] == b["mahalanobis_mean"]
    assert [r["train_loss"] for r in a["history"]["dclnn"]] != [
        r["train_loss"] for r in b["history"]["dclnn"]
    ]
    # a teacher with --thresholds-only is a usage error, said as one
    bad = ["--teacher", str(tiny_bundle), "--thresholds-only", str(tiny_checkpoint)]
    assert main([*args[:-2], "--out", str(tmp_path / "x"), *bad]) != 0
