"""``fdid average``: the averaged classifier is the log of the members' mean probability, each
member fed the window as it was normalised in training; mismatched bundles are refused."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("onnx")

from fdid.bundle import MANIFEST, load_bundle
from fdid.errors import BundleError
from fdid.learn.average import write_average

BASE = Path(__file__).resolve().parents[1] / "models" / "outputs"


def _member(tmp: Path, **changes) -> Path:
    """A copy of the shipped outputs bundle with its manifest edited."""
    out = tmp / "member"
    shutil.copytree(BASE, out)
    m = json.loads((out / MANIFEST).read_text())
    for key, value in changes.items():
        m[key] = value
    (out / MANIFEST).write_text(json.dumps(m))
    return out


def test_average_is_the_log_mean_probability_with_each_members_normalisation(tmp_path: Path):
    if not (BASE / MANIFEST).is_file():
        pytest.skip("no shipped outputs bundle")
    base = load_bundle(BASE)
    norm = base.manifest["normalisation"]
    other = {"mean": [v + 0.3 for v in norm["mean"]], "std": [v * 1.7 for v in norm["std"]]}
    member = load_bundle(_member(tmp_path, normalisation=other))
    write_average(BASE, [member.path], tmp_path / "avg", "test")
    avg = load_bundle(tmp_path / "avg")
    rng = np.random.default_rng(3)
    raw = rng.normal(size=(16, base.window, len(base.channels))) * base.normaliser.std + (
        base.normaliser.mean
    )
    lp_a = base.log_probabilities(base.normaliser.apply(raw))
    lp_b = member.log_probabilities(member.normaliser.apply(raw))
    want = np.log((np.exp(lp_a.astype(np.float64)) + np.exp(lp_b)) / 2)
    got = avg.log_probabilities(avg.normaliser.apply(raw))
    assert np.allclose(got, want, atol=2e-4)
    assert not np.allclose(lp_a, lp_b, atol=1e-2)  # the members do differ here
    assert np.isfinite(got).all()
    assert len(avg.manifest["classifier"]["members"]) == 2
    # the rest is the base's: the detector's scores are the same
    x = base.normaliser.apply(raw)
    assert np.allclose(avg.scores(x), base.scores(x))


def test_average_refuses_other_inputs(tmp_path: Path):
    if not (BASE / MANIFEST).is_file():
        pytest.skip("no shipped outputs bundle")
    m = json.loads((BASE / MANIFEST).read_text())
    member = _member(tmp_path, input={**m["input"], "stride": m["input"]["stride"] + 1})
    with pytest.raises(BundleError, match="stride"):
        write_average(BASE, [member], tmp_path / "avg", "test")
    with pytest.raises(BundleError, match="folder of its own"):
        write_average(BASE, [member], member, "test")


def test_without_the_base_the_members_classifiers_replace_its_own(tmp_path: Path):
    """``--without-base``: one member alone is that member's classifier (under its own
    normalisation), the rest of the bundle the base's."""
    if not (BASE / MANIFEST).is_file():
        pytest.skip("no shipped outputs bundle")
    base = load_bundle(BASE)
    norm = base.manifest["normalisation"]
    other = {"mean": [v - 0.2 for v in norm["mean"]], "std": [v * 1.3 for v in norm["std"]]}
    training = json.loads((BASE / MANIFEST).read_text())["training"]
    learnt = {**training, "data": ["seed=1010"]}  # a campaign the base never saw
    member = load_bundle(_member(tmp_path, normalisation=other, training=learnt))
    m = write_average(BASE, [member.path], tmp_path / "only", "test", include_base=False)
    assert [e["bundle"] for e in m["classifier"]["members"]] == [str(member.path)]
    # the manifest names every campaign the bundle learnt from, the base's and the member's
    assert m["training"]["data"] == sorted({*training["data"], "seed=1010"})
    got = load_bundle(tmp_path / "only")
    raw = np.random.default_rng(5).normal(size=(8, base.window, len(base.channels)))
    raw = raw * base.normaliser.std + base.normaliser.mean
    want = member.log_probabilities(member.normaliser.apply(raw))
    assert np.allclose(got.log_probabilities(got.normaliser.apply(raw)), want, atol=2e-4)
    assert got.manifest["normalisation"] == base.manifest["normalisation"]
    with pytest.raises(BundleError, match="needs a member"):
        write_average(BASE, [], tmp_path / "none", "test", include_base=False)
