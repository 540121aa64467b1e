"""A bundle that reads the commands less the hover estimate (channel group ``hover``,
fdid.hover): the daemon's replay builds the windows the batch path builds, the first second of
flight goes to the IMU-only path, and a manifest made with another estimate is refused."""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from fdid.bundle import MANIFEST, load_bundle
from fdid.dataset import WARMUP_S
from fdid.errors import BundleError
from fdid.hover import HoverConfig, HoverEstimate

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


@pytest.fixture(scope="module")
def hover_models(tiny_bundle: Path, tiny_outputs_bundle: Path, tmp_path_factory) -> Path:
    """The tiny IMU-only bundle with the tiny outputs bundle beside it, made to read the commands
    less the hover estimate: the same ten channels and networks (a test of the plumbing, not of
    what the networks learnt)."""
    d = tmp_path_factory.mktemp("hover") / "models"
    shutil.copytree(tiny_bundle, d)
    out = d / "outputs"
    shutil.copytree(tiny_outputs_bundle, out)
    m = json.loads((out / MANIFEST).read_text())
    m["input"]["channels"] = ["accel", "gyro", "hover"]
    m["input"]["outputs"]["hover"] = HoverConfig().as_dict()
    (out / MANIFEST).write_text(json.dumps(m))
    return d


@pytest.fixture(scope="module")
def loss_tlog(tmp_path_factory) -> Path:
    """A simulated hover with the outputs, motor 2's propeller lost at 8 s."""
    from firmware_sim.cli import main as sim_main

    tlog = tmp_path_factory.mktemp("hover_flight") / "loss.tlog"
    args = ["fly", "--mission", "hover", "--duration", "10", "--seed", "11", "--fault", "2"]
    assert sim_main([*args, "--at", "8", "--outputs", "servo", "--record", str(tlog)]) == 0
    return tlog


def test_replay_builds_the_windows_the_batch_path_builds(hover_models: Path, loss_tlog: Path):
    from fdid.daemon import config
    from fdid.daemon.cli_replay import Replay
    from fdid.daemon.cli_run import load_pipeline
    from fdid.dataset import load_logs
    from fdid.windows import HOVER_CHANNELS

    cfg = config.from_mapping({"models": str(hover_models), "model_gate": False})
    pipe = load_pipeline(cfg)
    b = pipe.outputs.bundle
    assert set(HOVER_CHANNELS) <= set(b.channels)
    seen: list[np.ndarray] = []
    log_probs = b.log_probabilities
    b.log_probabilities = lambda x: (seen.append(x[0].copy()), log_probs(x))[1]  # type: ignore[method-assign]
    out = io.StringIO()
    Replay(cfg, pipe, out).feed_file(loss_tlog)
    flight = load_logs(str(loss_tlog), b.rate_hz, workers=1, progress=False)[0]
    x, _ = flight.windows(b.window, b.stride, b.channels)
    assert not np.isnan(x).any()
    batch = b.normaliser.apply(x)
    # every whole window the outputs path ran in the hover before the loss is one of the batch
    # path's, to within what the two hover estimates differ by (the replay's starts a few rows
    # after the warm-up's second: 6e-4 of a spread here)
    whole = [w for w in seen if not (w[0] == w[1]).all()]
    assert len(whole) > 100
    flat = batch.reshape(len(batch), -1)
    hover = whole[: len(whole) // 2]  # the loss is at 8 s of 10
    for w in hover[:: max(1, len(hover) // 60)]:
        d = np.abs(flat - w.reshape(-1)).max(axis=1)
        assert d.min() < 2e-3, f"a streamed window is none of the batch's ({d.min():.2e} off)"
    # and the estimate itself: the daemon's after the flight, the batch's over the same flight
    late = flight.time_usec >= flight.time_usec[0] + WARMUP_S * 1e6
    est = HoverEstimate(HoverConfig(), b.rate_hz)
    for row in np.where(late[:, None], flight.outputs, np.nan):
        est.update(row)
    streamed = pipe.outputs._rows_of.hover
    assert abs(streamed.count - est.count) <= 10
    assert streamed.level == pytest.approx(est.level, abs=2e-3)
    # the commands' level is gone: the hover channels hover near zero before the loss
    hov = [b.channels.index(c) for c in HOVER_CHANNELS]
    before = x[: len(x) // 2][..., hov]
    assert abs(float(before.mean())) < 0.02
    assert abs(float(flight.outputs[len(flight.outputs) // 2].mean())) > 0.2


def test_the_first_second_of_flight_goes_to_the_imu_path(hover_models: Path, loss_tlog: Path):
    """No estimate yet: the outputs path takes over only once a second of commands above the
    floor is in, and nothing is said lost."""
    from fdid.daemon import config
    from fdid.daemon.cli_replay import Replay
    from fdid.daemon.cli_run import load_pipeline
    from fdid.dataset import load_logs

    cfg = config.from_mapping({"models": str(hover_models)})
    pipe = load_pipeline(cfg)
    flight = load_logs(str(loss_tlog), pipe.rate_hz, workers=1, progress=False)[0]
    above = np.flatnonzero(np.nanmean(flight.outputs, axis=1) >= HoverConfig().floor)
    ready_usec = flight.time_usec[above[0]] + HoverConfig().min_s * 1e6
    out = io.StringIO()
    Replay(cfg, pipe, out).feed_file(loss_tlog)
    said = [
        e["detail"]["outputs"] | {"t": e["time_usec"]}
        for e in map(json.loads, out.getvalue().splitlines())
        if e["event"] == "stream" and "outputs" in e["detail"]
    ]
    in_use = [s for s in said if s["status"] == "in_use"]
    assert in_use, said
    assert in_use[0]["t"] >= ready_usec - 2e4  # within two grid rows of the estimate's second
    assert not [s for s in said if s["status"] == "lost"]


def test_a_bundle_made_with_another_hover_estimate_is_refused(hover_models: Path, tmp_path: Path):
    out = tmp_path / "outputs"
    shutil.copytree(hover_models / "outputs", out)
    m = json.loads((out / MANIFEST).read_text())
    m["input"]["outputs"]["hover"]["tau_s"] = 5.0
    (out / MANIFEST).write_text(json.dumps(m))
    with pytest.raises(BundleError, match="hover estimate"):
        load_bundle(out)
    del m["input"]["outputs"]["hover"]
    (out / MANIFEST).write_text(json.dumps(m))
    with pytest.raises(BundleError, match="hover estimate"):
        load_bundle(out)
    assert load_bundle(hover_models / "outputs").channels[-4:] == [13, 14, 15, 16]


def test_the_thrust_trigger_needs_the_commands_as_they_are():
    import dataclasses

    from fdid.errors import ConfigError
    from fdid.learn.config import consistent, load_config

    cfg = load_config(None)
    cfg = dataclasses.replace(
        cfg,
        data=dataclasses.replace(cfg.data, channels=("accel", "gyro", "hover")),
        decision=dataclasses.replace(cfg.decision, thrust_trigger=True),
    )
    with pytest.raises(ConfigError, match="thrust_trigger"):
        consistent(cfg)
    ok = dataclasses.replace(cfg, decision=dataclasses.replace(cfg.decision, thrust_trigger=False))
    assert consistent(ok).autoenc.channels == 10
