"""The report's PNG figures (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fdid.evaluation.flights import FlightOutcome


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def roc(outcomes: list[FlightOutcome], path: Path) -> None:
    from sklearn.metrics import roc_auc_score, roc_curve

    plt = _plt()
    lab = np.concatenate([o.roc_label for o in outcomes])
    sel = lab >= 0
    fig, ax = plt.subplots(figsize=(4.5, 4))
    for name, text in (("detection", "combined detector"), ("scores", "AutoEnc + Mahalanobis")):
        if len(set(lab[sel])) != 2:
            break
        sc = np.concatenate([getattr(o, name) for o in outcomes])
        fpr, tpr, _ = roc_curve(lab[sel], sc[sel])
        a = roc_auc_score(lab[sel], sc[sel])
        ax.plot(fpr, tpr, label=f"{text} (AUC {a:.4f})")
    ax.plot([0, 1], [0, 1], "k:", lw=0.8)
    ax.set(
        xlabel="false positive rate (normal windows)",
        ylabel="true positive rate",
        title="Window ROC",
        xscale="log",
        xlim=(1e-5, 1),
    )
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def confusion(truth: list[str], pred: list[str], labels: list[str], path: Path) -> None:
    plt = _plt()
    idx = {c: i for i, c in enumerate(labels)}
    m = np.zeros((len(labels), len(labels)), int)
    for t, p in zip(truth, pred, strict=True):
        m[idx[t], idx.get(p, idx["?"])] += 1
    rows = [i for i in range(len(labels)) if m[i].sum()]
    fig, ax = plt.subplots(figsize=(7, 6))
    ax.imshow(m[rows], cmap="Blues", aspect="auto")
    ax.set_xticks(range(len(labels)), labels, rotation=90, fontsize=7)
    ax.set_yticks(range(len(rows)), [labels[i] for i in rows], fontsize=7)
    for r, i in enumerate(rows):
        for j in range(len(labels)):
            if m[i, j]:
                ax.text(j, r, str(m[i, j]), ha="center", va="center", fontsize=6)
    ax.set(
        xlabel="identified at onset + 300 ms",
        ylabel="true propeller loss",
        title="Identification confusion",
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def delays(values_ms: list[float], path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 3.2))
    if values_ms:
        ax.hist(values_ms, bins=np.arange(0, max(values_ms) + 20, 10))
        ax.axvline(float(np.median(values_ms)), color="k", ls="--", lw=1, label="median")
        ax.legend()
    ax.set(
        xlabel="onset → first alert (ms, vehicle time)",
        ylabel="flights",
        title="Detection delay, propeller losses",
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def score_traces(outcomes: list[FlightOutcome], threshold: float, path: Path) -> None:
    plt = _plt()
    fig, axes = plt.subplots(len(outcomes), 1, figsize=(7, 1.7 * len(outcomes)), squeeze=False)
    for ax, o in zip(axes[:, 0], outcomes, strict=True):
        ref = o.onset_usec if o.onset_usec is not None else int(o.end_usec[0])
        t = (o.end_usec - ref) / 1e6
        ax.semilogy(t, np.maximum(o.scores, 1e-3), lw=0.8)
        ax.axhline(threshold, color="r", lw=0.8, ls="--")
        if o.onset_usec is not None:
            ax.axvline(0.0, color="k", lw=0.8)
        for e in o.events:
            ax.axvline((e.time_usec - ref) / 1e6, color="g", lw=0.6, ls=":")
        ax.set_title(f"{o.name}: {o.cls.name} ({o.mission})", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[-1, 0].set_xlabel("seconds from onset (vehicle time); red: threshold, green: events")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
