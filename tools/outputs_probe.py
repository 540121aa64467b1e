"""A study script, not product code (docs/learning_experiments.md §17): does a classifier with the
motor outputs as channels separate early loss windows from normal flight? A DCLNN of the default
sizes, 3 epochs, no hard negatives, on data/campaigns/train (split by flight as fdid train does);
the threshold is the highest fault evidence over the normal windows of the first 60 flights of
data/campaigns/val-normal (1.9 h); the delay of each validation propeller loss is its first window
past it.

    .venv/bin/python tools/outputs_probe.py accel,gyro,outputs [thrust] [--relative] [--sitl DIR]

``--relative`` (docs/learning_experiments.md §27) takes the outputs relative to their level in each
window (fdid.windows.relative_to_window); ``--hover TAU`` (§28) takes them less the hover command
learnt in flight (fdid.hover, time constant TAU s) instead. ``--sitl DIR`` also scores a campaign
of another vehicle (``python -m fdid.bench.sitl_campaign``) at the same threshold: its normal
flights' peaks and its propeller losses' delays, and whether the first window past the threshold
names the motors right.

``thrust`` (docs/learning_experiments.md §21) appends one channel to each window: the log of the
measured specific force over the thrust the four commands ask for (fdid.thrust's ratio, the lag
started at the window's first row), so "half the thrust gone, commands unchanged" is one number.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from fdid.classes import DEFAULT_CLASSES
from fdid.dataset import FlightData, load_campaign, split_flights
from fdid.decision import fault_evidence_batch
from fdid.hover import HoverConfig, hover_relative
from fdid.learn.config import OptimConfig, consistent, load_config
from fdid.learn.data import classifier_windows
from fdid.learn.models import Dclnn
from fdid.learn.train import (
    _accuracy,
    _class_weights,
    _fit,
    relative_positions,
    seed_everything,
)
from fdid.thrust import ACCEL_Z, OUTPUTS, ThrustDrop
from fdid.windows import Normaliser, channel_indices


def main() -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("channels", nargs="?", default="accel,gyro,outputs")
    ap.add_argument("thrust", nargs="?", choices=["thrust"])
    ap.add_argument("--relative", action="store_true")
    ap.add_argument("--hover", type=float, default=None, metavar="TAU")
    ap.add_argument("--sitl", default=None)
    ap.add_argument("--save", default=None, help="write the network, normaliser and threshold")
    ap.add_argument("--load", default=None, help="score --sitl with a --save'd probe, no training")
    ap.add_argument(
        "--sitl-threshold", type=float, default=None,
        help="score --sitl at this threshold instead (what calibrate would place), a diagnostic",
    )  # fmt: skip
    args = ap.parse_args()
    chan = args.channels.split(",")
    thrust = args.thrust == "thrust"
    cfg = load_config(None)
    cfg = consistent(
        dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, channels=tuple(chan)))
    )
    seed_everything(0, 1)
    rng = np.random.default_rng(0)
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

    if args.load:
        saved = torch.load(args.load, weights_only=False)
        net = Dclnn(dataclasses.replace(cfg.dclnn, channels=saved["channels"]))
        net.load_state_dict(saved["net"])
        net.eval()
        norm = Normaliser.from_dict(saved["norm"])
        thr = saved["thr"] if args.sitl_threshold is None else args.sitl_threshold
        other(args.sitl, thr, ch, feat, lambda x: _log_p(net, norm, x), args.hover)
        return
    flights = _load("data/campaigns/train", args.hover)
    train_f, val_f = split_flights(flights, 0.15, 0)
    normal = _load("data/campaigns/val-normal", args.hover)[:60]
    ct = classifier_windows(train_f, dc, rng)
    cv = classifier_windows(val_f, dc, rng)
    ct = dataclasses.replace(ct, x=feat(ct.x))
    cv = dataclasses.replace(cv, x=feat(cv.x))
    rel = relative_positions(dataclasses.replace(dc, outputs_relative=args.relative))
    norm = Normaliser.fit(ct.x[ct.y == 0], rel)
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

    def log_p(x: np.ndarray) -> np.ndarray:
        return _log_p(net, norm, x)

    def evidence(x: np.ndarray) -> np.ndarray:
        return fault_evidence_batch(log_p(x), 0)

    peaks = np.array([evidence(feat(f.windows(25, 2, ch)[0])).max() for f in normal])
    thr = float(peaks.max())
    if args.save:
        torch.save(
            {"net": net.state_dict(), "norm": norm.as_dict(), "thr": thr,
             "channels": ct.x.shape[2]},
            args.save,
        )  # fmt: skip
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
    if args.sitl:
        other(args.sitl, thr, ch, feat, log_p, args.hover)


def _load(path: str, hover: float | None) -> list[FlightData]:
    """A campaign's flights, their outputs less the hover estimate with ``hover`` (its tau)."""
    flights = load_campaign(path, 100.0, workers=1, progress=False)
    if hover is None:
        return flights
    cfg = HoverConfig(tau_s=hover)
    for f in flights:
        if f.outputs is not None:
            f.outputs = hover_relative(f.outputs, f.grid_rate_hz, cfg)
    return flights


def _log_p(net: nn.Module, norm: Normaliser, x: np.ndarray) -> np.ndarray:
    """(N, W, C) raw windows → (N, classes) log-probabilities."""
    out = []
    net.eval()
    with torch.no_grad():
        for i in range(0, len(x), 4096):
            z = net(torch.from_numpy(norm.apply(x[i : i + 4096])))
            out.append(torch.log_softmax(z, 1).numpy())
    return np.concatenate(out) if out else np.zeros((0, len(DEFAULT_CLASSES)))


def other(
    path: str, thr: float, ch: list[int], feat: Callable, log_p: Callable, hover: float | None
) -> None:
    """Another vehicle's campaign at the F450's threshold: normal peaks, loss delays, names."""
    flights = [f for f in _load(path, hover) if f.has_outputs]
    normal_peaks, rows = [], []
    for f in flights:
        x, t = f.windows(25, 2, ch)
        if not len(x):
            continue
        lp = log_p(feat(x))
        ev = fault_evidence_batch(lp, 0)
        pre = ev if f.onset_usec is None else ev[t < f.onset_usec]
        if len(pre):
            normal_peaks.append(float(pre.max()))
        if f.onset_usec is None or f.fault_class.kind != "prop_loss":
            continue
        hit = np.flatnonzero((t >= f.onset_usec) & (ev > thr))
        if not len(hit):
            rows.append((f.fault_class.name, None, False))
            continue
        k = hit[0]
        named = DEFAULT_CLASSES[int(np.argmax(lp[k, 1:])) + 1] == f.fault_class
        rows.append((f.fault_class.name, (t[k] - f.onset_usec) / 1e3, named))
    peaks = np.array(normal_peaks)
    got = [d for _, d, _ in rows if d is not None]
    print(
        f"{path}: {len(flights)} flights; normal peaks max {peaks.max():.2f}, p90 "
        f"{np.percentile(peaks, 90):.2f}; {int((peaks > thr).sum())} flights over {thr:.2f} "
        f"before any onset"
    )
    if got:
        print(
            f"  losses {len(rows)}, detected {len(got)}, median {np.median(got):.1f} ms, p95 "
            f"{np.percentile(got, 95):.1f} ms, named right at detection "
            f"{sum(n for _, _, n in rows)}/{len(rows)}"
        )
    by: dict[str, list[str]] = {}
    for name, d, n in rows:
        by.setdefault(name, []).append("-" if d is None else f"{d:.0f}{'' if n else '!'}")
    for k, v in sorted(by.items()):
        print(" ", k, " ".join(v))


if __name__ == "__main__":
    main()
