"""Re-choose a checkpoint's thresholds as ``fdid train`` with today's decision defaults and
``--threshold-data`` would, without retraining: the networks do not depend on those flights or
settings, so the result equals a full ``make models`` run for the same recipe (a development aid;
the shipped bundle's thresholds were placed this way, see models/README.md).

    .venv/bin/python tools/rethreshold.py --checkpoint data/checkpoints/hn1000-slow \\
        --data data/campaigns/train --val-data data/campaigns/val-normal \\
        --threshold-data data/campaigns/val-normal-b
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
from pathlib import Path

import numpy as np

from fdid.dataset import load_campaign, split_flights
from fdid.decision import DecisionConfig
from fdid.learn.data import threshold_windows
from fdid.learn.export import load_checkpoint
from fdid.learn.train import choose_thresholds, seed_everything
from fdid.scoring import Mahalanobis
from fdid.windows import Normaliser

log = logging.getLogger("rethreshold")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", required=True, type=Path, help="fdid train output, rewritten")
    p.add_argument("--data", action="append", required=True, help="the training campaigns")
    p.add_argument("--val-data", action="append", default=[], help="its --val-data campaigns")
    p.add_argument("--threshold-data", action="append", default=[], help="normal flights")
    a = p.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    ck = a.checkpoint
    cfg, state, ae, net, _ = load_checkpoint(ck)
    new = DecisionConfig()
    changed = {
        k: (v, getattr(new, k)) for k, v in cfg.decision.__dict__.items() if getattr(new, k) != v
    }
    log.info("decision settings changed (old, new): %s", changed)
    cfg = dataclasses.replace(cfg, decision=new)
    seed_everything(cfg.seed, cfg.threads)

    def load(dirs: list[str]) -> list:
        return [f for d in dirs for f in load_campaign(Path(d), cfg.data.rate_hz, cfg.data.source)]

    flights, val_only, thr_only = load(a.data), load(a.val_data), load(a.threshold_data)
    _, val_f = split_flights(flights, cfg.data.val_fraction, cfg.seed)
    val_f = val_f + val_only
    if sorted(f"{f.campaign}/{f.name}" for f in val_f) != state["flights"]["validation"]:
        raise SystemExit("these are not the campaigns the checkpoint was trained on")
    norm = Normaliser.from_dict(state["normalisation"])
    maha = Mahalanobis.from_params(
        np.array(state["mahalanobis_mean"]), np.array(state["mahalanobis_inv_cov"])
    )
    per_flight, hours = threshold_windows(val_f + thr_only, cfg.data, cfg.data.stride)
    state.update(choose_thresholds(ae, maha, norm, net, per_flight, hours, cfg))
    state["flights"]["threshold"] = sorted(f"{f.campaign}/{f.name}" for f in thr_only)
    state["meta"]["data"] = sorted(
        {*state["meta"].get("data", []), *(f.campaign for f in thr_only)}
    )
    (ck / "state.json").write_text(json.dumps(state, indent=1))
    cj = json.loads((ck / "config.json").read_text())
    cj["decision"] = dict(new.__dict__)
    (ck / "config.json").write_text(json.dumps(cj, indent=2))
    log.info("thresholds rewritten in %s", ck)


if __name__ == "__main__":
    main()
