"""The simulated vehicle of the loopback chain: ``firmware-sim fly`` with a stopwatch.

``python -m fdid.bench.vehicle --connect udpout:127.0.0.1:PORT --fault 1+3 --at 4.5 --realtime
--report FILE.json`` flies like ``firmware-sim fly`` (same Flight, Streamer and link) and records,
for every IMU sample, the wall-clock time (``time.time()``, the clock every process on the machine
shares) just before its first IMU message was written to the link. That is what makes an honest
end-to-end latency: the fault's onset is a vehicle time, and the wall time it corresponds to is
the departure of the first IMU sample that shows the fault minus the vehicle time from the onset
to that sample (see :func:`onset_wall`). Mapping vehicle time through the simulator's pacing
instead would be off by up to a pacing period (it computes 10 ms of flight, sends, then sleeps)
and by any lag of the simulator behind the wall clock.

It prints JSON lines on stdout as the flight goes: ``start``, ``tick`` (every second of vehicle
time), ``onset`` (as the first faulty sample leaves) and ``end`` (with the label); the report file
holds the label and the per-sample departure times.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

IMU_IDS = frozenset((27, 26, 105, 116))  # RAW_IMU, SCALED_IMU, HIGHRES_IMU, SCALED_IMU2


def onset_wall(onset_usec: int, times_usec: np.ndarray, walls: np.ndarray) -> float | None:
    """The wall time of a vehicle-time onset: the departure of the first sample after it, minus
    the vehicle time between the onset and that sample."""
    i = int(np.searchsorted(times_usec, onset_usec, side="right"))
    if i >= len(times_usec):
        return None
    return float(walls[i]) - (int(times_usec[i]) - onset_usec) / 1e6


def departure(time_usec: int, times_usec: np.ndarray, walls: np.ndarray) -> float | None:
    """When the first sample at or after ``time_usec`` left the vehicle."""
    i = int(np.searchsorted(times_usec, time_usec, side="left"))
    return None if i >= len(times_usec) else float(walls[i])


def _say(obj: dict[str, Any]) -> None:
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m fdid.bench.vehicle", description=__doc__)
    p.add_argument("--connect", required=True, metavar="URL")
    p.add_argument("--fault", metavar="MOTORS", help="propeller loss, e.g. 1+3 (default: none)")
    p.add_argument("--at", type=float, metavar="SECONDS", help="onset in flight time")
    p.add_argument("--mission", default="hover")
    p.add_argument("--wind", type=float, default=0.0, metavar="M/S")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--imu-hz", type=float, default=200.0)
    p.add_argument("--duration", type=float, default=10.0)
    p.add_argument("--realtime", action="store_true")
    p.add_argument("--record", type=Path, metavar="FILE.tlog")
    p.add_argument("--report", type=Path, metavar="FILE.json")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from firmware_sim.environment import TURBULENCE_LEVELS, Environment
    from firmware_sim.errors import FirmwareSimError
    from firmware_sim.faults import FaultSpec, parse_prop_loss
    from firmware_sim.flight import Flight, FlightConfig
    from firmware_sim.link import open_link
    from firmware_sim.mavlink_out import Streamer, TlogWriter

    try:
        fault = parse_prop_loss(args.fault, args.at) if args.fault else FaultSpec()
        rng = np.random.default_rng([args.seed, 1])  # as firmware-sim fly draws the wind direction
        env = Environment(
            wind_speed_ms=args.wind,
            wind_from_deg=round(float(rng.uniform(0, 360)), 1),
            turbulence_severity=TURBULENCE_LEVELS.index("moderate" if args.wind > 0 else "none"),
            mass_kg=1.4,
        )
        config = FlightConfig(
            mission=args.mission,
            duration_s=args.duration,
            fault=fault,
            seed=args.seed,
            imu_hz=args.imu_hz,
            environment=env,
        )
        flight = Flight(config)
        link = open_link(args.connect)
    except (FirmwareSimError, OSError) as e:
        print(f"vehicle: error: {e}", file=sys.stderr)
        return 2
    streamer = Streamer(config.imu_hz, flight.physics_hz)
    writer = None
    if args.record:
        writer = TlogWriter(args.record)
        streamer.sinks.append(writer)
    onset_usec = flight.label()["fault"]["onset_time_usec"]
    n_max = math.ceil(config.duration_s * config.imu_hz) + 16
    times = np.zeros(n_max, np.int64)
    walls = np.zeros(n_max, np.float64)
    n = 0
    next_tick = [flight.boot_usec + 1_000_000]
    faulty = [onset_usec is None]
    clock = time.time
    write = link.conn.write

    def stamped_sink(t_usec: int, buf: bytes) -> None:
        """The link, noting the wall time just before the first IMU frame of each sample is
        sent (before, not after: a preemption after the send would make it late)."""
        nonlocal n
        imu = buf[0] == 0xFD and buf[7] in IMU_IDS and buf[8] == buf[9] == 0
        if imu and n < n_max and (n == 0 or times[n - 1] != t_usec):
            times[n], walls[n] = t_usec, clock()
            n += 1
        write(buf)

    streamer.sinks.append(stamped_sink)

    def hook(t_usec: int, state: Any, s0: Any, s1: Any) -> None:
        if not faulty[0] and t_usec > onset_usec:
            faulty[0] = True
            w = float(walls[n - 1]) if n and times[n - 1] == t_usec else clock()
            _say(
                {
                    "event": "onset",
                    "onset_time_usec": onset_usec,
                    "first_sample_usec": t_usec,
                    "wall": w,
                    "onset_wall": w - (t_usec - onset_usec) / 1e6,
                }
            )
        if t_usec >= next_tick[0]:
            next_tick[0] += 1_000_000
            phi, theta, _ = state.euler_rad
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(phi) * math.cos(theta)))))
            _say(
                {
                    "event": "tick",
                    "time_usec": t_usec,
                    "alt_m": round(-state.pos_ned_m[2], 2),
                    "tilt_deg": round(tilt, 1),
                }
            )

    stop = {"flag": False}

    def on_signal(signum: int, frame: object) -> None:
        stop["flag"] = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    _say(
        {
            "event": "start",
            "wall": clock(),
            "boot_time_usec": flight.boot_usec,
            "imu_hz": config.imu_hz,
            "physics_hz": flight.physics_hz,
        }
    )
    try:
        label = flight.run(
            streamer,
            link=link.conn,
            realtime=args.realtime,
            on_sample=hook,
            should_stop=lambda: stop["flag"],
        )
    finally:
        if writer:
            writer.close()
        link.close()
    if args.record:
        args.record.with_suffix(".json").write_text(json.dumps(label, indent=2) + "\n")
    if args.report:
        report = {
            "label": label,
            "times_usec": times[:n].tolist(),
            "walls": walls[:n].tolist(),
            "stopped": stop["flag"],
        }
        args.report.write_text(json.dumps(report))
    _say({"event": "end", "wall": clock(), "label": label, "stopped": stop["flag"]})
    return 0


if __name__ == "__main__":
    sys.exit(main())
