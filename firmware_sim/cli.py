"""``firmware-sim``: fly the simulated F450 (``fly``), record a training campaign (``campaign``) or
run the demonstration (``demo``). Bad arguments give a one-line error and exit status 2."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
from pathlib import Path

from firmware_sim.errors import ConfigError, FirmwareSimError

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """argparse that reports errors in one line."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be 0 or more")
    return value


def _positive(kind: type):
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if value <= 0:
            raise argparse.ArgumentTypeError(f"{text!r} must be positive")
        return value

    return parse


def build_parser() -> argparse.ArgumentParser:
    from firmware_sim.environment import TURBULENCE_LEVELS
    from firmware_sim.missions import MISSIONS
    from firmware_sim.vehicle import PRESETS

    p = _Parser(prog="firmware-sim", description=__doc__.split("\n\n")[0].replace("``", ""))
    p.add_argument("-v", "--verbose", action="store_true", help="log debug detail to stderr")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    fly = sub.add_parser(
        "fly",
        help="fly one flight, streaming MAVLink 2 and/or recording a .tlog",
        description="Fly one simulated flight. The vehicle never announces a fault; the truth goes "
        "only to the JSON label written beside a --record file.",
    )
    fault = fly.add_mutually_exclusive_group()
    fault.add_argument("--fault", metavar="MOTORS", help="propeller loss of these motors, e.g. 1+3")
    fault.add_argument(
        "--partial",
        metavar="MOTOR:FACTOR",
        help="partial loss: the motor keeps FACTOR of its thrust, e.g. 2:0.5",
    )
    fly.add_argument(
        "--at",
        type=float,
        metavar="SECONDS",
        help="fault onset in flight time (default: random, airborne, after 3 s)",
    )
    fly.add_argument(
        "--mission",
        default="hover",
        choices=sorted(MISSIONS),
        metavar="NAME",
        help=f"one of {', '.join(MISSIONS)} (default hover)",
    )
    fly.add_argument(
        "--wind",
        type=float,
        default=0.0,
        metavar="M/S",
        help="steady wind speed; turbulence is moderate when wind is given (default 0)",
    )
    fly.add_argument(
        "--turbulence",
        choices=TURBULENCE_LEVELS,
        help="Dryden turbulence: none, light, moderate, severe (default none; moderate in wind)",
    )
    fly.add_argument(
        "--mass",
        type=_positive(float),
        metavar="KG",
        help="take-off mass within the vehicle's payload range (f450: 0.98..1.82 kg, default "
        "the vehicle's nominal mass, 1.4 kg)",
    )
    fly.add_argument(
        "--vehicle",
        default="f450",
        metavar="NAME",
        help=f"{', '.join(PRESETS)}, random (drawn from the seed) or random:N (family member N; "
        "default f450)",
    )
    fly.add_argument(
        "--seed", type=_non_negative_int, default=0, help="seed of everything random (default 0)"
    )
    fly.add_argument(
        "--imu-hz",
        type=_positive(float),
        metavar="N",
        help="IMU sample and stream rate, 25..1000 (default: the vehicle's; 200 for the f450)",
    )
    fly.add_argument(
        "--duration",
        type=_positive(float),
        default=30.0,
        metavar="S",
        help="flight length in seconds (default 30; a propeller loss ends it sooner)",
    )
    fly.add_argument(
        "--connect",
        metavar="URL",
        help="pymavlink connection: udpout:HOST:PORT, udpin:, tcp:, tcpin:, serial",
    )
    fly.add_argument("--realtime", action="store_true", help="pace to the wall clock")
    fly.add_argument(
        "--record", type=Path, metavar="FILE.tlog", help="record a .tlog and its label FILE.json"
    )
    fly.add_argument("--system-id", type=int, default=1, help="MAVLink system id (default 1)")
    _add_output_args(fly)
    fly.add_argument(
        "--esc-hz",
        type=_positive(float),
        default=490.0,
        metavar="N",
        help="how often the ESCs take a new command, 50..32000 (default 490, ArduPilot's RC_SPEED)",
    )
    fly.add_argument(
        "--boot-usec",
        type=_non_negative_int,
        metavar="N",
        help="vehicle time at the start in us (default: drawn, 15-120 s); e.g. 4294000000 to "
        "cross SERVO_OUTPUT_RAW's uint32 wrap",
    )

    camp = sub.add_parser(
        "campaign",
        help="record a set of flights for training and evaluation",
        description="Record N flights, balanced over no fault, the 15 propeller losses and partial "
        "losses, across missions, wind and mass. Resumable: finished flights are kept.",
    )
    camp.add_argument("--flights", type=_positive(int), required=True, metavar="N")
    camp.add_argument("--out", type=Path, required=True, metavar="DIR")
    camp.add_argument("--seed", type=_non_negative_int, required=True, metavar="N")
    camp.add_argument("--workers", type=_positive(int), metavar="N", help="default: all cores")
    camp.add_argument(
        "--imu-hz",
        type=_positive(float),
        metavar="N",
        help="IMU rate of every flight (default: each vehicle's own; 200 for the f450)",
    )
    camp.add_argument(
        "--vehicles",
        default="f450",
        metavar="LIST|family",
        help="vehicles dealt across the flights, comma-separated: presets, random:N, family (a "
        "new family member each flight) or family:N (N members drawn for the seed; default f450)",
    )
    camp.add_argument(
        "--duration",
        type=_positive(float),
        default=40.0,
        metavar="S",
        help="length of each flight (default 40)",
    )
    camp.add_argument(
        "--kinds",
        default="none,prop_loss,partial",
        help="fault kinds to include, comma-separated (default all)",
    )
    camp.add_argument(
        "--missions",
        default=",".join(MISSIONS),
        help="missions dealt across the flights, comma-separated (default all: "
        f"{', '.join(MISSIONS)}); e.g. aggressive,velocity for a campaign of hard normal "
        "flight",
    )
    _add_output_args(camp)

    demo = sub.add_parser("demo", help="fly a propeller loss over UDP and show what a GCS sees")
    demo.add_argument("--seed", type=_non_negative_int, help="default: random")
    demo.add_argument(
        "--port",
        type=int,
        default=14560,
        help="ground-station UDP port on 127.0.0.1; the vehicle uses the next (default 14560)",
    )
    demo.add_argument("--fault", metavar="MOTORS", help="motors to lose, e.g. 1+3 (default random)")
    demo.add_argument("--models", metavar="DIR", help="model bundle (default: the shipped models/)")
    demo.add_argument(
        "--outputs",
        choices=OUTPUT_CHOICES,
        default="servo",
        help="motor outputs the vehicle streams: none, servo (SERVO_OUTPUT_RAW, default) or "
        "actuator (ACTUATOR_OUTPUT_STATUS, PX4-like); fdid run asks for their rate",
    )
    return p


OUTPUT_CHOICES = ("none", "servo", "actuator")


def _add_output_args(parser: argparse.ArgumentParser) -> None:
    """``--outputs`` and ``--output-hz`` of ``fly`` and ``campaign``."""
    parser.add_argument(
        "--outputs",
        choices=OUTPUT_CHOICES,
        default="servo",
        help="motor outputs to stream and record: none (IMU-only), servo (SERVO_OUTPUT_RAW, "
        "default) or actuator (ACTUATOR_OUTPUT_STATUS, a PX4-like vehicle)",
    )
    parser.add_argument(
        "--output-hz",
        type=float,
        metavar="N",
        help="output message rate from the start, as if a companion computer had asked, up to "
        "the IMU rate (default: the IMU rate; 0: the autopilot's own default, 2 Hz as "
        "ArduPilot's RC_CHAN stream)",
    )


def _output_hz(args: argparse.Namespace, imu_hz: float) -> float | None:
    """The output rate to start with (None: the autopilot's default), checked against the
    flight's IMU rate."""
    if args.outputs == "none":
        if args.output_hz:
            raise ConfigError("--output-hz needs --outputs servo or actuator")
        return None
    hz = imu_hz if args.output_hz is None else args.output_hz
    if hz < 0 or hz > imu_hz:
        raise ConfigError(f"--output-hz {hz:g}: expected 0..{imu_hz:g} (the IMU rate)")
    return hz or None


def _fly(args: argparse.Namespace) -> int:
    import numpy as np

    from firmware_sim.environment import TURBULENCE_LEVELS, Environment
    from firmware_sim.faults import FaultSpec, parse_partial, parse_prop_loss
    from firmware_sim.flight import Flight, FlightConfig
    from firmware_sim.link import open_link
    from firmware_sim.mavlink_out import Streamer, TlogWriter
    from firmware_sim.motors import MotorConfig
    from firmware_sim.vehicle import resolve_vehicle

    if args.fault:
        fault = parse_prop_loss(args.fault, args.at)
    elif args.partial:
        fault = parse_partial(args.partial, args.at)
    else:
        if args.at is not None:
            raise ConfigError("--at needs --fault or --partial")
        fault = FaultSpec()
    if not 0.0 <= args.wind <= 20.0:
        raise ConfigError(f"--wind {args.wind:g}: expected 0..20 m/s")
    vehicle = resolve_vehicle(args.vehicle, args.seed)
    lo, hi = (round(vehicle.mass_kg * x, 3) for x in vehicle.payload_range)
    if args.mass is not None and not lo <= args.mass <= hi:
        raise ConfigError(f"--mass {args.mass:g}: expected {lo:g}..{hi:g} kg for {vehicle.name}")
    rng = np.random.default_rng([args.seed, 1])
    level = args.turbulence or ("moderate" if args.wind > 0 else "none")
    turbulence = TURBULENCE_LEVELS.index(level)
    env = Environment(
        wind_speed_ms=args.wind,
        wind_from_deg=round(float(rng.uniform(0, 360)), 1),
        turbulence_severity=turbulence,
        mass_kg=args.mass,
    )
    config = FlightConfig(
        mission=args.mission,
        duration_s=args.duration,
        fault=fault,
        seed=args.seed,
        imu_hz=args.imu_hz,
        environment=env,
        system_id=args.system_id,
        motor=MotorConfig(esc_hz=args.esc_hz),
        boot_time_usec=args.boot_usec,
        vehicle=vehicle,
    )
    flight = Flight(config)
    output_hz = _output_hz(args, flight.imu_hz)
    streamer = Streamer(
        flight.imu_hz,
        flight.physics_hz,
        system_id=args.system_id,
        outputs=args.outputs,
        output_hz=output_hz,
    )
    link = writer = None
    if args.record:
        if args.record.suffix != ".tlog":
            raise ConfigError(f"--record {args.record}: the file must end in .tlog")
        args.record.parent.mkdir(parents=True, exist_ok=True)
        writer = TlogWriter(args.record)
        streamer.sinks.append(writer)
    if args.connect:
        link = open_link(args.connect, args.system_id)
        streamer.sinks.append(link.sink)
    stop = {"flag": False}

    def on_signal(signum: int, frame: object) -> None:
        stop["flag"] = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        label = flight.run(
            streamer,
            link=link.conn if link else None,
            realtime=args.realtime,
            should_stop=lambda: stop["flag"],
        )
    finally:
        if writer:
            writer.close()
        if link:
            link.close()
    if args.record:
        args.record.with_suffix(".json").write_text(json.dumps(label, indent=2) + "\n")
    f = label["fault"]
    st = label["stats"]
    onset = f"onset {f['onset_s']:.3f} s (time_usec {f['onset_time_usec']})" if f["onset_s"] else ""
    out = label["outputs"]
    outputs = f"; {out['message']} at {out['rate_hz']:g} Hz" if out["message"] else "; no outputs"
    print(
        f"flew {label['mission']} for {st['duration_s']:.2f} s, fault {f['label']} {onset}; "
        f"vehicle {label['vehicle']['name']}, wind {label['wind_ms']:g} m/s, "
        f"mass {label['mass_kg']:g} kg; "
        f"{st['imu_samples']} IMU samples at {label['imu_hz']:g} Hz{outputs}; "
        f"max tilt {st['max_tilt_deg']:.1f} deg, max tracking error {st['max_track_err_m']:.2f} m"
        + (f"; recorded {args.record}" if args.record else "")
    )
    return 0


def _campaign(args: argparse.Namespace) -> int:
    from firmware_sim.campaign import CampaignSpec, run_campaign

    kinds = tuple(k.strip() for k in args.kinds.split(",") if k.strip())
    vehicles = tuple(v.strip().lower() for v in args.vehicles.split(",") if v.strip())
    imu_hz = args.imu_hz
    if imu_hz is None and vehicles == ("f450",):
        imu_hz = 200.0  # as campaign.json has always said for the f450
    spec = CampaignSpec(
        flights=args.flights,
        seed=args.seed,
        imu_hz=imu_hz,
        vehicles=vehicles,
        duration_s=args.duration,
        kinds=kinds,
        missions=tuple(m.strip() for m in args.missions.split(",") if m.strip()),
        outputs=args.outputs,
        output_hz=args.output_hz,
    )
    summary = run_campaign(spec, args.out, workers=args.workers)
    print(summary)
    return 0


def _demo(args: argparse.Namespace) -> int:
    from firmware_sim.demo import run_demo

    return run_demo(
        seed=args.seed, port=args.port, fault=args.fault, models=args.models, outputs=args.outputs
    )


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    handlers = {"fly": _fly, "campaign": _campaign, "demo": _demo}
    try:
        return handlers[args.command](args)
    except FirmwareSimError as exc:
        print(f"firmware-sim: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:  # a file or folder that cannot be written, a port in use
        print(f"firmware-sim: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("firmware-sim: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
