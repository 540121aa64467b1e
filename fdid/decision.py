"""From window scores to events: the debounced threshold, the classifier's verdict and the
one-alert-per-event logic, as a small state machine over vehicle time.

The daemon, ``fdid replay`` and ``fdid eval`` all drive this same :class:`Decider`; they differ only
in where scores and class probabilities come from (live ONNX calls or precomputed batches).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from fdid.classes import FaultClass
from fdid.events import Event


@dataclass(frozen=True)
class DecisionConfig:
    """How scores become alerts; chosen at training time and carried in the bundle's manifest."""

    target_false_alarms_per_hour: float = 0.05
    debounce_n: int = 2
    debounce_m: int = 3
    min_confidence: float = 0.7  # classifier probability needed to name a fault
    veto_confidence: float = 0.9  # "no fault" this sure holds back an alert ...
    persist_windows: int = 10  # ... unless the detector keeps firing this many windows
    identify_horizon_s: float = 0.5  # identification may be revised this long after the trigger
    clear_windows: int = 50  # windows back under the threshold before a "clear"


NORMAL, PENDING, ALERT = "normal", "pending", "alert"


class Decider:
    """Feed it one window at a time with :meth:`step`; it returns the events to send."""

    def __init__(
        self, threshold: float, classes: tuple[FaultClass, ...], cfg: DecisionConfig
    ) -> None:
        self.threshold = float(threshold)
        self.classes = classes
        self.cfg = cfg
        self._none = next((i for i, c in enumerate(classes) if c.kind == "none"), None)
        self.reset()

    def reset(self) -> None:
        self.state = NORMAL
        self._recent: deque[tuple[bool, int]] = deque(maxlen=self.cfg.debounce_m)
        self._first_above_usec = 0
        self._trigger_usec = 0
        self._above_run = 0
        self._below_run = 0
        self._probs_sum: np.ndarray | None = None
        self._n_probs = 0
        self._named: FaultClass | None = None
        self._alerted = False

    def step(self, time_usec: int, score: float, classify: Callable[[], np.ndarray]) -> list[Event]:
        """One window: its end time (vehicle µs), its anomaly score, and a function giving the
        classifier's probabilities for it (called only when needed)."""
        cfg = self.cfg
        above = bool(score > self.threshold)
        self._recent.append((above, time_usec))
        fired = sum(a for a, _ in self._recent) >= cfg.debounce_n
        if self.state == NORMAL:
            if not fired:
                return []
            self.state = PENDING
            self._trigger_usec = time_usec
            self._first_above_usec = min(t for a, t in self._recent if a)
            self._above_run = 0
            self._below_run = 0
            self._probs_sum = None
            self._n_probs = 0
        events: list[Event] = []
        self._above_run = self._above_run + 1 if fired else self._above_run
        self._below_run = 0 if fired else self._below_run + 1
        within = time_usec - self._trigger_usec <= cfg.identify_horizon_s * 1e6
        if within:
            p = np.asarray(classify(), np.float64)
            self._probs_sum = p if self._probs_sum is None else self._probs_sum + p
            self._n_probs += 1
        if self._probs_sum is not None and (within or not self._alerted):
            mean = self._probs_sum / self._n_probs
            best = int(np.argmax(mean))
            conf = float(mean[best])
            cls = self.classes[best]
            if cls.kind != "none" and conf >= cfg.min_confidence:
                if cls != self._named:
                    self._named = cls
                    events.append(self._event("fault", time_usec, score, cls.kind, cls, conf))
                    self._alerted = True
            elif not self._alerted:
                vetoed = best == self._none and conf >= cfg.veto_confidence
                if fired and (self._above_run >= cfg.persist_windows or not (vetoed or within)):
                    events.append(self._event("anomaly", time_usec, score, "unknown", None, conf))
                    self._alerted = True
        if self._alerted:
            self.state = ALERT
        if self._below_run >= cfg.clear_windows:
            if self._alerted:
                events.append(self._event("clear", time_usec, score, None, None, None))
            self.reset()
        return events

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
