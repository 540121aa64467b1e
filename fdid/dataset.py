"""Campaign recordings as per-flight arrays, through the daemon's own decoding and resampling.

A campaign folder holds recordings (``.tlog``, ArduPilot ``.bin``, PX4 ``.ulg``: read by
:mod:`fdid.recording`), each with its label ``NAME.json`` beside it (firmware-sim's
``fdid-flight-label/1``); a recording without a label is taken as a normal flight, marked
``unlabelled`` (``FlightData.labelled`` is False) so reports can say so. Decoded, resampled
flights are cached in ``DIR/.fdid-cache/`` keyed by the decoding settings and each recording's
size and mtime, so a second run does not re-parse; a read-only folder (a shared data set: no write
bit in its mode, so not even root writes there) is cached under ``$FDID_CACHE_DIR`` (default
``~/.cache/fdid``) instead, as is every folder where that variable is set.

A real flight's label may say ``persistent_fault`` (e.g. a damaged propeller for the whole flight)
and ``normal_until_usec``: such a flight is no normal flight from then on (from its start, for a
whole-flight fault), and no fault class the models name either.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import re
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fdid.airborne import gate_windows, spans_of_frames
from fdid.classes import FaultClass, class_of_label
from fdid.errors import DataError
from fdid.hover import HoverConfig, hover_relative
from fdid.imu import IMU_SOURCES
from fdid.motor_outputs import PLAUSIBLE_PWM_US, OutputMap, pair_as_arrived, pair_with_imu
from fdid.recording import SUFFIXES, open_recording
from fdid.recording.model import rate_of
from fdid.resample import resample_array
from fdid.tlog import ImuSeries, OutputSeries, imu_of_frames, outputs_of_frames, read_frames
from fdid.windows import (
    anchored_window_ends,
    grid_index,
    needs_outputs,
    reads_hover,
    windows_ending_at,
)

log = logging.getLogger(__name__)
CACHE_DIR = ".fdid-cache"
CACHE_VERSION = 6  # 2: airborne spans; 3: grid past a multiple of its period; 4: outputs;
# 5: a tlog's outputs paired in arrival order; 6: ... with the daemon's hold for them
UNLABELLED = {"fault": {"kind": "none", "motors": []}, "unlabelled": True}
WARMUP_S = 1.0  # the first second of a recording is not used (filters and windows settling)


@dataclass
class FlightData:
    """One recorded flight resampled to the model rate: (M,) µs, (M, 9) SI, (M,) segment; and
    where the recording has them, (M, 4) the motor outputs paired with each IMU sample (0..1, NaN
    where missing or stale), resampled with it as the daemon does."""

    name: str
    campaign: str
    label: dict[str, Any]
    time_usec: np.ndarray
    values: np.ndarray
    segment: np.ndarray
    tlog: Path | None = None  # the recording it was decoded from (.tlog, .bin or .ulg)
    spans: tuple[tuple[int, int | None], ...] | None = None  # its airborne spans, if decoded
    rate_hz: float = 0.0  # the grid's rate; 0: taken from the times
    imu_rate_hz: float | None = None  # the recording's own IMU rate (before resampling), if known
    outputs: np.ndarray | None = None  # (M, 4) motor commands 0..1 beside ``values``, if any
    outputs_source: str | None = None  # the message they came from
    _hover: np.ndarray | None = field(default=None, repr=False, compare=False)  # (M, 4) cached

    @property
    def grid_rate_hz(self) -> float:
        """The rate of the grid the samples lie on (given, or the times' median step)."""
        if self.rate_hz > 0:
            return self.rate_hz
        if len(self.time_usec) < 2:
            return 100.0
        return float(1e6 / np.median(np.diff(self.time_usec)))

    def airborne_spans(self) -> list[tuple[int, int | None]]:
        """Where the daemon's default gate is open in the recording (:mod:`fdid.airborne`):
        found when the flight was decoded, else read from its tlog."""
        if self.spans is not None:
            return list(self.spans)
        if self.tlog is None:
            raise DataError(f"{self.name}: no recording to read the airborne spans from")
        return open_recording(self.tlog, details=False).gate_spans()

    @property
    def labelled(self) -> bool:
        """False for a recording that had no label beside it (taken as normal)."""
        return not self.label.get("unlabelled", False)

    @property
    def fault_class(self) -> FaultClass:
        return class_of_label(self.label["fault"])

    @property
    def onset_usec(self) -> int | None:
        return self.label["fault"].get("onset_time_usec")

    @property
    def impact_usec(self) -> int | None:
        s = self.label.get("impact_s")
        return None if s is None else int(self.label["boot_time_usec"] + s * 1e6)

    @property
    def ground_contact_usec(self) -> int | None:
        """A normal flight's first ground contact outside a landing (a crash), if it had one."""
        s = (self.label.get("stats") or {}).get("ground_contact_s")
        return None if s is None else int(self.label["boot_time_usec"] + s * 1e6)

    @property
    def normal_end_usec(self) -> int | None:
        """Where normal flight ends: the fault's onset, or a crash into the ground (an alert
        then is no false alarm, and the windows are no example of normal flight); None if never."""
        ends = [u for u in (self.onset_usec, self.ground_contact_usec) if u is not None]
        if self.label.get("normal_until_usec") is not None:
            ends.append(int(self.label["normal_until_usec"]))
        elif (self.label.get("persistent_fault") or {}).get("whole_flight"):
            ends.append(int(self.time_usec[0]) if len(self.time_usec) else 0)
        return min(ends) if ends else None

    @property
    def persistent_fault(self) -> dict[str, Any] | None:
        """A fault the label says the flight had throughout (``kind``, ``motors``), if any."""
        return self.label.get("persistent_fault") or None

    @property
    def thrust_factor(self) -> float:
        return float(self.label["fault"].get("thrust_factor", 1.0))

    @property
    def duration_s(self) -> float:
        return float((self.time_usec[-1] - self.time_usec[0]) / 1e6) if len(self.time_usec) else 0.0

    def normal_duration_s(self, spans: list[tuple[int, int | None]] | None = None) -> float:
        """Seconds of normal flight (before any onset or crash), after the warm-up; with
        ``spans`` (vehicle µs, end None: open), only the seconds inside them."""
        if len(self.time_usec) == 0:
            return 0.0
        stop = self.normal_end_usec
        end = int(self.time_usec[-1] if stop is None else min(stop, self.time_usec[-1]))
        lo = int(self.time_usec[0] + WARMUP_S * 1e6)
        if spans is None:
            return max(0.0, (end - lo) / 1e6)
        return sum(max(0, min(end if b is None else b, end) - max(a, lo)) for a, b in spans) / 1e6

    @property
    def has_outputs(self) -> bool:
        return self.outputs is not None

    def channel_values(self, channels: list[int]) -> np.ndarray:
        """(M, C) the ``channels`` (indices into :data:`fdid.windows.CHANNEL_NAMES`; the
        commands less the hover estimate learnt over the flight from the warm-up's end, as the
        daemon does row by row); a DataError when they include the motor outputs and the
        recording has none."""
        if not needs_outputs(channels):
            return self.values[:, channels]
        if self.outputs is None:
            raise DataError(f"{self.name}: the recording has no motor outputs")
        parts = [self.values, self.outputs]
        if reads_hover(channels):
            if self._hover is None:
                # from the warm-up's end, as the daemon's replay starts a second in
                late = self.time_usec >= self.time_usec[0] + WARMUP_S * 1e6
                seen = np.where(late[:, None], self.outputs, np.nan)
                self._hover = hover_relative(seen, self.grid_rate_hz, HoverConfig())
            parts.append(self._hover)
        return np.concatenate(parts, axis=1)[:, channels]

    def windows(
        self, window: int, stride: int, channels: list[int]
    ) -> tuple[np.ndarray, np.ndarray]:
        """(N, window, C) raw windows not crossing a restart or the warm-up; (N,) end µs. They
        end where the daemon's do: at grid rows whose index is a multiple of ``stride``
        (:func:`fdid.windows.anchored_window_ends`). With the motor outputs among ``channels``,
        windows where they are missing or stale (NaN) are left out: the daemon's IMU-only path
        has those."""
        xs, ts = [], []
        t0 = self.time_usec[0] + WARMUP_S * 1e6 if len(self.time_usec) else 0
        rate = self.grid_rate_hz
        allx = self.channel_values(channels)
        for seg in np.unique(self.segment):
            idx = np.flatnonzero(self.segment == seg)
            x = allx[idx]
            t_seg = self.time_usec[idx]
            end = anchored_window_ends(grid_index(t_seg, rate), window, stride)
            w = windows_ending_at(x, end, window)
            t_end = t_seg[end]
            keep = t_seg[end - window + 1] >= t0
            if needs_outputs(channels):
                keep &= ~np.isnan(w).any(axis=(1, 2))
            xs.append(w[keep])
            ts.append(t_end[keep])
        if not xs:
            return np.zeros((0, window, len(channels)), np.float64), np.zeros(0, np.int64)
        return np.concatenate(xs), np.concatenate(ts)

    def sliced(self, start: str | float | None, end: str | float | None) -> FlightData:
        """The part of the flight from ``start`` to ``end``: seconds after its first sample, or
        a share of its duration as ``"60%"``; None: from the start, to the end. Named
        ``NAME@START:END``; airborne spans are clipped to it."""
        if not len(self.time_usec):
            return self
        t0, dur = int(self.time_usec[0]), self.duration_s

        def at(v: str | float | None, default: float) -> float:
            if v is None or v == "":
                return default
            if isinstance(v, str) and v.endswith("%"):
                return dur * float(v[:-1]) / 100.0
            return float(v)

        a, b = at(start, 0.0), at(end, dur)
        if not 0 <= a < b:
            raise DataError(f"{self.name}: the part {start}:{end} is empty ({dur:.1f} s flight)")
        lo, hi = t0 + round(a * 1e6), t0 + round(b * 1e6)
        keep = (self.time_usec >= lo) & (self.time_usec <= hi)
        open_end = end is None or end == ""  # to the recording's end: open spans stay open
        spans = None
        if self.spans is not None:
            spans = tuple(
                (max(x, lo), None if y is None and open_end else min(hi if y is None else y, hi))
                for x, y in self.spans
                if x < hi and (y is None or y > lo)
            )
        return dataclasses.replace(
            self,
            name=f"{self.name}@{'' if start is None else start}:{'' if end is None else end}",
            time_usec=self.time_usec[keep],
            values=self.values[keep],
            segment=self.segment[keep],
            outputs=None if self.outputs is None else self.outputs[keep],
            spans=spans,
            _hover=None,  # learnt afresh from the slice's start
        )

    def normal_runs(
        self, window: int, stride: int, channels: list[int]
    ) -> tuple[list[np.ndarray], float]:
        """The windows thresholds are chosen on, as the daemon alerts by default: normal windows
        lying wholly inside a span where the recording says armed and airborne, one (N, window,
        C) array per span (the daemon's decision starts afresh at each take-off; empty ones are
        left out); and those spans' normal seconds. A flight without its recording counts whole."""
        x, t = self.windows(window, stride, channels)
        runs, seconds = self.normal_run_index(t, window)
        return [x[r] for r in runs], seconds

    def normal_run_index(self, end_usec: np.ndarray, window: int) -> tuple[list[np.ndarray], float]:
        """:meth:`normal_runs` as index arrays into the windows ending at ``end_usec``."""
        t = end_usec
        end = self.normal_end_usec
        normal = t < end if end is not None else np.ones(len(t), bool)
        if self.tlog is None:
            runs = [np.flatnonzero(normal)]
            seconds = self.normal_duration_s()
        else:
            spans = self.airborne_spans()
            span_of = gate_windows(spans, t, (window - 1) / self.grid_rate_hz)
            runs = [np.flatnonzero(normal & (span_of == k)) for k in range(len(spans))]
            seconds = self.normal_duration_s(spans)
        return [r for r in runs if len(r)], seconds


def _cache_key(source: str, rate_hz: float, tlog: Path) -> str:
    st = tlog.stat()
    raw = f"{CACHE_VERSION}|{source}|{rate_hz:.6f}|{st.st_size}|{st.st_mtime_ns}"
    return hashlib.sha256(raw.encode()).hexdigest()[:16]


def _cache_path(rec: Path, source: str, rate_hz: float) -> Path:
    """A tlog's cache file is named by its stem (as it always was), another log's by its whole
    name (``flight.bin`` and ``flight.ulg`` beside each other)."""
    stem = rec.stem if rec.suffix.lower() == ".tlog" else rec.name
    return _cache_dir(rec.parent) / f"{stem}.{_cache_key(source, rate_hz, rec)}.npz"


def _cache_dir(folder: Path) -> Path:
    """``folder/.fdid-cache``, or for a read-only folder (or with ``$FDID_CACHE_DIR`` set) a
    folder of its own, named by its path, under ``$FDID_CACHE_DIR`` (default ~/.cache/fdid)."""
    root = os.environ.get("FDID_CACHE_DIR")
    if root is None and os.access(folder, os.W_OK) and folder.stat().st_mode & 0o222:
        return folder / CACHE_DIR
    base = Path(root) if root else Path.home() / ".cache" / "fdid"
    key = hashlib.sha256(str(folder.resolve()).encode()).hexdigest()[:12]
    return base / f"{folder.resolve().name}-{key}"


def _decode_one(args: tuple[str, str, float]) -> str:
    """Decode one recording into the cache (worker process); returns the cache file path."""
    rec_s, source, rate_hz = args
    tlog = Path(rec_s)
    cache = _cache_path(tlog, source, rate_hz)
    if cache.exists():
        return str(cache)
    omap = _output_map(tlog.with_suffix(".json"))
    outs: OutputSeries | None
    if tlog.suffix.lower() == ".tlog":
        data, frames = read_frames(tlog)  # scanned once for the samples and the gate
        series = imu_of_frames(data, frames, source, tlog)
        spans = spans_of_frames(data, frames, source)
        outs = outputs_of_frames(data, frames, series.system_id, int(series.time_usec[0]), omap)
    else:  # a .bin/.ulg: its own sources; a MAVLink name means the one replay would stream
        rec = open_recording(tlog)
        src = "auto" if source in IMU_SOURCES else source
        series, spans = rec.imu(src), rec.gate_spans(src)
        outs = _recording_outputs(rec, omap)
    values = series.values
    if outs is not None:  # paired with each IMU sample, then resampled with it, as live
        paired = _paired(series, outs)
        values = np.concatenate([values, paired], axis=1)
    t, v, seg = resample_array(series.time_usec, values, rate_hz)
    extra = {} if outs is None else {"outputs": v[:, 9:].astype(np.float32)}
    if outs is not None:
        extra["outputs_source"] = np.array(outs.source)
        v = v[:, :9]
    cache.parent.mkdir(parents=True, exist_ok=True)
    tmp = cache.with_suffix(f".tmp{os.getpid()}.npz")
    span_arr = np.array([(a, -1 if b is None else b) for a, b in spans], np.int64).reshape(-1, 2)
    rate = np.float64(rate_of(series.time_usec))
    np.savez(
        tmp,
        time_usec=t,
        values=v.astype(np.float32),
        segment=seg,
        airborne=span_arr,
        imu_rate_hz=rate,
        **extra,
    )
    os.replace(tmp, cache)
    return str(cache)


def _output_map(label_path: Path) -> OutputMap:
    """The PWM range a flight's label gives (firmware-sim writes it), else the default map."""
    try:
        motors = json.loads(label_path.read_text()).get("motors") or {}
        return OutputMap(
            pwm_min_us=float(motors.get("pwm_min_us", 1000.0)),
            pwm_max_us=float(motors.get("pwm_max_us", 2000.0)),
        )
    except (OSError, ValueError, TypeError, AttributeError):
        return OutputMap()


def _paired(series: ImuSeries, outs: OutputSeries) -> np.ndarray:
    """Each IMU sample's motor outputs as the daemon pairs them reading the recording in order:
    a tlog's in arrival order, each sample held for the outputs stamped with its time until the
    next sample comes (:func:`~fdid.motor_outputs.pair_as_arrived`), a .bin/.ulg's in time order
    (it has no other)."""
    if series.arrival is not None and outs.arrival is not None:
        return pair_as_arrived(
            series.time_usec, series.arrival, outs.time_usec, outs.arrival, outs.motors
        )
    return pair_with_imu(series.time_usec, outs.time_usec, outs.motors)


def _recording_outputs(rec: Any, omap: OutputMap) -> OutputSeries | None:
    """A .bin/.ulg's motor outputs scaled to 0..1 per motor (rows without usable values left
    out), or None."""
    m = rec.motors
    if m is None or m.values.shape[1] < max(omap.channels):
        return None
    cols = m.values[:, [c - 1 for c in omap.channels]].astype(np.float64)
    ok = np.isfinite(cols).all(axis=1)
    if m.unit == "pwm_us":  # as OutputMap.scale: a pulse outside the plausible range is no command
        lo, hi = PLAUSIBLE_PWM_US
        ok &= ((cols >= lo) & (cols <= hi)).all(axis=1)
        cols = np.clip((cols - omap.pwm_min_us) / (omap.pwm_max_us - omap.pwm_min_us), 0, 1)
    if not ok.any():
        return None
    return OutputSeries(m.source, m.time_usec[ok], cols[ok], int((~ok).sum()))


def list_flights(directory: str | Path) -> list[tuple[Path, Path | None]]:
    """(recording, label) pairs of a folder (``.tlog``, ``.bin``, ``.ulg`` in any case), sorted;
    the label is ``NAME.json`` beside the recording, None where there is none. A single
    recording file is a folder of one."""
    d = Path(directory)
    if d.is_file() and d.suffix.lower() in SUFFIXES:
        files = [d]
    elif d.is_dir():
        files = sorted(p for p in d.iterdir() if p.suffix.lower() in SUFFIXES and p.is_file())
    else:
        raise DataError(f"{d}: not a campaign folder or a recording")
    pairs: list[tuple[Path, Path | None]] = []
    for rec in files:
        label = rec.with_suffix(".json")
        pairs.append((rec, label if label.exists() else None))
    if not pairs:
        raise DataError(f"{d}: no recordings (.tlog, .bin, .ulg)")
    unlabelled = [r.name for r, lab in pairs if lab is None]
    if unlabelled:
        more = " ..." if len(unlabelled) > 5 else ""
        log.info(
            "%s: %d recording(s) without a label, taken as normal flights: %s%s",
            d,
            len(unlabelled),
            ", ".join(unlabelled[:5]),
            more,
        )
    return pairs


def load_campaign(
    directory: str | Path,
    rate_hz: float,
    source: str = "auto",
    workers: int | None = None,
    progress: bool = True,
) -> list[FlightData]:
    """Every flight of a campaign, decoded (in parallel, cached) and resampled to ``rate_hz``."""
    pairs = list_flights(directory)
    d = Path(directory)
    d = d.parent if d.is_file() else d
    jobs = [(str(t), source, float(rate_hz)) for t, _ in pairs]
    workers = workers or os.cpu_count() or 1
    todo = [j for j in jobs if not _cached(j)]
    if todo and progress:
        log.info("%s: decoding %d of %d recordings (%d workers)", d, len(todo), len(jobs), workers)
    if len(todo) > 4 and workers > 1:
        with ProcessPoolExecutor(workers) as ex:
            list(ex.map(_decode_one, todo, chunksize=4))
    else:
        for j in todo:
            _decode_one(j)
    campaign = _campaign_id(d)
    return [
        _from_cache(_decode_one(job), tlog, _read_label(label_path), campaign, float(rate_hz))
        for (tlog, label_path), job in zip(pairs, jobs, strict=True)
    ]


def _from_cache(
    cache: str, tlog: Path, label: dict[str, Any], campaign: str, rate_hz: float
) -> FlightData:
    z = np.load(cache)
    spans = tuple((int(a), None if b < 0 else int(b)) for a, b in z["airborne"])
    return FlightData(
        tlog.stem,
        campaign,
        label,
        z["time_usec"],
        z["values"],
        z["segment"],
        tlog,
        spans,
        rate_hz,
        imu_rate_hz=float(z["imu_rate_hz"]) if "imu_rate_hz" in z else None,
        outputs=z.get("outputs"),
        outputs_source=str(z["outputs_source"]) if "outputs_source" in z else None,
    )


def airborne_samples(f: FlightData, skip_s: float = 0.0) -> np.ndarray:
    """(M,) the flight's samples in its airborne spans (past ``skip_s`` of each), before any
    fault's onset and, where it has the motor outputs, with all four commands: the normal
    flight a command model is fitted and thresholded on (fdid torque, fdid calibrate)."""
    t = f.time_usec
    m = np.zeros(len(t), bool)
    for a, b in f.airborne_spans():
        m |= (t >= a + skip_s * 1e6) & (t < (np.inf if b is None else b))
    if f.onset_usec is not None:
        m &= t < f.onset_usec
    if f.outputs is not None:
        m &= ~np.isnan(f.outputs).any(axis=1)
    return m


def at_rate(flight: FlightData, rate_hz: float, source: str = "auto") -> FlightData:
    """The same recording on another grid (decoded once, cached beside the others): the torque
    observer's samples at the IMU's own rate beside the bundle's grid (fdid.torque)."""
    if flight.tlog is None:
        raise DataError(f"{flight.name}: no recording to decode at {rate_hz:g} Hz")
    if flight.rate_hz == rate_hz:
        return flight
    job = (str(flight.tlog), source, float(rate_hz))
    return _from_cache(_decode_one(job), flight.tlog, flight.label, flight.campaign, rate_hz)


SLICE = re.compile(r"^(?P<path>.+)@(?P<a>\d+(?:\.\d+)?%?)?:(?P<b>\d+(?:\.\d+)?%?)?$")


def split_slice(spec: str) -> tuple[str, tuple[str | None, str | None] | None]:
    """``PATH@START:END`` → (PATH, (START, END)); a plain path (or one that exists as
    given) → (path, None). START and END: seconds from the recording's start, or ``60%``."""
    m = SLICE.match(spec)
    if Path(spec).exists() or m is None:
        return spec, None
    return m["path"], (m["a"], m["b"])


def load_logs(
    spec: str,
    rate_hz: float,
    source: str = "auto",
    workers: int | None = None,
    progress: bool = True,
) -> list[FlightData]:
    """:func:`load_campaign` of a folder or a recording, or of part of each of its flights
    (``PATH@START:END``, :meth:`FlightData.sliced`)."""
    path, part = split_slice(spec)
    flights = load_campaign(path, rate_hz, source, workers, progress)
    return flights if part is None else [f.sliced(*part) for f in flights]


def _read_label(path: Path | None) -> dict[str, Any]:
    """A flight's label; none: a normal flight, marked unlabelled. A label whose ``fault`` is
    null (real flights with no onset) counts as no fault."""
    if path is None:
        return json.loads(json.dumps(UNLABELLED))
    try:
        label = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise DataError(f"{path}: unreadable label ({e})") from None
    if not isinstance(label, dict):
        raise DataError(f"{path}: a label must be a JSON object")
    if label.get("fault") is None:
        label["fault"] = {"kind": "none", "motors": []}
    return label


def _cached(job: tuple[str, str, float]) -> bool:
    return _cache_path(Path(job[0]), job[1], job[2]).exists()


def _campaign_id(d: Path) -> str:
    """``seed=N`` of the campaign manifest when there is one, else the folder name."""
    try:
        spec = json.loads((d / "campaign.json").read_text())["spec"]
        return f"seed={spec['seed']}"
    except (OSError, KeyError, json.JSONDecodeError):
        return d.name


def split_flights(
    flights: list[FlightData], val_fraction: float, seed: int
) -> tuple[list[FlightData], list[FlightData]]:
    """Split by flight (never by window), stratified by fault class, reproducibly for a seed."""
    rng = np.random.default_rng(seed)
    by_class: dict[str, list[FlightData]] = {}
    for f in flights:
        by_class.setdefault(f.fault_class.name, []).append(f)
    train, val = [], []
    for name in sorted(by_class):
        group = by_class[name]
        order = rng.permutation(len(group))
        n_val = round(val_fraction * len(group))
        if len(group) >= 2 and n_val == 0 and val_fraction > 0:
            n_val = 1
        for rank, i in enumerate(order):
            (val if rank < n_val else train).append(group[i])
    return train, val
