"""The gate (fdid.gate): features of a window, the limits chosen so that no guarded window is
calm, the Decider skipping the models only where it may, and the bundle's gate."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from fdid.classes import DEFAULT_CLASSES
from fdid.decision import Decider, DecisionConfig
from fdid.errors import BundleError
from fdid.gate import N_FEATURES, calm, choose_gate, gate_features

T, C = 25, 6


def _noise(n: int, seed: int = 0, sd: float = 0.3) -> np.ndarray:
    return np.random.default_rng(seed).normal(0.0, sd, (n, T, C))


def test_features_of_known_windows():
    x = np.zeros((2, T, C))
    x[0] += 2.0  # a constant window: its mean, no spread, no step
    x[1, -1, 3] = 5.0  # one channel jumps on the newest sample
    f = gate_features(x).reshape(2, N_FEATURES, C)
    assert np.allclose(f[0, 0], 2.0) and np.allclose(f[0, 1:], 0.0)
    assert f[1, 4, 3] == pytest.approx(5.0)  # |last - mean of the rest|
    assert f[1, 3, 3] == pytest.approx(5.0 / 3)  # |mean of the last 3 - mean of the rest|
    assert f[1, 2, 3] == pytest.approx(0.5)  # |mean of the last 10 - mean of the first 8|
    assert f[1, 1, 3] == pytest.approx(np.std(x[1, :, 3]))
    assert np.allclose(np.delete(f[1], 3, axis=1), 0.0)  # the other channels are untouched
    with pytest.raises(ValueError, match="windows"):
        gate_features(np.zeros((1, 10, C)))


def test_the_chosen_gate_opens_on_every_guarded_window_and_closes_on_most_normal_ones():
    normal = gate_features(_noise(4000))
    faults = _noise(300, seed=1)
    faults[:, -2:, 2] += np.linspace(2.0, 4.0, 300)[:, None]  # steps on accel z, small to large
    guarded = gate_features(faults)
    g = choose_gate(normal, guarded, margin=0.7)
    limits = np.asarray(g.limits)
    assert not calm(guarded, limits).any()
    assert not calm(guarded, limits / g.margin * 0.999).any()  # even with no margin at all
    assert calm(guarded, limits / g.margin * 1.001).any()  # the level is the lowest safe one
    assert g.calm_share_normal > 0.5
    held_out = gate_features(_noise(2000, seed=2))
    assert calm(held_out, limits).mean() > 0.5
    with pytest.raises(ValueError, match="margin"):
        choose_gate(normal, guarded, margin=1.5)
    with pytest.raises(ValueError, match="guarded"):
        choose_gate(normal, guarded[:0])


def _probs_log(evidence: float) -> np.ndarray:
    p_fault = 1.0 / (1.0 + np.exp(-evidence))
    out = np.full(len(DEFAULT_CLASSES), 1e-300)
    out[0], out[4] = 1.0 - p_fault, p_fault  # none, M4
    return np.log(out)


def _run(evidence, calm_at, scores=None, cfg=None):
    """Windows of the given evidence (class M4); ``calm_at(i)``: the gate's verdict."""
    cfg = cfg or DecisionConfig(fault_debounce_n=2, fault_debounce_m=3, clear_windows=10)
    dec = Decider(3.0, DEFAULT_CLASSES, cfg, 9.0, 5.0)
    calls, events = [], []
    for i, ev in enumerate(evidence):

        def classify(i=i, ev=ev):
            calls.append(i)
            return _probs_log(ev)

        s = None if scores is None else float(scores[i])
        for e in dec.step(10_000_000 + i * 20_000, s, classify, i, bool(calm_at(i))):
            events.append((i, e.event))
    return calls, events


def test_calm_windows_skip_the_classifier_only_while_nothing_is_pending():
    ev = np.full(40, -10.0)
    ev[10:20] = 12.0  # a loss seen from window 10; the gate wrongly says calm on window 10
    calls, events = _run(ev, lambda i: i < 10 or i == 10 or i >= 20)
    assert calls[0] == 10 or 10 not in calls  # window 10 was calm: not classified
    assert 10 not in calls and list(range(11, 40)) == calls  # from 11 on, every window
    assert events[0] == (12, "fault")  # the trigger waited for windows 11 and 12
    # the same without the gate: the trigger at window 11
    _, plain = _run(ev, lambda i: False)
    assert plain[0] == (11, "fault")


def test_after_an_alert_the_flight_is_classified_on_every_window_even_after_clear():
    ev = np.full(60, -10.0)
    ev[5:8] = 12.0
    calls, events = _run(ev, lambda i: i not in (5, 6, 7))
    assert [e for _, e in events] == ["fault", "clear"]
    clear_at = events[1][0]
    assert set(range(clear_at, 60)) <= set(calls)  # calm, but the gate is off for the flight
    assert not set(range(0, 5)) & set(calls)  # before the alert, calm windows were skipped


def test_a_calm_window_is_still_classified_when_the_autoencoder_fires():
    ev = np.full(20, -10.0)
    scores = np.full(20, 1.0)
    scores[8:] = 8.0  # the autoencoder fires from window 9 (2 of 3 above 3.0)
    calls, _ = _run(ev, lambda i: True, scores)
    assert calls[0] == 9


def _gated_copy(src: Path, dst: Path, gate: dict) -> Path:
    shutil.copytree(src, dst)
    m = json.loads((dst / "manifest.json").read_text())
    m["classifier"]["gate"] = gate
    (dst / "manifest.json").write_text(json.dumps(m))
    return dst


def test_the_bundle_loads_its_gate_and_refuses_a_wrong_one(tiny_bundle: Path, tmp_path: Path):
    from fdid.bundle import load_bundle
    from fdid.gate import GATE_FEATURES

    b = load_bundle(tiny_bundle)
    if b.fault_threshold is None:
        pytest.skip("the tiny bundle has no classifier trigger")
    c = len(b.channels)
    limits = [1.0] * (N_FEATURES * c)
    good = _gated_copy(
        tiny_bundle, tmp_path / "good", {"features": GATE_FEATURES, "limits": limits}
    )
    gb = load_bundle(good)
    x = np.zeros((2, gb.window, c), np.float32)
    x[1, -1, 0] = 5.0
    assert gb.calm(x).tolist() == [True, False]
    assert not b.calm(x).any()  # no gate: never calm
    short = {"features": GATE_FEATURES, "limits": limits[:-1]}
    with pytest.raises(BundleError, match="limits"):
        load_bundle(_gated_copy(tiny_bundle, tmp_path / "short", short))
    other = {"features": "something else", "limits": limits}
    with pytest.raises(BundleError, match="features"):
        load_bundle(_gated_copy(tiny_bundle, tmp_path / "other", other))


def test_fdid_gate_refuses_a_campaign_the_bundle_was_not_trained_on(
    tiny_bundle: Path, tmp_path: Path, capsys
):
    from fdid.cli import main

    pytest.importorskip("jsbsim")
    from firmware_sim.campaign import CampaignSpec, run_campaign

    camp = tmp_path / "other"
    run_campaign(CampaignSpec(flights=1, seed=77, duration_s=8.0), camp, workers=1, progress=False)
    models = tmp_path / "models"
    shutil.copytree(tiny_bundle, models)
    before = (models / "manifest.json").read_text()
    assert main(["gate", "--models", str(models), "--data", str(camp)]) == 2
    assert "not one of the bundle's training campaigns" in capsys.readouterr().err
    assert (models / "manifest.json").read_text() == before


def test_fdid_gate_on_the_training_campaign_writes_a_gate_the_bundle_loads(
    tiny_bundle: Path, tiny_campaign: Path, tmp_path: Path
):
    from fdid.bundle import load_bundle
    from fdid.cli import main

    models = tmp_path / "models"
    shutil.copytree(tiny_bundle, models)
    assert main(["gate", "--models", str(models), "--data", str(tiny_campaign)]) == 0
    gate = json.loads((models / "manifest.json").read_text())["classifier"]["gate"]
    assert gate["choice"]["margin"] == 0.7 and gate["choice"]["guarded_windows"] > 0
    b = load_bundle(models)
    assert b.gate_limits is not None and len(b.gate_limits) == N_FEATURES * len(b.channels)


def test_the_shipped_gate_skips_calm_windows_and_changes_no_event_of_the_golden_flight():
    from fdid.bundle import load_bundle
    from fdid.imu import ImuSample
    from fdid.pipeline import Pipeline
    from fdid.tlog import read_imu

    repo = Path(__file__).resolve().parents[1]
    if not (repo / "models" / "manifest.json").is_file():
        pytest.skip("no model bundle in models/ (make models)")
    gated = load_bundle(repo / "models")
    if gated.gate_limits is None:
        pytest.skip("the shipped bundle has no classifier gate")
    series = read_imu(repo / "tests" / "data" / "golden" / "prop_loss_m13.tlog")
    plain = load_bundle(repo / "models")
    plain.gate_limits = None
    runs = []
    for b in (gated, plain):
        pipe = Pipeline(b)
        events = []
        for tk, vk in zip(series.time_usec.tolist(), series.values, strict=True):
            s = ImuSample(tk, tuple(vk[:3]), tuple(vk[3:6]), tuple(vk[6:]), series.source)
            events += pipe.push(s)
        runs.append((events, dict(pipe.stats)))
    (ev_g, st_g), (ev_p, st_p) = runs
    assert [(e.event, e.time_usec, e.kind, e.motors) for e in ev_g] == [
        (e.event, e.time_usec, e.kind, e.motors) for e in ev_p
    ]
    assert ev_g and ev_g[0].motors == (1, 3)
    assert st_g["calm"] > 0 and st_p["calm"] == 0
    assert st_g["scored"] < st_p["scored"]  # neither model runs on a calm window
    # a calm window is still classified where the autoencoder fires
    assert st_p["classified"] - st_g["calm"] <= st_g["classified"] < st_p["classified"]


def test_a_calm_window_on_the_autoencoders_turn_counts_as_below_its_threshold():
    cfg = DecisionConfig(debounce_n=2, debounce_m=3)
    ev = np.full(4, -10.0)
    scores = [8.0, None, None, 8.0]  # above the threshold of 3.0, two calm turns, above again

    def run(ae_due: bool) -> str:
        dec = Decider(3.0, DEFAULT_CLASSES, cfg, 9.0, 5.0)
        for i, s in enumerate(scores):
            calm = s is None
            dec.step(i * 20_000, s, lambda i=i: _probs_log(ev[i]), i, calm, ae_due and calm)
        return dec.state

    assert run(ae_due=True) == "normal"  # the calm turns pushed the first score out of 2 of 3
    assert run(ae_due=False) == "pending"  # skipped windows, not turns: the debounce stood


def test_model_gate_false_runs_the_models_on_every_window(tmp_path: Path):
    from fdid.daemon import config as config_mod
    from fdid.daemon.cli_run import load_pipeline

    repo = Path(__file__).resolve().parents[1]
    if not (repo / "models" / "manifest.json").is_file():
        pytest.skip("no model bundle in models/ (make models)")
    f = tmp_path / "fdid.yaml"
    f.write_text(f"models: {repo / 'models'}\nmodel_gate: false\n")
    off = load_pipeline(config_mod.load(f))
    paths = [off.imu, off.outputs] if hasattr(off, "outputs") else [off]  # models/outputs/ too
    assert all(p.bundle.gate_limits is None for p in paths)
    f.write_text(f"models: {repo / 'models'}\nmodel_gate: 1\n")
    with pytest.raises(Exception, match="model_gate"):
        config_mod.load(f)
