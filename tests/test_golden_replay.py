"""The golden replay: a short flight recorded by our simulator (``tests/data/golden/*.tlog``,
committed) through ``fdid replay --json`` with the shipped bundle gives exactly the committed
alerts: the same events, kinds, motors and times; scores and confidences to a tolerance.

The expected alerts belong to one bundle: when ``models/`` is retrained its sha256 changes and
this test skips, saying so, until ``python -m fdid.bench.golden`` regenerates the expected file.
``FDID_GOLDEN_MODELS=DIR`` and ``FDID_GOLDEN_DIR=DIR`` point it at another bundle and folder
(e.g. one made with ``python -m fdid.bench.golden --models DIR --dir DIR``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from fdid.bench.golden import FORMAT, bundle_sha256, compare, replay_json
from fdid.bundle import sha256_file

REPO = Path(__file__).resolve().parent.parent
GOLDEN = Path(os.environ.get("FDID_GOLDEN_DIR", REPO / "tests" / "data" / "golden"))
MODELS = Path(os.environ.get("FDID_GOLDEN_MODELS", REPO / "models"))
EXPECTED = sorted(GOLDEN.glob("*.expected.json"))
NO_EXPECTED = (
    f"no expected alerts in {GOLDEN} yet (made with the shipped bundle by "
    "`python -m fdid.bench.golden`)"
)


def test_golden_tlogs_are_small_and_present():
    tlogs = sorted(GOLDEN.glob("*.tlog"))
    assert tlogs, f"no golden tlog in {GOLDEN}"
    for t in tlogs:
        assert t.stat().st_size < 400_000, f"{t} is too big for the repository"
        assert t.with_suffix(".json").is_file(), f"{t}: its label is missing"


@pytest.mark.parametrize(
    "expected", EXPECTED or [None], ids=[p.name.split(".")[0] for p in EXPECTED] or ["none"]
)
def test_golden_replay_gives_the_expected_alerts(expected: Path | None):
    if expected is None:
        pytest.skip(NO_EXPECTED)
    exp = json.loads(expected.read_text())
    assert exp["format"] == FORMAT
    tlog = expected.parent / exp["tlog"]
    assert sha256_file(tlog) == exp["tlog_sha256"], (
        f"{tlog} changed without its expected alerts: run python -m fdid.bench.golden"
    )
    if not (MODELS / "manifest.json").is_file():
        pytest.skip(f"no model bundle at {MODELS} (the golden alerts need the shipped bundle)")
    sha = bundle_sha256(MODELS)
    if sha != exp["bundle_sha256"]:
        pytest.skip(
            f"{MODELS} is not the bundle {expected.name} was made with (manifest sha256 "
            f"{sha[:12]}…, expected {exp['bundle_sha256'][:12]}…): after retraining, regenerate "
            "with `python -m fdid.bench.golden` and commit the new expected file"
        )
    got = replay_json(tlog, MODELS)
    problems = compare(got, exp["events"])
    assert not problems, "; ".join(problems) + f"\ngot: {json.dumps(got)}"
    # and what is certain whatever the bundle: nothing about the time before the onset
    onset = exp["truth"]["onset_time_usec"]
    assert all(e["time_usec"] >= onset for e in got if e["event"] in ("anomaly", "fault"))


@pytest.mark.skipif(not EXPECTED, reason=NO_EXPECTED)
def test_compare_catches_differences():
    exp = json.loads(EXPECTED[0].read_text())["events"]
    assert compare(exp, exp) == []
    if exp:
        moved = [dict(exp[0], time_usec=exp[0]["time_usec"] + 10_000), *exp[1:]]
        assert any("time_usec" in p for p in compare(moved, exp))
        if exp[0]["score"] is not None:
            nudged = [dict(exp[0], score=exp[0]["score"] * (1 + 1e-5)), *exp[1:]]
            assert compare(nudged, exp) == []  # within tolerance
    assert compare(exp + exp[:1], exp) if exp else compare([{}], exp)


@pytest.mark.parametrize(
    "expected", EXPECTED or [None], ids=[p.name.split(".")[0] for p in EXPECTED] or ["none"]
)
def test_eval_sees_the_golden_flights_as_replay_does(expected: Path | None, tmp_path: Path):
    """``fdid eval``'s batched path (window indices as the namer's handles) gives the events that
    ``fdid replay``'s streaming one (window arrays) committed: times, kinds and motors."""
    if expected is None:
        pytest.skip(NO_EXPECTED)
    exp = json.loads(expected.read_text())
    if not (MODELS / "manifest.json").is_file() or bundle_sha256(MODELS) != exp["bundle_sha256"]:
        pytest.skip(f"{MODELS} is not the bundle {expected.name} was made with")
    from fdid.bundles import load_models
    from fdid.dataset import load_campaign
    from fdid.evaluation.flights import evaluate_flight

    tlog = expected.parent / exp["tlog"]
    for f in (tlog, tlog.with_suffix(".json")):
        (tmp_path / f.name).write_bytes(f.read_bytes())  # its decode cache goes there
    models = load_models(MODELS)
    bundle = models.imu
    (flight,) = load_campaign(tmp_path, bundle.rate_hz, "auto", workers=1, progress=False)
    paths = {e["detail"].get("path") for e in exp["events"] if e["event"] != "stream"}
    if paths == {"outputs"}:  # the outputs path decided the replay: eval its bundle
        assert models.outputs is not None and flight.has_outputs
        bundle = models.outputs
    exp["events"] = [e for e in exp["events"] if e["event"] != "stream"]
    got = evaluate_flight(bundle, flight).events
    # the same events, kinds and motors; times within a stride (eval's windows start at the
    # recording's first sample, the daemon's at its first sample after it resampled, 0-1 grid
    # step apart)
    key = ("event", "kind", "motors")
    assert [(e.event, e.kind, list(e.motors)) for e in got] == [
        tuple(e[k] for k in key) for e in exp["events"]
    ]
    stride_usec = bundle.stride / bundle.rate_hz * 1e6
    for g, w in zip(got, exp["events"], strict=True):
        assert abs(g.time_usec - w["time_usec"]) <= stride_usec


def test_cut_tlog_keeps_the_records_between_two_imu_times(tmp_path: Path):
    """``--cut-sitl``'s cut: every IMU frame kept is within the span, and the records between
    them (heartbeats, outputs) come along, stamps and all."""
    import struct

    from fdid.bench.golden import _imu_time_ids, cut_tlog
    from fdid.tlog import scan_frames

    src = GOLDEN / "sitl_m2.tlog"
    if not src.is_file():
        pytest.skip(f"{src} is not there")
    onset = json.loads(src.with_suffix(".json").read_text())["fault"]["onset_time_usec"]
    dst = tmp_path / "cut.tlog"
    n = cut_tlog(src, dst, onset - 1_000_000, onset)
    frames = scan_frames(dst.read_bytes())
    assert len(frames) == n and 0 < dst.stat().st_size < src.stat().st_size
    data = dst.read_bytes()
    times = [
        struct.unpack_from("<Q", data, start + 10)[0]
        for mid, start, _ in frames
        if mid in _imu_time_ids()
    ]
    assert min(times) >= onset - 1_000_000 and max(times) < onset
    assert {mid for mid, _, _ in frames} - set(_imu_time_ids())  # not the IMU alone
    with pytest.raises(ValueError, match="no IMU frame"):
        cut_tlog(src, tmp_path / "none.tlog", 0, 1000)
