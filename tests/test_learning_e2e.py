"""Train → export → eval on a tiny campaign, and the promises between them: export parity, a
manifest that carries its recipe, the daemon's streaming pipeline agreeing with the batch
evaluation, and no test flight among the training flights."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import train_and_export

pytest.importorskip("torch")

from fdid.bundle import load_bundle
from fdid.cli import main
from fdid.errors import BundleError


def test_checkpoint_carries_recipe_and_split(tiny_checkpoint: Path) -> None:
    cfg = json.loads((tiny_checkpoint / "config.json").read_text())
    state = json.loads((tiny_checkpoint / "state.json").read_text())
    assert cfg["seed"] == 3 and cfg["autoenc"]["lstm_units"] == 8
    train, val = set(state["flights"]["train"]), set(state["flights"]["validation"])
    assert train and val and not train & val  # split by flight
    assert len(state["classes"]) == 20 and state["classes"][0] == "none"
    assert state["threshold"] > 0
    assert cfg["hard_negatives"]["count"] == 40
    assert [h["epoch"] for h in state["history"]["dclnn"]] == [1, 2, 1]  # + hard negatives


def test_bundle_manifest_and_parity(tiny_bundle: Path) -> None:
    m = json.loads((tiny_bundle / "manifest.json").read_text())
    for key in (
        "input",
        "normalisation",
        "detector",
        "decision",
        "classifier",
        "training",
        "files",
    ):
        assert key in m
    assert m["input"]["channels"] == ["accel", "gyro"] and m["input"]["window"] == 25
    assert max(m["parity_max_abs_diff"].values()) <= 1e-4
    assert len(m["detector"]["mahalanobis_inv_cov"]) == 12
    assert m["training"]["seed"] == 3 and "fdid train" in m["training"]["command"]
    b = load_bundle(tiny_bundle)
    # the three triggers' thresholds, the slow one debounced longer
    assert b.fault_threshold == m["classifier"]["fault_threshold"]
    assert b.slow_threshold == m["classifier"]["slow_threshold"] is not None
    assert m["decision"]["slow_debounce_m"] > m["decision"]["fault_debounce_m"]
    x = np.random.default_rng(0).normal(size=(7, 25, 6)).astype(np.float32)
    assert b.scores(x).shape == (7,)
    p = b.probabilities(x)
    assert p.shape == (7, 20) and np.allclose(p.sum(axis=1), 1.0, atol=1e-5)
    # the partial-loss namer: its own file, sha256 and parity; four motors
    assert m["namer"]["file"] == "namer.onnx" and "namer.onnx" in m["files"]
    assert m["namer"]["motors"] == [1, 2, 3, 4] and "namer" in m["parity_max_abs_diff"]
    q = np.exp(b.namer_log_probabilities(x))
    assert q.shape == (7, 4) and np.allclose(q.sum(axis=1), 1.0, atol=1e-5)
    assert load_bundle(tiny_bundle, batch=1).namer_log_probabilities(x).shape == (7, 4)


def test_corrupt_bundle_is_refused(tiny_bundle: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad"
    shutil.copytree(tiny_bundle, bad)
    with (bad / "detector.onnx").open("r+b") as f:
        f.seek(100)
        f.write(b"\x00\x01\x02")
    with pytest.raises(BundleError, match="sha256"):
        load_bundle(bad)
    m = json.loads((tiny_bundle / "manifest.json").read_text())
    m["input"]["window"] = 30
    shutil.copy(tiny_bundle / "detector.onnx", bad / "detector.onnx")
    (bad / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(BundleError, match="windows"):
        load_bundle(bad)
    m["input"]["window"] = json.loads((tiny_bundle / "manifest.json").read_text())["input"][
        "window"
    ]
    m["decision"]["detector_every"] = 0
    (bad / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(BundleError, match="detector_every"):
        load_bundle(bad)
    with pytest.raises(BundleError, match="no model bundle"):
        load_bundle(tmp_path / "nowhere")
    m["decision"]["detector_every"] = 2
    m["namer"]["motors"] = [1, 2, 3, 5]  # a motor without its partial-loss class
    (bad / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(BundleError, match="namer"):
        load_bundle(bad)
    m["namer"]["motors"] = [1, 2, 3, 4]
    del m["files"]["namer.onnx"]  # a namer whose file is not checked
    (bad / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(BundleError, match="sha256"):
        load_bundle(bad)
    # the daemon's sessions take one window at a time (a fixed batch of 1), eval's any batch
    b1, bn = load_bundle(tiny_bundle, batch=1), load_bundle(tiny_bundle)
    x = np.zeros((3, b1.window, len(b1.channels)), np.float32)
    np.testing.assert_allclose(b1.scores(x[:1]), bn.scores(x[:1]), rtol=1e-6)
    assert bn.scores(x).shape == (3,)
    with pytest.raises(Exception, match=r"(?i)dimension|shape"):
        b1.scores(x)


def test_streaming_pipeline_matches_batch_evaluation(tiny_bundle: Path, tiny_campaign: Path):
    """The daemon's sample-by-sample path and eval's batched path give the same scores."""
    from fdid.dataset import load_campaign
    from fdid.evaluation.flights import evaluate_flight
    from fdid.imu import ImuSample
    from fdid.pipeline import Pipeline
    from fdid.tlog import read_imu
    from fdid.windows import grid_index_of

    b = load_bundle(tiny_bundle)
    flight = next(f for f in load_campaign(tiny_campaign, b.rate_hz) if f.onset_usec)
    batch = evaluate_flight(b, flight)
    series = read_imu(tiny_campaign / f"{flight.name}.tlog")
    pipe = Pipeline(b)
    streamed: dict[int, float] = {}
    orig = pipe.decider.step

    def spy(t_usec, score, classify, *rest):
        streamed[t_usec] = score
        return orig(t_usec, score, classify, *rest)

    pipe.decider.step = spy
    for t, v in zip(series.time_usec, series.values, strict=True):
        pipe.push(ImuSample(int(t), tuple(v[:3]), tuple(v[3:6]), tuple(v[6:]), series.source))
    windows = [t for t in batch.end_usec.tolist() if t in streamed]
    assert len(windows) >= 0.95 * len(batch.end_usec)
    # the tiny recipe's autoencoder scores every other window: the decider gets None between
    every = b.decision.detector_every
    assert every == 2
    scored = [t for t in sorted(streamed) if streamed[t] is not None]
    assert 0.45 < len(scored) / len(streamed) < 0.55
    # windows off the autoencoder's turn (anchored to vehicle time) get no score
    off_turn = [t for t in streamed if (grid_index_of(t, b.rate_hz) // b.stride) % every]
    assert len(off_turn) > 0.4 * len(streamed) and all(streamed[t] is None for t in off_turn)
    assert pipe.stats["scored"] == len(scored) and pipe.stats["windows"] == len(streamed)
    common = [t for t in windows if streamed[t] is not None]
    got = np.array([streamed[t] for t in common])
    want = batch.scores[np.isin(batch.end_usec, common)]
    np.testing.assert_allclose(got, want, rtol=1e-3, atol=1e-3)


def test_eval_writes_report_and_refuses_training_data(
    tiny_bundle: Path, tiny_campaign: Path, tmp_path: Path
) -> None:
    # the tiny campaign was the training set: evaluating on it must be refused
    assert (
        main(
            [
                "eval",
                "--data",
                str(tiny_campaign),
                "--models",
                str(tiny_bundle),
                "--report",
                str(tmp_path / "r0"),
            ]
        )
        == 2
    )
    from firmware_sim.campaign import CampaignSpec, run_campaign

    test_dir = tmp_path / "test_campaign"
    run_campaign(
        CampaignSpec(flights=17, seed=999, duration_s=9.0), test_dir, workers=2, progress=False
    )
    rep = tmp_path / "report"
    rc = main(
        [
            "eval",
            "--data",
            str(test_dir),
            "--models",
            str(tiny_bundle),
            "--report",
            str(rep),
            "--baselines",
            "svm",
            "--train-data",
            str(tiny_campaign),
            "--workers",
            "2",
        ]
    )
    assert rc == 0
    doc = json.loads((rep / "report.json").read_text())
    s = doc["summary"]
    assert s["flights"] == 17 and s["detection"]["prop_loss_flights"] == 15
    assert 0.0 <= s["detection"]["window_roc_auc"] <= 1.0
    assert "svm" in doc["baselines"] and "fdid" in doc["baselines"]
    for fig in ("roc.png", "confusion.png", "delays.png", "scores.png"):
        assert (rep / fig).stat().st_size > 1000
    md = (rep / "report.md").read_text()
    assert "# fdid evaluation report" in md
    # each flight's row says its fault, delay and what was named; the report lists the misses
    rows = s["labels"]["per_flight"]
    loss = [r for r in rows if r["label"] == "prop_loss"]
    assert len(loss) == 15 and all(r["fault"] and r["mission"] for r in loss)
    right = sum(r["named_at_300ms"] == r["fault"] for r in loss)
    assert right == round(s["identification"]["accuracy_at_300ms"] * 15)
    assert "## Flights to look at" in md
    for r in loss:
        if r["named_at_300ms"] != r["fault"]:
            assert f"{r['flight']}` ({r['mission']}) {r['fault']}, said" in md
    # by default as the daemon alerts (armed and airborne only); --ungated counts every hour
    assert doc["meta"]["airborne_gate"] is True
    args = ["eval", "--data", str(test_dir), "--models", str(tiny_bundle), "--workers", "2"]
    assert main([*args, "--report", str(tmp_path / "r2"), "--ungated"]) == 0
    raw = json.loads((tmp_path / "r2" / "report.json").read_text())
    assert raw["meta"]["airborne_gate"] is False
    assert raw["summary"]["normal_flight_hours"] > s["normal_flight_hours"]


def test_training_is_deterministic_for_a_seed_and_threshold_flights_move_only_thresholds(
    tiny_campaign: Path, tiny_checkpoint: Path, tmp_path: Path
) -> None:
    from firmware_sim.campaign import CampaignSpec, run_campaign

    extra = tmp_path / "normal"  # normal flights for the thresholds alone
    run_campaign(
        CampaignSpec(flights=2, seed=4343, duration_s=10.0, kinds=("none",)),
        extra,
        workers=2,
        progress=False,
    )
    recipe = tiny_checkpoint.parent / "recipe.yaml"  # the one the fixture trained with
    again = tmp_path / "again"
    args = ["train", "--data", str(tiny_campaign), "--out", str(again), "--config", str(recipe)]
    assert main([*args, "--workers", "1", "--threshold-data", str(extra)]) == 0
    a = json.loads((tiny_checkpoint / "state.json").read_text())
    b = json.loads((again / "state.json").read_text())
    # the same networks, seed for seed ...
    assert a["mahalanobis_mean"] == b["mahalanobis_mean"]
    assert [r["val_loss"] for r in a["history"]["dclnn"]] == [
        r["val_loss"] for r in b["history"]["dclnn"]
    ]
    # ... and thresholds chosen over the validation flights and the extra ones: their hours
    # added, each threshold the highest peak (no alarm allowed in so few hours) of more flights
    assert len(b["flights"]["threshold"]) == 2 and a["flights"]["threshold"] == []
    ha, hb = a["threshold_choice"]["normal_hours"], b["threshold_choice"]["normal_hours"]
    assert hb > ha + 15 / 3600
    for key in ("threshold", "fault_threshold", "slow_threshold"):
        assert a[f"{key}_choice"]["alarms_at_threshold"] == 0
        assert b[key] >= a[key]
    assert "seed=4343" in b["meta"]["data"]
    untimed = lambda h: [{k: v for k, v in r.items() if k != "seconds"} for r in h]  # noqa: E731
    assert untimed(a["namer"]["history"]) == untimed(b["namer"]["history"])


def test_namer_data_trains_only_the_namer(
    tiny_campaign: Path, tiny_checkpoint: Path, tmp_path: Path
) -> None:
    from firmware_sim.campaign import CampaignSpec, run_campaign

    extra = tmp_path / "partial"  # partial losses for the namer alone
    run_campaign(
        CampaignSpec(flights=4, seed=4344, duration_s=8.0, kinds=("partial",)),
        extra,
        workers=2,
        progress=False,
    )
    recipe = tiny_checkpoint.parent / "recipe.yaml"
    out = tmp_path / "namer"
    args = ["train", "--data", str(tiny_campaign), "--out", str(out), "--config", str(recipe)]
    assert main([*args, "--workers", "1", "--namer-data", str(extra)]) == 0
    a = json.loads((tiny_checkpoint / "state.json").read_text())
    b = json.loads((out / "state.json").read_text())
    # the detector, the classifier and the thresholds as without it, seed for seed
    assert a["mahalanobis_mean"] == b["mahalanobis_mean"]
    assert a["history"]["dclnn"] == [
        {**r, "seconds": a["history"]["dclnn"][i]["seconds"]}
        for i, r in enumerate(b["history"]["dclnn"])
    ]
    for key in ("threshold", "fault_threshold", "slow_threshold"):
        assert a[key] == b[key]
    # the namer trained on more windows, the new flights split between its train and validation
    assert b["namer"]["windows"][0] + b["namer"]["windows"][1] > sum(a["namer"]["windows"])
    new = {n for n in b["flights"]["namer_train"] + b["flights"]["namer_validation"]}
    assert len(new) == 4 and all(n.startswith("seed=4344/") for n in new)
    assert not set(b["flights"]["namer_train"]) & set(b["flights"]["namer_validation"])
    assert "seed=4344" in b["meta"]["data"]
    assert a["namer"]["history"] != b["namer"]["history"]


def test_a_second_hard_negative_round_trains_on_after_the_first(
    tiny_campaign: Path, tiny_checkpoint: Path, tmp_path: Path
) -> None:
    """``rounds: 2`` is the one-round training, seed for seed, then one more mining and fit."""
    recipe = (tiny_checkpoint.parent / "recipe.yaml").read_text()
    assert "hard_negatives: {count: 40, epochs: 1}" in recipe
    f = tmp_path / "rounds.yaml"
    f.write_text(recipe.replace("{count: 40, epochs: 1}", "{count: 40, epochs: 1, rounds: 2}"))
    out = tmp_path / "rounds"
    args = ["train", "--data", str(tiny_campaign), "--out", str(out), "--config", str(f)]
    assert main([*args, "--workers", "1"]) == 0
    a = json.loads((tiny_checkpoint / "state.json").read_text())["history"]["dclnn"]
    b = json.loads((out / "state.json").read_text())["history"]["dclnn"]
    assert len(b) == len(a) + 1  # one more epoch: the second round's
    assert [r["val_loss"] for r in b[: len(a)]] == [r["val_loss"] for r in a]
    assert b[-1]["val_loss"] != a[-1]["val_loss"]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("data: {windw: 25}", "unknown config key 'data.windw'"),
        ("data: {window: twenty}", "'data.window': expected int"),
        ("optim_autoenc: {epochs: 1.5}", "'optim_autoenc.epochs': expected an integer"),
        ("data: {channels: [accel, baro]}", "data.channels"),
        ("seed: [1]", "'seed': expected int"),
        ("hard_negatives: {rounds: 0}", "rounds ≥ 1"),
        ("data: {early_repeats: -1}", "early_repeats"),
    ],
)
def test_recipe_errors_name_the_key(tmp_path: Path, text: str, message: str) -> None:
    from fdid.errors import ConfigError
    from fdid.learn.config import load_config

    f = tmp_path / "r.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("(", r"\(")):
        load_config(f)


def test_recipe_reads_exponent_numbers(tmp_path: Path) -> None:
    """``lr: 1e-3`` is a float (PyYAML alone would read the string "1e-3")."""
    from fdid.learn.config import load_config

    f = tmp_path / "r.yaml"
    f.write_text("optim_dclnn: {lr: 1e-3, weight_decay: 1E-5}\nhard_negatives: {lr: 5e-4}\n")
    cfg = load_config(f)
    assert (cfg.optim_dclnn.lr, cfg.optim_dclnn.weight_decay, cfg.hard_negatives.lr) == (
        1e-3,
        1e-5,
        5e-4,
    )


def test_hard_negatives_are_the_most_fault_like_normal_windows(tiny_campaign: Path) -> None:
    """The mined windows are normal (before any onset) and have the highest fault evidence."""
    import dataclasses

    import torch

    from fdid.dataset import load_campaign
    from fdid.decision import fault_evidence_batch
    from fdid.learn.config import HardNegativeConfig, TrainConfig, consistent
    from fdid.learn.data import normal_windows
    from fdid.learn.infer import OrtScorer
    from fdid.learn.models import Dclnn
    from fdid.learn.train import _hard_negatives
    from fdid.windows import Normaliser

    torch.manual_seed(0)
    cfg = consistent(
        dataclasses.replace(TrainConfig(), hard_negatives=HardNegativeConfig(count=7, stride=3))
    )
    net = Dclnn(dataclasses.replace(cfg.dclnn, lstm_units=8, dense=16)).eval()
    flights = load_campaign(tiny_campaign, 100.0, "auto")
    allx, _ = normal_windows(flights, cfg.data, 3)
    norm = Normaliser.fit(allx)
    hx = _hard_negatives(net, norm, flights, cfg)
    assert hx.shape == (7, 25, 6)
    log_probs = OrtScorer(net, 1)
    e_all = np.sort(fault_evidence_batch(log_probs(norm.apply(allx)), 0))[::-1]
    e_hard = np.sort(fault_evidence_batch(log_probs(norm.apply(hx)), 0))[::-1]
    assert np.allclose(e_hard, e_all[:7], atol=1e-5)


def test_emphasise_early_repeats_only_early_fault_windows() -> None:
    from fdid.learn.data import ClassifierSet, emphasise_early

    delay = np.array([0.0, 0.02, 0.15, 0.16, 0.5, 0.0])
    cs = ClassifierSet(
        np.arange(6, dtype=float)[:, None, None], np.array([0, 3, 3, 4, 4, 0]), delay
    )
    out = emphasise_early(cs, 0.15, 2)
    assert out.x[:6].ravel().tolist() == list(range(6))  # the original set comes first, whole
    assert out.x[6:].ravel().tolist() == [1, 2, 1, 2]  # windows 1 and 2, twice more
    assert out.y[6:].tolist() == [3, 3, 3, 3] and out.delay_s[6:].tolist() == [0.02, 0.15] * 2
    assert emphasise_early(cs, 0.15, 0) is cs and emphasise_early(cs, 0.01, 2) is cs


def test_thresholds_only_keeps_the_networks_and_moves_only_the_thresholds(
    tiny_campaign: Path, tiny_checkpoint: Path, tmp_path: Path
) -> None:
    """A new trigger debounce needs no retraining: the same networks and namer, the
    thresholds chosen again for it; a recipe that changes the networks is refused."""
    import torch

    recipe = tiny_checkpoint.parent / "recipe.yaml"
    longer = tmp_path / "longer.yaml"  # the slow trigger debounced 3 of 3 instead of 6 of 8
    longer.write_text(
        recipe.read_text().replace(
            "decision: {detector_every: 2}",
            "decision: {detector_every: 2, slow_debounce_n: 3, slow_debounce_m: 3}",
        )
    )
    out = tmp_path / "rethreshold"
    base = ["train", "--data", str(tiny_campaign), "--workers", "1"]
    rc = main([*base, "--out", str(out), "--config", str(longer),
               "--thresholds-only", str(tiny_checkpoint)])  # fmt: skip
    assert rc == 0
    a = json.loads((tiny_checkpoint / "state.json").read_text())
    b = json.loads((out / "state.json").read_text())
    for key in ("normalisation", "mahalanobis_mean", "history", "flights", "threshold"):
        assert a[key] == b[key]
    for name in ("dclnn.pt", "autoenc.pt", "namer.pt"):
        wa = torch.load(tiny_checkpoint / name, weights_only=True)
        wb = torch.load(out / name, weights_only=True)
        assert all(torch.equal(wa[k], wb[k]) for k in wa)
    # 3 of 3 windows above it is a weaker demand than 6 of 8: its threshold is at least as high
    assert b["slow_threshold"] >= a["slow_threshold"]
    assert b["fault_threshold"] == a["fault_threshold"]
    assert json.loads((out / "config.json").read_text())["decision"]["slow_debounce_m"] == 3
    assert b["thresholds_only"]["from"] == str(tiny_checkpoint)
    assert b["meta"]["data"] == a["meta"]["data"]
    # the networks' settings may not change, nor the campaigns
    wider = tmp_path / "wider.yaml"
    wider.write_text(longer.read_text().replace("lstm_units: 16", "lstm_units: 24"))
    again = ["--out", str(tmp_path / "x"), "--thresholds-only", str(tiny_checkpoint)]
    assert main([*base, "--config", str(wider), *again]) == 2
    other = tmp_path / "other"
    from firmware_sim.campaign import CampaignSpec, run_campaign

    run_campaign(CampaignSpec(flights=2, seed=4344, duration_s=10.0, kinds=("none",)), other,
                 workers=1, progress=False)  # fmt: skip
    assert main([*base, "--config", str(longer), "--val-data", str(other), *again]) == 2


def test_thresholds_only_from_a_bundle_adds_the_thrust_trigger_with_the_same_networks(
    tiny_campaign: Path, tiny_outputs_bundle: Path, tmp_path: Path
) -> None:
    """A shipped bundle (no checkpoint at hand) gets new decision settings and thresholds: the
    same ONNX files byte for byte, the thrust trigger's threshold chosen on the same flights,
    the other triggers' thresholds as they were; other data settings or the same folder: exit 2."""
    recipe = tiny_outputs_bundle.parent / "recipe.yaml"
    thrust = tmp_path / "thrust.yaml"
    thrust.write_text(
        recipe.read_text().replace(
            "decision: {detector_every: 2}",
            "decision: {detector_every: 2, thrust_trigger: true, thrust_evidence: -20.0}",
        )
    )
    out = tmp_path / "bundle"
    base = ["train", "--data", str(tiny_campaign), "--workers", "1", "--config", str(thrust)]
    assert main([*base, "--out", str(out), "--thresholds-only", str(tiny_outputs_bundle)]) == 0
    a = json.loads((tiny_outputs_bundle / "manifest.json").read_text())
    b = json.loads((out / "manifest.json").read_text())
    assert a["files"] == b["files"]
    for name in a["files"]:
        assert (out / name).read_bytes() == (tiny_outputs_bundle / name).read_bytes()
    assert b["classifier"]["fault_threshold"] == pytest.approx(a["classifier"]["fault_threshold"])
    assert b["detector"]["threshold"] == pytest.approx(a["detector"]["threshold"])
    assert b["decision"]["thrust_trigger"] is True
    assert b["classifier"]["thrust_threshold_choice"]["alarms_at_threshold"] == 0
    assert b["training"]["thresholds_only"]["from"] == str(tiny_outputs_bundle)
    bundle = load_bundle(out)
    assert bundle.thrust_threshold == pytest.approx(b["classifier"]["thrust_threshold"])
    assert bundle.thrust_drop is not None
    # the data settings may not change, and the bundle is not written over itself
    wider = tmp_path / "wider.yaml"
    wider.write_text(thrust.read_text().replace("data: {", "data: {window: 30, "))
    again = ["--thresholds-only", str(tiny_outputs_bundle)]
    assert main([*base[:-2], "--config", str(wider), "--out", str(tmp_path / "x"), *again]) == 2
    assert main([*base, "--out", str(tiny_outputs_bundle), *again]) == 2
    # more normal flights may place the thresholds (never seen by the networks); other
    # validation flights may not
    from firmware_sim.campaign import CampaignSpec, run_campaign

    more = tmp_path / "more"
    run_campaign(CampaignSpec(flights=2, seed=4345, duration_s=10.0, kinds=("none",)), more,
                 workers=1, progress=False)  # fmt: skip
    wide = tmp_path / "wide"
    assert main([*base, "--threshold-data", str(more), "--out", str(wide), *again]) == 0
    w = json.loads((wide / "manifest.json").read_text())
    assert w["training"]["flights"]["threshold"] == 2
    assert len(w["training"]["data"]) == len(a["training"]["data"]) + 1
    assert main([*base, "--val-data", str(more), "--out", str(tmp_path / "y"), *again]) == 2


def test_thresholds_only_on_an_average_bounds_the_evidence_and_chooses_the_same_thresholds(
    tiny_campaign: Path, tiny_outputs_bundle: Path, tmp_path: Path, caplog
) -> None:
    """An average with its first member alone: the thresholds chosen again with the first
    member's bound standing in where the evidence is surely low are those of the whole average
    scored everywhere (the same bundle without its first member)."""
    pytest.importorskip("onnx")
    import logging

    from fdid.bundle import FIRST_MEMBER
    from fdid.learn.average import write_average

    member = tmp_path / "member"
    shutil.copytree(tiny_outputs_bundle, member)
    m = json.loads((member / "manifest.json").read_text())
    m["normalisation"]["std"] = [v * 1.5 for v in m["normalisation"]["std"]]
    (member / "manifest.json").write_text(json.dumps(m))
    avg, whole = tmp_path / "avg", tmp_path / "whole"
    write_average(tiny_outputs_bundle, [member], avg, "test")
    shutil.copytree(avg, whole)
    w = json.loads((whole / "manifest.json").read_text())
    del w["classifier"]["first_member"], w["files"][FIRST_MEMBER]
    (whole / "manifest.json").write_text(json.dumps(w))
    recipe = str(tiny_outputs_bundle.parent / "recipe.yaml")
    base = ["train", "--data", str(tiny_campaign), "--workers", "1", "--config", recipe]
    got = {}
    for name, src in (("bounded", avg), ("whole", whole)):
        with caplog.at_level(logging.INFO, logger="fdid.learn.rebundle"):
            out = tmp_path / f"{name}-r"
            assert main([*base, "--out", str(out), "--thresholds-only", str(src)]) == 0
        got[name] = json.loads((out / "manifest.json").read_text())["classifier"]
    assert "its first member alone on the rest" in caplog.text  # the bound decided
    for key in ("fault_threshold", "slow_threshold"):
        assert got["bounded"][key] == pytest.approx(got["whole"][key], abs=1e-5)
        assert got["bounded"][f"{key}_choice"]["evidence_bounded_below"] > 0
        assert "evidence_bounded_below" not in got["whole"][f"{key}_choice"]


def test_outputs_relative_trains_a_bundle_blind_to_the_vehicles_hover_level(
    tiny_campaign: Path, tiny_outputs_bundle: Path, tmp_path: Path
) -> None:
    """data.outputs_relative: the manifest names the outputs' window positions, and the loaded
    bundle's classifier gives the same answer whatever level the four commands hover at (another
    vehicle's hover throttle), where the plain outputs bundle's answer moves."""
    from fdid.dataset import load_campaign

    recipe = (tiny_outputs_bundle.parent / "recipe.yaml").read_text()
    rel_recipe = recipe.replace("data: {", "data: {outputs_relative: true, ")
    out = train_and_export(tiny_campaign, rel_recipe, tmp_path)
    m = json.loads((out / "manifest.json").read_text())
    assert m["normalisation"]["relative_channels"] == [6, 7, 8, 9]
    assert (
        "relative_channels"
        not in json.loads((tiny_outputs_bundle / "manifest.json").read_text())["normalisation"]
    )
    rel, plain = load_bundle(out), load_bundle(tiny_outputs_bundle)
    flight = next(f for f in load_campaign(tiny_campaign, rel.rate_hz) if f.onset_usec)
    x, _ = flight.windows(rel.window, rel.stride, rel.channels)
    higher = x.copy()
    higher[..., 6:] += 0.19  # ArduCopter SITL's quad hovers at 0.59, the F450 at 0.40
    for b, same in ((rel, True), (plain, False)):
        a, h = (b.log_probabilities(b.normaliser.apply(v[:64])) for v in (x, higher))
        assert np.allclose(a, h, atol=1e-5) == same
    # a recipe that asks for it without the outputs is refused, naming the key
    imu = tmp_path / "imu.yaml"
    imu.write_text(recipe.replace("channels: [accel, gyro, outputs], ", "outputs_relative: true, "))
    args = ["train", "--data", str(tiny_campaign), "--config", str(imu)]
    assert main([*args, "--out", str(tmp_path / "x")]) == 2


def test_thresholds_only_of_a_checkpoint_refuses_other_threshold_flights_before_decoding(
    tiny_campaign: Path, tiny_checkpoint: Path, tmp_path: Path, capsys, caplog
) -> None:
    """A checkpoint trained without --threshold-data: asking for its thresholds on some is
    refused at once (no campaign decoded), saying to export it and rethreshold the bundle."""
    import logging

    recipe = tiny_checkpoint.parent / "recipe.yaml"
    caplog.set_level(logging.INFO)
    rc = main(["train", "--config", str(recipe), "--data", str(tiny_campaign),
               "--threshold-data", str(tiny_campaign), "--thresholds-only", str(tiny_checkpoint),
               "--out", str(tmp_path / "out")])  # fmt: skip
    assert rc == 2
    err = capsys.readouterr().err
    assert "no --threshold-data" in err and "fdid export" in err
    assert "decoded" not in caplog.text and "decoding" not in caplog.text
    assert not (tmp_path / "out").exists()
