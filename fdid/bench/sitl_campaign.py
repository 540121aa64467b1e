"""Labelled ArduCopter SITL flights for ``fdid eval``: single motors, pairs and triples lost,
partial losses (``SIM_ENGINE_MUL`` 0.2-0.8), and normal flights with GUIDED velocity manoeuvres
as hard as ArduCopter allows with a raised ``ANGLE_MAX``, take-off and landing, in SITL wind.

``python -m fdid.bench.sitl_campaign --flights N --out DIR --seed S [--workers K]``: each worker
runs its own SITL instance (``-I``); each flight is a tlog of what a ground station on SERIAL0
received (HIGHRES_IMU, RAW_IMU and SERVO_OUTPUT_RAW at 200 Hz, the state messages) and its label
(``fdid-flight-label/1``; ``onset_time_usec`` is the first IMU time after the vehicle echoed
``SIM_ENGINE_FAIL``). Finished flights are kept: the same seed resumes. SITL flights are a test
set: no training reads them.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import multiprocessing
import random
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from fdid.bench.sitl import GroundStation, Sitl, SitlError, find_sitl

log = logging.getLogger(__name__)
HIGHRES_IMU, RAW_IMU, SERVO_OUTPUT_RAW, EXTENDED_SYS_STATE = 105, 27, 36, 245
SET_POSITION_TARGET_LOCAL_NED = 84
MAV_FRAME_LOCAL_NED = 1
VELOCITY_ONLY = 0b0000_1111_1100_0111  # type_mask: use vx, vy, vz only
MAV_CMD_NAV_LAND = 21


@dataclass(frozen=True)
class FlightSpec:
    """One SITL flight, drawn from the campaign seed."""

    index: int
    kind: str  # none | prop_loss | partial
    motors: tuple[int, ...]
    thrust_factor: float
    hover_s: float  # vehicle seconds in the air before the fault (or of manoeuvres)
    wind_ms: float
    turbulence: float
    seed: int


def draw(index: int, seed: int) -> FlightSpec:
    """Flight ``index`` of campaign ``seed``: a third normal, the rest losses of one, two or three
    motors (full) or part of one motor's thrust."""
    rng = random.Random(seed * 100_003 + index)
    r = rng.random()
    wind, turb = round(rng.uniform(0, 6), 1), round(rng.uniform(0, 1), 2)
    if r < 1 / 3:
        return FlightSpec(index, "none", (), 1.0, rng.uniform(90, 150), wind, turb, seed)
    if r < 0.55:
        m = (rng.randint(1, 4),)
    elif r < 0.70:
        m = tuple(sorted(rng.sample(range(1, 5), 2)))
    elif r < 0.80:
        m = tuple(sorted(rng.sample(range(1, 5), 3)))
    else:
        f = round(rng.uniform(0.2, 0.8), 2)
        motor = (rng.randint(1, 4),)
        return FlightSpec(index, "partial", motor, f, rng.uniform(4, 8), wind, turb, seed)
    return FlightSpec(index, "prop_loss", m, 0.0, rng.uniform(4, 8), wind, turb, seed)


KINDS = ("none", "prop_loss", "partial")


def drawn(flights: int, seed: int, kinds: set[str]) -> list[FlightSpec]:
    """The first ``flights`` draws of the seed whose kind is in ``kinds`` (their indices as in
    the whole campaign, so a flight is the same whatever the filter)."""
    out: list[FlightSpec] = []
    index = 0
    while len(out) < flights:
        spec = draw(index, seed)
        if spec.kind in kinds:
            out.append(spec)
        index += 1
    return out


def fly_one(sitl_dir: Path, spec: FlightSpec, out: Path, speedup: int, instance: int) -> None:
    """Fly ``spec`` and write ``out/flight_NNNNN.tlog`` and its label."""
    name = out / f"flight_{spec.index:05d}"
    from fdid.bench.sitl import Flight

    flight = Flight(spec.motors[0] if spec.motors else 0)
    sitl = Sitl(sitl_dir, speedup, instance)
    extra = [f"SIM_WIND_SPD {spec.wind_ms}", f"SIM_WIND_TURB {spec.turbulence}",
             f"SIM_WIND_DIR {spec.seed % 360}", "ANGLE_MAX 4500"]  # fmt: skip
    gcs = None
    try:
        sitl.start(extra)
        gcs = GroundStation(sitl.port0, flight)
        gcs.conn.setup_logfile(str(name) + ".tlog.part", mode="wb")
        for mid, hz in ((HIGHRES_IMU, 200), (RAW_IMU, 200), (SERVO_OUTPUT_RAW, 200),
                        (EXTENDED_SYS_STATE, 10)):  # fmt: skip
            gcs.command(511, mid, 1e6 / hz)
        gcs.arm_and_take_off(10.0, 240.0 / speedup + 30.0)
        if spec.kind == "none":
            _manoeuvre(gcs, spec, speedup)
            gcs.command(MAV_CMD_NAV_LAND)
            gcs.wait("the landing", lambda: not gcs.armed, 120.0 / speedup + 20.0)
        else:
            gcs.pump(spec.hover_s / speedup)
            mask = sum(1 << (m - 1) for m in spec.motors)
            gcs.conn.param_set_send("SIM_ENGINE_MUL", spec.thrust_factor)
            gcs.pump(0.05)
            gcs.conn.param_set_send("SIM_ENGINE_FAIL", float(mask))
            gcs.pump((6.0 if spec.kind == "partial" else 3.0) / speedup)
            if flight.onset_usec is None:
                raise SitlError("the vehicle did not echo SIM_ENGINE_FAIL")
    finally:
        if gcs is not None:
            gcs.close()
        sitl.stop()
    label = {
        "format": "fdid-flight-label/1",
        "fault": {
            "kind": spec.kind,
            "motors": list(spec.motors),
            "thrust_factor": spec.thrust_factor,
            "onset_time_usec": flight.onset_usec,
            "label": "none" if spec.kind == "none" else "M" + "+".join(map(str, spec.motors)),
        },
        "mission": "sitl_manoeuvres" if spec.kind == "none" else "sitl_hover",
        "wind_ms": spec.wind_ms,
        "seed": spec.seed,
        "boot_time_usec": 0,
        "impact_s": None,
        "stats": {},
        "simulator": {"name": "ArduCopter SITL", "speedup": speedup, "spec": asdict(spec)},
        "autopilot_said": [t for t in flight.autopilot_texts if "hrust" in t or "Crash" in t],
    }
    Path(str(name) + ".tlog.part").rename(str(name) + ".tlog")
    Path(str(name) + ".json").write_text(json.dumps(label, indent=1))


def _manoeuvre(gcs: GroundStation, spec: FlightSpec, speedup: int) -> None:
    """GUIDED velocity set-points, a new one every 1-3 s (vehicle time): sprints, stops and
    reversals up to 12 m/s across and 3 m/s up or down, near the take-off point."""
    rng = random.Random(spec.seed * 7 + spec.index)
    end = time.monotonic() + spec.hover_s / speedup
    while time.monotonic() < end:
        speed, heading = rng.uniform(0, 12), rng.uniform(0, 2 * math.pi)
        vz = rng.uniform(-2, 2) if gcs.rel_alt_m > 6 else -1.0  # NED: negative is up
        vx, vy = speed * math.cos(heading), speed * math.sin(heading)
        gcs.conn.mav.set_position_target_local_ned_send(
            0, *gcs.target, MAV_FRAME_LOCAL_NED, VELOCITY_ONLY, 0, 0, 0, vx, vy, vz, 0, 0, 0, 0, 0
        )
        gcs.pump(rng.uniform(1, 3) / speedup)
        gcs.conn.mav.set_position_target_local_ned_send(
            0, *gcs.target, MAV_FRAME_LOCAL_NED, VELOCITY_ONLY, 0, 0, 0, -vx, -vy, 0, 0, 0, 0, 0, 0
        )  # come back, so the flight stays near home
        gcs.pump(rng.uniform(1, 3) / speedup)


_INSTANCE = 0  # this worker process's SITL instance (its own ports)


def _init(counter: Any) -> None:
    global _INSTANCE
    with counter.get_lock():
        _INSTANCE = counter.value
        counter.value += 1


def _job(args: tuple[str, FlightSpec, str, int]) -> str:
    sitl_dir, spec, out, speedup = args
    instance = _INSTANCE
    try:
        fly_one(Path(sitl_dir), spec, Path(out), speedup, instance)
    except SitlError as e:
        return f"flight {spec.index}: {e}"
    return ""


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m fdid.bench.sitl campaign", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--flights", type=int, required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--workers", type=int, default=2, help="SITL instances at once (default 2)")
    p.add_argument("--speedup", type=int, default=4, help="SITL --speedup (default 4)")
    p.add_argument(
        "--kinds",
        default=",".join(KINDS),
        help="flights of these kinds only, comma-separated (none, prop_loss, partial; default "
        "all): the campaign's first FLIGHTS draws of them, as drawn for the seed",
    )
    p.add_argument(
        "--first-instance",
        type=int,
        default=0,
        help="SITL -I of the first worker (default 0): another campaign at once needs its own",
    )
    args = p.parse_args(argv)
    kinds = {k.strip() for k in args.kinds.split(",") if k.strip()}
    if not kinds or kinds - set(KINDS):
        print(f"--kinds: choose from {', '.join(KINDS)}", file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.WARNING, format="%(message)s", stream=sys.stderr)
    sitl_dir = find_sitl()
    if sitl_dir is None:
        print("no ArduCopter SITL binary (../shared/tools/ardupilot-sitl)", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    spec = {"seed": args.seed, "flights": args.flights, "simulator": "ArduCopter SITL"}
    if kinds != set(KINDS):
        spec["kinds"] = sorted(kinds)
    (args.out / "campaign.json").write_text(json.dumps({"spec": spec}))
    todo = drawn(args.flights, args.seed, kinds)
    todo = [s for s in todo if not (args.out / f"flight_{s.index:05d}.json").is_file()]
    jobs = [(str(sitl_dir), s, str(args.out), args.speedup) for s in todo]
    failed = 0
    counter = multiprocessing.Value("i", args.first_instance)
    with ProcessPoolExecutor(args.workers, initializer=_init, initargs=(counter,)) as pool:
        for k, err in enumerate(pool.map(_job, jobs), 1):
            if err:
                failed += 1
                print(err, file=sys.stderr)
            print(f"\r{k}/{len(jobs)} flights", end="", file=sys.stderr, flush=True)
    print(f"\n{len(jobs) - failed} flown, {failed} failed", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
