"""The training loop for both networks, then the Mahalanobis fit and the threshold choice on
validation normal flights. Deterministic for a seed (fixed threads, seeded permutations)."""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from fdid.classes import DEFAULT_CLASSES
from fdid.dataset import FlightData, split_flights
from fdid.decision import fault_evidence_batch
from fdid.learn.config import DataConfig, OptimConfig, TrainConfig
from fdid.learn.data import (
    classifier_windows,
    emphasise_early,
    namer_flights,
    namer_windows,
    normal_windows,
    threshold_windows,
)
from fdid.learn.distil import DistilLoss, Teacher, label_accuracy
from fdid.learn.infer import OrtScorer
from fdid.learn.models import AutoEnc, Dclnn
from fdid.scoring import Mahalanobis, choose_trigger_thresholds
from fdid.thrust import WindowDrop
from fdid.trim import new_rows, trim_series
from fdid.windows import OUTPUT_CHANNELS, Normaliser, channel_indices, command_columns

log = logging.getLogger(__name__)
NONE = next(i for i, c in enumerate(DEFAULT_CLASSES) if c.kind == "none")  # "no fault" index


def seed_everything(seed: int, threads: int) -> None:
    torch.manual_seed(seed)
    torch.set_num_threads(max(1, threads))
    torch.use_deterministic_algorithms(True)
    torch.set_flush_denormal(True)  # LSTM training on CPU slows ~20x on denormal floats


def _batches(n: int, batch: int, gen: torch.Generator):
    order = torch.randperm(n, generator=gen)
    for i in range(0, n, batch):
        yield order[i : i + batch]


def _fit(
    name: str,
    model: nn.Module,
    loss_fn,
    x_train: torch.Tensor,
    y_train: torch.Tensor | None,
    x_val: torch.Tensor,
    y_val: torch.Tensor | None,
    opt_cfg: OptimConfig,
    seed: int,
    metric=None,
) -> list[dict]:
    """Adam with early stopping on the validation metric (higher is better) when given, else on
    the validation loss; keeps the best weights."""
    gen = torch.Generator().manual_seed(seed)
    opt = torch.optim.Adam(model.parameters(), lr=opt_cfg.lr, weight_decay=opt_cfg.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, opt_cfg.epochs))
    best, best_state, bad, history = float("inf"), None, 0, []
    for epoch in range(1, opt_cfg.epochs + 1):
        t0 = time.monotonic()
        model.train()
        total, count = 0.0, 0
        for idx in _batches(len(x_train), opt_cfg.batch, gen):
            xb = x_train[idx]
            out = model(xb)
            loss = loss_fn(out, xb if y_train is None else y_train[idx])
            opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(model.parameters(), 5.0)
            opt.step()
            total += loss.item() * len(idx)
            count += len(idx)
        sched.step()
        model.eval()
        with torch.no_grad():
            vl, vm, n = 0.0, 0.0, 0
            for i in range(0, len(x_val), 2048):
                xb = x_val[i : i + 2048]
                out = model(xb)
                target = xb if y_val is None else y_val[i : i + 2048]
                vl += float(loss_fn(out, target)) * len(xb)
                if metric is not None:
                    vm += float(metric(out, target)) * len(xb)
                n += len(xb)
        val = vl / max(1, n)
        row = {
            "epoch": epoch,
            "train_loss": total / max(1, count),
            "val_loss": val,
            "seconds": round(time.monotonic() - t0, 1),
        }
        if metric is not None:
            row["val_accuracy"] = vm / max(1, n)
        history.append(row)
        extra = f" val_acc {row['val_accuracy']:.4f}" if metric is not None else ""
        log.info(
            "%s epoch %d/%d: train %.5f val %.5f%s (%.1f s)",
            name,
            epoch,
            opt_cfg.epochs,
            row["train_loss"],
            val,
            extra,
            row["seconds"],
        )
        objective = -row["val_accuracy"] if metric is not None else val
        if objective < best - 1e-6:
            best, bad = objective, 0
            best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        else:
            bad += 1
            if bad >= opt_cfg.patience:
                log.info("%s: no improvement for %d epochs, stopping", name, bad)
                break
    if best_state is not None:
        model.load_state_dict(best_state)
    model.eval()
    return history


def _class_weights(counts: np.ndarray, none_weight: float) -> np.ndarray:
    """Per-class loss weights: "no fault" (class 0) carries ``none_weight`` of the total, the
    fault classes share the rest equally; as a detector the classifier must be sure of normal."""
    w = np.zeros(len(counts))
    present = np.flatnonzero(counts[1:] > 0) + 1
    n = counts.sum()
    if counts[0] > 0:
        w[0] = none_weight * n / counts[0]
    w[present] = (1.0 - none_weight) * n / (len(present) * counts[present])
    return w


def _hard_negatives(
    net: Dclnn, norm: Normaliser, flights: list[FlightData], cfg: TrainConfig
) -> np.ndarray:
    """(K, W, C) raw training normal windows with the highest fault evidence."""
    hn = cfg.hard_negatives
    log_probs = OrtScorer(net, cfg.threads)
    best_x: list[np.ndarray] = []
    best_e: list[np.ndarray] = []
    for f in flights:  # windowed and scored flight by flight: hours of flight stay small
        x = normal_windows([f], cfg.data, hn.stride)[0]
        if not len(x):
            continue
        e = fault_evidence_batch(log_probs(norm.apply(x)), NONE)
        top = np.argsort(e)[::-1][: hn.count]
        best_x.append(x[top])
        best_e.append(e[top])
    if not best_x:
        return np.zeros((0, cfg.data.window, len(channel_indices(cfg.data.channels))))
    e = np.concatenate(best_e)
    top = np.argsort(e)[::-1][: hn.count]
    log.info(
        "hard negatives: %d normal windows with fault evidence %.2f to %.2f",
        len(top),
        e[top[0]],
        e[top[-1]],
    )
    return np.concatenate(best_x)[top]


@dataclass
class TrainResult:
    autoenc: AutoEnc
    dclnn: Dclnn
    state: dict
    parity_windows: np.ndarray  # (100, W, C) normalised validation windows for export checks
    namer: Dclnn | None = None  # the partial-loss namer (motor 1..4), when trained


def _accuracy(out: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    return (out.argmax(dim=1) == y).float().mean()


def train_namer(
    train_f: list[FlightData],
    val_f: list[FlightData],
    norm: Normaliser,
    cfg: TrainConfig,
) -> tuple[Dclnn | None, dict]:
    """The partial-loss namer on the training flights' partial (and single-motor) losses,
    early-stopped on the validation flights'; (None, why) when there are too few windows. Its
    own torch seed, so that it leaves the two other networks as they would be without it."""
    nc = cfg.namer
    xt, yt = namer_windows(train_f, cfg.data, nc.after_s, nc.singles)
    xv, yv = namer_windows(val_f, cfg.data, nc.after_s, nc.singles)
    if not len(yv) and len(yt):  # no partial or single-motor loss among the validation flights
        log.warning("namer: no validation windows; holding out some of its training flights")
        own = namer_flights(train_f, nc.singles)
        order = np.random.default_rng(cfg.seed + 5).permutation(len(own))
        n_held = max(1, round(cfg.data.val_fraction * len(own))) if len(own) > 1 else 0
        keep = [own[i] for i in sorted(order[n_held:])]
        held = [own[i] for i in sorted(order[:n_held])]
        xt, yt = namer_windows(keep, cfg.data, nc.after_s, nc.singles)
        xv, yv = namer_windows(held, cfg.data, nc.after_s, nc.singles)
    counts = np.bincount(yt, minlength=4)
    info: dict[str, Any] = {"motors": [1, 2, 3, 4], "windows": [len(yt), len(yv)]}
    if len(yt) < nc.min_windows or not len(yv):
        log.warning(
            "namer: %d training and %d validation windows (need %d and 1): no namer; partial "
            "losses are named by the classifier",
            len(yt),
            len(yv),
            nc.min_windows,
        )
        return None, {**info, "skipped": True}
    log.info("namer: %d training windows, %d validation; per motor %s", len(yt), len(yv), counts)
    torch.manual_seed(cfg.seed)
    namer = Dclnn(dataclasses.replace(cfg.dclnn, n_classes=4))
    weights = torch.tensor(len(yt) / (4 * np.maximum(1, counts)), dtype=torch.float32)
    info["history"] = _fit(
        "namer",
        namer,
        nn.CrossEntropyLoss(weight=weights),
        torch.from_numpy(norm.apply(xt)),
        torch.from_numpy(yt),
        torch.from_numpy(norm.apply(xv)),
        torch.from_numpy(yv),
        nc.optim,
        cfg.seed + 5,
        metric=_accuracy,
    )
    return namer, info


def choose_thresholds(
    ae: AutoEnc,
    maha: Mahalanobis,
    norm: Normaliser,
    net: Dclnn,
    normal_flights: list[FlightData],
    cfg: TrainConfig,
    trim_flights: list[FlightData] | None = None,
) -> dict[str, Any]:
    """Each trigger's threshold on the normal windows of the validation and threshold flights
    (at the daemon's stride, one run per airborne span, see ``threshold_windows``), scored as
    the daemon scores them (the autoencoder every ``detector_every``-th window from the first),
    debounced as the Decider debounces, for an equal share of the false-alarm target. The
    checkpoint state's threshold entries."""
    errors, log_probs = OrtScorer(ae, cfg.threads), OrtScorer(net, cfg.threads)
    return thresholds_from_scorers(errors, log_probs, maha, norm, normal_flights, cfg, trim_flights)


def thresholds_from_scorers(
    errors: OrtScorer,
    log_probs: OrtScorer,
    maha: Mahalanobis,
    norm: Normaliser,
    normal_flights: list[FlightData],
    cfg: TrainConfig,
    trim_flights: list[FlightData] | None = None,
    evidence: Callable[[np.ndarray], np.ndarray] | None = None,
) -> dict[str, Any]:
    """:func:`choose_thresholds` with the networks already as scorers (a checkpoint's, or an
    exported bundle's files: ``fdid train --thresholds-only BUNDLE``); ``evidence``: normalised
    windows → the classifier's fault evidence, in place of ``log_probs``' (an averaged
    classifier's bounded evidence, :class:`~fdid.learn.infer.BoundedEvidence`)."""
    d = cfg.decision
    per_flight, hours = threshold_windows(normal_flights, cfg.data, cfg.data.stride)
    flights = [x for x in per_flight if len(x)]
    t0 = time.monotonic()
    total = sum(len(x) for x in flights)
    log.info(
        "thresholds: scoring %d windows of %d flights (%.2f h) with the detector%s",
        total, len(flights), hours, " and the classifier" if d.classifier_trigger else "",
    )  # fmt: skip
    step = _Progress("detector", total)
    scores = [step(maha.score(errors(norm.apply(x[:: d.detector_every]))), len(x)) for x in flights]
    ev = None
    if d.classifier_trigger:
        step = _Progress("classifier", total)
        if evidence is None:
            evidence = lambda xn: fault_evidence_batch(log_probs(xn), NONE)  # noqa: E731
        ev = [step(evidence(norm.apply(x)), len(x)) for x in flights]
    drops = None
    if d.classifier_trigger and d.thrust_trigger:  # raw windows, as the daemon computes it
        drop = WindowDrop(
            d.thrust_drop(), channel_indices(cfg.data.channels), cfg.data.window, cfg.data.rate_hz
        )
        drops = [drop(x) for x in flights]
    trims, trim_hours = None, hours
    if d.trim_trigger:  # raw windows, one decision per run, as the daemon computes it
        tcols = command_columns(channel_indices(cfg.data.channels))
        more, more_hours = threshold_windows(list(trim_flights or []), cfg.data, cfg.data.stride)
        trims = [
            trim_series(
                new_rows(x, cfg.data.stride, tcols),
                d.trim_tau_s,
                cfg.data.rate_hz,
                d.trim_statistic,
            )
            for x in flights + [x for x in more if len(x)]
        ]
        trim_hours = hours + more_hours
    out = choose_trigger_thresholds(
        scores, ev, hours, d, drops=drops, trims=trims, trim_hours=trim_hours
    )
    for key, name in (("threshold", "detector"), ("fault_threshold", "classifier trigger"),
                      ("slow_threshold", "slow trigger"),
                      ("thrust_threshold", "thrust trigger"),
                      ("trim_threshold", "trim trigger")):  # fmt: skip
        c = out[f"{key}_choice"]
        if c is not None:
            log.info(
                "%s threshold %.3f (empirical %.3f, tail %.3f) from %.2f validation flight-hours",
                name,
                c["threshold"],
                c["empirical"],
                c["extrapolated"],
                c["normal_hours"],
            )
    n = sum(len(x) for x in flights)
    log.info("thresholds: %d validation windows scored in %.0f s", n, time.monotonic() - t0)
    return out


class _Progress:
    """Logs how far a long scoring pass has come, at most once a minute: hands back what it is
    given, counting ``n`` windows done."""

    def __init__(self, what: str, total: int, every_s: float = 60.0) -> None:
        self._what, self._total, self._every = what, total, every_s
        self._done, self._t0 = 0, time.monotonic()
        self._last = self._t0

    def __call__(self, value: Any, n: int) -> Any:
        self._done += n
        now = time.monotonic()
        if now - self._last >= self._every and self._done < self._total:
            self._last = now
            rate = self._done / (now - self._t0)
            log.info(
                "thresholds: %s %d of %d windows (%.0f %%), about %.0f s left",
                self._what, self._done, self._total, 100 * self._done / self._total,
                (self._total - self._done) / rate,
            )  # fmt: skip
        return value


def _classifier_objective(cfg: TrainConfig, teacher: Teacher | None):
    """(loss from class weights, targets from raw windows and labels, early-stopping metric):
    cross-entropy on the labels, or with a teacher :mod:`fdid.learn.distil`'s."""
    if teacher is None:
        return (
            lambda w: nn.CrossEntropyLoss(weight=w),
            lambda x, y: torch.from_numpy(y),
            _accuracy,
        )
    log.info(
        "distillation: the teacher %s's probabilities at T=%.2f carry %.0f %% of the loss",
        teacher.path,
        cfg.distil.temperature,
        100 * cfg.distil.weight,
    )
    return (lambda w: DistilLoss(w, cfg.distil), teacher.targets, label_accuracy)


def relative_positions(dc: DataConfig) -> tuple[int, ...]:
    """The window positions of the motor outputs when ``dc.outputs_relative`` asks for them
    relative to the window (none otherwise)."""
    if not dc.outputs_relative:
        return ()
    return tuple(i for i, c in enumerate(channel_indices(dc.channels)) if c in OUTPUT_CHANNELS)


def train(
    flights: list[FlightData],
    cfg: TrainConfig,
    val_only: list[FlightData] | None = None,
    threshold_only: list[FlightData] | None = None,
    namer_only: list[FlightData] | None = None,
    teacher: Teacher | None = None,
    trim_only: list[FlightData] | None = None,
    negative_only: list[FlightData] | None = None,
) -> TrainResult:
    """Both networks, the Mahalanobis model and the thresholds, from campaign flights;
    ``val_only`` flights (e.g. a campaign of normal flights) are used for validation only,
    ``threshold_only`` flights (normal flights) only to choose the thresholds: more hours there
    place the thresholds for a low false-alarm rate without changing the networks;
    ``namer_only`` flights (faulty flights, split by flight as well) only for the partial-loss
    namer, trained last (``cfg.namer``). With a ``teacher`` the classifier learns its
    probabilities beside the labels (``cfg.distil``, :mod:`fdid.learn.distil`). ``trim_only``
    normal flights place only the trim trigger's threshold (no network needs them).
    ``negative_only`` normal flights (e.g. hard manoeuvres) join only the classifier's "no fault"
    examples and the hard negatives' search: the detector, the split and the thresholds do not
    see them."""
    seed_everything(cfg.net_seed, cfg.threads)
    rng = np.random.default_rng(cfg.seed)
    dc = cfg.data
    train_f, val_f = split_flights(flights, dc.val_fraction, cfg.seed)
    val_f = val_f + list(val_only or [])
    log.info("flights: %d train, %d validation", len(train_f), len(val_f))
    # --- detector ----------------------------------------------------------------------------
    xn, _ = normal_windows(train_f, dc, dc.detector_stride)
    if len(xn) > dc.max_normal_windows:
        xn = xn[np.sort(rng.choice(len(xn), dc.max_normal_windows, replace=False))]
    xv, _ = normal_windows(val_f, dc, dc.detector_stride * 2)
    if len(xv) > dc.max_normal_windows // 3:  # the validation loss needs no more
        xv = xv[np.sort(rng.choice(len(xv), dc.max_normal_windows // 3, replace=False))]
    if len(xn) < 100 or len(xv) < 10:
        from fdid.errors import DataError

        raise DataError(f"too little normal flight to train on ({len(xn)} windows)")
    norm = Normaliser.fit(xn, relative_positions(dc))
    xn_t = torch.from_numpy(norm.apply(xn))
    xv_t = torch.from_numpy(norm.apply(xv))
    log.info("detector: %d training and %d validation normal windows", len(xn), len(xv))
    ae = AutoEnc(cfg.autoenc)
    ae_hist = _fit(
        "autoenc", ae, nn.MSELoss(), xn_t, None, xv_t, None, cfg.optim_autoenc, cfg.net_seed
    )
    maha = Mahalanobis().fit(OrtScorer(ae, cfg.threads)(xn_t.numpy()))
    # --- classifier --------------------------------------------------------------------------
    neg_f = list(negative_only or [])
    ct = emphasise_early(classifier_windows(train_f + neg_f, dc, rng), dc.early_s, dc.early_repeats)
    cv = classifier_windows(val_f, dc, rng)
    counts = np.bincount(ct.y, minlength=len(DEFAULT_CLASSES))
    log.info(
        "classifier: %d training windows, %d validation; per class %s",
        len(ct.y),
        len(cv.y),
        counts.tolist(),
    )
    weights = torch.tensor(_class_weights(counts, dc.none_weight), dtype=torch.float32)
    net = Dclnn(cfg.dclnn)
    loss, targets, metric = _classifier_objective(cfg, teacher)
    cv_target = targets(cv.x, cv.y)
    cl_hist = _fit(
        "dclnn",
        net,
        loss(weights),
        torch.from_numpy(norm.apply(ct.x)),
        targets(ct.x, ct.y),
        torch.from_numpy(norm.apply(cv.x)),
        cv_target,
        cfg.optim_dclnn,
        cfg.net_seed + 1,
        metric=metric,
    )
    hn = cfg.hard_negatives
    mined: list[np.ndarray] = []
    for r in range(hn.rounds if hn.count and hn.epochs else 0):
        mined.append(_hard_negatives(net, norm, train_f + neg_f, cfg))
        hx = np.concatenate(mined)  # this round's windows and every earlier round's
        x2 = np.concatenate([ct.x, np.repeat(hx, hn.repeats, axis=0)])
        y2 = np.concatenate([ct.y, np.zeros(len(hx) * hn.repeats, np.int64)])
        counts2 = np.bincount(y2, minlength=len(DEFAULT_CLASSES))
        weights2 = torch.tensor(_class_weights(counts2, dc.none_weight), dtype=torch.float32)
        cl_hist += _fit(
            f"dclnn (hard negatives{f', round {r + 1}' if hn.rounds > 1 else ''})",
            net,
            loss(weights2),
            torch.from_numpy(norm.apply(x2)),
            targets(x2, y2),
            torch.from_numpy(norm.apply(cv.x)),
            cv_target,
            OptimConfig(
                epochs=hn.epochs,
                batch=cfg.optim_dclnn.batch,
                lr=hn.lr,
                weight_decay=cfg.optim_dclnn.weight_decay,
                patience=hn.epochs,
            ),
            cfg.net_seed + 2 + r,
            metric=metric,
        )
    # --- thresholds on validation normal flights, at the daemon's stride ----------------------
    thresholds = choose_thresholds(
        ae, maha, norm, net, val_f + list(threshold_only or []), cfg, trim_only
    )
    # --- the partial-loss namer, last: the networks above are as they would be without it -----
    namer, namer_info = None, {}
    namer_train, namer_val = split_flights(list(namer_only or []), dc.val_fraction, cfg.seed)
    if cfg.namer.enabled:
        namer, namer_info = train_namer(train_f + namer_train, val_f + namer_val, norm, cfg)
    state = {
        "normalisation": norm.as_dict(),
        "mahalanobis_mean": maha.mean_.tolist(),
        "mahalanobis_inv_cov": maha.inv_cov_.tolist(),
        **thresholds,
        "classes": [c.name for c in DEFAULT_CLASSES],
        "history": {"autoenc": ae_hist, "dclnn": cl_hist},
        "namer": namer_info,
        **({"teacher": teacher.describe()} if teacher is not None else {}),
        "flights": {
            "train": sorted(f"{f.campaign}/{f.name}" for f in train_f),
            "validation": sorted(f"{f.campaign}/{f.name}" for f in val_f),
            "threshold": sorted(f"{f.campaign}/{f.name}" for f in threshold_only or []),
            "trim_threshold": sorted(f"{f.campaign}/{f.name}" for f in trim_only or []),
            "negatives": sorted(f"{f.campaign}/{f.name}" for f in neg_f),
            "namer_train": sorted(f"{f.campaign}/{f.name}" for f in namer_train),
            "namer_validation": sorted(f"{f.campaign}/{f.name}" for f in namer_val),
        },
    }
    pick = rng.choice(len(xv), size=min(100, len(xv)), replace=False)
    return TrainResult(ae, net, state, norm.apply(xv[np.sort(pick)]), namer)


def save_checkpoint(result: TrainResult, cfg: TrainConfig, out: Path, meta: dict) -> None:
    """``config.json``, ``state.json`` (normalisation, Mahalanobis, threshold, classes, history,
    flights) and the two state dicts."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(cfg.as_dict(), indent=2))
    (out / "state.json").write_text(json.dumps({**result.state, "meta": meta}, indent=1))
    torch.save(result.autoenc.state_dict(), out / "autoenc.pt")
    torch.save(result.dclnn.state_dict(), out / "dclnn.pt")
    (out / "namer.pt").unlink(missing_ok=True)  # a namer from an earlier run is not this one's
    if result.namer is not None:
        torch.save(result.namer.state_dict(), out / "namer.pt")
    np.save(out / "parity_windows.npy", result.parity_windows)


def rethreshold(
    ckpt: Path,
    flights: list[FlightData],
    cfg: TrainConfig,
    val_only: list[FlightData] | None = None,
    threshold_only: list[FlightData] | None = None,
    trim_only: list[FlightData] | None = None,
) -> TrainResult:
    """A checkpoint's networks, normalisation, Mahalanobis model and namer as they are, with
    the thresholds chosen again for ``cfg``'s decision settings, on the validation and threshold
    flights the checkpoint's training used (a change of trigger debounce needs no retraining:
    the networks do not depend on it). The data, network and seed settings must be the
    checkpoint's, and ``flights`` must split into its validation flights."""
    from fdid.errors import ConfigError, DataError
    from fdid.learn.export import load_checkpoint, load_namer

    old, state, ae, net, parity = load_checkpoint(ckpt)
    differ = [k for k in ("seed", "data", "autoenc", "dclnn") if getattr(old, k) != getattr(cfg, k)]
    if differ:
        raise ConfigError(
            f"{ckpt}: trained with other {', '.join(differ)} settings than this recipe's; only "
            "the decision settings may change when the thresholds alone are chosen again"
        )
    seed_everything(cfg.seed, cfg.threads)
    _, val_f = split_flights(flights, cfg.data.val_fraction, cfg.seed)
    val_f = val_f + list(val_only or [])
    names = sorted(f"{f.campaign}/{f.name}" for f in val_f)
    thr_names = sorted(f"{f.campaign}/{f.name}" for f in threshold_only or [])
    was = state.get("flights", {})
    if names != was.get("validation") or thr_names != was.get("threshold"):
        raise DataError(
            f"{ckpt}: these campaigns are not the ones it was trained on (its validation and "
            "threshold flights differ); give the same --data, --val-data and --threshold-data"
        )
    norm = Normaliser.from_dict(state["normalisation"])
    maha = Mahalanobis.from_params(
        np.asarray(state["mahalanobis_mean"]), np.asarray(state["mahalanobis_inv_cov"])
    )
    thresholds = choose_thresholds(
        ae, maha, norm, net, val_f + list(threshold_only or []), cfg, trim_only
    )
    trained_by = state.pop("meta", {})
    state.update(thresholds)
    state["thresholds_only"] = {"from": str(ckpt), "trained_by": trained_by}
    return TrainResult(ae, net, state, parity, load_namer(ckpt, old))
