"""The thrust drop of a window: how far the measured specific force fell against the thrust the
motor commands ask for (issue "Motor outputs"; docs/learning_experiments.md §20).

The accelerometer measures thrust and drag over mass whatever the attitude or the motion, so in
any commanded manoeuvre ``-accel_z`` follows the summed thrust of the commands (through the
rotors' lag), and at a propeller loss it falls by the lost share at once while the commands
have not moved: a diagonal pair's half of the thrust within a sample, a step the networks see
only as a relation between two channel groups. The drop is window-local (nothing carried across
windows, so a gap, a restart or a batch of recorded windows all give the same number):

    ratio_k = -accel_z_k / lag(Σ_i thrust(cmd_i))_k      (k: the window's rows)
    drop    = log(median(ratio, ref_rows from ref_start_row) / mean(ratio, last last_rows))

``thrust`` inverts ArduPilot's thrust curve (``MOT_THST_EXPO``, ``MOT_SPIN_MIN``/``MAX``) and
``lag`` is a first-order lag of the rotors' time constant, started at the window's first row.
Higher means more thrust lost (0: the force follows the commands).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ACCEL_Z, OUTPUTS = 2, (9, 10, 11, 12)  # the channels it reads (fdid.windows.CHANNEL_NAMES)
_FLOOR = 1e-3  # ratios and thrust shares are kept above this (a motor at spin-min, a free fall)


def motor_thrust(commands: np.ndarray, expo: float, spin_min: float, spin_max: float) -> np.ndarray:
    """(..., M) commands 0..1 of the PWM range → (..., M) each motor's thrust in shares of its
    full thrust, by the inverse of ArduPilot's curve (``MOT_THST_EXPO``, ``MOT_SPIN_MIN``,
    ``MOT_SPIN_MAX``)."""
    x = np.clip((commands - spin_min) / (spin_max - spin_min), 0.0, 1.0)
    return (1.0 - expo) * x + expo * x * x


@dataclass(frozen=True)
class ThrustDrop:
    """How the drop is computed (the training vehicle's thrust curve and rotor lag)."""

    tau_s: float = 0.064  # the rotors' time constant about hover
    last_rows: int = 2
    ref_rows: int = 12
    ref_start_row: int = 0  # the reference: ref_rows from this row (0: the window's first)
    expo: float = 0.65  # MOT_THST_EXPO
    spin_min: float = 0.05  # MOT_SPIN_MIN (the simulated F450's; ArduPilot's default is 0.15)
    spin_max: float = 0.95  # MOT_SPIN_MAX

    def check(self, window: int) -> None:
        if not self.tau_s > 0:
            raise ValueError("thrust_tau_s must be positive")
        rows = self.ref_start_row + self.ref_rows + self.last_rows
        if min(self.last_rows, self.ref_rows) < 1 or self.ref_start_row < 0 or rows > window:
            raise ValueError(
                f"thrust rows: 1 ≤ last, 1 ≤ ref, 0 ≤ ref start, start + ref + last ≤ the window "
                f"({window})"
            )
        if not 0.0 <= self.expo <= 1.0 or not 0.0 <= self.spin_min < self.spin_max <= 1.0:
            raise ValueError("thrust curve: expo in 0..1 and 0 ≤ spin_min < spin_max ≤ 1")

    def thrust(self, commands: np.ndarray) -> np.ndarray:
        """(..., M) commands 0..1 of the PWM range → (...) the summed thrust, in shares of one
        motor's full thrust, by the inverse of ArduPilot's curve."""
        return motor_thrust(commands, self.expo, self.spin_min, self.spin_max).sum(axis=-1)

    def lag_weights(self, window: int, rate_hz: float) -> np.ndarray:
        """(window, window) W with ``lag = thrust @ W.T``: row k weighs rows 0..k as the
        first-order lag started at row 0 does."""
        a = 1.0 - np.exp(-1.0 / (rate_hz * self.tau_s))
        w = np.zeros((window, window))
        w[0, 0] = 1.0
        for k in range(1, window):
            w[k] = (1.0 - a) * w[k - 1]
            w[k, k] += a
        return w

    def ratio(
        self, windows: np.ndarray, accel_z: int, outputs: list[int], lag: np.ndarray
    ) -> np.ndarray:
        """(N, W, C) raw windows (``accel_z`` and ``outputs``: their columns) → (N, W) each row's
        ``-accel_z`` over the lagged thrust of the commands; ``lag``: :meth:`lag_weights`."""
        t = self.thrust(windows[:, :, outputs]) @ lag.T  # (N, W) the lagged thrust
        return np.maximum(-windows[:, :, accel_z], _FLOOR) / np.maximum(t, _FLOOR)

    def of_windows(
        self, windows: np.ndarray, accel_z: int, outputs: list[int], lag: np.ndarray
    ) -> np.ndarray:
        """(N, W, C) raw windows (``accel_z`` and ``outputs``: their columns) → (N,) drops;
        ``lag``: :meth:`lag_weights` for W."""
        ratio = self.ratio(windows, accel_z, outputs, lag)
        a = self.ref_start_row
        base = np.median(ratio[:, a : a + self.ref_rows], axis=1)
        end = ratio[:, -self.last_rows :].mean(axis=1)
        return np.log(base) - np.log(end)


class WindowDrop:
    """The drop of one bundle's windows: its columns and lag found once, then one call per window
    (the daemon asks it only on calm windows and where the evidence is above ``thrust_evidence``:
    about 90 µs a window on the 2-core development machine, most of it the median)."""

    def __init__(self, cfg: ThrustDrop, channels: list[int], window: int, rate_hz: float) -> None:
        missing = [c for c in (ACCEL_Z, *OUTPUTS) if c not in channels]
        if missing:
            raise ValueError("the thrust drop needs accel z and the four motor outputs as channels")
        cfg.check(window)
        self.cfg = cfg
        self.accel_z = channels.index(ACCEL_Z)
        self.outputs = [channels.index(c) for c in OUTPUTS]
        self.lag = cfg.lag_weights(window, rate_hz)

    def __call__(self, windows: np.ndarray) -> np.ndarray:
        """(N, W, C) raw windows → (N,) drops."""
        return self.cfg.of_windows(windows, self.accel_z, self.outputs, self.lag)
