"""Distillation: a classifier that learns a teacher bundle's probabilities beside the labels.

An average of several classifiers (``fdid average``) names faults sooner and raises fewer false
alarms than any one of them, but costs as many networks per window. Trained on the average's
probabilities over the same windows, one network of the shipped size might keep some of that
(docs/learning_experiments.md §23: on dev it kept none). The teacher is an exported bundle, run
by ONNX Runtime as the daemon runs it, on the raw windows normalised as the teacher was.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from fdid.bundle import load_bundle
from fdid.classes import DEFAULT_CLASSES
from fdid.errors import BundleError
from fdid.learn.config import DistilConfig, TrainConfig
from fdid.learn.infer import OrtScorer
from fdid.windows import Normaliser


class Teacher:
    """A bundle's classifier as a function of raw (N, window, C) windows → (N, K) probabilities
    at ``temperature``."""

    def __init__(self, path: Path, cfg: TrainConfig) -> None:
        b = load_bundle(Path(path))
        inp = b.manifest["input"]
        want = {"channels": list(cfg.data.channels), "window": cfg.data.window,
                "rate_hz": cfg.data.rate_hz}  # fmt: skip
        differ = [k for k, v in want.items() if inp.get(k) != v]
        if [c.name for c in b.classes] != [c.name for c in DEFAULT_CLASSES]:
            differ.append("classes")
        if differ:
            raise BundleError(f"{path}: other {', '.join(differ)} than this recipe: not a teacher")
        name = b.manifest["classifier"]["file"]
        cfile = b.path / name
        self.path = Path(path)
        self.sha256 = b.manifest["files"][name]  # load_bundle checked it against the file
        self.norm = Normaliser.from_dict(b.manifest["normalisation"])
        self.temperature = cfg.distil.temperature
        self._scorer = OrtScorer.from_file(cfile, len(b.classes), cfg.threads)

    def probabilities(self, x: np.ndarray) -> np.ndarray:
        """(N, W, C) raw windows → (N, K) float32 probabilities, softened by the temperature."""
        logp = self._scorer(self.norm.apply(x)).astype(np.float64) / self.temperature
        logp -= logp.max(axis=1, keepdims=True)
        p = np.exp(logp)
        return (p / p.sum(axis=1, keepdims=True)).astype(np.float32)

    def targets(self, x: np.ndarray, y: np.ndarray) -> torch.Tensor:
        """(N, 1 + K) training targets: the label (as a float) then the teacher's probabilities."""
        p = self.probabilities(x)
        return torch.from_numpy(np.concatenate([y[:, None].astype(np.float32), p], axis=1))

    def describe(self) -> dict:
        return {"bundle": str(self.path), "classifier_sha256": self.sha256}


class DistilLoss(nn.Module):
    """Targets of :meth:`Teacher.targets`; the class weights as ``CrossEntropyLoss(weight=)``
    applies them (a weighted mean over the batch, by each window's label)."""

    def __init__(self, class_weights: torch.Tensor, cfg: DistilConfig) -> None:
        super().__init__()
        self.register_buffer("w", class_weights)
        self.weight = cfg.weight
        self.t = cfg.temperature

    def forward(self, logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        y = target[:, 0].long()
        p = target[:, 1:]
        hard = F.cross_entropy(logits, y, reduction="none")
        soft = -(p * F.log_softmax(logits / self.t, dim=1)).sum(dim=1) * self.t**2
        w = self.w[y]
        return (w * ((1 - self.weight) * hard + self.weight * soft)).sum() / w.sum()


def label_accuracy(out: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Accuracy against the labels of :meth:`Teacher.targets` (the early-stopping metric)."""
    return (out.argmax(dim=1) == target[:, 0].long()).float().mean()
