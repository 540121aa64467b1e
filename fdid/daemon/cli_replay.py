"""``fdid replay FILE.tlog``: the daemon's own message handling and pipeline over a recorded log,
as fast as it goes; ``--json`` prints the alert log's JSON objects, one a line."""

from __future__ import annotations

import argparse
import struct
import sys
from pathlib import Path
from typing import Any, TextIO

from fdid.daemon import config as config_mod
from fdid.daemon.config import DaemonConfig
from fdid.errors import DataError

_STAMP = struct.Struct(">Q")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("tlog", metavar="FILE.tlog", help="a MAVLink telemetry log")
    p.add_argument("--json", action="store_true", help="print the events as JSON Lines")
    p.add_argument("--models", metavar="DIR", help="model bundle (default: the shipped models/)")
    p.add_argument("--config", metavar="FILE", help="the daemon's YAML configuration")
    p.add_argument("--system-id", type=int, metavar="N", help="the vehicle (default: the first)")
    p.add_argument("--imu-source", metavar="MSG", help="auto (default) or an IMU message name")
    p.add_argument(
        "--alert-on-ground", action="store_true", help="report also while disarmed or landed"
    )


class Replay:
    """A :class:`fdid.daemon.service.Service` without links, fed from a tlog's records; the
    records' timestamps are its clock (arrival time for rates, wall time of events)."""

    def __init__(self, cfg: DaemonConfig, pipeline: Any, out: TextIO | None = None) -> None:
        from fdid.daemon.service import Service

        self.now = 0.0
        self.out = out
        self.service = Service(cfg, pipeline, event_sink=self._print, wall_clock=lambda: self.now)

    def _print(self, event: Any) -> None:
        if self.out is not None:
            self.out.write(event.to_json() + "\n")
            self.out.flush()

    def feed_file(self, path: Path) -> int:
        """All records of the tlog; returns how many frames were read."""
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


def summary(replay: Replay, path: Path, frames: int) -> str:
    """What a person wants to read after a replay."""
    from fdid.daemon.outputs import statustext

    svc = replay.service
    v = svc.tracker.vehicle
    lines = [f"{path}: {frames} frames"]
    if v is None:
        lines.append("  no vehicle heartbeat found")
    else:
        lines.append(f"  vehicle: system {v.system_id} component {v.component_id}")
    src = svc.selector.source
    lines.append(
        f"  IMU: {src or 'none'}, {svc.counts['imu']} samples"
        + (f", last rate {svc.stream.last_rate:.1f} Hz" if src else "")
        + f" (the model needs {svc.min_rate_hz:.0f} Hz)"
    )
    bad = {k: n for k, n in svc.bad_counts().items() if n}
    lines.append("  input: " + (", ".join(f"{k} {n}" for k, n in bad.items()) or "all clean"))
    held = svc.counts["events_held"]
    lines.append(f"  events: {len(svc.events)}" + (f" ({held} held: not flying)" if held else ""))
    t0 = None
    for ev in svc.events:
        t0 = ev.time_usec if t0 is None else t0
        lines.append(f"    t={ev.time_usec / 1e6:10.3f} s  {ev.event:8s} {statustext(ev)[1]}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from fdid.daemon.cli_run import load_pipeline

    overrides = {
        "models": args.models,
        "system_id": args.system_id,
        "imu_source": args.imu_source,
        "alert_only_airborne": False if args.alert_on_ground else None,
    }
    cfg = config_mod.load(args.config, overrides)
    path = Path(args.tlog)
    if not path.is_file():
        raise DataError(f"{path}: no such file")
    replay = Replay(cfg, load_pipeline(cfg), sys.stdout if args.json else None)
    frames = replay.feed_file(path)
    if not args.json:
        print(summary(replay, path, frames))
    return 0
