"""The hover command learnt in flight (fdid.hover): the level drops out, a loss survives."""

from __future__ import annotations

import numpy as np
import pytest

from fdid.hover import HoverConfig, HoverEstimate, hover_relative

RATE_HZ = 100.0


def _flight(hover: float, seconds: float = 60.0, seed: int = 0) -> np.ndarray:
    """(M, 4) commands: 2 s idle on the ground, then hover at ``hover`` with noise."""
    rng = np.random.default_rng(seed)
    n_ground, n = int(2 * RATE_HZ), int(seconds * RATE_HZ)
    x = hover + 0.02 * rng.standard_normal((n, 4))
    x[:n_ground] = 0.05  # armed on the ground, below the floor
    return x


def test_streaming_and_batch_agree() -> None:
    x = _flight(0.45)
    x[500:520] = np.nan  # a stretch of missing outputs
    cfg = HoverConfig()
    est = HoverEstimate(cfg, RATE_HZ)
    rows = np.array([est.update(r) for r in x])
    np.testing.assert_array_equal(rows, hover_relative(x, RATE_HZ, cfg))


def test_the_level_drops_out_but_a_loss_survives() -> None:
    cfg = HoverConfig(tau_s=10.0)
    a = hover_relative(_flight(0.40), RATE_HZ, cfg)
    b = hover_relative(_flight(0.59), RATE_HZ, cfg)  # same noise, another vehicle's hover
    late = slice(int(30 * RATE_HZ), None)
    assert abs(np.nanmean(a[late]) - np.nanmean(b[late])) < 1e-3
    assert abs(np.nanmean(a[late])) < 0.005
    # a loss: motor 1 to zero and the others up by a third from t = 40 s; 300 ms later the
    # estimate has followed little of the collective's move
    x = _flight(0.40)
    k = int(40 * RATE_HZ)
    x[k:, 0] = 0.0
    x[k:, 1:] *= 1.33
    y = hover_relative(x, RATE_HZ, cfg)
    at = k + int(0.3 * RATE_HZ)
    assert y[at, 0] < -0.35
    assert y[at, 1:].mean() > 0.1


def test_ground_rows_do_not_count_and_early_rows_are_missing() -> None:
    cfg = HoverConfig(min_s=1.0)
    x = _flight(0.5)
    y = hover_relative(x, RATE_HZ, cfg)
    first = int(2 * RATE_HZ)  # the first row above the floor
    assert np.isnan(y[: first + int(RATE_HZ) - 1]).all()  # the ground, then under a second
    assert np.isfinite(y[first + int(RATE_HZ) :]).all()
    est = HoverEstimate(cfg, RATE_HZ)
    for r in x[:first]:
        est.update(r)
    assert est.count == 0 and np.isnan(est.level)
    assert np.isnan(est.update(np.array([0.5, np.nan, 0.5, 0.5]))).all()
    assert est.count == 0


@pytest.mark.parametrize("kw", [{"tau_s": 0.0}, {"min_s": -1.0}, {"floor": 1.0}, {"floor": -0.1}])
def test_config_refuses_nonsense(kw: dict) -> None:
    with pytest.raises(ValueError):
        HoverConfig(**kw)


def test_config_round_trips() -> None:
    cfg = HoverConfig(tau_s=5.0, floor=0.25, min_s=2.0)
    assert HoverConfig.from_dict(cfg.as_dict()) == cfg
