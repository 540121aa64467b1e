"""The command trim: how far one motor's command has stood above the others' for seconds (issue
"Motor outputs"; docs/learning_experiments.md §24).

A motor that lost part of its thrust (a chipped or cracked propeller, a weak motor) makes the
autopilot's controller hold that motor's command higher than the others' for as long as the
vehicle flies, to keep the attitude; a manoeuvre asks for an asymmetry too, but only for as long
as it accelerates. So each motor's command minus the four's mean, low-passed over seconds,
separates a loss of 30-50 % of one motor's thrust, which the classifier's 250-ms windows cannot
tell from normal flight, from the hardest normal manoeuvres:

    d_k(row) = cmd_k(row) - mean_i cmd_i(row)             (commands 0..1 of the PWM range)
    s_k      = first-order low-pass of d_k, time constant tau_s, from 0 when the decision starts
    trim     = max_k s_k,  its motor = argmax_k s_k

The filter sees each grid row once: a window passes the rows that are new since the window
before it (the last ``stride`` rows), so that the daemon, ``fdid replay`` and the batch
evaluation agree. Rows with a missing command are skipped.
"""

from __future__ import annotations

import math

import numpy as np

OUTPUTS = (9, 10, 11, 12)  # the four motor commands (fdid.windows.CHANNEL_NAMES)
SQRT_3_4 = math.sqrt(0.75)  # |e_k - 1/4| of a pattern with one motor alone above the others


def _alpha(tau_s: float, rate_hz: float) -> float:
    return 1.0 - math.exp(-1.0 / (rate_hz * tau_s))


class TrimFilter:
    """The streaming trim of one decision (started afresh with it)."""

    def __init__(self, tau_s: float, rate_hz: float) -> None:
        if not tau_s > 0 or not rate_hz > 0:
            raise ValueError("the trim needs tau_s > 0 and a positive rate")
        self.tau_s = tau_s
        self._a = _alpha(tau_s, rate_hz)
        self._s = [0.0, 0.0, 0.0, 0.0]  # plain floats: a window's update is a few µs

    @property
    def state(self) -> np.ndarray:
        """(4,) each motor's filtered deviation from the four's mean."""
        return np.array(self._s)

    def update(self, commands: np.ndarray) -> float:
        """(R, 4) the new rows' commands → the trim after them."""
        a, s = self._a, self._s
        for c0, c1, c2, c3 in np.asarray(commands, np.float64).tolist():
            m = (c0 + c1 + c2 + c3) * 0.25
            if m != m:  # a missing command (NaN): the row is skipped
                continue
            s[0] += a * (c0 - m - s[0])
            s[1] += a * (c1 - m - s[1])
            s[2] += a * (c2 - m - s[2])
            s[3] += a * (c3 - m - s[3])
        return max(s)

    @property
    def motor(self) -> int:
        """The motor (1-4) whose command stands highest."""
        return self._s.index(max(self._s)) + 1

    @property
    def confidence(self) -> float:
        """How much the pattern is one motor alone above the others: the cosine between the
        filtered deviations and that motor's ideal pattern (1: the other three equal)."""
        norm = math.sqrt(sum(v * v for v in self._s))
        if norm == 0.0:
            return 0.0
        return max(0.0, min(1.0, max(self._s) / (norm * SQRT_3_4)))


def trim_series(new_rows: np.ndarray, tau_s: float, rate_hz: float) -> np.ndarray:
    """(N, R, 4) each window's new rows' commands, in order → (N,) the trim after each window,
    as :class:`TrimFilter` gives it window by window (one decision over the N windows)."""
    from scipy.signal import lfilter  # batch work only: the daemon never loads scipy.signal

    rows = np.asarray(new_rows, np.float64)
    n, r = rows.shape[:2]
    if n == 0:
        return np.zeros(0)
    flat = rows.reshape(n * r, 4)
    ok = ~np.isnan(flat).any(axis=1)
    d = flat[ok] - flat[ok].mean(axis=1, keepdims=True)
    a = _alpha(tau_s, rate_hz)
    s_ok = lfilter([a], [1.0, -(1.0 - a)], d, axis=0)  # from 0, as the streaming filter
    s = np.zeros((n * r, 4))
    # a skipped row leaves the state as it was: carry the last filtered row forward
    pos = np.cumsum(ok) - 1  # each row's latest filtered row (-1: none yet, the state is 0)
    have = pos >= 0
    s[have] = s_ok[pos[have]]
    return s.reshape(n, r, 4)[:, -1, :].max(axis=1)


def new_rows(windows: np.ndarray, stride: int, columns: list[int]) -> np.ndarray:
    """(N, W, C) windows → (N, stride, 4) the commands of each window's last ``stride`` rows
    (the rows the window added to the one before it, at the daemon's stride)."""
    return np.asarray(windows)[:, -stride:, :][:, :, columns]
