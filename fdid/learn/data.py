"""Training sets from campaign flights: normal windows for the detector, labelled transition
windows for the classifier. Splits are by flight; window labels follow vehicle time."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from fdid.classes import DEFAULT_CLASSES, FaultClass
from fdid.dataset import FlightData
from fdid.learn.config import DataConfig
from fdid.windows import channel_indices


def normal_windows(
    flights: list[FlightData], cfg: DataConfig, stride: int
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Normal windows (before any onset or crash): all of them (N, W, C) and per flight."""
    ch = channel_indices(cfg.channels)
    per_flight = []
    for f in flights:
        x, t = f.windows(cfg.window, stride, ch)
        end = f.normal_end_usec
        if end is not None:
            x = x[t < end]
        per_flight.append(x)
    c = len(ch)
    allw = np.concatenate(per_flight) if per_flight else np.zeros((0, cfg.window, c))
    return allw, per_flight


def threshold_windows(
    flights: list[FlightData], cfg: DataConfig, stride: int
) -> tuple[list[np.ndarray], float]:
    """The windows that thresholds are chosen on, as the daemon alerts by default: normal
    windows lying wholly inside a span where the recording says armed and airborne, one
    (N, W, C) array per span (the daemon's decision starts afresh at each take-off); and those
    spans' normal flight-hours. A flight without its recording counts whole."""
    ch = channel_indices(cfg.channels)
    runs: list[np.ndarray] = []
    seconds = 0.0
    for f in flights:
        r, sec = f.normal_runs(cfg.window, stride, ch)
        runs += r
        seconds += sec
    return runs, seconds / 3600.0


@dataclass
class ClassifierSet:
    x: np.ndarray  # (N, W, C) raw windows
    y: np.ndarray  # (N,) class index
    delay_s: np.ndarray  # (N,) window end minus onset (0 for "none")


def classifier_windows(
    flights: list[FlightData],
    cfg: DataConfig,
    rng: np.random.Generator,
    classes: tuple[FaultClass, ...] = DEFAULT_CLASSES,
) -> ClassifierSet:
    """Windows ending from onset + ``classify_from_s`` (20 ms) to onset + ``classify_after_s``
    (before impact), at
    ``classify_stride``, labelled with the flight's class; plus a share of normal windows as
    "none"."""
    ch = channel_indices(cfg.channels)
    index = {c: i for i, c in enumerate(classes)}
    xs, ys, ds = [], [], []
    for f in flights:
        cls = f.fault_class
        if cls.kind == "none" or f.onset_usec is None:
            continue
        if cls.kind == "partial" and f.thrust_factor > cfg.partial_max_factor:
            continue
        x, t = f.windows(cfg.window, cfg.classify_stride, ch)
        lo = f.onset_usec + cfg.classify_from_s * 1e6
        hi = f.onset_usec + cfg.classify_after_s * 1e6
        if f.impact_usec is not None:
            hi = min(hi, f.impact_usec)
        keep = (t >= lo) & (t <= hi)
        xs.append(x[keep])
        ys.append(np.full(int(keep.sum()), index[cls]))
        ds.append((t[keep] - f.onset_usec) / 1e6)
    n_fault = sum(len(y) for y in ys)
    normal, _ = normal_windows(flights, cfg, cfg.detector_stride)
    n_none = round(cfg.none_share / max(1e-9, 1 - cfg.none_share) * n_fault)
    if len(normal) and n_none:
        pick = rng.choice(len(normal), size=min(n_none, len(normal)), replace=False)
        xs.append(normal[np.sort(pick)])
        ys.append(np.full(len(pick), index[FaultClass("none")]))
        ds.append(np.zeros(len(pick)))
    if not xs:
        return ClassifierSet(np.zeros((0, cfg.window, len(ch))), np.zeros(0, np.int64), np.zeros(0))
    return ClassifierSet(
        np.concatenate(xs), np.concatenate(ys).astype(np.int64), np.concatenate(ds)
    )


def emphasise_early(cs: ClassifierSet, early_s: float, repeats: int) -> ClassifierSet:
    """The set with each fault window ending within ``early_s`` of onset ``repeats`` more times
    (appended): the classifier's first windows after onset set the delay, and they hold the
    least fault. "No fault" windows are left alone."""
    early = (cs.delay_s > 0) & (cs.delay_s <= early_s)
    if repeats <= 0 or not early.any():
        return cs
    return ClassifierSet(
        np.concatenate([cs.x] + [cs.x[early]] * repeats),
        np.concatenate([cs.y] + [cs.y[early]] * repeats),
        np.concatenate([cs.delay_s] + [cs.delay_s[early]] * repeats),
    )


def namer_windows(
    flights: list[FlightData], cfg: DataConfig, after_s: float, singles: bool
) -> tuple[np.ndarray, np.ndarray]:
    """The partial-loss namer's set: (N, W, C) raw windows ending from onset + 20 ms to onset +
    ``after_s`` of partial losses (no milder than ``cfg.partial_max_factor``) and, with
    ``singles``, of single-motor propeller losses; (N,) the motor, 0 for motor 1 … 3 for 4."""
    motor_of = _namer_motor(singles)
    dc = dataclasses.replace(cfg, classify_after_s=after_s, none_share=0.0)
    keep = namer_flights(flights, singles)
    s = classifier_windows(keep, dc, np.random.default_rng(0))  # no "none" windows: no draws
    y = np.array([motor_of[int(v)] for v in s.y], np.int64)
    return s.x, y


def namer_flights(flights: list[FlightData], singles: bool) -> list[FlightData]:
    """The flights whose fault the namer learns: partial losses (and single-motor losses)."""
    motor_of = _namer_motor(singles)
    return [f for f in flights if DEFAULT_CLASSES.index(f.fault_class) in motor_of]


def _namer_motor(singles: bool) -> dict[int, int]:
    """Class index → the namer's output (motor - 1) for the classes it learns."""
    return {
        k: c.motors[0] - 1
        for k, c in enumerate(DEFAULT_CLASSES)
        if c.kind == "partial" or (singles and c.kind == "prop_loss" and len(c.motors) == 1)
    }
