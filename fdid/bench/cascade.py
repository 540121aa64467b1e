"""How often an averaged classifier needs more than its first member, on a campaign's flights.

    python -m fdid.bench.cascade --models models/outputs --data data/campaigns/dev-normal

For a bundle made by ``fdid average`` (its ``classifier-first.onnx``), every window of the
flights is classified twice, by the whole average and as the daemon does
(:meth:`fdid.bundle.Bundle.decision_log_probabilities`: the first member alone where it is sure
enough of "no fault", the rest of the average fed its output elsewhere). It prints how many
windows needed more than the first member, whether any trigger decision (evidence above the fast
or the slow threshold) differs, the largest difference of log-probability on those windows
(0 where the rest of the average gives the whole's, node for node), and the CPU each way. A
differing trigger decision is a bug: the command exits 1.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def count(models: Path, data: Path, flights: int | None) -> dict[str, float]:
    """The counts over the first ``flights`` flights of ``data`` (all: None)."""
    from fdid.bundle import load_bundle
    from fdid.dataset import load_campaign
    from fdid.decision import fault_evidence_batch

    b = load_bundle(models)
    if b.first_member is None or b.first_alone_log_none is None:
        raise SystemExit(f"{models}: not an average whose first member can decide alone")
    runs = load_campaign(data, rate_hz=b.rate_hz, progress=False)[:flights]
    none, lows = b.none_index, [t for t in (b.fault_threshold, b.slow_threshold) if t]
    out = {"flights": len(runs), "windows": 0, "whole": 0, "mismatches": 0, "cpu_whole_s": 0.0,
           "cpu_decision_s": 0.0, "max_abs_diff": 0.0}  # fmt: skip
    for f in runs:
        x, _ = f.windows(b.window, b.stride, b.channels)
        xn = b.normaliser.apply(x)
        t0 = time.process_time()
        whole = b.log_probabilities(xn)
        t1 = time.process_time()
        decided = b.decision_log_probabilities(xn)
        out["cpu_whole_s"] += t1 - t0
        out["cpu_decision_s"] += time.process_time() - t1
        first = b.first_member.run(None, {"x": xn})[0]
        out["windows"] += len(xn)
        unsure = first[:, none] <= b.first_alone_log_none
        out["whole"] += int(unsure.sum())
        if unsure.any():
            diff = float(abs(decided[unsure] - whole[unsure]).max())
            out["max_abs_diff"] = max(out["max_abs_diff"], diff)
        e_whole, e_dec = fault_evidence_batch(whole, none), fault_evidence_batch(decided, none)
        out["mismatches"] += int(sum(((e_whole > t) != (e_dec > t)).sum() for t in lows))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m fdid.bench.cascade", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--models", type=Path, default=Path("models/outputs"), help="an averaged bundle")
    p.add_argument("--data", type=Path, required=True, help="a campaign folder")
    p.add_argument("--flights", type=int, default=None, help="its first N flights (default all)")
    a = p.parse_args(argv)
    c = count(a.models, a.data, a.flights)
    share = 100 * c["whole"] / max(c["windows"], 1)
    print(f"{c['flights']} flights, {c['windows']} windows: more than the first member ran on "
          f"{c['whole']} ({share:.2f} %), the largest difference there {c['max_abs_diff']:.3g}; "
          f"trigger decisions that differ: {c['mismatches']}; CPU "
          f"{c['cpu_whole_s']:.1f} s the whole average everywhere, {c['cpu_decision_s']:.1f} s "
          "as the daemon runs it")  # fmt: skip
    return 1 if c["mismatches"] else 0


if __name__ == "__main__":
    sys.exit(main())
