"""The paper's two networks (SPEC.md, "The method"), each with its own default config.

AutoEnc: Conv1d 48@5, 64@5, 96@3 → 2 BiLSTM layers → final states = embedding → decoder BiLSTM →
transposed Conv1d back to the input shape. DCLNN: the same convolutional front → 2 BiLSTM layers →
dense → class logits. Inputs are normalised windows shaped (batch, window, channels).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import torch
from torch import nn


@dataclass(frozen=True)
class ConvFront:
    """Filters and kernels of the convolutional front (stride 1, same padding, no pooling)."""

    filters: tuple[int, ...] = (48, 64, 96)
    kernels: tuple[int, ...] = (5, 5, 3)


@dataclass(frozen=True)
class AutoEncConfig:
    channels: int = 6
    window: int = 25
    conv: ConvFront = field(default_factory=ConvFront)
    lstm_units: int = 32
    lstm_layers: int = 2
    tail: int = 5  # the error vector also covers the last ``tail`` samples, where a fault begins
    eps: float = 1e-3  # floor inside the log of the errors (normalised units)

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class DclnnConfig:
    channels: int = 6
    window: int = 25
    n_classes: int = 20
    conv: ConvFront = field(default_factory=ConvFront)
    lstm_units: int = 128
    lstm_layers: int = 2
    dense: int = 128
    dropout: float = 0.3

    def as_dict(self) -> dict:
        return asdict(self)


def _conv_stack(channels: int, front: ConvFront) -> nn.Sequential:
    layers: list[nn.Module] = []
    c = channels
    for f, k in zip(front.filters, front.kernels, strict=True):
        layers += [nn.Conv1d(c, f, k, padding=k // 2), nn.ReLU()]
        c = f
    return nn.Sequential(*layers)


class AutoEnc(nn.Module):
    """Reconstructs a window; the error vector is the log mean-square error per channel over the
    whole window and over its last ``tail`` samples: (B, 2·C)."""

    def __init__(self, cfg: AutoEncConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.front = _conv_stack(cfg.channels, cfg.conv)
        h = cfg.lstm_units
        self.encoder = nn.LSTM(
            cfg.conv.filters[-1], h, cfg.lstm_layers, batch_first=True, bidirectional=True
        )
        self.decoder = nn.LSTM(2 * h, h, cfg.lstm_layers, batch_first=True, bidirectional=True)

        back: list[nn.Module] = []
        c = 2 * h
        outs = [*reversed(cfg.conv.filters[:-1]), cfg.channels]
        for i, (f, k) in enumerate(zip(outs, reversed(cfg.conv.kernels), strict=True)):
            back.append(nn.ConvTranspose1d(c, f, k, padding=k // 2))
            if i < len(outs) - 1:
                back.append(nn.ReLU())
            c = f
        self.back = nn.Sequential(*back)

    def embed(self, x: torch.Tensor) -> torch.Tensor:
        """(B, T, C) → (B, 2H): the top encoder layer's final forward and backward states."""
        z = self.front(x.transpose(1, 2)).transpose(1, 2)
        _, (h, _) = self.encoder(z)
        return torch.cat([h[-2], h[-1]], dim=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, T, C) → reconstruction (B, T, C)."""
        e = self.embed(x)
        seq = e.unsqueeze(1).expand(-1, x.shape[1], -1)
        y, _ = self.decoder(seq)
        return self.back(y.transpose(1, 2)).transpose(1, 2)

    def error_vector(self, x: torch.Tensor) -> torch.Tensor:
        """(B, T, C) → (B, 2C) log MSE per channel, whole window then tail."""
        r = (self(x) - x) ** 2
        full = r.mean(dim=1)
        tail = r[:, -self.cfg.tail :, :].mean(dim=1)
        return torch.log(torch.cat([full, tail], dim=1) + self.cfg.eps)


class ErrorHead(nn.Module):
    """What the detector ONNX file computes: normalised window → error vector."""

    def __init__(self, ae: AutoEnc) -> None:
        super().__init__()
        self.ae = ae

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.ae.error_vector(x)


class Dclnn(nn.Module):
    """Window → class logits (softmax is applied in the exported model)."""

    def __init__(self, cfg: DclnnConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.front = _conv_stack(cfg.channels, cfg.conv)
        self.lstm = nn.LSTM(
            cfg.conv.filters[-1],
            cfg.lstm_units,
            cfg.lstm_layers,
            batch_first=True,
            bidirectional=True,
            dropout=cfg.dropout if cfg.lstm_layers > 1 else 0.0,
        )
        self.head = nn.Sequential(
            nn.Linear(2 * cfg.lstm_units, cfg.dense),
            nn.ReLU(),
            nn.Dropout(cfg.dropout),
            nn.Linear(cfg.dense, cfg.n_classes),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        z = self.front(x.transpose(1, 2)).transpose(1, 2)
        _, (h, _) = self.lstm(z)
        return self.head(torch.cat([h[-2], h[-1]], dim=1))


class ProbHead(nn.Module):
    """What the classifier ONNX file computes: normalised window → class log-probabilities (log
    space keeps the fault evidence of a confident window finite: P(no fault) can be 1e-12)."""

    def __init__(self, net: Dclnn) -> None:
        super().__init__()
        self.net = net

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.log_softmax(self.net(x), dim=1)
