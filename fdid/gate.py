"""The gate: a cheap look at a window that finds it plainly normal, so that the daemon can skip
both models there (at a steady hover, most of its CPU; see docs/demo_bench.md).

The classifier's fault evidence jumps from its normal level to above its thresholds within one
window of a fault's onset, on the newest one or two samples, so the gate looks at what such a
step moves: per channel, the window's mean and spread and how far its last 10, 3 and 1 samples
are from the samples before them. A window is calm when every one of these is below its limit.
The limits are a percentile of each over normal training flight, times one level: a margin
below the lowest level at which any training window the gate must not hide (one whose evidence
was above the classifier's lower threshold, or whose autoencoder score was above its threshold,
where the decider heeds the gate) would have been calm (:func:`choose_gate`). Noisier sensors,
biases or manoeuvres only open it.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

# names what gate_features computes; a bundle's gate is refused if it names something else
GATE_FEATURES = "calm-1: |mean|, std, |mean last 10 - first 8|, |last 3 - rest|, |last - rest|"
N_FEATURES = 5  # per channel
DEFAULT_MARGIN = 0.7  # held-out halves of the training campaigns: no window hidden at 0.7
DEFAULT_QUANTILE = 75.0  # each feature's scale: this percentile over normal windows


def gate_features(windows: np.ndarray) -> np.ndarray:
    """(B, T, C) normalised windows (T ≥ 18) → (B, 5·C) features, grouped by feature then
    channel: |mean|, std, |mean of the last 10 − mean of the first 8|, |mean of the last 3 −
    mean of the rest|, |last − mean of the rest|. One small matrix product for the four linear
    ones: the daemon asks for it on every window."""
    x = np.asarray(windows, np.float64)
    if x.ndim != 3 or x.shape[1] < 18:
        raise ValueError(f"expected (B, T ≥ 18, C) windows, got {x.shape}")
    lin = _weights(x.shape[1]) @ x  # (B, 4, C)
    std = np.sqrt(np.maximum((x * x).mean(axis=1) - lin[:, 0] ** 2, 0.0))
    out = np.abs(lin)
    return np.concatenate([out[:, 0], std, out[:, 1], out[:, 2], out[:, 3]], axis=1)


@lru_cache(maxsize=4)
def _weights(n: int) -> np.ndarray:
    """(4, n) weights of the linear features over a window of n samples (read-only, cached)."""
    w = np.zeros((4, n))
    w[0] = 1 / n
    w[1, -10:], w[1, :8] = 1 / 10, -1 / 8
    w[2, -3:], w[2, :-3] = 1 / 3, -1 / (n - 3)
    w[3, -1], w[3, :-1] = 1.0, -1 / (n - 1)
    w.setflags(write=False)
    return w


def calm(features: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """(B, F) features, (F,) limits → (B,) bool: every feature below its limit."""
    return np.all(np.asarray(features) < np.asarray(limits), axis=1)


@dataclass(frozen=True)
class GateChoice:
    """The gate's limits and what they were chosen from (kept in the bundle's manifest)."""

    limits: list[float]  # (5·C,) per feature
    level: float  # limits = level × each feature's percentile over normal windows
    quantile: float  # that percentile
    lowest_level: float  # the level at which the first guarded window would be calm
    margin: float
    normal_windows: int
    guarded_windows: int
    calm_share_normal: float  # of the normal windows given, at these limits


def choose_gate(
    normal: np.ndarray,
    guarded: np.ndarray,
    margin: float = DEFAULT_MARGIN,
    quantile: float = DEFAULT_QUANTILE,
) -> GateChoice:
    """Limits from (N, F) features of normal windows and (G, F) features of the windows the gate
    must leave open: ``margin`` (0 < margin ≤ 1) times the lowest level at which any of those
    would have been calm, the level scaling every feature's ``quantile`` percentile over the
    normal windows."""
    normal, guarded = np.asarray(normal, np.float64), np.asarray(guarded, np.float64)
    if normal.ndim != 2 or len(normal) == 0:
        raise ValueError("choose_gate needs normal windows' features")
    if guarded.ndim != 2 or guarded.shape[1] != normal.shape[1] or len(guarded) == 0:
        raise ValueError("choose_gate needs guarded windows' features, as many per window")
    if not 0 < margin <= 1:
        raise ValueError("margin must be in (0, 1]")
    if not 0 < quantile < 100:
        raise ValueError("quantile must be in (0, 100)")
    scale = np.maximum(np.percentile(normal, quantile, axis=0), 1e-9)
    lowest = float((guarded / scale).max(axis=1).min())  # calm below this level
    level = margin * lowest
    limits = level * scale
    return GateChoice(
        limits=[float(v) for v in limits],
        level=level,
        quantile=float(quantile),
        lowest_level=lowest,
        margin=float(margin),
        normal_windows=len(normal),
        guarded_windows=len(guarded),
        calm_share_normal=float(calm(normal, limits).mean()),
    )
