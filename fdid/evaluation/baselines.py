"""The comparison models on the same windows and splits: the paper's RBF SVMs (scikit-learn) and
MiniRocket (aeon). They are supervised, so they train on the training campaign's windows; they are
scored on windows drawn from the test flights, beside the bundle on exactly the same windows."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np
from sklearn.metrics import roc_auc_score

from fdid.bundle import Bundle
from fdid.classes import FaultClass
from fdid.dataset import FlightData
from fdid.evaluation.flights import IDENT_DELAYS_MS, ROC_FROM_S, ROC_TO_S, detection_score

log = logging.getLogger(__name__)
N_TRAIN_DET, N_TRAIN_ID, N_TEST_NEG, N_TEST_POS = 3000, 4000, 20000, 5000


@dataclass
class WindowSet:
    x: np.ndarray  # (N, W, C) normalised
    y: np.ndarray  # detection: 0/1; identification: class index
    delay_ms: np.ndarray | None = None


def _detection_windows(
    flights: list[FlightData], bundle: Bundle, n_neg: int, n_pos: int, rng: np.random.Generator
) -> WindowSet:
    neg, pos = [], []
    for f in flights:
        cls = f.fault_class
        if cls.kind == "partial" and f.thrust_factor > 0.5:
            continue
        x, t = f.windows(bundle.window, bundle.stride, bundle.channels)
        on, end = f.onset_usec, f.normal_end_usec
        neg.append(x if end is None else x[t < end])
        if on is not None:
            hi = on + ROC_TO_S * 1e6
            if f.impact_usec is not None:
                hi = min(hi, f.impact_usec)
            pos.append(x[(t >= on + ROC_FROM_S * 1e6) & (t <= hi)])
    neg_a, pos_a = np.concatenate(neg), np.concatenate(pos)
    neg_a = neg_a[rng.choice(len(neg_a), min(n_neg, len(neg_a)), replace=False)]
    pos_a = pos_a[rng.choice(len(pos_a), min(n_pos, len(pos_a)), replace=False)]
    x = bundle.normaliser.apply(np.concatenate([neg_a, pos_a]))
    return WindowSet(x, np.r_[np.zeros(len(neg_a)), np.ones(len(pos_a))].astype(int))


def _ident_windows(
    flights: list[FlightData],
    bundle: Bundle,
    delays_ms,
    per_flight: int | None,
    rng: np.random.Generator,
) -> WindowSet:
    index = {c: i for i, c in enumerate(bundle.classes)}
    xs, ys, ds = [], [], []
    for f in flights:
        if f.fault_class.kind != "prop_loss":
            continue
        x, t = f.windows(bundle.window, 1, bundle.channels)
        if per_flight is None:
            for d in delays_ms:
                j = np.searchsorted(t, f.onset_usec + d * 1000, side="right") - 1
                if j >= 0:
                    xs.append(x[j])
                    ys.append(index[f.fault_class])
                    ds.append(d)
        else:
            keep = np.flatnonzero((t >= f.onset_usec + 20_000) & (t <= f.onset_usec + 600_000))
            for j in rng.choice(keep, min(per_flight, len(keep)), replace=False):
                xs.append(x[j])
                ys.append(index[f.fault_class])
                ds.append((t[j] - f.onset_usec) / 1e3)
    return WindowSet(bundle.normaliser.apply(np.asarray(xs)), np.asarray(ys), np.asarray(ds))


def _timed(predict, x: np.ndarray) -> float:
    """Seconds per window, one window at a time (what a daemon would do)."""
    n = min(100, len(x))
    t0 = time.perf_counter()
    for i in range(n):
        predict(x[i : i + 1])
    return (time.perf_counter() - t0) / n


def run_baselines(
    names: list[str], train: list[FlightData], test: list[FlightData], bundle: Bundle, seed: int = 0
) -> dict:
    """Window-level detection AUC, identification accuracy at fixed delays, and time per window
    for the bundle and each baseline, all on the same windows."""
    from threadpoolctl import threadpool_limits

    rng = np.random.default_rng(seed)
    det_tr = _detection_windows(train, bundle, N_TRAIN_DET, N_TRAIN_DET, rng) if names else None
    det_te = _detection_windows(test, bundle, N_TEST_NEG, N_TEST_POS, rng)
    per = max(4, N_TRAIN_ID // max(1, sum(f.fault_class.kind == "prop_loss" for f in train)))
    id_tr = _ident_windows(train, bundle, (), per, rng) if names else None
    id_te = _ident_windows(test, bundle, IDENT_DELAYS_MS, None, rng)
    results: dict = {
        "windows": {"detection_test": len(det_te.y), "identification_test": len(id_te.y)}
    }
    ours_p = bundle.probabilities(id_te.x)
    results["fdid"] = _row(
        roc_auc_score(
            det_te.y,
            detection_score(bundle, bundle.scores(det_te.x), bundle.log_probabilities(det_te.x)),
        ),
        ours_p.argmax(1),
        id_te,
        _timed(lambda w: (bundle.scores(w), bundle.probabilities(w)), det_te.x),
    )
    with threadpool_limits(1):
        for name in names:
            t0 = time.monotonic()
            log.info("baseline %s: training", name)
            det, ident = _make(name, seed)
            det.fit(_feat(name, det_tr.x), det_tr.y)
            ident.fit(_feat(name, id_tr.x), id_tr.y)
            det_score = _decision(det, _feat(name, det_te.x))
            pred = ident.predict(_feat(name, id_te.x))
            per_window = _timed(
                lambda w, d=det, i=ident, n=name: (
                    _decision(d, _feat(n, w)),
                    i.predict(_feat(n, w)),
                ),
                det_te.x,
            )
            results[name] = _row(roc_auc_score(det_te.y, det_score), pred, id_te, per_window)
            results[name]["train_seconds"] = round(time.monotonic() - t0, 1)
    results["classes"] = [c.name for c in bundle.classes]
    return results


def _row(auc: float, pred: np.ndarray, ws: WindowSet, sec_per_window: float) -> dict:
    row = {"window_roc_auc": float(auc), "ms_per_window": sec_per_window * 1e3}
    for d in IDENT_DELAYS_MS:
        sel = ws.delay_ms == d
        row[f"window_accuracy_at_{d}ms"] = (
            float(np.mean(pred[sel] == ws.y[sel])) if sel.any() else None
        )
    return row


def _make(name: str, seed: int):
    if name == "svm":
        from sklearn.svm import SVC

        return SVC(C=10, gamma=0.1), SVC(C=10, gamma=0.01)
    if name == "minirocket":
        from aeon.classification.convolution_based import MiniRocketClassifier

        return (
            MiniRocketClassifier(random_state=seed, n_jobs=1),
            MiniRocketClassifier(random_state=seed, n_jobs=1),
        )
    raise ValueError(f"unknown baseline {name!r}: choose from svm, minirocket")


def _feat(name: str, x: np.ndarray) -> np.ndarray:
    if name == "svm":
        return x.reshape(len(x), -1).astype(np.float64)
    return np.ascontiguousarray(x.transpose(0, 2, 1), dtype=np.float64)  # aeon: (N, C, T)


def _decision(model, x: np.ndarray) -> np.ndarray:
    if hasattr(model, "decision_function"):
        return model.decision_function(x)
    return model.predict_proba(x)[:, 1]


__all__ = ["FaultClass", "run_baselines"]
