"""``fdid average``: a bundle whose classifier averages several bundles' classifiers
(:mod:`fdid.learn.average`); the thresholds are then chosen again with ``fdid train
--thresholds-only`` and the gate with ``fdid gate``."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from fdid.errors import require_extra

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    require_extra("onnx", "onnx")
    p.add_argument("--models", required=True, metavar="DIR",
                   help="the base bundle: everything but the classifier comes from it")  # fmt: skip
    p.add_argument("--member", required=True, action="append", metavar="DIR",
                   help="a bundle of the same inputs and classes whose classifier joins the "
                   "average (repeat for more)")  # fmt: skip
    p.add_argument("--out", required=True, metavar="DIR", help="bundle folder to write")
    p.add_argument("--without-base", action="store_true",
                   help="average the members' classifiers only; the base gives the rest (its "
                   "detector, normalisation, namer): e.g. several smaller classifiers in place "
                   "of the base's one")  # fmt: skip


def run(args: argparse.Namespace) -> int:
    from fdid.learn.average import write_average

    m = write_average(Path(args.models), [Path(p) for p in args.member], Path(args.out),
                      args.command_line, include_base=not args.without_base)  # fmt: skip
    n = len(m["classifier"]["members"])
    log.info("%s: the average of %d classifiers; its thresholds are still the base's", args.out, n)
    log.warning(
        "choose the thresholds again on the base's campaigns: fdid train --config RECIPE --data "
        "... --val-data ... --threshold-data ... --thresholds-only %s --out DIR; then fdid gate "
        "--models DIR --data ...",
        args.out,
    )
    return 0
