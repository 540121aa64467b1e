"""``fdid replay FILE``: the daemon's own message handling and pipeline over a recorded log, as
fast as it goes; ``--json`` prints the alert log's JSON objects, one a line.

A ``.tlog`` is fed frame by frame as recorded; an ArduPilot ``.bin`` or a PX4 ``.ulg`` is read
into a :class:`fdid.recording.Recording` and fed as the MAVLink stream the vehicle would have
sent (:mod:`fdid.recording.mavlink_stream`). A log whose IMU is too slow for the bundle is said
plainly, with what to set on the autopilot, and exits with status 3. ``--plot OUT.png`` draws
the flight (:mod:`fdid.evaluation.replay_plot`), ``--from``/``--to`` zoom into it."""

from __future__ import annotations

import argparse
import re
import struct
import sys
from pathlib import Path
from typing import Any, TextIO

from fdid.daemon import config as config_mod
from fdid.daemon.config import DaemonConfig
from fdid.errors import ConfigError, DataError
from fdid.imu import IMU_SOURCES

_STAMP = struct.Struct(">Q")
EXIT_TOO_SLOW = 3
_NOTABLE = re.compile(r"thrust|crash|fail|loss|emergency|error|hit ground|not safe", re.I)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "file", metavar="FILE", help="a flight log: MAVLink .tlog, ArduPilot .bin or PX4 .ulg"
    )
    p.add_argument("--json", action="store_true", help="print the events as JSON Lines")
    p.add_argument(
        "--models",
        metavar="DIR",
        help="models folder: an IMU-only bundle, and in DIR/outputs/ one that also reads the motor "
        "outputs, used while the vehicle streams them (default: the shipped models/)",
    )
    p.add_argument("--config", metavar="FILE", help="the daemon's YAML configuration")
    p.add_argument("--system-id", type=int, metavar="N", help="the vehicle (default: the first)")
    p.add_argument(
        "--imu-source",
        metavar="NAME",
        help="auto (default: the daemon's choice; the fastest in a .bin/.ulg), an IMU message "
        "name (.tlog) or a log's source (IMU[1], ACC/GYR[0], sensor_combined, ...)",
    )
    p.add_argument(
        "--alert-on-ground", action="store_true", help="report also while disarmed or landed"
    )
    p.add_argument(
        "--plot",
        metavar="OUT.png",
        help="also draw the flight: IMU, detector score and classifier evidence against their "
        "thresholds, armed/airborne spans, every event and the label's onset (needs matplotlib)",
    )
    p.add_argument(
        "--from",
        dest="from_s",
        type=float,
        metavar="S",
        help="--plot from this vehicle time (seconds since the autopilot booted, as the summary's "
        "t= and time_usec/1e6 of the events); default: the start",
    )
    p.add_argument(
        "--to",
        dest="to_s",
        type=float,
        metavar="S",
        help="--plot up to this vehicle time (seconds since boot); default: the end",
    )


class Replay:
    """A :class:`fdid.daemon.service.Service` without links, fed from a tlog's records; the
    records' timestamps are its clock (arrival time for rates, wall time of events)."""

    def __init__(self, cfg: DaemonConfig, pipeline: Any, out: TextIO | None = None) -> None:
        from fdid.daemon.service import Service

        self.now = 0.0
        self.out = out
        self.recording: Any = None  # the .bin/.ulg read, once fed
        self.log_source = "auto"
        self.emitted: list[Any] = []  # every event, forwarded or withheld, as --json prints them
        self.service = Service(cfg, pipeline, event_sink=self._print, wall_clock=lambda: self.now)

    def _print(self, event: Any) -> None:
        self.emitted.append(event)
        if self.out is not None:
            self.out.write(event.to_json() + "\n")
            self.out.flush()

    def feed_file(self, path: Path, log_source: str = "auto") -> int:
        """All of a recording: a tlog's records, or a .bin/.ulg as the stream its vehicle would
        have sent (IMU ``log_source``); returns how many frames were fed."""
        from fdid.recording import kind_of

        if kind_of(path) != "tlog":
            return self._feed_recording(path, log_source)
        from fdid.tlog import scan_frames

        try:
            data = path.read_bytes()
        except OSError as e:
            raise DataError(f"{path}: cannot read ({e.strerror})") from None
        frames = scan_frames(data)
        if not frames:
            raise DataError(f"{path}: no MAVLink frames (is it a .tlog?)")
        svc = self.service
        for _, start, end in frames:
            (stamp,) = _STAMP.unpack_from(data, start - 8)
            self.now = stamp / 1e6
            svc.handle_bytes(data[start:end], self.now, True)
            svc.tick(self.now)
        svc.tick(self.now + 0.1)
        return len(frames)

    def _feed_recording(self, path: Path, log_source: str) -> int:
        from fdid.recording import mavlink_stream, open_recording

        rec = open_recording(path)
        self.recording, self.log_source = rec, log_source
        svc = self.service
        n = 0
        for stamp_usec, frame in mavlink_stream.frames(rec, log_source):
            self.now = stamp_usec / 1e6
            svc.handle_bytes(frame, self.now, True)
            svc.tick(self.now)
            n += 1
        svc.tick(self.now + 0.1)
        return n

    def too_slow(self) -> bool:
        """The daemon said the IMU was too slow for the model (a ``too_slow`` stream event)."""
        return any(
            e.event == "stream" and (e.detail or {}).get("status") == "too_slow"
            for e in self.service.events
        )

    def too_slow_message(self, path: Path) -> str:
        """What was too slow and what to set on the autopilot to log (or stream) faster."""
        from fdid.recording import rates

        svc, rec = self.service, self.recording
        if rec is not None:
            msg = rates.too_slow(rec, svc.min_rate_hz, self.log_source)
            if msg is not None:
                return msg
        src = svc.selector.source or "IMU"
        return (
            f"{path.name}: {src} arrives at {svc.stream.last_rate:.1f} Hz, below the "
            f"{svc.min_rate_hz:.0f} Hz the model needs: the flight was not monitored. "
            + rates.how_to_log_faster("tlog" if rec is None else rec.kind, {}, svc.min_rate_hz)
        )


def summary(replay: Replay, path: Path, frames: int) -> str:
    """What a person wants to read after a replay."""
    from fdid.daemon.outputs import statustext

    svc = replay.service
    v = svc.tracker.vehicle
    lines = [f"{path}: {frames} frames"]
    rec = replay.recording
    if rec is not None:
        lines += _recording_lines(rec, replay.log_source)
    if v is None:
        lines.append("  no vehicle heartbeat found")
    else:
        lines.append(f"  vehicle: system {v.system_id} component {v.component_id}")
    lines += _models_line(svc.pipeline)
    src = svc.selector.source
    lines.append(
        f"  IMU: {src or 'none'}, {svc.counts['imu']} samples"
        + (f", last rate {svc.stream.last_rate:.1f} Hz" if src else "")
        + f" (the model needs {svc.min_rate_hz:.0f} Hz)"
    )
    feed = svc.motor_feed
    if feed is not None:
        st = svc.pipeline.stats
        lines.append(
            f"  motor outputs: {feed.source or 'none'}, {feed.counts['outputs']} used"
            + (f", last rate {feed.rate_hz:.1f} Hz" if feed.source else "")
            + f"; windows through the outputs models {st.get('outputs_windows', 0)}, "
            f"the IMU-only models {st.get('windows', 0)}"
        )
    bad = {k: n for k, n in svc.bad_counts().items() if n}
    lines.append("  input: " + (", ".join(f"{k} {n}" for k, n in bad.items()) or "all clean"))
    suspect = svc.counts["imu_suspect"]
    if suspect:
        which = ", ".join(svc.suspect_fields) or "?"
        lines.append(f"  kept with implausible fields the models do not read: {suspect} ({which})")
    if svc.selector.failed:
        given_up = ", ".join(svc.selector.failed)
        lines.append(f"  IMU sources given up (kept being rejected): {given_up}")
    held = ", ".join(f"{n} {why}" for why, n in svc.withheld.items())
    lines.append(f"  events: {len(svc.events)}" + (f" (withheld: {held})" if held else ""))
    t0 = None
    for ev in svc.events:
        t0 = ev.time_usec if t0 is None else t0
        lines.append(f"    t={ev.time_usec / 1e6:10.3f} s  {ev.event:8s} {statustext(ev)[1]}")
    return "\n".join(lines)


def _recording_lines(rec: Any, source: str) -> list[str]:
    """What the reader found in a .bin/.ulg: its IMU sources and rates, the one replayed, motor
    outputs, arming and landed state, and what the autopilot itself said that matters."""
    what = {"bin": "ArduPilot dataflash log", "ulg": "PX4 ULog"}.get(rec.kind, rec.kind)
    chosen = rec.source(source)
    srcs = ", ".join(f"{n} {r:.1f} Hz" for n, r in rec.sources.items())
    lines = [f"  log: {what}{' (truncated: read up to the cut)' if rec.truncated else ''}"]
    lines.append(f"  IMU sources: {srcs}; replayed: {chosen} (as HIGHRES_IMU)")
    m = rec.motors
    lines.append(
        f"  motor outputs: {m.source} {m.rate_hz:.1f} Hz ({m.unit})"
        if m
        else "  motor outputs: none"
    )

    def spans(s: Any) -> str:
        if s is None:
            return "not in the log"
        return (
            ", ".join(f"{a / 1e6:.1f}-{'end' if b is None else f'{b / 1e6:.1f}'} s" for a, b in s)
            or "never"
        )

    lines.append(f"  armed: {spans(rec.armed)}; airborne: {spans(rec.airborne)}")
    notable = [(t, x) for t, x in rec.messages if _NOTABLE.search(x)]
    for t, text in notable[:5]:
        lines.append(f"  autopilot said at t={t / 1e6:.3f} s: {text.strip()}")
    lines += [f"  note: {n}" for n in rec.notes if not n.startswith("truncated")]
    return lines


def _models_line(pipeline: Any) -> list[str]:
    """Which bundle ran: its folder, and whether ``fdid calibrate`` fitted it to a vehicle."""
    b = getattr(getattr(pipeline, "imu", pipeline), "bundle", None)
    if b is None:  # a pipeline of no bundle (tests)
        return []
    cal = b.manifest.get("calibration")
    fitted = f" (fitted by fdid calibrate on {len(cal['flights'])} flights)" if cal else ""
    return [f"  models: {b.path}{fitted}"]


def run(args: argparse.Namespace) -> int:
    from fdid.daemon.cli_run import load_pipeline

    path = Path(args.file)
    if not path.is_file():
        raise DataError(f"{path}: no such file")
    if args.plot is None and (args.from_s is not None or args.to_s is not None):
        raise ConfigError("--from/--to zoom the figure: give --plot OUT.png too")
    if args.plot is not None:
        from fdid.evaluation.replay_plot import require_matplotlib

        require_matplotlib()  # before the replay, not after it
        if args.from_s is not None and args.to_s is not None and args.to_s <= args.from_s:
            raise ConfigError(f"--from {args.from_s:g} must be before --to {args.to_s:g}")
    from fdid.recording import kind_of

    is_tlog = kind_of(path) == "tlog"
    # a .bin/.ulg is replayed as HIGHRES_IMU of the log's source, which --imu-source names
    log_source = "auto" if is_tlog or args.imu_source in (None, *IMU_SOURCES) else args.imu_source
    overrides = {
        "models": args.models,
        "system_id": args.system_id,
        "imu_source": args.imu_source if is_tlog else None,
        "alert_only_airborne": False if args.alert_on_ground else None,
    }
    cfg = config_mod.load(args.config, overrides)
    replay = Replay(cfg, load_pipeline(cfg), sys.stdout if args.json else None)
    frames = replay.feed_file(path, log_source)
    if not args.json:
        print(summary(replay, path, frames))
    if args.plot is not None:
        plot(replay, path, cfg, args)
        if not args.json:
            print(f"  figure: {args.plot}")
    if replay.too_slow():
        print(f"fdid replay: {replay.too_slow_message(path)}", file=sys.stderr)
        return EXIT_TOO_SLOW
    return 0


def plot(replay: Replay, path: Path, cfg: DaemonConfig, args: argparse.Namespace) -> None:
    """The figure of the replayed flight: the events the replay emitted, and every window's
    score and evidence from the batch evaluation path (its own bundle: the replay's takes one
    window at a time)."""
    from fdid.bundle import load_bundle
    from fdid.daemon.cli_run import models_dir
    from fdid.evaluation import replay_plot
    from fdid.recording import open_recording

    svc = replay.service
    rec = replay.recording if replay.recording is not None else open_recording(path)
    source = replay.log_source if rec.kind != "tlog" else (svc.selector.source or "auto")
    bundle = load_bundle(models_dir(cfg), threads=1)
    if not cfg.model_gate:
        bundle.gate_limits = None
    not_scored = None
    if replay.too_slow():
        not_scored = (
            f"IMU {rec.rate_hz(source):.1f} Hz, below the {svc.min_rate_hz:.0f} Hz the model needs"
        )
    inp = replay_plot.build_input(
        rec, source, bundle, replay.emitted, cfg.alert_only_airborne, not_scored
    )
    fig = replay_plot.draw(inp, args.from_s, args.to_s)
    replay_plot.write(fig, Path(args.plot))
