"""``fdid export``: a checkpoint as the ONNX bundle that ``fdid run`` loads."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from fdid.errors import require_torch

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    require_torch()
    p.add_argument("--checkpoint", required=True, metavar="DIR", help="output of fdid train")
    p.add_argument("--out", required=True, metavar="DIR", help="bundle folder to write")


def run(args: argparse.Namespace) -> int:
    from fdid.bundle import load_bundle
    from fdid.learn.export import export

    command = args.command_line
    manifest = export(Path(args.checkpoint), Path(args.out), command)
    load_bundle(args.out)  # what the daemon will do: verify it loads
    size = sum((Path(args.out) / f).stat().st_size for f in manifest["files"])
    log.info(
        "bundle written to %s (%.2f MB), threshold %.3f",
        args.out,
        size / 1e6,
        manifest["detector"]["threshold"],
    )
    return 0
