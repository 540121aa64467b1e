"""A study script, not product code (docs/learning_experiments.md §17): does a classifier with the
motor outputs as channels separate early loss windows from normal flight? A DCLNN of the default
sizes, 3 epochs, no hard negatives, on data/campaigns/train (split by flight as fdid train does);
the threshold is the highest fault evidence over the normal windows of the first 60 flights of
data/campaigns/val-normal (1.9 h); the delay of each validation propeller loss is its first window
past it.

    .venv/bin/python tools/outputs_probe.py accel,gyro,outputs [thrust]

``thrust`` (docs/learning_experiments.md §21) appends one channel to each window: the log of the
measured specific force over the thrust the four commands ask for (fdid.thrust's ratio, the lag
started at the window's first row), so "half the thrust gone, commands unchanged" is one number.
"""

from __future__ import annotations

import dataclasses
import logging
import sys

import numpy as np
import torch
from torch import nn

from fdid.classes import DEFAULT_CLASSES
from fdid.dataset import load_campaign, split_flights
from fdid.decision import fault_evidence_batch
from fdid.learn.config import OptimConfig, consistent, load_config
from fdid.learn.data import classifier_windows
from fdid.learn.models import Dclnn
from fdid.learn.train import _accuracy, _class_weights, _fit, seed_everything
from fdid.thrust import ACCEL_Z, OUTPUTS, ThrustDrop
from fdid.windows import Normaliser, channel_indices


def main() -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    chan = sys.argv[1].split(",") if len(sys.argv) > 1 else ["accel", "gyro", "outputs"]
    thrust = len(sys.argv) > 2 and sys.argv[2] == "thrust"
    cfg = load_config(None)
    cfg = consistent(
        dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, channels=tuple(chan)))
    )
    seed_everything(0, 1)
    rng = np.random.default_rng(0)
    flights = load_campaign("data/campaigns/train", 100.0, workers=1, progress=False)
    train_f, val_f = split_flights(flights, 0.15, 0)
    normal = load_campaign("data/campaigns/val-normal", 100.0, workers=1, progress=False)[:60]
    dc = cfg.data
    ch = channel_indices(dc.channels)
    td = ThrustDrop()
    lag = td.lag_weights(dc.window, dc.rate_hz)
    az, outs = ch.index(ACCEL_Z), [ch.index(c) for c in OUTPUTS]

    def feat(x: np.ndarray) -> np.ndarray:
        """(N, W, C) → (N, W, C + 1) with the log force/thrust ratio when asked."""
        if not thrust:
            return x
        r = np.log(td.ratio(x, az, outs, lag))
        return np.concatenate([x, r[:, :, None]], axis=2)

    ct = classifier_windows(train_f, dc, rng)
    cv = classifier_windows(val_f, dc, rng)
    ct = dataclasses.replace(ct, x=feat(ct.x))
    cv = dataclasses.replace(cv, x=feat(cv.x))
    norm = Normaliser.fit(ct.x[ct.y == 0])
    counts = np.bincount(ct.y, minlength=len(DEFAULT_CLASSES))
    weights = torch.tensor(_class_weights(counts, dc.none_weight), dtype=torch.float32)
    net = Dclnn(dataclasses.replace(cfg.dclnn, channels=ct.x.shape[2]))
    _fit(
        "dclnn",
        net,
        nn.CrossEntropyLoss(weight=weights),
        torch.from_numpy(norm.apply(ct.x)),
        torch.from_numpy(ct.y),
        torch.from_numpy(norm.apply(cv.x)),
        torch.from_numpy(cv.y),
        OptimConfig(epochs=3),
        1,
        metric=_accuracy,
    )

    def evidence(x: np.ndarray) -> np.ndarray:
        out = []
        with torch.no_grad():
            for i in range(0, len(x), 4096):
                z = net(torch.from_numpy(norm.apply(x[i : i + 4096])))
                out.append(fault_evidence_batch(torch.log_softmax(z, 1).numpy(), 0))
        return np.concatenate(out) if out else np.zeros(0)

    peaks = np.array([evidence(feat(f.windows(25, 2, ch)[0])).max() for f in normal])
    thr = float(peaks.max())
    hours = sum(f.duration_s for f in normal) / 3600
    print(
        f"normal peaks: max {thr:.2f}, p90 {np.percentile(peaks, 90):.2f}, median "
        f"{np.median(peaks):.2f} over {len(normal)} flights ({hours:.1f} h)"
    )
    delays: dict[str, list[float | None]] = {}
    for f in val_f:
        if f.onset_usec is None or f.fault_class.kind != "prop_loss":
            continue
        x, t = f.windows(25, 2, ch)
        x = feat(x)
        hit = np.flatnonzero((t >= f.onset_usec) & (evidence(x) > thr))
        d = (t[hit[0]] - f.onset_usec) / 1e3 if len(hit) else None
        delays.setdefault(f.fault_class.name, []).append(d)
    every = [d for v in delays.values() for d in v]
    got = [d for d in every if d is not None]
    print(
        f"losses {len(every)}, detected {len(got)}, median {np.median(got):.1f} ms, p95 "
        f"{np.percentile(got, 95):.1f} ms, max {max(got):.1f}"
    )
    for k, v in sorted(delays.items()):
        print(k, [None if d is None else round(d) for d in v])


if __name__ == "__main__":
    main()
