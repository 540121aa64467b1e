"""``fdid``: the daemon and its tools. The daemon (``fdid run``, ``replay``) and the learning
commands (``train``, ``eval``, ``export``) are being built (issues 3 and 4); this entry point never
imports torch."""

from __future__ import annotations

import argparse
import sys

from fdid import __version__


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="fdid",
        description="On-board fault detection and identification for multirotors, over MAVLink. "
        "Commands arrive with the daemon and learning issues; for now see firmware-sim.",
    )
    p.add_argument("--version", action="version", version=f"fdid {__version__}")
    return p


def main(argv: list[str] | None = None) -> int:
    build_parser().parse_args(argv)
    build_parser().print_help()
    return 0


if __name__ == "__main__":
    sys.exit(main())
