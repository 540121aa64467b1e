"""Running the bundle over recorded flights exactly as the daemon would: the same windows at the
bundle's stride, the same scores, the same :class:`~fdid.decision.Decider` (only batched)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fdid.airborne import gate_windows
from fdid.bundle import Bundle
from fdid.classes import FaultClass
from fdid.dataset import FlightData, at_rate
from fdid.decision import fault_evidence_batch
from fdid.events import Event
from fdid.windows import grid_index

ROC_FROM_S, ROC_TO_S = 0.05, 1.0  # fault windows for the ROC: ending in this span after onset
IDENT_DELAYS_MS = (100, 200, 300, 500)


@dataclass
class FlightOutcome:
    """What the bundle did on one flight, all times vehicle µs."""

    name: str
    campaign: str
    cls: FaultClass
    thrust_factor: float
    onset_usec: int | None
    normal_hours: float
    mission: str
    events: list[Event]
    end_usec: np.ndarray  # (N,) window end times
    scores: np.ndarray  # (N,) AutoEnc Mahalanobis scores
    detection: np.ndarray  # (N,) combined detection score: > 1 where either detector is above
    roc_label: np.ndarray  # (N,) 0 normal, 1 fault window, -1 neither
    calm: np.ndarray | None = None  # (N,) bool: the gate found the window calm
    evidence: np.ndarray | None = None  # (N,) classifier fault evidence, if it is a trigger
    labelled: bool = True  # False: no label beside the recording, taken as a normal flight
    persistent_fault: dict | None = None  # the label's whole-flight fault (propeller damage)
    airborne_hours: float = 0.0  # hours the gate was open (all of it ungated), after warm-up
    alert_episodes: int = 0  # alerts a user sees as new, normal flight or not
    # (N,) bool: windows the gate must not hide: airborne, where the decider heeds it, with the
    # classifier's evidence above its lower threshold or the detector's score above its own
    guarded: np.ndarray | None = None
    gate_missed: int = 0  # calm guarded windows
    false_alarms: int = 0
    first_alert_usec: int | None = None
    first_ident: str | None = None  # class name of the first identification after onset
    ident_at: dict[int, str | None] = field(default_factory=dict)  # delay ms → class in force
    window_pred_at: dict[int, str | None] = field(default_factory=dict)  # classifier alone

    @property
    def delay_ms(self) -> float | None:
        if self.onset_usec is None or self.first_alert_usec is None:
            return None
        return (self.first_alert_usec - self.onset_usec) / 1e3


def detection_score(bundle: Bundle, scores: np.ndarray, log_probs: np.ndarray) -> np.ndarray:
    """(N,) combined detection score, above 1 where either trigger's threshold is exceeded: the
    AutoEnc score over its threshold, or the classifier's fault evidence over its threshold."""
    detection = scores / bundle.threshold
    evidence = classifier_evidence(bundle, log_probs)
    if evidence is not None:
        detection = np.maximum(detection, evidence / max(bundle.fault_threshold, 1e-3))
    return detection


def classifier_evidence(bundle: Bundle, log_probs: np.ndarray) -> np.ndarray | None:
    """(N, K) log-probabilities → (N,) fault evidence; None when the classifier is no trigger."""
    if bundle.fault_threshold is None:
        return None
    none = next(i for i, c in enumerate(bundle.classes) if c.kind == "none")
    return fault_evidence_batch(log_probs, none)


def evaluate_flight(
    bundle: Bundle,
    flight: FlightData,
    gate: bool = True,
    networks: tuple[np.ndarray, np.ndarray] | None = None,
    samples: FlightData | None = None,
) -> FlightOutcome:
    """Score every window of a flight and run the decision logic over them. With ``gate``, as
    ``fdid run`` does by default: alerts only while the recording says armed and airborne, the
    decision starting afresh each time it takes off; normal flight-hours are airborne ones.
    ``networks``: the detector's error vectors and the classifier's log-probabilities of every
    window under the bundle's normalisation, when already computed (fdid calibrate).
    ``samples``: the flight at the torque model's rate, for a bundle with the torque trigger
    (default: decoded from its recording, :func:`fdid.dataset.at_rate`)."""
    x, t = flight.windows(bundle.window, bundle.stride, bundle.channels)
    xn = bundle.normaliser.apply(x)
    if networks is None:
        networks = network_outputs(bundle, xn, decision=True)
    errors, logp = networks
    scores = bundle.scorer.score(errors) if len(errors) else np.zeros(0)
    detection = detection_score(bundle, scores, logp)
    drops = bundle.drops(x)
    commands = bundle.new_commands(x) if bundle.trim_threshold is not None else None
    torques = None
    if bundle.torque is not None:
        native = samples or at_rate(
            flight, bundle.torque.rate_hz, bundle.manifest["input"].get("source", "auto")
        )
        torques = bundle.torques(native, t)
    calm = bundle.calm(xn)
    if bundle.thrust_threshold is not None:  # as the daemon: never calm past the thrust trigger
        calm &= drops <= bundle.thrust_threshold
    spans = flight.airborne_spans() if gate and flight.tlog is not None else None
    span_of = (
        gate_windows(spans, t, (bundle.window - 1) / bundle.rate_hz)
        if spans is not None
        else np.zeros(len(t), np.int64)
    )

    def new_decider():  # the namer's window handles are indices into xn
        return bundle.decider(lambda idx: xn[np.asarray(idx, np.int64)])

    decider = new_decider()
    every = bundle.decision.detector_every  # the daemon's autoencoder skips the others
    kgrid = grid_index(t, bundle.rate_hz)
    events: list[Event] = []
    episodes: list[Event] = []  # the alerts a user sees as new: the first of each episode
    current, open_ = -1, False  # the span in force, an alert open
    gate_off = np.zeros(len(scores), bool)
    for i in range(len(scores)):
        if span_of[i] >= 0 and span_of[i] != current:  # took off: the daemon starts afresh
            current, open_, decider = int(span_of[i]), False, new_decider()
        gate_off[i] = not decider.gate_active
        due = (kgrid[i] // bundle.stride) % every == 0  # anchored to vehicle time, as the daemon
        skip = bool(calm[i]) and decider.gate_active  # as the daemon: no model on a calm window
        s = float(scores[i]) if due and not skip else None
        step = decider.step(
            int(t[i]), s, lambda i=i: logp[i], i, bool(calm[i]), due, lambda i=i: drops[i],
            lambda i=i: commands[i],
            None if torques is None else (
                lambda i=i: (float(torques[0][i]), int(torques[1][i]), float(torques[2][i]),
                             torques[3][i])),
        )  # fmt: skip
        if span_of[i] < 0:
            continue  # held, as the daemon holds them
        for e in step:
            if e.event in ("anomaly", "fault") and not open_:
                episodes.append(e)
            open_ = e.event != "clear"
        events += step
    onset, normal_end = flight.onset_usec, flight.normal_end_usec
    label = np.full(len(t), -1, np.int8)
    label[(t < (normal_end if normal_end is not None else np.inf)) & (span_of >= 0)] = 0
    if onset is not None:
        hi = onset + ROC_TO_S * 1e6
        if flight.impact_usec is not None:
            hi = min(hi, flight.impact_usec)
        label[(t >= onset + ROC_FROM_S * 1e6) & (t <= hi)] = 1
    out = FlightOutcome(
        flight.name,
        flight.campaign,
        flight.fault_class,
        flight.thrust_factor,
        onset,
        flight.normal_duration_s(spans) / 3600.0,
        str(flight.label.get("mission") or "unknown"),
        events,
        t,
        scores,
        detection,
        label,
    )
    evidence = classifier_evidence(bundle, logp)
    out.evidence = evidence
    out.labelled, out.persistent_fault = flight.labelled, flight.persistent_fault
    out.airborne_hours = _airborne_s(flight, spans) / 3600.0
    out.alert_episodes = len(episodes)
    if evidence is not None:
        low = min(x for x in (bundle.fault_threshold, bundle.slow_threshold) if x is not None)
        near = (evidence > low) | (scores > bundle.threshold)  # either trigger's to see
        out.calm, out.guarded = calm, ~gate_off & (span_of >= 0) & near
        out.gate_missed = int(np.sum(calm & out.guarded))
    alerts = [e for e in events if e.event in ("anomaly", "fault")]
    # one false alarm per alert episode, however often its identification was updated
    out.false_alarms = sum(1 for e in episodes if normal_end is None or e.time_usec < normal_end)
    if onset is not None:
        after = [e for e in alerts if e.time_usec >= onset]
        if after:
            out.first_alert_usec = after[0].time_usec
        faults = [e for e in after if e.event == "fault"]
        if faults:
            out.first_ident = _name(faults[0])
        for d in IDENT_DELAYS_MS:
            cutoff = onset + d * 1000
            in_force = [e for e in faults if e.time_usec <= cutoff]
            out.ident_at[d] = _name(in_force[-1]) if in_force else None
            j = np.searchsorted(t, cutoff, side="right") - 1
            if j >= 0 and t[j] >= onset:
                out.window_pred_at[d] = bundle.classes[int(np.argmax(logp[j]))].name
            else:
                out.window_pred_at[d] = None
    return out


def network_outputs(
    bundle: Bundle, xn: np.ndarray, batch: int = 2048, decision: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """(N, window, C) normalised windows → the detector's (N, D) error vectors and the
    classifier's (N, K) log-probabilities, ``batch`` windows at a time (ONNX Runtime's memory
    arena grows with the batch: 256 halves fdid calibrate's peak RSS, at the same speed).
    ``decision``: the log-probabilities the daemon decides with
    (:meth:`Bundle.decision_log_probabilities`), not the classifier's everywhere (what
    thresholds are chosen from)."""
    d = len(bundle.scorer.mean_) if bundle.scorer.mean_ is not None else 0
    classify = bundle.decision_log_probabilities if decision else bundle.log_probabilities
    errors = [bundle.errors(xn[i : i + batch]) for i in range(0, len(xn), batch)]
    logp = [classify(xn[i : i + batch]) for i in range(0, len(xn), batch)]
    return (
        np.concatenate(errors) if errors else np.zeros((0, d), np.float32),
        np.concatenate(logp) if logp else np.zeros((0, len(bundle.classes)), np.float32),
    )


def _airborne_s(flight: FlightData, spans: list[tuple[int, int | None]] | None) -> float:
    """Seconds inside ``spans`` (None: the whole recording) after the warm-up, fault or not."""
    from fdid.dataset import WARMUP_S

    t = flight.time_usec
    if len(t) == 0:
        return 0.0
    lo, end = int(t[0] + WARMUP_S * 1e6), int(t[-1])
    if spans is None:
        return max(0.0, (end - lo) / 1e6)
    return sum(max(0, min(end if b is None else b, end) - max(a, lo)) for a, b in spans) / 1e6


def _name(e: Event) -> str:
    return FaultClass(e.kind or "unknown", tuple(e.motors)).name if e.kind != "unknown" else "?"
