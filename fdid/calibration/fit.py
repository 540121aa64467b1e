"""What ``fdid calibrate`` fits on a vehicle's normal flights, and the leave-one-flight-out
estimate of its false-alarm rate.

Fitted per vehicle (the networks are the base bundle's): the per-channel normalisation (so the
vehicle's normal flight reaches the networks as the base's training flight did), the detector's
Mahalanobis model of the autoencoder's errors, each trigger's threshold (chosen as training
chooses them, never below the base bundle's; with ``below_base``, the classifier's never below
``MIN_EVIDENCE`` and the command trim's never below the base's)
and the model gate's scales (the base's level times each gate feature's percentile over the
vehicle's normal windows).

Shapes: a flight's windows are (N, window, C); a *run* indexes those of one airborne span.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from fdid.bundle import Bundle
from fdid.dataset import FlightData
from fdid.evaluation.flights import (
    FlightOutcome,
    classifier_evidence,
    evaluate_flight,
    network_outputs,
)
from fdid.gate import DEFAULT_QUANTILE, calm, gate_features
from fdid.scoring import Mahalanobis, choose_trigger_thresholds, debounced, thrust_scores
from fdid.windows import Normaliser

log = logging.getLogger(__name__)
BATCH = 256  # windows per network call: ONNX Runtime's arena grows with it
GATE_EVERY = 4  # every 4th normal window is enough for the gate's percentiles
FAULT_LIKE_S = 1.0  # a held-out flight above a threshold this long looks like a fault
# --below-base: the classifier's triggers still need it 90 % sure of a fault in a window
# (fault evidence log(0.9 / 0.1)), whatever calm flight the vehicle's own windows show
MIN_EVIDENCE = math.log(0.9 / 0.1)


@dataclass
class FlightRuns:
    """One flight's windows, which of them are normal airborne flight, and once scored under a
    normalisation the networks' outputs on every one of them."""

    flight: FlightData
    x: np.ndarray  # (N, window, C) raw windows of the whole flight
    runs: list[np.ndarray]  # index arrays into x: the normal airborne windows of each span
    hours: float
    errors: np.ndarray | None = None  # (N, D) the detector's error vectors
    logp: np.ndarray | None = None  # (N, K) the classifier's log-probabilities
    gate: np.ndarray | None = None  # (K, F) gate features of every GATE_EVERY-th normal window
    drops: np.ndarray | None = None  # (N,) thrust drops (fdid.thrust), for a thrust trigger
    trims: list[np.ndarray] | None = None  # the trim of each run's windows (fdid.trim)

    @property
    def name(self) -> str:
        return self.flight.name

    @property
    def windows(self) -> int:
        return sum(len(r) for r in self.runs)


@dataclass
class Fit:
    """What calibration puts into the bundle."""

    normaliser: Normaliser
    scorer: Mahalanobis
    thresholds: dict[str, object]  # choose_trigger_thresholds' entries
    gate_limits: np.ndarray | None
    gate_calm_share: float | None  # of the normal windows fitted on
    hours: float
    windows: int


def flight_runs(bundle: Bundle, flight: FlightData) -> FlightRuns:
    x, t = flight.windows(bundle.window, bundle.stride, bundle.channels)
    runs, seconds = flight.normal_run_index(t, bundle.window)
    drops = bundle.drops(x) if bundle.thrust_threshold is not None else None
    trims = [bundle.trims(x[r]) for r in runs] if bundle.trim_threshold is not None else None
    return FlightRuns(flight, x, runs, seconds / 3600.0, drops=drops, trims=trims)


def fit_normaliser(flights: list[FlightRuns], relative: tuple[int, ...] = ()) -> Normaliser:
    """Per-channel mean and spread of every sample of every normal window (with the base's
    ``relative`` outputs: the networks' inputs stay what they were trained on)."""
    return Normaliser.fit(np.concatenate([f.x[r] for f in flights for r in f.runs]), relative)


def score_runs(bundle: Bundle, norm: Normaliser, flights: list[FlightRuns]) -> list[FlightRuns]:
    """The flights scored under ``norm``: both networks on every window (once: the
    leave-one-out runs reuse them) and the gate's features of the normal ones."""
    out = []
    for f in flights:
        xn = norm.apply(f.x)
        errors, logp = network_outputs(bundle, xn, BATCH)
        normal = np.concatenate(f.runs) if f.runs else np.zeros(0, np.int64)
        gate = gate_features(xn[normal[::GATE_EVERY]]) if len(normal) else None
        out.append(dataclasses.replace(f, errors=errors, logp=logp, gate=gate))
    return out


def fit_parts(
    bundle: Bundle,
    norm: Normaliser,
    flights: list[FlightRuns],
    target_per_hour: float,
    rule: str,
    below_base: bool = False,
    stricter: frozenset[str] = frozenset(),
) -> Fit:
    """Mahalanobis, thresholds and gate from scored flights (:func:`score_runs`): the
    detector's turns are every ``detector_every``-th window of a run from its first, as
    training chooses thresholds; the classifier's evidence is every window's. The thresholds
    are never below the base bundle's unless ``below_base``; those named in ``stricter``
    (manifest keys) take the "stricter" rule."""
    every = bundle.decision.detector_every
    turns = [f.errors[r[::every]] for f in flights for r in f.runs]  # type: ignore[index]
    scorer = Mahalanobis().fit(np.concatenate(turns))
    scores = [scorer.score(e) for e in turns]
    evidence = None
    if bundle.fault_threshold is not None:
        evidence = [
            classifier_evidence(bundle, f.logp[r])  # type: ignore[index]
            for f in flights
            for r in f.runs
        ]
    hours = sum(f.hours for f in flights)
    decision = dataclasses.replace(bundle.decision, target_false_alarms_per_hour=target_per_hour)
    floors = {"threshold": bundle.threshold}
    if bundle.fault_threshold is not None:
        floors["fault_threshold"] = bundle.fault_threshold
    if bundle.slow_threshold is not None:
        floors["slow_threshold"] = bundle.slow_threshold
    drops = None
    if bundle.thrust_threshold is not None:
        floors["thrust_threshold"] = bundle.thrust_threshold
        drops = [f.drops[r] for f in flights for r in f.runs]  # type: ignore[index]
    trims = None
    if bundle.trim_threshold is not None:
        floors["trim_threshold"] = bundle.trim_threshold
        trims = [t for f in flights for t in f.trims]  # type: ignore[union-attr]
    if below_base:  # the vehicle's alone, but never a trigger on a classifier that doubts it
        # nor a trim below the base's: a command held off the others' for seconds (an 8-s
        # low-pass) has a few hundred independent values in 30 min, too few for its tail; on
        # ArduCopter SITL the vehicle's own took its false alarms from 1 to 15 in 1.2 h
        # (docs/learning_experiments.md §27)
        trim = floors.get("trim_threshold")
        floors = {k: MIN_EVIDENCE for k in ("fault_threshold", "slow_threshold") if k in floors}
        if trim is not None:
            floors["trim_threshold"] = trim
    thresholds = choose_trigger_thresholds(
        scores, evidence, hours, decision, rule, floors, drops=drops, trims=trims,
        stricter=stricter,
    )  # fmt: skip
    limits, share = None, None
    level = _gate_level(bundle)
    feats = [f.gate for f in flights if f.gate is not None and len(f.gate)]
    if level is not None and feats:
        g = np.concatenate(feats)
        limits = level * np.maximum(np.percentile(g, _gate_quantile(bundle), axis=0), 1e-9)
        share = float(calm(g, limits).mean())
    return Fit(norm, scorer, thresholds, limits, share, hours, sum(f.windows for f in flights))


def calibrated(bundle: Bundle, fit: Fit) -> Bundle:
    """The base bundle with the fitted parts in place (the same ONNX sessions)."""
    t = fit.thresholds
    return dataclasses.replace(
        bundle,
        normaliser=fit.normaliser,
        scorer=fit.scorer,
        threshold=float(t["threshold"]),  # type: ignore[arg-type]
        fault_threshold=None if t["fault_threshold"] is None else float(t["fault_threshold"]),  # type: ignore[arg-type]
        slow_threshold=None if t["slow_threshold"] is None else float(t["slow_threshold"]),  # type: ignore[arg-type]
        thrust_threshold=None if t["thrust_threshold"] is None else float(t["thrust_threshold"]),  # type: ignore[arg-type]
        trim_threshold=None if t["trim_threshold"] is None else float(t["trim_threshold"]),  # type: ignore[arg-type]
        gate_limits=fit.gate_limits,
    )


@dataclass
class HeldOut:
    """One flight run by the bundle fitted on all the others."""

    name: str
    hours: float
    false_alarms: int
    peaks: dict[str, float]  # each trigger's highest debounced score over its threshold
    above_s: float  # seconds of windows above a threshold
    fault_like: bool


def leave_one_out(
    bundle: Bundle,
    runs: list[FlightRuns],
    norm: Normaliser,
    target_per_hour: float,
    rule: str,
    progress: Callable[[int, int], None] | None = None,
    below_base: bool = False,
    stricter: frozenset[str] = frozenset(),
) -> list[HeldOut]:
    """Each flight run as the daemon would run it (:func:`evaluate_flight`) by the bundle whose
    Mahalanobis model, thresholds and gate were fitted on the other flights (the normalisation,
    a mean and spread over every flight, is shared: one flight moves it little)."""
    out = []
    for k, fr in enumerate(runs):
        others = [r for j, r in enumerate(runs) if j != k]
        fit = fit_parts(bundle, norm, others, target_per_hour, rule, below_base, stricter)
        b = calibrated(bundle, fit)
        o = evaluate_flight(b, fr.flight, networks=(fr.errors, fr.logp))  # type: ignore[arg-type]
        out.append(_held_out(b, fr, o))
        if progress is not None:
            progress(k + 1, len(runs))
    return out


def _held_out(b: Bundle, fr: FlightRuns, o: FlightOutcome) -> HeldOut:
    d = b.decision
    normal = o.roc_label == 0
    every = np.zeros(len(o.scores), bool)
    every[:: d.detector_every] = True  # near enough to the daemon's turns for a peak
    peaks = {
        "detector": _peak(
            debounced(o.scores[normal & every], d.debounce_n, d.debounce_m), b.threshold
        )
    }
    if o.evidence is not None and b.fault_threshold is not None:
        ev = o.evidence[normal]
        peaks["fast"] = _peak(
            debounced(ev, d.fault_debounce_n, d.fault_debounce_m), b.fault_threshold
        )
        if b.slow_threshold is not None:
            peaks["slow"] = _peak(
                debounced(ev, d.slow_debounce_n, d.slow_debounce_m), b.slow_threshold
            )
        if b.thrust_threshold is not None and fr.drops is not None:
            thrust = thrust_scores(fr.drops[normal], ev, d.thrust_evidence)
            peaks["thrust"] = _peak(
                debounced(thrust, d.thrust_debounce_n, d.thrust_debounce_m), b.thrust_threshold
            )
    if b.trim_threshold is not None and fr.trims is not None:
        peaks["trim"] = max((_peak(t, b.trim_threshold) for t in fr.trims), default=0.0)
    above_s = float(np.sum(o.detection[normal] > 1.0)) * b.stride / b.rate_hz
    return HeldOut(fr.name, fr.hours, o.false_alarms, peaks, above_s, above_s >= FAULT_LIKE_S)


def _peak(series: np.ndarray, threshold: float) -> float:
    s = series[np.isfinite(series)]
    return float(s.max() / threshold) if len(s) else 0.0


def _gate_level(bundle: Bundle) -> float | None:
    gate = bundle.manifest["classifier"].get("gate")
    if gate is None or bundle.gate_limits is None:
        return None
    return float(gate["choice"]["level"])


def _gate_quantile(bundle: Bundle) -> float:
    gate = bundle.manifest["classifier"].get("gate") or {}
    return float((gate.get("choice") or {}).get("quantile", DEFAULT_QUANTILE))


# a held-out peak's trigger → its threshold's manifest key
PEAK_KEYS = {"detector": "threshold", "fast": "fault_threshold", "slow": "slow_threshold",
             "thrust": "thrust_threshold", "trim": "trim_threshold"}  # fmt: skip


def reached(held: list[HeldOut]) -> frozenset[str]:
    """The thresholds (manifest keys) that some held-out flight went over: fitted on the other
    flights, the empirical rule placed them too low for a flight it had not seen."""
    return frozenset(PEAK_KEYS[k] for h in held for k, p in h.peaks.items() if p > 1.0)


NORMALISATIONS = ("vehicle", "base")  # the vehicle's own mean and spread; the base bundle's


@dataclass
class Candidate:
    """One way to normalise the vehicle's windows, with its flights held out one at a time."""

    name: str  # "vehicle": its own mean and spread; "base": the base bundle's
    norm: Normaliser
    runs: list[FlightRuns]  # scored under ``norm``
    held: list[HeldOut]

    @property
    def false_alarms(self) -> int:
        return sum(h.false_alarms for h in self.held)

    @property
    def mean_peak(self) -> float:
        """Mean over the held-out flights of their highest peak over its threshold."""
        return float(np.mean([max(h.peaks.values()) for h in self.held]))

    def summary(self) -> dict[str, object]:
        return {"false_alarms": self.false_alarms, "mean_peak": round(self.mean_peak, 3)}


def candidates(
    bundle: Bundle,
    runs: list[FlightRuns],
    target_per_hour: float,
    rule: str,
    progress: Callable[[int, int], None] | None = None,
    below_base: bool = False,
    which: tuple[str, ...] = NORMALISATIONS,
) -> list[Candidate]:
    """Both normalisations, each held out flight by flight. The vehicle's own brings a
    vehicle's normal flight to where the base's training flight was (motor commands above all:
    hover throttle differs from vehicle to vehicle); the base's keeps what the networks learnt
    about sizes (a bigger vehicle turns more slowly). Which travels better differs by vehicle
    and bundle, so the held-out flights choose (:func:`best`); ``which`` names the ones to try
    (``fdid calibrate --normalisation``)."""
    if not which or any(w not in NORMALISATIONS for w in which):
        raise ValueError(f"normalisations: choose from {NORMALISATIONS}")
    out = []
    for name in which:
        norm = (
            fit_normaliser(runs, bundle.normaliser.relative)
            if name == "vehicle"
            else bundle.normaliser
        )
        scored = score_runs(bundle, norm, runs)
        held = leave_one_out(bundle, scored, norm, target_per_hour, rule, progress, below_base)
        out.append(Candidate(name, norm, scored, held))
    return out


def best(cands: list[Candidate]) -> Candidate:
    """Fewest held-out false alarms; then the lowest peaks over the thresholds."""
    return min(cands, key=lambda c: (c.false_alarms, c.mean_peak))
