"""``fdid replay --plot``: one figure of a replayed flight that a crash investigator can read on a
laptop screen.

Top to bottom, on one vehicle-time axis (seconds since the autopilot booted, as the replay's
summary prints them): the accelerometer and gyroscope channels the models read (SI, as logged),
the autoencoder's Mahalanobis score and the classifier's fault evidence per window against their
thresholds, with the armed and airborne spans shaded, every event the replay emitted (with its
STATUSTEXT) and the label's onset where a label sits beside the file. The per-window score and
evidence come from the batch evaluation path (:func:`fdid.evaluation.flights.evaluate_flight`:
the same bundle, windows and decision logic as the daemon); the events from the replay itself.

matplotlib is no runtime dependency: :func:`require_matplotlib` says how to install it. Every
artist drawn carries a ``gid`` (``imu:accel_x``, ``score``, ``threshold:detector``,
``event:fault``, ``span:airborne``, ``onset``, ...) so that tests can read back what was drawn.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fdid.errors import ConfigError, DataError, MissingDependencyError
from fdid.events import Event

log = logging.getLogger(__name__)

Spans = list[tuple[int, int | None]]
IMU_GROUPS = (  # (channel indices, title, y label, axis names)
    ((0, 1, 2), "Accelerometer (specific force, body FRD)", "accel (m/s²)", "xyz"),
    ((3, 4, 5), "Gyroscope (body rates, FRD)", "gyro (rad/s)", "pqr"),
    ((6, 7, 8), "Magnetometer", "mag (gauss)", "xyz"),
)
EVENT_COLOURS = {"anomaly": "tab:orange", "fault": "tab:red", "clear": "tab:green"}
STREAM_COLOUR = "tab:blue"
SPAN_COLOURS = {"armed": "0.55", "airborne": "tab:green"}
STRIP_ROWS = 4  # event texts are staggered over this many rows
FIG_SIZE_IN = (13.0, 9.0)  # 1430 × 990 px at FIG_DPI: fits a laptop screen
FIG_DPI = 110
EVIDENCE_FLOOR_BELOW = 15.0  # the evidence axis shows at most this far below the lower threshold


def require_matplotlib() -> None:
    """Fail with an install hint (a one-line error, exit 2), not an ImportError."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise MissingDependencyError(
            "--plot needs matplotlib, which fdid's runtime does not install: "
            "pip install matplotlib (or the 'dev'/'train' extra)"
        ) from None


@dataclass
class PlotInput:
    """What the figure shows, all times vehicle µs."""

    title: str
    imu_time_usec: np.ndarray  # (N,) the IMU source replayed, as logged
    imu_values: np.ndarray  # (N, 9) SI
    channels: list[int]  # the model's channels (indices into the 9)
    armed: Spans | None = None
    airborne: Spans | None = None  # where the daemon's gate is open (armed and airborne)
    window_end_usec: np.ndarray | None = None  # (W,) window end times
    scores: np.ndarray | None = None  # (W,) autoencoder Mahalanobis scores
    evidence: np.ndarray | None = None  # (W,) classifier fault evidence (log-odds)
    threshold: float | None = None
    fault_threshold: float | None = None
    slow_threshold: float | None = None
    events: list[Event] = field(default_factory=list)
    onset_usec: int | None = None
    onset_text: str = ""
    not_scored: str | None = None  # why there are no scores (e.g. IMU too slow)


def label_note(label: dict[str, Any]) -> tuple[int | None, str]:
    """The label's onset (vehicle µs, or None) and a short text of what it says."""
    if label.get("unlabelled"):
        return None, "no label (taken as a normal flight)"
    fault = label.get("fault") or {}
    pf = label.get("persistent_fault")
    if pf:
        motors = "+".join(str(m) for m in pf.get("motors", []))
        when = "whole flight" if pf.get("whole_flight") else "persistent"
        return label.get("normal_until_usec"), f"label: {pf.get('kind')} M{motors} ({when})"
    if fault.get("kind", "none") == "none":
        return None, "label: normal flight"
    text = fault.get("label") or f"{fault.get('kind')} {fault.get('motors')}"
    return fault.get("onset_time_usec"), f"label: {fault.get('kind')} {text}"


def draw(inp: PlotInput, from_s: float | None = None, to_s: float | None = None) -> Any:
    """The figure (a :class:`matplotlib.figure.Figure`), zoomed to ``from_s``..``to_s`` (vehicle
    seconds; None: the recording's start or end)."""
    require_matplotlib()
    from matplotlib.figure import Figure

    t_imu = inp.imu_time_usec / 1e6
    if len(t_imu) == 0:
        raise DataError("--plot: the recording has no IMU samples to draw")
    lo = float(t_imu[0]) if from_s is None else from_s
    hi = float(t_imu[-1]) if to_s is None else to_s
    if hi <= lo:
        raise ConfigError(f"--from {lo:g} must be before --to {hi:g} (vehicle seconds)")
    sel = (t_imu >= lo) & (t_imu <= hi)
    if not np.any(sel):
        raise ConfigError(
            f"--from/--to: no IMU samples between {lo:g} and {hi:g} s; the recording spans "
            f"{t_imu[0]:.3f}-{t_imu[-1]:.3f} s of vehicle time"
        )
    groups = [g for g in IMU_GROUPS if any(c in inp.channels for c in g[0])]
    fig = Figure(figsize=FIG_SIZE_IN, dpi=FIG_DPI, layout="constrained")
    ratios = [1.1] + [3] * len(groups) + [2, 2]
    axes = fig.subplots(len(ratios), 1, sharex=True, height_ratios=ratios)
    fig.suptitle(inp.title, fontsize=11)
    for ax, (chans, title, ylabel, names) in zip(axes[1:], groups, strict=False):
        for c, name in zip(chans, names, strict=True):
            if c in inp.channels:
                kind = ylabel.split()[0]
                ax.plot(
                    t_imu[sel], inp.imu_values[sel, c], lw=0.6, label=name, gid=f"imu:{kind}_{name}"
                )
        ax.set_title(title, fontsize=10, loc="left")
        ax.set_ylabel(ylabel)
        ax.legend(loc="upper right", fontsize=8, ncol=3)
    _score_axis(axes[-2], inp, lo, hi)
    _evidence_axis(axes[-1], inp, lo, hi)
    axes[-1].set_xlabel("vehicle time (s since boot)")
    axes[-1].set_xlim(lo, hi)
    for ax in axes:
        _spans(ax, inp, lo, hi)
        _events(ax, inp, lo, hi)
    _event_strip(axes[0], inp, lo, hi)
    return fig


def _event_strip(ax: Any, inp: PlotInput, lo: float, hi: float) -> None:
    """The top strip: each event's STATUSTEXT beside its line (staggered in rows so that close
    events stay legible), the label's onset, and the legend of colours and spans."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    ax.set_title(
        "Events the replay emitted (STATUSTEXT; dotted: withheld, not sent) and the label",
        fontsize=10,
        loc="left",
    )
    ax.set_yticks([])
    ax.set_ylim(0, 1)
    marks = [(e.time_usec, _event_text(e), _colour(e), f"event_text:{e.event}") for e in inp.events]
    if inp.onset_usec is not None:
        marks.append((inp.onset_usec, inp.onset_text, "k", "onset_text"))
    shown = sorted((m for m in marks if lo <= m[0] / 1e6 <= hi), key=lambda m: m[0])
    for k, (t_usec, text, colour, gid) in enumerate(shown):
        ax.text(
            t_usec / 1e6,
            0.82 - 0.24 * (k % STRIP_ROWS),
            " " + text,
            va="center",
            ha="left",
            fontsize=8,
            color=colour,
            clip_on=True,
            bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.75, "pad": 0.5},
            gid=gid,
        )
    if not shown:
        ax.text(0.5, 0.5, "no events here", transform=ax.transAxes, ha="center", fontsize=8)
    kinds = (*EVENT_COLOURS.items(), ("stream", STREAM_COLOUR))
    handles: list[Any] = [Line2D([], [], color=c, label=e) for e, c in kinds]
    handles.append(Line2D([], [], color="k", ls="--", label="label onset"))
    if inp.armed:
        handles.append(Patch(color=SPAN_COLOURS["armed"], alpha=0.25, label="armed"))
    if inp.airborne:
        handles.append(
            Patch(color=SPAN_COLOURS["airborne"], alpha=0.25, label="armed and airborne: alerts on")
        )
    ax.figure.legend(
        handles=handles, loc="outside lower center", ncol=len(handles), fontsize=8, frameon=False
    )


def _score_axis(ax: Any, inp: PlotInput, lo: float, hi: float) -> None:
    ax.set_title("Detector: autoencoder Mahalanobis score per window", fontsize=10, loc="left")
    ax.set_ylabel("score (log)")
    if inp.scores is None or inp.window_end_usec is None:
        _no_scores(ax, inp)
        return
    t = inp.window_end_usec / 1e6
    sel = (t >= lo) & (t <= hi)
    from matplotlib.ticker import LogLocator, NullFormatter, ScalarFormatter

    ax.semilogy(t[sel], np.maximum(inp.scores[sel], 1e-2), lw=0.7, color="k", gid="score")
    ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_major_formatter(ScalarFormatter())
    ax.yaxis.set_minor_formatter(NullFormatter())
    if inp.threshold is not None:
        ax.axhline(
            inp.threshold,
            color="tab:red",
            ls="--",
            lw=1,
            label=f"threshold {inp.threshold:.2f}",
            gid="threshold:detector",
        )
    ax.legend(loc="upper right", fontsize=8)


def _evidence_axis(ax: Any, inp: PlotInput, lo: float, hi: float) -> None:
    ax.set_title("Classifier: fault evidence per window", fontsize=10, loc="left")
    ax.set_ylabel("log-odds fault : none")
    if inp.evidence is None or inp.window_end_usec is None:
        _no_scores(ax, inp, "the bundle's classifier is no trigger")
        return
    t = inp.window_end_usec / 1e6
    sel = (t >= lo) & (t <= hi)
    ax.plot(t[sel], inp.evidence[sel], lw=0.7, color="k", gid="evidence")
    levels = [
        (inp.fault_threshold, "--", "threshold", "threshold:fault"),
        (inp.slow_threshold, ":", "slow threshold", "threshold:slow"),
    ]
    for level, ls, what, gid in levels:
        if level is not None:
            ax.axhline(level, color="tab:red", ls=ls, lw=1, label=f"{what} {level:.2f}", gid=gid)
    present = [lv for lv, *_ in levels if lv is not None]
    if present and np.any(sel):
        floor = min(present) - EVIDENCE_FLOOR_BELOW
        top = max(float(np.max(inp.evidence[sel])), max(present)) + 1.0
        ax.set_ylim(max(floor, float(np.min(inp.evidence[sel])) - 1.0), top)
    ax.legend(loc="upper right", fontsize=8)


def _no_scores(ax: Any, inp: PlotInput, default: str = "no windows") -> None:
    ax.set_yscale("linear")
    ax.text(
        0.5,
        0.5,
        f"not scored: {inp.not_scored or default}",
        transform=ax.transAxes,
        ha="center",
        va="center",
        fontsize=9,
        gid="not_scored",
    )


def _spans(ax: Any, inp: PlotInput, lo: float, hi: float) -> None:
    """Armed (grey) and alerting (armed and airborne: green) spans, clipped to the view."""
    for spans, what in ((inp.armed, "armed"), (inp.airborne, "airborne")):
        for a, b in spans or []:
            x0, x1 = max(a / 1e6, lo), min(hi if b is None else b / 1e6, hi)
            if x1 > x0:
                ax.axvspan(x0, x1, color=SPAN_COLOURS[what], alpha=0.12, lw=0, gid=f"span:{what}")


def _events(ax: Any, inp: PlotInput, lo: float, hi: float) -> None:
    for ev in inp.events:
        t = ev.time_usec / 1e6
        if lo <= t <= hi:
            withheld = "withheld" in (ev.detail or {})
            ax.axvline(
                t, color=_colour(ev), lw=1.0, ls=":" if withheld else "-", gid=f"event:{ev.event}"
            )
    if inp.onset_usec is not None and lo <= inp.onset_usec / 1e6 <= hi:
        ax.axvline(inp.onset_usec / 1e6, color="k", ls="--", lw=1.2, gid="onset")


def _colour(ev: Event) -> str:
    return EVENT_COLOURS.get(ev.event, STREAM_COLOUR)


def _event_text(ev: Event) -> str:
    """The event's STATUSTEXT, and why it was not sent where it was withheld."""
    from fdid.daemon.outputs import statustext

    text = statustext(ev)[1]
    why = (ev.detail or {}).get("withheld")
    return f"{text} [withheld: {why}]" if why else text


def write(fig: Any, out: Path) -> None:
    """Save the figure as PNG (the folder must exist); a one-line error where it cannot."""
    try:
        fig.savefig(out, dpi=FIG_DPI)
    except OSError as e:
        raise DataError(f"--plot {out}: cannot write ({e.strerror})") from None
    log.info("figure written to %s", out)


def build_input(
    rec: Any,
    source: str,
    bundle: Any,
    events: list[Event],
    gate: bool = True,
    not_scored: str | None = None,
) -> PlotInput:
    """Everything the figure shows for one recording (:class:`fdid.recording.Recording`) and
    its IMU ``source`` (the one the replay read): its samples, spans and label, the events the
    replay emitted, and, unless ``not_scored`` says why not, every window's score and evidence
    from :func:`~fdid.evaluation.flights.evaluate_flight` (``gate``: as the daemon's default,
    the decision starting afresh at each take-off)."""
    from fdid.dataset import FlightData, _read_label, list_flights
    from fdid.evaluation.flights import evaluate_flight
    from fdid.resample import resample_array

    series = rec.imu(source)
    spans = rec.gate_spans(source)
    label_path = list_flights(rec.path)[0][1]
    label = _read_label(label_path)
    onset, note = label_note(label)
    kind = {"bin": "ArduPilot dataflash", "ulg": "PX4 ULog", "tlog": "MAVLink tlog"}[rec.kind]
    rate = rec.rate_hz(source)
    title = f"{rec.path.name}  ·  {kind}  ·  IMU {series.source} {rate:.1f} Hz  ·  {note}"
    inp = PlotInput(
        title=title,
        imu_time_usec=series.time_usec,
        imu_values=series.values,
        channels=list(bundle.channels),
        armed=rec.armed,
        airborne=spans,
        events=list(events),
        onset_usec=onset,
        onset_text=note.removeprefix("label: ") + " (label)",
        not_scored=not_scored,
        threshold=bundle.threshold,
        fault_threshold=bundle.fault_threshold,
        slow_threshold=bundle.slow_threshold,
    )
    if not_scored is not None:
        return inp
    t, v, seg = resample_array(series.time_usec, series.values, bundle.rate_hz)
    flight = FlightData(
        name=rec.path.stem,
        campaign=rec.path.parent.name,
        label=label,
        time_usec=t,
        values=v.astype(np.float32),
        segment=seg,
        tlog=rec.path,
        spans=tuple(spans),
    )
    out = evaluate_flight(bundle, flight, gate=gate)
    if len(out.end_usec) == 0:
        inp.not_scored = "too short for one window"
        return inp
    inp.window_end_usec, inp.scores, inp.evidence = out.end_usec, out.scores, out.evidence
    return inp
