"""The daemon's pipeline, sample by sample, builds exactly the windows that the batch path
(resample_array → channels → windows ending at grid indices that are multiples of the stride →
Normaliser.apply) builds from the same samples,
across a gap (the grid restarts) and duplicated or late samples."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fdid.bundle import load_bundle
from fdid.imu import ImuSample
from fdid.pipeline import Pipeline, PipelineConfig, pad_window
from fdid.resample import resample_array
from fdid.tlog import read_imu
from fdid.windows import anchored_window_ends, grid_index, windows_ending_at

REPO = Path(__file__).resolve().parents[1]
GOLDEN = REPO / "tests" / "data" / "golden" / "prop_loss_m13.tlog"


def test_streamed_windows_equal_the_batch_windows():
    if not (REPO / "models" / "manifest.json").is_file():
        pytest.skip("no model bundle in models/ (make models)")
    bundle = load_bundle(REPO / "models")
    bundle.gate_limits = None  # no classifier gate: the classifier sees every window
    seen: list[np.ndarray] = []  # the classifier's windows: all of them
    scored: list[np.ndarray] = []  # the autoencoder's: every detector_every-th of a segment
    scores, log_probs = bundle.scores, bundle.log_probabilities
    bundle.scores = lambda x: (scored.append(x.copy()), scores(x))[1]  # type: ignore[method-assign]
    bundle.log_probabilities = lambda x: (seen.append(x.copy()), log_probs(x))[1]  # type: ignore[method-assign]
    assert bundle.decision.classifier_trigger  # so the classifier sees every window
    series = read_imu(GOLDEN)
    keep = np.ones(len(series.time_usec), bool)
    keep[300:340] = False  # a 0.2 s gap: the grid restarts
    t, v = series.time_usec[keep], series.values[keep]
    late = [(int(t[k]), v[k]) for k in (100, 99, 500)]  # a duplicate, a late one, a duplicate
    pipe = Pipeline(bundle, PipelineConfig(partial_window_s=None))  # whole windows only
    for k, (tk, vk) in enumerate(zip(t.tolist(), v, strict=True)):
        pipe.push(ImuSample(tk, tuple(vk[:3]), tuple(vk[3:6]), tuple(vk[6:]), series.source))
        if k in (100, 500):
            for tl, vl in late[:2] if k == 100 else late[2:]:
                pipe.push(ImuSample(tl, tuple(vl[:3]), tuple(vl[3:6]), tuple(vl[6:]), "x"))
    gt, gv, seg = resample_array(t, v, bundle.rate_hz)
    want, want_scored = [], []
    for s in np.unique(seg):
        rows = gv[seg == s][:, bundle.channels]
        k = grid_index(gt[seg == s], bundle.rate_hz)
        ends = anchored_window_ends(k, bundle.window, bundle.stride)
        w = bundle.normaliser.apply(windows_ending_at(rows, ends, bundle.window))
        due = (k[ends] // bundle.stride) % bundle.decision.detector_every == 0
        want.extend(w)
        want_scored.extend(w[due])
    assert len(seen) == len(want) > 100
    assert len(scored) == len(want_scored)
    for got, w in zip(seen + scored, want + want_scored, strict=True):
        assert got.dtype == np.float32 and got.shape == (1, *w.shape)
        assert np.array_equal(got[0], w)


def test_pad_window_fills_the_part_before_the_fresh_rows():
    rows = np.arange(8, dtype=float).reshape(4, 2)  # rows 0..3, oldest first
    edge = pad_window(rows, 6, "edge")
    assert edge.shape == (6, 2)
    assert np.array_equal(edge[2:], rows) and np.array_equal(edge[:2], rows[[0, 0]])
    mirror = pad_window(rows, 6, "reflect")  # mirrored back in time about the first row
    assert np.array_equal(mirror[2:], rows) and np.array_equal(mirror[:2], rows[[2, 1]])
    long = pad_window(rows[:2], 6, "reflect")  # fewer rows than the gap: reflected again
    assert np.array_equal(long[4:], rows[:2]) and long.shape == (6, 2)
    assert np.array_equal(pad_window(rows, 3, "edge"), rows[1:])  # a whole window: the latest
    with pytest.raises(ValueError):
        pad_window(rows[:0], 6, "edge")
    with pytest.raises(ValueError):
        PipelineConfig(partial_pad="zeros")


@pytest.mark.parametrize("pad", ["edge", "reflect"])
def test_partial_windows_start_after_a_gap_once_enough_fresh_rows_are_in(pad: str):
    """With ``partial_window_s`` the windows of each segment (the start, after the gap) begin
    once that much of it is in, padded as ``pad_window`` pads; from a whole window on they are
    the batch windows, as without it."""
    if not (REPO / "models" / "manifest.json").is_file():
        pytest.skip("no model bundle in models/ (make models)")
    bundle = load_bundle(REPO / "models")
    bundle.gate_limits = None
    seen: list[np.ndarray] = []
    log_probs = bundle.log_probabilities
    bundle.log_probabilities = lambda x: (seen.append(x.copy()), log_probs(x))[1]  # type: ignore[method-assign]
    series = read_imu(GOLDEN)
    keep = np.ones(len(series.time_usec), bool)
    keep[300:340] = False  # a 0.2 s gap: the grid restarts
    t, v = series.time_usec[keep], series.values[keep]
    cfg = PipelineConfig(partial_window_s=0.1, partial_pad=pad)
    pipe = Pipeline(bundle, cfg)
    for tk, vk in zip(t.tolist(), v, strict=True):
        pipe.push(ImuSample(tk, tuple(vk[:3]), tuple(vk[3:6]), tuple(vk[6:]), series.source))
    gt, gv, seg = resample_array(t, v, bundle.rate_hz)
    min_rows = round(0.1 * bundle.rate_hz)
    assert 2 <= min_rows < bundle.window
    want, partial = [], 0
    for s in np.unique(seg):
        rows = gv[seg == s][:, bundle.channels]
        k = grid_index(gt[seg == s], bundle.rate_hz)
        for j in range(min_rows - 1, len(rows)):
            if k[j] % bundle.stride == 0:
                want.append(pad_window(rows[: j + 1], bundle.window, pad))
                partial += j + 1 < bundle.window
    assert pipe.stats["partial"] == partial >= 2 * ((bundle.window - min_rows) // bundle.stride)
    assert len(seen) == len(want)
    for got, w in zip(seen, want, strict=True):
        assert np.array_equal(got[0], bundle.normaliser.apply(w))
