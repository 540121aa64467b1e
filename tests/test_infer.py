"""Training's ONNX Runtime scorer gives what torch gives, batch by batch and as a whole."""

import dataclasses

import numpy as np
import pytest
import torch

from fdid.learn.infer import OrtScorer
from fdid.learn.models import AutoEnc, AutoEncConfig, Dclnn, DclnnConfig, ErrorHead, ProbHead


def _small_nets() -> list[torch.nn.Module]:
    torch.manual_seed(3)
    ae = AutoEnc(dataclasses.replace(AutoEncConfig(), lstm_units=8))
    net = Dclnn(dataclasses.replace(DclnnConfig(), lstm_units=8, dense=16))
    return [ae, net]


@pytest.mark.parametrize("which", [0, 1], ids=["autoenc", "dclnn"])
def test_scorer_matches_torch_across_batches(which: int) -> None:
    net = _small_nets()[which]
    net.train()  # the scorer must score the network in eval mode and leave its mode alone
    x = np.random.default_rng(0).normal(size=(37, 25, 6)).astype(np.float32)
    got = OrtScorer(net, threads=1, batch=8)(x)  # 5 batches, the last one short
    assert net.training
    head = ErrorHead(net) if which == 0 else ProbHead(net)
    with torch.no_grad():
        want = head.eval()(torch.from_numpy(x)).numpy()
    assert got.shape == want.shape == (37, 12 if which == 0 else 20)
    assert np.max(np.abs(got - want)) < 1e-4
    # neither batching nor scoring batches in parallel changes a window's score
    assert np.array_equal(got, OrtScorer(net, threads=2, batch=8)(x))
    assert np.array_equal(got[:8], OrtScorer(net, threads=1, batch=37)(x[:8]))


def test_scorer_of_no_windows_has_the_output_width() -> None:
    ae, net = _small_nets()
    empty = np.zeros((0, 25, 6), np.float32)
    assert OrtScorer(ae, 1)(empty).shape == (0, 12)
    assert OrtScorer(net, 1)(empty).shape == (0, 20)


def test_threshold_scoring_says_how_far_it_has_come(caplog):
    """The thresholds' scoring pass (tens of minutes on 48 h of flight) logs its progress and
    hands each flight's scores back unchanged; nothing once every window is done."""
    import logging

    from fdid.learn.train import _Progress

    step = _Progress("classifier", 10, every_s=0.0)
    value = object()
    with caplog.at_level(logging.INFO, logger="fdid.learn.train"):
        assert step(value, 4) is value
        assert step(value, 6) is value
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 1 and "classifier 4 of 10 windows (40 %)" in lines[0], lines
