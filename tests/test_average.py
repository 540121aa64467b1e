"""``fdid average``: the averaged classifier is the log of the members' mean probability, each
member fed the window as it was normalised in training; mismatched bundles are refused."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("onnx")

from fdid.bundle import FIRST_MEMBER, MANIFEST, REST_MEMBERS, first_alone_log_none, load_bundle
from fdid.decision import fault_evidence_batch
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


def test_first_alone_bound_holds_whatever_the_others_say():
    """Where the first member's P(no fault) is above the bound, no other members' probabilities
    lift the average's fault evidence to the threshold."""
    rng = np.random.default_rng(11)
    for k in (2, 3, 5):
        for t in (0.8, 1.62, 3.56, 10.0):
            bound = first_alone_log_none(k, t)
            if t <= np.log(k - 1):
                assert bound is None
                continue
            p0 = np.exp(bound) + (1 - np.exp(bound)) * rng.uniform(1e-6, 1, 2000)
            others = rng.uniform(0, 1, (2000, k - 1)) ** 8  # mostly sure of a fault
            p_none = (p0 + others.sum(axis=1)) / k
            assert (np.log1p(-p_none) - np.log(p_none) < t).all()
    assert first_alone_log_none(3, 0.5) is None  # log 2 or lower: no P is sure enough


def test_the_cascade_decides_as_the_average_and_runs_it_only_where_it_could_trigger(
    tmp_path: Path,
):
    """An average of two: the first member alone decides the windows it is sure are normal; on
    every window the fault evidence is on the same side of both trigger thresholds as the full
    average's, and equal to it wherever the full average ran."""
    if not (BASE / MANIFEST).is_file():
        pytest.skip("no shipped outputs bundle")
    base = load_bundle(BASE)
    norm = base.manifest["normalisation"]
    other = {"mean": [v + 0.3 for v in norm["mean"]], "std": [v * 1.7 for v in norm["std"]]}
    member = _member(tmp_path, normalisation=other)
    m = write_average(BASE, [member], tmp_path / "avg", "test")
    assert m["classifier"]["first_member"] == {
        "file": FIRST_MEMBER,
        "members": 2,
        "rest": {"file": REST_MEMBERS, "first_input": "m0_log_probabilities"},
    }
    m["classifier"]["fault_threshold"], m["classifier"]["slow_threshold"] = 2.0, 1.0
    (tmp_path / "avg" / MANIFEST).write_text(json.dumps(m))
    avg = load_bundle(tmp_path / "avg")
    assert avg.rest_members is not None
    assert avg.first_alone_log_none == pytest.approx(first_alone_log_none(2, 1.0))
    rng = np.random.default_rng(3)
    x = (rng.normal(size=(256, base.window, len(base.channels))) * 4).astype(np.float32)
    full = avg.log_probabilities(x)
    got = avg.decision_log_probabilities(x)
    first = avg.first_member.run(None, {"x": x})[0]
    alone = first[:, avg.none_index] > avg.first_alone_log_none
    assert 10 < alone.sum() < len(x) - 10  # both kinds of window are here
    assert np.array_equal(got[alone], first[alone])
    assert np.array_equal(got[~alone], full[~alone])
    e_full = fault_evidence_batch(full, avg.none_index)
    e_got = fault_evidence_batch(got, avg.none_index)
    for t in (2.0, 1.0):
        assert np.array_equal(e_full > t, e_got > t)
    # one window at a time, as the daemon runs it
    for i in np.flatnonzero(alone)[:3].tolist() + np.flatnonzero(~alone)[:3].tolist():
        assert np.allclose(avg.decision_log_probabilities(x[i : i + 1])[0], got[i], atol=1e-5)
    # an average written before the rest was (no classifier-rest.onnx): the whole one runs
    del m["classifier"]["first_member"]["rest"], m["files"][REST_MEMBERS]
    (tmp_path / "avg" / MANIFEST).write_text(json.dumps(m))
    older = load_bundle(tmp_path / "avg")
    assert older.rest_members is None
    assert np.array_equal(older.decision_log_probabilities(x), got)


def test_the_rest_of_the_average_fed_the_first_member_is_the_whole_average(tmp_path: Path):
    """``classifier-rest.onnx`` is the averaged graph cut below its first member: fed the
    first member's output it gives the whole graph's, bit for bit, so where the first member is
    unsure the daemon runs K networks, not K + 1."""
    if not (BASE / MANIFEST).is_file():
        pytest.skip("no shipped outputs bundle")
    norm = load_bundle(BASE).manifest["normalisation"]
    other = {"mean": [v - 0.2 for v in norm["mean"]], "std": [v * 0.8 for v in norm["std"]]}
    write_average(BASE, [_member(tmp_path, normalisation=other)], tmp_path / "avg", "test")
    avg = load_bundle(tmp_path / "avg")
    x = (np.random.default_rng(5).normal(size=(64, avg.window, 10)) * 3).astype(np.float32)
    first = avg.first_member.run(None, {"x": x})[0]
    rest = avg.rest_members.run(None, {"x": x, avg.rest_first_input: first})[0]
    assert np.array_equal(rest, avg.log_probabilities(x))
    # the rest is not the first member again: fed another first output, the average moves
    moved = avg.rest_members.run(None, {"x": x, avg.rest_first_input: first - 3.0})[0]
    assert not np.allclose(moved, rest)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda m: m["files"].pop(REST_MEMBERS), "rest of the average's file"),
        (lambda m: m["classifier"]["first_member"]["rest"].pop("first_input"), "invalid"),
        (
            lambda m: m["classifier"]["first_member"]["rest"].update(first_input="nope"),
            "does not take",
        ),
    ],
)
def test_a_broken_rest_of_the_average_is_refused(tmp_path: Path, edit, message: str):
    if not (BASE / MANIFEST).is_file():
        pytest.skip("no shipped outputs bundle")
    m = write_average(BASE, [_member(tmp_path)], tmp_path / "avg", "test")
    edit(m)
    (tmp_path / "avg" / MANIFEST).write_text(json.dumps(m))
    with pytest.raises(BundleError, match=message):
        load_bundle(tmp_path / "avg")


def test_an_average_of_one_has_no_first_member(tmp_path: Path):
    if not (BASE / MANIFEST).is_file():
        pytest.skip("no shipped outputs bundle")
    m = write_average(BASE, [_member(tmp_path)], tmp_path / "one", "test", include_base=False)
    assert "first_member" not in m["classifier"]
    assert not (tmp_path / "one" / FIRST_MEMBER).exists()
    assert not (tmp_path / "one" / REST_MEMBERS).exists()
    assert load_bundle(tmp_path / "one").first_member is None


def test_a_first_member_without_its_checksum_is_refused(tmp_path: Path):
    if not (BASE / MANIFEST).is_file():
        pytest.skip("no shipped outputs bundle")
    m = write_average(BASE, [_member(tmp_path)], tmp_path / "avg", "test")
    del m["files"][FIRST_MEMBER]
    (tmp_path / "avg" / MANIFEST).write_text(json.dumps(m))
    with pytest.raises(BundleError, match="first member's file"):
        load_bundle(tmp_path / "avg")


def test_bounded_evidence_is_exact_above_its_floor_and_an_upper_bound_below(tmp_path: Path):
    """``fdid train --thresholds-only`` on an average scores its first member alone where the
    average's evidence is surely under the floor: there the value is an upper bound still under
    it, elsewhere the average's own."""
    pytest.importorskip("torch")
    from fdid.learn.infer import BoundedEvidence, OrtScorer

    if not (BASE / MANIFEST).is_file():
        pytest.skip("no shipped outputs bundle")
    norm = json.loads((BASE / MANIFEST).read_text())["normalisation"]
    other = {"mean": [v + 0.3 for v in norm["mean"]], "std": [v * 1.7 for v in norm["std"]]}
    write_average(BASE, [_member(tmp_path, normalisation=other)], tmp_path / "avg", "test")
    avg = load_bundle(tmp_path / "avg")
    n = len(avg.classes)
    first = OrtScorer.from_file(tmp_path / "avg" / FIRST_MEMBER, n, 1)
    whole = OrtScorer.from_file(tmp_path / "avg" / "classifier.onnx", n, 1)
    floor = 1.0
    bounded = BoundedEvidence(first, whole, 2, floor, avg.none_index)
    x = (np.random.default_rng(4).normal(size=(300, avg.window, len(avg.channels))) * 4).astype(
        np.float32
    )
    exact = fault_evidence_batch(whole(x), avg.none_index)
    got = bounded(x)
    ran = np.isclose(got, exact, atol=1e-5)
    assert 10 < bounded.exact < len(x) - 10  # both kinds of window are here
    assert (got >= exact - 1e-5).all()  # an upper bound everywhere
    assert (got[~ran] < floor).all()  # ... and under the floor where it is not the average's
    assert np.array_equal(exact > floor, got > floor)
    assert got.max() == pytest.approx(exact.max(), abs=1e-5)
    with pytest.raises(ValueError, match="no bound"):
        BoundedEvidence(first, whole, 3, 0.5, avg.none_index)


def test_the_cascade_count_finds_no_trigger_that_differs(tmp_path: Path, tiny_campaign: Path):
    """``python -m fdid.bench.cascade`` on recorded flights: the daemon's way and the whole
    average decide every trigger alike; a bundle that is not such an average is refused."""
    if not (BASE / MANIFEST).is_file():
        pytest.skip("no shipped outputs bundle")
    from fdid.bench.cascade import count, main

    m = write_average(BASE, [_member(tmp_path)], tmp_path / "avg", "test")
    m["classifier"]["fault_threshold"], m["classifier"]["slow_threshold"] = 2.0, 1.0
    (tmp_path / "avg" / MANIFEST).write_text(json.dumps(m))
    c = count(tmp_path / "avg", tiny_campaign, 4)
    assert c["flights"] == 4 and c["windows"] > 100
    assert c["mismatches"] == 0 and c["max_abs_diff"] == 0.0
    assert 0 <= c["whole"] < c["windows"]
    assert (
        main(["--models", str(tmp_path / "avg"), "--data", str(tiny_campaign), "--flights", "2"])
        == 0
    )
    with pytest.raises(SystemExit, match="not an average"):
        count(BASE.parent, tiny_campaign, 1)
