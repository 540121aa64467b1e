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
    trim     = max_k s_k,  its motor = argmax_k s_k                  (statistic "motor")

A vehicle that yaws for seconds holds one spinning direction's pair above the other (two motors
up, two down), which the statistic above reads as one motor's trim: a heavy quad with 18"
propellers, whose yaw authority is small, reaches 0.054 in normal `aggressive` flight. A weak
motor cannot hide in yaw: to keep the attitude its command must stand above the others' in roll
and in pitch at once (with its diagonal partner lowered when it saturates, in which case the yaw
is given up). So the statistic "roll_pitch" reads the filtered deviations' roll and pitch
moments and takes the smaller of the two (docs/learning_experiments.md §31):

    roll  = (-s_1 + s_2 + s_3 - s_4) / 2        (left motors M2, M3 against right M1, M4)
    pitch = ( s_1 - s_2 + s_3 - s_4) / 2        (front M1, M3 against rear M2, M4)
    trim  = min(|roll|, |pitch|),  its motor the one on that side in both (signs of roll, pitch)

A yaw pattern, and an offset of the centre of mass (one moment alone), read zero.

The filter sees each grid row once: a window passes the rows that are new since the window
before it (the last ``stride`` rows), so that the daemon, ``fdid replay`` and the batch
evaluation agree. Rows with a missing command are skipped.
"""

from __future__ import annotations

import math

import numpy as np

OUTPUTS = (9, 10, 11, 12)  # the four motor commands (fdid.windows.CHANNEL_NAMES)
SQRT_3_4 = math.sqrt(0.75)  # |e_k - 1/4| of a pattern with one motor alone above the others
STATISTICS = ("motor", "roll_pitch")
# the motor on the side of a (roll > 0, pitch > 0) pair of moments (SPEC's quad X numbering:
# M1 front right, M2 rear left, M3 front left, M4 rear right)
_SIDE_MOTOR = {(False, True): 1, (True, False): 2, (True, True): 3, (False, False): 4}


def _roll_pitch(s: list[float] | np.ndarray) -> tuple[float, float]:
    """The four filtered deviations' (or (4, N) rows of them) roll and pitch moments."""
    return (-s[0] + s[1] + s[2] - s[3]) * 0.5, (s[0] - s[1] + s[2] - s[3]) * 0.5


def _check_statistic(statistic: str) -> None:
    if statistic not in STATISTICS:
        raise ValueError(
            f"unknown trim statistic {statistic!r}: choose from {', '.join(STATISTICS)}"
        )


def _alpha(tau_s: float, rate_hz: float) -> float:
    return 1.0 - math.exp(-1.0 / (rate_hz * tau_s))


class TrimFilter:
    """The streaming trim of one decision (started afresh with it)."""

    def __init__(self, tau_s: float, rate_hz: float, statistic: str = "motor") -> None:
        if not tau_s > 0 or not rate_hz > 0:
            raise ValueError("the trim needs tau_s > 0 and a positive rate")
        _check_statistic(statistic)
        self.tau_s = tau_s
        self.statistic = statistic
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
        if self.statistic == "roll_pitch":
            roll, pitch = _roll_pitch(s)
            return min(abs(roll), abs(pitch))
        return max(s)

    @property
    def motor(self) -> int:
        """The motor (1-4) whose command stands highest ("roll_pitch": on the side of both
        moments)."""
        if self.statistic == "roll_pitch":
            roll, pitch = _roll_pitch(self._s)
            return _SIDE_MOTOR[(roll > 0, pitch > 0)]
        return self._s.index(max(self._s)) + 1

    @property
    def confidence(self) -> float:
        """How much the pattern is one motor alone above the others: the cosine between the
        filtered deviations and that motor's ideal pattern (1: the other three equal);
        "roll_pitch": the smaller moment over the larger (1: both equal, as one motor gives)."""
        if self.statistic == "roll_pitch":
            roll, pitch = (abs(v) for v in _roll_pitch(self._s))
            return 0.0 if max(roll, pitch) == 0.0 else min(roll, pitch) / max(roll, pitch)
        norm = math.sqrt(sum(v * v for v in self._s))
        if norm == 0.0:
            return 0.0
        return max(0.0, min(1.0, max(self._s) / (norm * SQRT_3_4)))


def trim_series(
    new_rows: np.ndarray, tau_s: float, rate_hz: float, statistic: str = "motor"
) -> np.ndarray:
    """(N, R, 4) each window's new rows' commands, in order → (N,) the trim after each window,
    as :class:`TrimFilter` gives it window by window (one decision over the N windows)."""
    from scipy.signal import lfilter  # batch work only: the daemon never loads scipy.signal

    _check_statistic(statistic)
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
    last = s.reshape(n, r, 4)[:, -1, :]
    if statistic == "roll_pitch":
        roll, pitch = _roll_pitch(last.T)
        return np.minimum(np.abs(roll), np.abs(pitch))
    return last.max(axis=1)


def new_rows(windows: np.ndarray, stride: int, columns: list[int]) -> np.ndarray:
    """(N, W, C) windows → (N, stride, 4) the commands of each window's last ``stride`` rows
    (the rows the window added to the one before it, at the daemon's stride)."""
    return np.asarray(windows)[:, -stride:, :][:, :, columns]
