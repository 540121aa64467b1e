"""Per-flight table of what a bundle did on campaigns (a development aid, never on test
campaigns when tuning): class, mission, environment, delay, identifications, false alarms with
their time in the flight and which detector fired.

    .venv/bin/python tools/diagnose.py --models models --data data/campaigns/dev --out build/dev.csv
"""

from __future__ import annotations

import argparse
import csv
import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from fdid.dataset import load_campaign
from fdid.evaluation import cli_eval


def _row(o, flight) -> dict:
    lab = flight.label
    env = lab.get("environment", {})
    boot = int(lab.get("boot_time_usec", 0))
    fas = [e for e in o.events if e.event in ("anomaly", "fault")]
    end = flight.normal_end_usec
    fas = [e for e in fas if end is None or e.time_usec < end]
    fa_desc = ";".join(
        f"{(e.time_usec - boot) / 1e6:.2f}s:{e.event}:{e.kind}:{'+'.join(map(str, e.motors))}"
        f":sc{e.score:.1f}"
        for e in fas
    )
    stats = lab.get("stats", {})
    return {
        "name": f"{o.campaign}/{o.name}",
        "cls": o.cls.name,
        "factor": round(o.thrust_factor, 2),
        "mission": o.mission,
        "wind": env.get("wind_speed_ms"),
        "turb": env.get("turbulence_severity"),
        "mass": env.get("mass_kg"),
        "onset_s": (lab.get("fault") or {}).get("onset_s"),
        "delay_ms": o.delay_ms,
        "first": o.first_ident,
        "at100": o.ident_at.get(100),
        "at300": o.ident_at.get(300),
        "at500": o.ident_at.get(500),
        "win300": o.window_pred_at.get(300),
        "max_det_pre": float(np.max(o.detection[o.roc_label == 0], initial=0.0)),
        "false_alarms": o.false_alarms,
        "fa": fa_desc,
        "landed_s": stats.get("landed_s"),
        "max_tilt": stats.get("max_tilt_deg"),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--models", default="models")
    p.add_argument("--data", action="append", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--workers", type=int, default=os.cpu_count())
    a = p.parse_args()
    from fdid.bundle import load_bundle

    b = load_bundle(a.models)
    flights = [f for d in a.data for f in load_campaign(d, b.rate_hz, "auto")]
    with ProcessPoolExecutor(a.workers, initializer=cli_eval._init, initargs=(a.models,)) as ex:
        outs = list(ex.map(cli_eval._one, flights, chunksize=2))
    rows = [_row(o, f) for o, f in zip(outs, flights, strict=True)]
    with open(a.out, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


if __name__ == "__main__":
    main()
