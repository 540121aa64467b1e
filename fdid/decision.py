"""From window scores to events: the debounced thresholds, the classifier's verdict and the
one-alert-per-event logic, as a small state machine over vehicle time.

Up to four triggers, each debounced N of M with its own threshold chosen for an equal share of
the false-alarm budget: the unsupervised AutoEnc's Mahalanobis score (any anomaly), and, when the
bundle has them, the classifier's fault evidence ``log P(fault) - log P(no fault)`` (the known
faults, which it sees within tens of milliseconds while the reconstruction error is still small)
twice: high for a few windows (the fast trigger), or moderate for longer (the slow trigger:
single motors and diagonal pairs, whose evidence plateaus about as high as hard manoeuvres reach
for a moment, but does not fall back); and, for a bundle that reads the motor outputs, the
window's thrust drop (:mod:`fdid.thrust`) while the evidence leans to a fault: a loss takes
thrust the commands still ask for, a manoeuvre does not.

The cause is the classifier's mean class probabilities over the latest windows; a partial loss's
motor comes from the first windows of the evidence run that led to the trigger instead
(``partial_span_s``), because the classifier names it right early and then drifts to others:
from the bundle's partial-loss namer over those windows when it has one (a network trained to
name the motor only, consulted only then), else from the classifier's partial classes.

The daemon, ``fdid replay`` and ``fdid eval`` all drive this same :class:`Decider`; they differ only
in where scores and class probabilities come from (live ONNX calls or precomputed batches).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from scipy.special import logsumexp

from fdid.classes import FaultClass
from fdid.events import Event
from fdid.thrust import ThrustDrop
from fdid.torque import weigh_faults
from fdid.trim import TrimFilter


@dataclass(frozen=True)
class DecisionConfig:
    """How scores become alerts; chosen at training time and carried in the bundle's manifest."""

    target_false_alarms_per_hour: float = 0.05  # shared equally by the triggers
    threshold_rule: str = "empirical"  # or "stricter": also an exponential tail extrapolation
    classifier_trigger: bool = True  # the classifier's fault evidence may trigger as well
    fault_debounce_n: int = 2  # ... when n of the last m windows have evidence above its
    fault_debounce_m: int = 3  # threshold
    # ... or, a third trigger, when n of the last m windows have evidence above a lower threshold
    # of its own: losses whose evidence stays moderate but persists (0: no such trigger)
    slow_debounce_n: int = 6
    slow_debounce_m: int = 8
    debounce_n: int = 2  # the autoencoder fires when n of its last m scores are above
    debounce_m: int = 3
    # the autoencoder scores every k-th window (its m scores then span k·m windows): it reacts
    # to a propeller loss only after about 0.7 s, and the classifier, which sees every window,
    # triggers within tens of milliseconds; every 4th saves a quarter of the daemon's CPU
    detector_every: int = 4
    min_confidence: float = 0.7  # classifier probability needed to name a fault
    # ... and to revise a name already given (None: min_confidence): a fault can be named early
    # at a lower confidence while a revision, which a tumbling vehicle's windows can lead to
    # other motors, still waits for a surer class (docs/learning_experiments.md §38)
    revise_confidence: float | None = None
    veto_confidence: float = 0.9  # "no fault" this sure holds back an alert ...
    persist_windows: int = 10  # ... unless the detector keeps firing this many windows
    identify_horizon_s: float = 0.5  # identification may be revised this long after the trigger
    identify_windows: int = 5  # identification: mean class probabilities of the latest windows
    # a revision never moves to motors not named before (a propeller does not come back): a full
    # loss is revised only to a full loss of the same motors and more, or to a partial loss of
    # one of them (ArduCopter SITL: a tumbling vehicle's windows revised M1+2 to M3+4 at +480 ms)
    revise_keeps_motors: bool = False
    # a full loss of one motor already named is revised to a partial loss of that motor (False:
    # never, the motor stays named and so does the loss: the family-trained classifier's windows
    # of a small quad spinning after a lost propeller read as a partial loss of that motor for a
    # few windows at +250 ms, docs/learning_experiments.md §32); a loss of several motors may
    # still be revised to a partial loss of one of them
    revise_loss_to_partial: bool = True
    # a partial loss's motor: from the classifier's first windows of the evidence run that led to
    # the trigger, this long (its later windows drift to other motors); 0: as any other class
    partial_span_s: float = 0.15
    clear_windows: int = 50  # windows back under the threshold before a "clear"
    # a fourth trigger, for a bundle that reads the motor outputs: the window's thrust drop
    # (fdid.thrust: the specific force fallen against the commanded thrust) above a threshold of
    # its own while the classifier's fault evidence is above ``thrust_evidence``, on n of the last
    # m windows; the drop's settings follow, ``thrust_`` and each of :class:`ThrustDrop`'s (the
    # training vehicle's thrust curve and rotor lag), its defaults
    thrust_trigger: bool = False
    thrust_evidence: float = 0.0
    thrust_debounce_n: int = 1
    thrust_debounce_m: int = 1
    thrust_tau_s: float = ThrustDrop.tau_s
    thrust_last_rows: int = ThrustDrop.last_rows
    thrust_ref_rows: int = ThrustDrop.ref_rows
    thrust_ref_start_row: int = ThrustDrop.ref_start_row
    thrust_expo: float = ThrustDrop.expo
    thrust_spin_min: float = ThrustDrop.spin_min
    thrust_spin_max: float = ThrustDrop.spin_max
    # a fifth trigger, for a bundle that reads the motor outputs: the command trim (fdid.trim:
    # one motor's command held above the others' for seconds, low-passed with trim_tau_s) above
    # a threshold of its own; it names a partial loss of that motor when the classifier names
    # nothing (a mild partial loss, whose windows look normal to the classifier)
    trim_trigger: bool = False
    trim_tau_s: float = 5.0
    # what of the filtered deviations is read (fdid.trim): "motor", the highest motor's; or
    # "roll_pitch", the smaller of their roll and pitch moments (a yaw held for seconds, which
    # raises one spinning direction's pair, reads zero)
    trim_statistic: str = "motor"
    # the torque trigger (fdid.torque, its model and threshold in the manifest's "torque"): its
    # score above the threshold, with its motor, on torque_debounce_n of the latest m windows (a
    # lost share of thrust lasts; a touchdown's jolt does not)
    torque_debounce_n: int = 1
    torque_debounce_m: int = 1
    # the torque's residual in the naming (fdid.torque.weigh_faults): each fault class's
    # probability times exp(-torque_naming × how much of the residual it leaves unexplained),
    # within the classifier's total for the faults; 0: the classifier alone names
    torque_naming: float = 0.0
    # ... for this long after the trigger (seconds; the residual reads the loss while the
    # vehicle still flies as the model was fitted, before it tumbles); None: the whole horizon
    torque_naming_s: float | None = None

    def thrust_drop(self) -> ThrustDrop:
        """The thrust drop's settings (:mod:`fdid.thrust`)."""
        return ThrustDrop(**{f.name: getattr(self, f"thrust_{f.name}") for f in fields(ThrustDrop)})


NORMAL, PENDING, ALERT = "normal", "pending", "alert"
HISTORY_WINDOWS = 64  # the classifier's recent windows kept for a partial loss's motor
Namer = Callable[[Sequence[Any]], np.ndarray]  # window handles → (B, motors) log-probabilities


class Decider:
    """Feed it one window at a time with :meth:`step`; it returns the events to send.

    ``namer`` (optional) names a partial loss's motor: given the handles of the span's windows
    (whatever ``step`` was given as ``window``), their log-probabilities of ``namer_motors``."""

    def __init__(
        self,
        threshold: float,
        classes: tuple[FaultClass, ...],
        cfg: DecisionConfig,
        fault_threshold: float | None = None,
        slow_threshold: float | None = None,
        namer: Namer | None = None,
        namer_motors: tuple[int, ...] = (),
        thrust_threshold: float | None = None,
        trim_threshold: float | None = None,
        rate_hz: float = 100.0,
        torque_threshold: float | None = None,
        torque_directions: np.ndarray | None = None,
    ) -> None:
        self.threshold = float(threshold)
        self.torque_threshold = None if torque_threshold is None else float(torque_threshold)
        self.trim_threshold = None if trim_threshold is None else float(trim_threshold)
        self.thrust_threshold = None if thrust_threshold is None else float(thrust_threshold)
        self.fault_threshold = None if fault_threshold is None else float(fault_threshold)
        self.slow_threshold = None if slow_threshold is None else float(slow_threshold)
        self.classes = classes
        self.cfg = cfg
        self._none = next((i for i, c in enumerate(classes) if c.kind == "none"), None)
        if self.fault_threshold is not None and self._none is None:
            raise ValueError("a classifier trigger needs a 'none' class")
        if self.slow_threshold is not None and (
            self.fault_threshold is None or not 1 <= cfg.slow_debounce_n <= cfg.slow_debounce_m
        ):
            raise ValueError("a slow trigger needs the fast one and 1 ≤ slow_debounce_n ≤ m")
        if self.thrust_threshold is not None and (
            self.fault_threshold is None or not 1 <= cfg.thrust_debounce_n <= cfg.thrust_debounce_m
        ):
            raise ValueError("a thrust trigger needs the fast one and 1 ≤ thrust_debounce_n ≤ m")
        if not 1 <= cfg.torque_debounce_n <= cfg.torque_debounce_m:
            raise ValueError("the torque trigger needs 1 ≤ torque_debounce_n ≤ torque_debounce_m")
        tn = cfg.torque_naming
        if isinstance(tn, bool) or not isinstance(tn, int | float) or not 0 <= tn < math.inf:
            raise ValueError("torque_naming must be a number ≥ 0")
        ts = cfg.torque_naming_s
        if ts is not None and (isinstance(ts, bool) or not isinstance(ts, int | float)
                               or not 0 <= ts < math.inf):  # fmt: skip
            raise ValueError("torque_naming_s must be a number ≥ 0, or null: the whole horizon")
        # each class's residual direction (fdid.torque.class_directions), for torque_naming
        self._torque_dirs = None
        if torque_directions is not None and tn > 0 and self._none is not None:
            self._torque_dirs = np.asarray(torque_directions, np.float64)
            if self._torque_dirs.shape != (len(classes), 3):
                raise ValueError("torque_directions needs one (3,) direction per class")
        if self.trim_threshold is not None and not cfg.trim_tau_s > 0:
            raise ValueError("a trim trigger needs trim_tau_s > 0")
        # the trim filter runs over the whole decision, across clears (a loss does not heal)
        self.trim = (
            TrimFilter(cfg.trim_tau_s, rate_hz, cfg.trim_statistic)
            if self.trim_threshold is not None
            else None
        )
        if not isinstance(cfg.detector_every, int) or cfg.detector_every < 1:
            raise ValueError("detector_every must be a whole number ≥ 1")
        if not cfg.partial_span_s >= 0:
            raise ValueError("partial_span_s must be ≥ 0")
        rc = cfg.revise_confidence
        if rc is not None and (isinstance(rc, bool) or not isinstance(rc, int | float)
                               or not 0 < rc <= 1):  # fmt: skip
            raise ValueError("revise_confidence must be in (0, 1], or null: min_confidence")
        self._partials = [i for i, c in enumerate(classes) if c.kind == "partial"]
        self._namer = namer
        by_motors = {c.motors: c for c in classes if c.kind == "partial"}
        if namer is not None and any((k,) not in by_motors for k in namer_motors):
            raise ValueError("every motor the namer names needs its partial-loss class")
        self._namer_classes = [by_motors[(k,)] for k in namer_motors] if namer else []
        self._score = 0.0  # the latest autoencoder score, reported in events
        self._ever_alerted = False  # since this decider began (a take-off), whatever cleared
        self.reset()

    @property
    def gate_active(self) -> bool:
        """Whether a calm window (see :meth:`step`) may skip the models now: while nothing is
        pending and, once the vehicle has had an alert, never again on this flight (a partial
        loss that flies on can look calm to the gate while the classifier still sees it)."""
        return self.state == NORMAL and not self._ever_alerted

    def reset(self) -> None:
        self.state = NORMAL
        self._recent: deque[tuple[bool, int]] = deque(maxlen=self.cfg.debounce_m)
        self._recent_cls: deque[tuple[bool, int]] = deque(maxlen=self.cfg.fault_debounce_m)
        self._recent_slow: deque[tuple[bool, int]] = deque(maxlen=max(1, self.cfg.slow_debounce_m))
        self._recent_thrust: deque[tuple[bool, int]] = deque(maxlen=self.cfg.thrust_debounce_m)
        self._recent_torque: deque[tuple[bool, int]] = deque(maxlen=self.cfg.torque_debounce_m)
        self._first_above_usec = 0
        self._trigger_usec = 0
        self._above_run = 0
        self._below_run = 0
        self._probs: deque[np.ndarray] = deque(maxlen=self.cfg.identify_windows)
        self._named: FaultClass | None = None
        self._alerted = False
        # (window end, fault evidence, log-probabilities (None: not classified), window handle)
        # of the latest windows; a partial loss's span never reaches back to an unclassified one
        self._history: deque[tuple[int, float, np.ndarray | None, Any]] = deque(
            maxlen=HISTORY_WINDOWS
        )
        self._named_span: tuple[tuple[int, int], FaultClass] | None = None  # the namer's verdict
        self._trim_hit: tuple[int, float] | None = None  # the trim trigger: (motor, confidence)
        self._torque_hit: tuple[int, float] | None = None  # the torque trigger: (motor, share)
        self._torque_r: Any = None  # the residual the torque read on the latest window

    def step(
        self,
        time_usec: int,
        score: float | None,
        classify: Callable[[], np.ndarray],
        window: Any = None,
        calm: bool = False,
        ae_due: bool = False,
        drop: Callable[[], float] | None = None,
        commands: Callable[[], np.ndarray] | None = None,
        torque: Callable[[], tuple[Any, ...]] | None = None,
    ) -> list[Event]:
        """One window: its end time (vehicle µs), its anomaly score (None on the windows the
        autoencoder skips, see ``detector_every``: its debounce then stands as it was), a
        function giving the classifier's log-probabilities for it (called every window when the
        classifier is a trigger too, otherwise only from a trigger on), and a handle on the
        window for the namer (kept, never looked into, for the latest windows).

        ``calm``: the bundle's gate (:mod:`fdid.gate`) found the window plainly normal. While
        :attr:`gate_active`, the models need not run on it: on the autoencoder's turn
        (``ae_due``) a missing score counts as below its threshold, and unless the autoencoder
        fires the classifier is not asked and its evidence counts as below both of its
        thresholds (the gate's limits are chosen so that both were, on every such training
        window); otherwise every window is classified. The caller does not call a window calm
        whose thrust drop is above its threshold.

        ``drop``: a function giving the window's thrust drop (:mod:`fdid.thrust`), asked only
        when the bundle has the thrust trigger and the evidence is above ``thrust_evidence``.

        ``commands``: a function giving the (R, 4) motor commands of the rows the window added
        (:mod:`fdid.trim`), asked on every window when the bundle has the trim trigger.

        ``torque``: a function giving the unexplained torque's score, its motor (0: none) and
        the share of the residual that motor explains after the window's last sample
        (:mod:`fdid.torque`), asked on every window when the bundle has the torque trigger. Like
        the trim's, its motor names a partial loss where the classifier names nothing. A fourth
        element, the (3,) residual it read (None: nothing), weighs the classifier's fault
        classes when they name (``torque_naming``)."""
        cfg = self.cfg
        if score is not None:
            self._score = float(score)
            self._recent.append((bool(score > self.threshold), time_usec))
        elif ae_due and calm and self.gate_active:  # the gate stood in for the autoencoder
            self._recent.append((False, time_usec))
        score = self._score
        fired_ae = sum(a for a, _ in self._recent) >= cfg.debounce_n
        logp = None
        fired_cls = False
        if self.fault_threshold is not None:
            if calm and self.gate_active and not fired_ae:
                evidence = -np.inf  # below every threshold; no log-probabilities to keep
            else:
                logp = np.asarray(classify(), np.float64)
                evidence = fault_evidence(logp, self._none)
            self._history.append((time_usec, evidence, logp, window))
            self._recent_cls.append((bool(evidence > self.fault_threshold), time_usec))
            fired_cls = sum(a for a, _ in self._recent_cls) >= cfg.fault_debounce_n
            if self.slow_threshold is not None:
                self._recent_slow.append((bool(evidence > self.slow_threshold), time_usec))
                fired_cls |= sum(a for a, _ in self._recent_slow) >= cfg.slow_debounce_n
            if self.thrust_threshold is not None:
                hit = bool(
                    evidence > cfg.thrust_evidence
                    and drop is not None
                    and drop() > self.thrust_threshold
                )
                self._recent_thrust.append((hit, time_usec))
                fired_cls |= sum(a for a, _ in self._recent_thrust) >= cfg.thrust_debounce_n
        fired_trim = False
        if self.trim is not None and commands is not None:
            fired_trim = self.trim.update(commands()) > self.trim_threshold
            if fired_trim and self._trim_hit is None:
                self._trim_hit = (self.trim.motor, self.trim.confidence)
        fired_torque = False
        if self.torque_threshold is not None and torque is not None:
            reading = torque()
            t_score, t_motor, t_share = reading[:3]
            self._torque_r = reading[3] if len(reading) > 3 else None
            self._recent_torque.append((t_motor > 0 and t_score > self.torque_threshold, time_usec))
            fired_torque = sum(a for a, _ in self._recent_torque) >= cfg.torque_debounce_n
            if fired_torque and self._torque_hit is None and t_motor > 0:
                self._torque_hit = (int(t_motor), float(t_share))
        fired = fired_ae or fired_cls or fired_trim or fired_torque
        if self.state == NORMAL:
            if not fired:
                return []
            self.state = PENDING
            self._trigger_usec = time_usec
            recent = (
                *self._recent, *self._recent_cls, *self._recent_slow, *self._recent_thrust,
                *self._recent_torque,
            )  # fmt: skip
            firsts = [t for a, t in recent if a]
            if fired_trim:
                firsts.append(time_usec)
            self._first_above_usec = min(firsts)
            self._above_run = 0
            self._below_run = 0
            self._probs.clear()
        events: list[Event] = []
        self._above_run = self._above_run + 1 if fired else self._above_run
        self._below_run = 0 if fired else self._below_run + 1
        within = time_usec - self._trigger_usec <= cfg.identify_horizon_s * 1e6
        if within:
            p = np.exp(logp if logp is not None else np.asarray(classify(), np.float64))
            self._probs.append(p)
        if self._probs and (within or not self._alerted):
            mean = np.mean(self._probs, axis=0)
            t_ok = cfg.torque_naming_s is None or (
                time_usec - self._trigger_usec <= cfg.torque_naming_s * 1e6
            )
            if self._torque_dirs is not None and self._torque_r is not None and t_ok:
                mean = weigh_faults(
                    mean, self._torque_r, self._torque_dirs, cfg.torque_naming, self._none
                )
            best = int(np.argmax(mean))
            conf = float(mean[best])
            cls = self.classes[best]
            if cls.kind == "partial":
                cls = self._partial_motor(time_usec) or cls
            need = cfg.min_confidence
            if self._named is not None and cfg.revise_confidence is not None:
                need = cfg.revise_confidence
            if cls.kind != "none" and conf >= need:
                if cls != self._named and not self._drops_named_motor(cls):
                    self._named = cls
                    events.append(self._event("fault", time_usec, score, cls.kind, cls, conf))
                    self._alerted = True
            elif (self._torque_hit or self._trim_hit) is not None and not self._alerted:
                # the classifier names nothing: the torque's motor, else the trim's
                motor, tconf = self._torque_hit or self._trim_hit  # type: ignore[misc]
                tcls = FaultClass("partial", (motor,))
                self._named = tcls
                events.append(self._event("fault", time_usec, score, "partial", tcls, tconf))
                self._alerted = True
            elif not self._alerted:
                vetoed = best == self._none and conf >= cfg.veto_confidence
                if fired_ae and (self._above_run >= cfg.persist_windows or not (vetoed or within)):
                    events.append(self._event("anomaly", time_usec, score, "unknown", None, conf))
                    self._alerted = True
        if self._alerted:
            self.state = ALERT
            self._ever_alerted = True
        if self._below_run >= cfg.clear_windows:
            if self._alerted:
                events.append(self._event("clear", time_usec, score, None, None, None))
            self.reset()
        return events

    def _drops_named_motor(self, cls: FaultClass) -> bool:
        """``cls`` would revise a full loss already named to one without all of its motors, or
        to a partial loss of another motor, and the decision keeps them
        (``revise_keeps_motors``); or a full loss of one motor to a partial loss of it, and the
        decision keeps the loss (``revise_loss_to_partial`` off)."""
        named = self._named
        if named is None or named.kind != "prop_loss":
            return False
        same = cls.kind == "partial" and set(cls.motors) == set(named.motors)
        if same and not self.cfg.revise_loss_to_partial:
            return True
        if not self.cfg.revise_keeps_motors:
            return False
        if cls.kind == "partial":
            return not set(cls.motors) <= set(named.motors)
        return not set(named.motors) <= set(cls.motors)

    def _partial_motor(self, now_usec: int) -> FaultClass | None:
        """The partial-loss class most likely over the first ``partial_span_s`` of the evidence
        run that led to the trigger: from the trigger's window back while the window before it
        had evidence above the classifier's lowest threshold (a trigger without such a run, the
        autoencoder's, starts the span at the trigger). None when the rule is off or the classifier
        is not a trigger (it did not see the windows before). With a namer (and the span's window
        handles), the motor it finds most likely over the span, asked once per span."""
        span_usec = self.cfg.partial_span_s * 1e6
        low = self.slow_threshold if self.slow_threshold is not None else self.fault_threshold
        if not span_usec or low is None or not self._partials:
            return None
        hist = list(self._history)
        times = [h[0] for h in hist]
        if self._trigger_usec not in times:
            return None
        k = times.index(self._trigger_usec)
        while k > 0 and hist[k - 1][1] > low:
            k -= 1
        end = min(now_usec, times[k] + span_usec)
        span = [h for h in hist[k:] if h[0] <= end]
        if self._namer is not None and all(h[3] is not None for h in span):
            key = (span[0][0], span[-1][0])
            if self._named_span is None or self._named_span[0] != key:  # once per span
                p = np.mean(np.exp(np.asarray(self._namer([h[3] for h in span]))), axis=0)
                self._named_span = (key, self._namer_classes[int(np.argmax(p))])
            return self._named_span[1]
        p = np.mean(np.exp(np.asarray([h[2] for h in span])[:, self._partials]), axis=0)
        return self.classes[self._partials[int(np.argmax(p))]]

    def _event(self, kind, time_usec, score, fault_kind, cls, conf) -> Event:
        return Event(
            event=kind,
            time_usec=int(time_usec),
            score=float(score),
            threshold=self.threshold,
            kind=fault_kind,
            motors=cls.motors if cls is not None else (),
            confidence=conf,
            onset_time_usec=self._first_above_usec,
        )


def fault_evidence(log_probs: np.ndarray, none_index: int) -> float:
    """``log P(any fault) - log P(no fault)`` from class log-probabilities (one window, on the
    daemon's hot path: plain numpy, a few microseconds)."""
    lp = np.asarray(log_probs, np.float64)
    others = np.delete(lp, none_index)
    top = others.max()
    return float(top + np.log(np.exp(others - top).sum()) - lp[none_index])


def fault_evidence_batch(log_probs: np.ndarray, none_index: int) -> np.ndarray:
    """(N, K) log-probabilities → (N,) fault evidence, as :func:`fault_evidence`."""
    lp = np.asarray(log_probs, np.float64)
    others = np.delete(lp, none_index, axis=1)
    return logsumexp(others, axis=1) - lp[:, none_index]
