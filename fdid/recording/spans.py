"""Spans of vehicle time (armed, airborne, the daemon's gate) from the state changes a log
records. A span is ``(start_usec, end_usec)``, end None while it lasts to the end of the log."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

Spans = list[tuple[int, int | None]]


def spans_of_changes(changes: Iterable[tuple[int, bool]], initial: bool, start_usec: int) -> Spans:
    """The spans where a state is true, from its (µs, new state) changes in time order and its
    state at ``start_usec`` (the start of the log). Repeated states change nothing."""
    out: Spans = []
    since: int | None = start_usec if initial else None
    for t, state in sorted(changes, key=lambda c: c[0]):
        if state and since is None:
            since = int(t)
        elif not state and since is not None:
            if int(t) > since:
                out.append((since, int(t)))
            since = None
    if since is not None:
        out.append((since, None))
    return out


def initial_state(changes: list[tuple[int, bool]], default: bool) -> bool:
    """A log that starts in a state says so only by its first change leaving it: the state
    before the first change is its opposite; with no change at all, ``default``."""
    if not changes:
        return default
    return not sorted(changes, key=lambda c: c[0])[0][1]


def intersect(a: Spans, b: Spans) -> Spans:
    """Where both span lists are true."""
    big = np.iinfo(np.int64).max
    out: Spans = []
    for a0, a1 in a:
        for b0, b1 in b:
            lo, hi = max(a0, b0), min(big if a1 is None else a1, big if b1 is None else b1)
            if hi > lo:
                out.append((lo, None if hi == big else hi))
    return sorted(out)


def gate_spans(
    armed: Spans | None, airborne: Spans | None, time_usec: np.ndarray, landed_wait_s: float
) -> Spans:
    """Where the daemon's gate is open (:meth:`fdid.daemon.vehicle.Vehicle.flying`): armed and
    airborne; a log without arming state counts as armed throughout, one without a landed state
    as airborne from ``landed_wait_s`` after its start. Each span is snapped to the samples
    ``time_usec``: from the first at or after it opens to the last before it closes."""
    if len(time_usec) == 0:
        return []
    t0 = int(time_usec[0])
    armed_s = armed if armed is not None else [(t0, None)]
    air = airborne if airborne is not None else [(t0 + round(landed_wait_s * 1e6), None)]
    out: Spans = []
    for a, b in intersect(armed_s, air):
        i = int(np.searchsorted(time_usec, a, side="left"))
        if i >= len(time_usec):
            continue
        if b is None:
            out.append((int(time_usec[i]), None))
            continue
        j = int(np.searchsorted(time_usec, b, side="left")) - 1
        if j >= i:
            out.append((int(time_usec[i]), int(time_usec[j])))
    return out
