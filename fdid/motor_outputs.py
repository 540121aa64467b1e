"""The vehicle's motor outputs beside its IMU: decoded, scaled to 0..1 per motor, and paired with
IMU samples in vehicle time (issue "Motor outputs"; SPEC.md, "Motor outputs").

``SERVO_OUTPUT_RAW`` (port 0) carries pulse widths in µs with a uint32 ``time_usec`` that wraps
every 71.6 minutes; ``ACTUATOR_OUTPUT_STATUS`` (PX4) carries its outputs as floats with a uint64
``time_usec`` (pulse widths in µs for PWM ESCs, as PX4's ``actuator_outputs``). Which output
drives which motor and the PWM range come from the configuration (default: outputs 1-4 are
motors 1-4, 1000-2000 µs, as ArduPilot's ``SERVOn_FUNCTION`` 33-36 and PX4's Quad-X). An IMU
sample is paired with the latest outputs at or before it; outputs older than ``stale_s`` count as
missing.
"""

from __future__ import annotations

import math
import struct
from bisect import bisect_right
from collections import deque
from dataclasses import dataclass

import numpy as np

WRAP_USEC = 1 << 32  # SERVO_OUTPUT_RAW.time_usec is a uint32
PLAUSIBLE_PWM_US = (500.0, 2500.0)  # beyond these a pulse width is not a motor command


class OutputDecodeError(ValueError):
    """An output message whose motor values are not usable (NaN, out of range, not configured)."""


class OutputIdle(OutputDecodeError):
    """A motor output of 0 µs: not driven (disarmed with ``MOT_SAFE_DISARM``, or not yet set up),
    which is no bad input but no command either."""


@dataclass(frozen=True, slots=True)
class OutputSample:
    """The motor commands at vehicle ``time_usec``, 0 (min) .. 1 (max) per motor 1..n."""

    time_usec: int
    motors: tuple[float, ...]
    source: str


@dataclass(frozen=True)
class OutputMap:
    """Output channel (1-based) of each motor 1..n, and the PWM range of the ESCs."""

    channels: tuple[int, ...] = (1, 2, 3, 4)
    pwm_min_us: float = 1000.0
    pwm_max_us: float = 2000.0

    def __post_init__(self) -> None:
        if not self.pwm_max_us > self.pwm_min_us:
            raise ValueError("pwm_max_us must be above pwm_min_us")
        if not self.channels or min(self.channels) < 1:
            raise ValueError("output channels are numbered from 1")

    def scale(self, pulses_us: list[float] | tuple[float, ...], source: str) -> tuple[float, ...]:
        """Pulse widths of all outputs → each motor's command in 0..1 (clipped); an
        OutputDecodeError when a motor's output is missing, NaN or no plausible pulse."""
        lo, hi = self.pwm_min_us, self.pwm_max_us
        out = []
        for ch in self.channels:
            if ch > len(pulses_us):
                raise OutputDecodeError(f"{source}: no output {ch}")
            v = float(pulses_us[ch - 1])
            if v == 0:
                raise OutputIdle(f"{source}: output {ch} is not driven (0)")
            if not math.isfinite(v) or not PLAUSIBLE_PWM_US[0] <= v <= PLAUSIBLE_PWM_US[1]:
                raise OutputDecodeError(f"{source}: output {ch} = {v!r} is not a motor pulse")
            out.append(min(1.0, max(0.0, (v - lo) / (hi - lo))))
        return tuple(out)


def unwrap_usec(time32_usec: int, reference_usec: int) -> int:
    """A uint32 µs time on the 64-bit clock of ``reference_usec`` (the IMU's, the same boot
    clock): the value congruent to it mod 2³² nearest to the reference."""
    base = reference_usec - (reference_usec % WRAP_USEC)
    t = base + (time32_usec % WRAP_USEC)
    if t - reference_usec > WRAP_USEC // 2:
        t -= WRAP_USEC
    elif reference_usec - t > WRAP_USEC // 2:
        t += WRAP_USEC
    return t


def from_servo_output_raw(msg: object, omap: OutputMap, reference_usec: int) -> OutputSample:
    """A pymavlink SERVO_OUTPUT_RAW of port 0 → OutputSample (its time unwrapped against the
    latest IMU time)."""
    pulses = [getattr(msg, f"servo{k}_raw", 0) or 0 for k in range(1, 17)]
    return _servo(int(msg.time_usec), int(msg.port), pulses, omap, reference_usec)  # type: ignore[attr-defined]


def from_actuator_output_status(msg: object, omap: OutputMap) -> OutputSample:
    """A pymavlink ACTUATOR_OUTPUT_STATUS → OutputSample (only the ``active`` outputs count)."""
    return _actuator(int(msg.time_usec), int(msg.active), list(msg.actuator), omap)  # type: ignore[attr-defined]


SERVO_OUTPUT_RAW_ID, ACTUATOR_OUTPUT_STATUS_ID = 36, 375
# the messages that carry motor outputs, in order of preference
OUTPUT_MESSAGES = {
    SERVO_OUTPUT_RAW_ID: "SERVO_OUTPUT_RAW",
    ACTUATOR_OUTPUT_STATUS_ID: "ACTUATOR_OUTPUT_STATUS",
}
# the wire layouts (MAVLink 2 drops trailing zero bytes: padded back before unpacking)
_SERVO_WIRE = struct.Struct("<I8HB8H")  # time_usec, servo1-8, port, servo9-16 (extensions)
_ACTUATOR_WIRE = struct.Struct("<QI32f")  # time_usec, active, actuator[32]


def from_frame(
    frame: bytes, msg_id: int, mavlink1: bool, omap: OutputMap, reference_usec: int
) -> OutputSample:
    """One whole, CRC-checked frame of SERVO_OUTPUT_RAW or ACTUATOR_OUTPUT_STATUS → OutputSample,
    read straight from its bytes (the daemon's path: as the IMU's, no message object); the same
    result as :func:`from_servo_output_raw` / :func:`from_actuator_output_status`."""
    head = 6 if mavlink1 else 10
    payload = frame[head : head + frame[1]]
    if msg_id == SERVO_OUTPUT_RAW_ID:
        size = _SERVO_WIRE.size
        t32, *rest = _SERVO_WIRE.unpack((payload + bytes(size))[:size])
        return _servo(t32, rest[8], rest[:8] + rest[9:], omap, reference_usec)
    if msg_id == ACTUATOR_OUTPUT_STATUS_ID:
        size = _ACTUATOR_WIRE.size
        t, active, *values = _ACTUATOR_WIRE.unpack((payload + bytes(size))[:size])
        return _actuator(t, active, values, omap)
    raise OutputDecodeError(f"message id {msg_id} carries no motor outputs")


def _servo(t32: int, port: int, pulses: list, omap: OutputMap, reference_usec: int) -> OutputSample:
    if port != 0:
        raise OutputDecodeError(f"SERVO_OUTPUT_RAW: port {port} (outputs 1-16 are port 0)")
    t = unwrap_usec(t32, reference_usec)
    return OutputSample(t, omap.scale(pulses, "SERVO_OUTPUT_RAW"), "SERVO_OUTPUT_RAW")


def _actuator(t: int, active: int, values: list, omap: OutputMap) -> OutputSample:
    name = "ACTUATOR_OUTPUT_STATUS"
    return OutputSample(int(t), omap.scale(values[: int(active)], name), name)


class OutputAligner:
    """Output samples in, the one to pair with an IMU time out (``at``).

    Duplicates (same time) and late ones (older than the newest kept by more than the buffer)
    are counted and dropped; out-of-order ones within the buffer are placed where they belong,
    so jitter between the two streams does not matter."""

    def __init__(self, stale_s: float = 0.1, keep: int = 64) -> None:
        self.stale_us = int(stale_s * 1e6)
        self._times: deque[int] = deque(maxlen=keep)
        self._samples: deque[OutputSample] = deque(maxlen=keep)
        self.duplicates = 0
        self.late = 0

    def push(self, s: OutputSample) -> None:
        times = self._times
        if times and s.time_usec <= times[-1]:
            if s.time_usec in times:
                self.duplicates += 1
                return
            if s.time_usec < times[0]:
                self.late += 1
                return
            if len(times) == times.maxlen:
                times.popleft()
                self._samples.popleft()
            k = bisect_right(times, s.time_usec)  # jitter: put it where it belongs
            times.insert(k, s.time_usec)
            self._samples.insert(k, s)
            return
        times.append(s.time_usec)
        self._samples.append(s)

    def at(self, time_usec: int) -> OutputSample | None:
        """The latest outputs at or before ``time_usec``, None if none or staler than the
        limit (the IMU path never waits for them)."""
        times = self._times
        k = bisect_right(times, time_usec)
        if k == 0:
            return None
        s = self._samples[k - 1]
        return s if time_usec - s.time_usec <= self.stale_us else None

    @property
    def newest_usec(self) -> int | None:
        """The time of the newest outputs kept, None if none."""
        return self._times[-1] if self._times else None

    def reset(self) -> None:
        self._times.clear()
        self._samples.clear()


def pair_with_imu(
    imu_usec: np.ndarray, out_usec: np.ndarray, out_motors: np.ndarray, stale_s: float = 0.1
) -> np.ndarray:
    """Batch form of :class:`OutputAligner`: (N,) IMU µs, (K,) output µs, (K, M) commands →
    (N, M) the latest commands at or before each IMU sample, NaN where none or staler than
    ``stale_s``. Duplicate output times keep the first, as the aligner does."""
    n, m = len(imu_usec), out_motors.shape[1] if out_motors.ndim == 2 else 0
    paired = np.full((n, m), np.nan)
    if len(out_usec) == 0 or n == 0:
        return paired
    order = np.argsort(out_usec, kind="stable")
    t, v = out_usec[order], out_motors[order]
    first = np.concatenate([[True], np.diff(t) > 0])
    t, v = t[first], v[first]
    k = np.searchsorted(t, imu_usec, side="right") - 1
    ok = (k >= 0) & (imu_usec - t[np.maximum(k, 0)] <= int(stale_s * 1e6))
    paired[ok] = v[k[ok]]
    return paired


def pair_as_arrived(
    imu_usec: np.ndarray,
    imu_arrival: np.ndarray,
    out_usec: np.ndarray,
    out_arrival: np.ndarray,
    out_motors: np.ndarray,
    stale_s: float = 0.1,
    keep: int = 64,
) -> np.ndarray:
    """:func:`pair_with_imu` as the daemon pairs a recording it reads in order
    (``*_arrival``: each sample's position in it, e.g. its byte offset). While the outputs are
    coming (the newest arrived is fresh at the sample), the daemon holds an IMU sample until
    outputs stamped at or after it arrive or the next IMU sample does, then pairs it with the
    latest outputs at or before its time among those arrived: so an output sent just after the
    IMU samples stamped with its time is paired with them, and one sent a sample later is not.

    Outputs in time and arrival order (the usual case) are paired with arrays; otherwise the
    samples are run through :class:`OutputAligner` in arrival order, as the daemon does."""
    n, m = len(imu_usec), out_motors.shape[1] if out_motors.ndim == 2 else 0
    paired = np.full((n, m), np.nan)
    if len(out_usec) == 0 or n == 0:
        return paired
    stale_us = int(stale_s * 1e6)
    ordered = np.all(np.diff(out_usec) > 0) and np.all(np.diff(out_arrival) > 0)
    if ordered and np.all(np.diff(imu_arrival) > 0):
        before = np.searchsorted(out_arrival, imu_arrival, side="left")  # arrived before each
        newest = np.maximum(before - 1, 0)
        live = (before > 0) & (imu_usec - out_usec[newest] <= stale_us)
        nxt = np.append(imu_arrival[1:], np.iinfo(np.int64).max)  # held until the next sample
        upto = np.where(live, np.searchsorted(out_arrival, nxt, side="left"), before)
        k = np.minimum(np.searchsorted(out_usec, imu_usec, side="right"), upto) - 1
        ok = (k >= 0) & (k >= upto - keep)  # the aligner keeps the latest ``keep``
        ok &= imu_usec - out_usec[np.maximum(k, 0)] <= stale_us
        paired[ok] = out_motors[k[ok]]
        return paired
    return _pair_as_the_daemon(
        imu_usec, imu_arrival, out_usec, out_arrival, out_motors, stale_us, keep, paired
    )


def _pair_as_the_daemon(
    imu_usec: np.ndarray,
    imu_arrival: np.ndarray,
    out_usec: np.ndarray,
    out_arrival: np.ndarray,
    out_motors: np.ndarray,
    stale_us: int,
    keep: int,
    paired: np.ndarray,
) -> np.ndarray:
    """:func:`pair_as_arrived` sample by sample through an :class:`OutputAligner` (out-of-order
    or duplicated outputs): outputs in arrival order up to each IMU sample, then, while they are
    live, up to the first that covers its time or the next IMU sample."""
    aligner = OutputAligner(stale_us / 1e6, keep)
    order = np.argsort(out_arrival, kind="stable")
    imus = np.argsort(imu_arrival, kind="stable")
    j = 0

    def push_next() -> None:
        nonlocal j
        o = order[j]
        aligner.push(OutputSample(int(out_usec[o]), tuple(out_motors[o]), "recording"))
        j += 1

    for q, i in enumerate(imus):
        t = int(imu_usec[i])
        while j < len(order) and out_arrival[order[j]] < imu_arrival[i]:
            push_next()
        newest = aligner.newest_usec
        if newest is not None and t - newest <= stale_us:  # live: held for its outputs
            nxt = imu_arrival[imus[q + 1]] if q + 1 < len(imus) else np.iinfo(np.int64).max
            while (aligner.newest_usec or 0) < t and j < len(order):
                if out_arrival[order[j]] >= nxt:
                    break
                push_next()
        s = aligner.at(t)
        if s is not None:
            paired[i] = s.motors
    return paired
