"""``fdid``: the daemon and its tools. Each sub-command lives in its own module and is imported only
when chosen, so ``fdid run`` and ``fdid replay`` never import torch (only ``train`` and ``export``
do)."""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import shlex
import sys

from fdid import __version__
from fdid.errors import FdidError

# sub-command → module with ``add_arguments(parser)`` and ``run(args) -> int``
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("fdid.daemon.cli_run", "watch a live MAVLink link and alert on propeller faults"),
    "replay": ("fdid.daemon.cli_replay", "run the daemon's pipeline over a .tlog, .bin or .ulg"),
    "train": ("fdid.learn.cli_train", "train the detector and the classifier on campaigns"),
    "export": ("fdid.learn.cli_export", "export a trained checkpoint as an ONNX model bundle"),
    "average": (
        "fdid.learn.cli_average",
        "average several bundles' classifiers in one bundle (thresholds chosen again after)",
    ),
    "eval": ("fdid.evaluation.cli_eval", "evaluate a model bundle (and baselines) on a campaign"),
    "signing": (
        "fdid.daemon.cli_signing",
        "make a MAVLink 2 signing key and give it to the autopilot",
    ),
    "calibrate": (
        "fdid.calibration.cli",
        "fit a bundle to one vehicle from its own normal flights",
    ),
    "torque": (
        "fdid.learn.cli_torque",
        "fit a bundle's torque trigger (the commands' unexplained torque) on normal flights",
    ),
    "gate": (
        "fdid.evaluation.cli_gate",
        "choose a bundle's model gate (no model on calm windows) on its training campaigns",
    ),
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="fdid",
        description="On-board fault detection and identification for multirotors, over MAVLink: "
        "detects a broken propeller or motor from the IMU stream and names it.",
    )
    p.add_argument("--version", action="version", version=f"fdid {__version__}")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        sp = sub.add_parser(name, help=help_text, description=help_text)
        if name == command:  # only the chosen command's module is imported
            importlib.import_module(module).add_arguments(sp)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    command = next((a for a in argv if a in COMMANDS), None)
    try:
        parser = build_parser(command)
    except FdidError as e:  # e.g. the training extra is not installed
        print(f"fdid: error: {e}", file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    args.command_line = "fdid " + shlex.join(argv)  # recorded in checkpoints, bundles, reports
    if args.command is None:
        parser.print_help()
        return 0
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    try:
        return int(importlib.import_module(COMMANDS[args.command][0]).run(args) or 0)
    except FdidError as e:
        print(f"fdid {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"fdid {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # its output piped into head or a closed pager: no traceback
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
