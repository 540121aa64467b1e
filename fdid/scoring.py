"""Anomaly scoring and thresholds (PyOD's contract: ``fit``, ``score``; higher is more anomalous;
``threshold_``), plus the N-of-M debounce and the choice of threshold for a target false-alarm
rate per flight-hour. Pure numpy/scipy: the daemon runs this."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy import linalg

if TYPE_CHECKING:
    from fdid.decision import DecisionConfig


class Mahalanobis:
    """Mahalanobis distance of error vectors from the Gaussian fitted to normal ones."""

    def __init__(self, ridge: float = 1e-6) -> None:
        self.ridge = ridge
        self.mean_: np.ndarray | None = None
        self.cov_: np.ndarray | None = None
        self.inv_cov_: np.ndarray | None = None
        self.threshold_: float | None = None

    def fit(self, errors: np.ndarray) -> Mahalanobis:
        """errors: (N, D) error vectors of normal windows, N > D."""
        e = _check_2d(errors)
        if e.shape[0] <= e.shape[1]:
            raise ValueError(f"need more windows than dimensions, got {e.shape}")
        self.mean_ = e.mean(axis=0)
        cov = np.cov(e, rowvar=False).reshape(e.shape[1], e.shape[1])
        cov += self.ridge * np.trace(cov) / len(cov) * np.eye(len(cov))
        self.cov_ = cov
        self.inv_cov_ = linalg.inv(cov)
        return self

    def score(self, errors: np.ndarray) -> np.ndarray:
        """(N, D) → (N,) distances."""
        if self.mean_ is None or self.inv_cov_ is None:
            raise RuntimeError("Mahalanobis.score before fit")
        return mahalanobis(_check_2d(errors), self.mean_, self.inv_cov_)

    @classmethod
    def from_params(cls, mean: np.ndarray, inv_cov: np.ndarray) -> Mahalanobis:
        m = cls()
        m.mean_ = np.asarray(mean, np.float64)
        m.inv_cov_ = np.asarray(inv_cov, np.float64)
        return m


def mahalanobis(errors: np.ndarray, mean: np.ndarray, inv_cov: np.ndarray) -> np.ndarray:
    """(N, D) error vectors → (N,) Mahalanobis distances."""
    d = errors - mean
    q = np.einsum("nd,de,ne->n", d, inv_cov, d)
    return np.sqrt(np.maximum(q, 0.0))


def _check_2d(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, np.float64)
    if x.ndim != 2 or not np.isfinite(x).all():
        raise ValueError("expected a finite (N, D) array")
    return x


def debounced(scores: np.ndarray, n: int, m: int) -> np.ndarray:
    """(T,) window scores → (T,) the n-th largest of the last m scores (fewer at the start:
    -inf until n scores exist). ``debounced(s) > thr`` ⇔ at least n of the last m exceed thr."""
    if not 1 <= n <= m:
        raise ValueError("debounce needs 1 ≤ n ≤ m")
    s = np.asarray(scores, np.float64)
    t = len(s)
    out = np.full(t, -np.inf)
    if t == 0:
        return out
    pad = np.concatenate([np.full(m - 1, -np.inf), s])
    win = np.lib.stride_tricks.sliding_window_view(pad, m)  # (T, m)
    out[:] = np.sort(win, axis=1)[:, m - n]
    return out


def alarm_onsets(debounced_scores: np.ndarray, threshold: float) -> np.ndarray:
    """Indices where the debounced score rises above the threshold (one per alarm event)."""
    above = debounced_scores > threshold
    prev = np.concatenate([[False], above[:-1]])
    return np.flatnonzero(above & ~prev)


@dataclass(frozen=True)
class ThresholdChoice:
    """The chosen threshold and how it was reached."""

    threshold: float
    empirical: float  # lowest threshold meeting the target on the validation flights themselves
    extrapolated: float  # from an exponential tail fitted to the alarm peaks
    normal_hours: float
    target_per_hour: float
    alarms_at_threshold: int


def select_threshold(
    debounced_per_flight: list[np.ndarray],
    normal_hours: float,
    target_per_hour: float,
    tail_peaks: int = 30,
    rule: str = "stricter",
) -> ThresholdChoice:
    """Threshold so that debounced alarms on held-out normal flights stay under the target rate.

    Validation rarely holds enough hours to observe a rate of 0.1 per hour, so two rules are
    combined and the stricter wins: (1) the empirical one: the lowest threshold at which the
    validation flights raise at most ``target × hours`` alarms; (2) a peaks-over-threshold
    extrapolation: the alarm peaks' exceedance rate is fitted with an exponential tail and
    solved for the target rate. ``rule="empirical"`` takes (1) alone: the tail fit is far too
    pessimistic for scores whose tail is lighter than exponential (a classifier's logit).
    """
    if normal_hours <= 0 or target_per_hour <= 0:
        raise ValueError("normal_hours and target_per_hour must be positive")
    peaks = np.sort(np.concatenate([_cluster_peaks(d) for d in debounced_per_flight] or [[]]))
    peaks = peaks[np.isfinite(peaks)][::-1]  # descending
    if len(peaks) == 0:
        raise ValueError("no scores to choose a threshold from")
    allowed = math.floor(target_per_hour * normal_hours)
    empirical = float(peaks[allowed]) if allowed < len(peaks) else float(peaks[-1])
    k = min(tail_peaks, len(peaks) - 1)
    if k >= 3:
        u = float(peaks[k])
        sigma = float(np.mean(peaks[:k] - u))
        rate_u = k / normal_hours
        extrapolated = u + max(sigma, 1e-9) * math.log(max(rate_u / target_per_hour, 1.0))
    else:
        extrapolated = empirical
    if rule not in ("stricter", "empirical"):
        raise ValueError(f"threshold rule {rule!r}: choose stricter or empirical")
    thr = max(empirical, extrapolated) if rule == "stricter" else empirical
    n_alarms = int(sum(len(alarm_onsets(d, thr)) for d in debounced_per_flight))
    return ThresholdChoice(thr, empirical, extrapolated, normal_hours, target_per_hour, n_alarms)


def _cluster_peaks(d: np.ndarray, base_quantile: float = 0.5) -> np.ndarray:
    """The maximum of each excursion of a debounced score series above its median."""
    d = np.asarray(d, np.float64)
    d = d[np.isfinite(d)]
    if len(d) == 0:
        return np.zeros(0)
    base = float(np.quantile(d, base_quantile))
    above = d > base
    if not above.any():
        return np.array([d.max()])
    edges = np.diff(np.concatenate([[0], above.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return np.array([d[s:e].max() for s, e in zip(starts, ends, strict=True)])


def choose_trigger_thresholds(
    detector_scores: list[np.ndarray],
    evidence: list[np.ndarray] | None,
    hours: float,
    decision: DecisionConfig,
    rule: str | None = None,
    floors: dict[str, float] | None = None,
    drops: list[np.ndarray] | None = None,
    trims: list[np.ndarray] | None = None,
    trim_hours: float | None = None,
    stricter: frozenset[str] = frozenset(),
) -> dict[str, object]:
    """Each trigger's threshold from normal flight, debounced as the Decider debounces, for an
    equal share of ``decision.target_false_alarms_per_hour``: ``detector_scores`` (one array per
    airborne run, the autoencoder's turns only), ``evidence`` (the classifier's fault evidence
    of every window, per run; None: no classifier trigger). ``rule`` overrides the decision's;
    ``floors`` (``threshold``, ``fault_threshold``, ``slow_threshold``, ``thrust_threshold``) are
    lowest values allowed; ``drops`` (the thrust drop of every window, per run, as ``evidence``;
    None: no thrust trigger) counts only where the evidence is above ``thrust_evidence``;
    ``trims`` (the command trim after every window, per run, :mod:`fdid.trim`; None: no trim
    trigger) over ``trim_hours`` of normal flight (default ``hours``: the trim needs no network,
    so its threshold may be placed on more flight than the others'); ``stricter``: the keys
    chosen with the "stricter" rule whatever ``rule`` says (``fdid calibrate --rule held-out``).
    Returns the manifest's entries: each threshold and, under ``<name>_choice``, how it was
    reached (:class:`ThresholdChoice` as a dict)."""
    d = decision
    rule = rule or d.threshold_rule
    classifier = d.classifier_trigger and evidence is not None
    slow = classifier and d.slow_debounce_n > 0
    thrust = classifier and d.thrust_trigger and drops is not None
    trim = d.trim_trigger and trims is not None
    budget = d.target_false_alarms_per_hour / (1 + classifier + slow + thrust + trim)
    floors = floors or {}

    def choose(key: str, series: list[np.ndarray], h: float = hours) -> None:
        c = select_threshold(series, h, budget, rule="stricter" if key in stricter else rule)
        floor = floors.get(key)
        if floor is not None and floor > c.threshold:
            n = int(sum(len(alarm_onsets(s, floor)) for s in series))
            c = ThresholdChoice(floor, c.empirical, c.extrapolated, hours, budget, n)
        out[key], out[f"{key}_choice"] = c.threshold, c.__dict__

    out: dict[str, object] = {}
    choose("threshold", [debounced(s, d.debounce_n, d.debounce_m) for s in detector_scores])
    for key in ("fault_threshold", "slow_threshold", "thrust_threshold", "trim_threshold"):
        out[key], out[f"{key}_choice"] = None, None
    if trim:
        assert trims is not None
        th = hours if trim_hours is None else trim_hours
        choose("trim_threshold", [np.asarray(r, np.float64) for r in trims], th)
    if classifier:
        assert evidence is not None
        choose(
            "fault_threshold",
            [debounced(e, d.fault_debounce_n, d.fault_debounce_m) for e in evidence],
        )
        if slow:
            choose(
                "slow_threshold",
                [debounced(e, d.slow_debounce_n, d.slow_debounce_m) for e in evidence],
            )
        if thrust:
            assert drops is not None
            choose(
                "thrust_threshold",
                [
                    debounced(thrust_scores(r, e, d.thrust_evidence), d.thrust_debounce_n,
                              d.thrust_debounce_m)
                    for r, e in zip(drops, evidence, strict=True)
                ],
            )  # fmt: skip
    return out


def thrust_scores(drops: np.ndarray, evidence: np.ndarray, evidence_above: float) -> np.ndarray:
    """(N,) thrust drops and (N,) fault evidence → (N,) the thrust trigger's score: the drop
    where the evidence is above ``evidence_above``, -inf elsewhere (the Decider's rule)."""
    return np.where(np.asarray(evidence) > evidence_above, np.asarray(drops, np.float64), -np.inf)
