"""Draw the IMU signatures of the 15 propeller-loss classes of the simulated F450 (README figure).

For each class in ``firmware_sim.faults.PROP_LOSS_CLASSES`` it flies a calm hover with that
propeller loss at a fixed onset through the ``firmware-sim fly`` command, records a tlog, decodes
the tlog's ``HIGHRES_IMU`` messages through MAVLink (the path training data takes) and the label
JSON beside it, and plots gyroscope and accelerometer around the onset, one panel per class. It
also prints a markdown table of the signs a physically right model must show.

    .venv/bin/python tools/signatures.py --out docs/signatures.png
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import tempfile
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")  # before pyplot: no display needed
import matplotlib.pyplot as plt

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run from a checkout without an installed package
    sys.path.insert(0, str(ROOT))

from fdid import mav  # noqa: E402
from firmware_sim import cli  # noqa: E402
from firmware_sim.faults import MOTOR_NAMES, PROP_LOSS_CLASSES  # noqa: E402

ONSET_S = 5.0
DURATION_S = 7.0
WINDOW_MS = (-500.0, 1000.0)
AVG_HALF_MS = 25.0  # point values in the table are means over ±25 ms: vibration is ~1.3 m/s² rms

# body rates on the left axis: thick solid lines; specific force on the right axis: thin lines (the
# accelerometer carries rotor vibration, which a dashed line would turn into a smear)
GYRO_STYLE = {"p": "tab:red", "q": "tab:green", "r": "tab:blue"}
ACCEL_STYLE = {"x": "darkorange", "y": "deepskyblue", "z": "purple"}
GYRO_LINE = {"lw": 1.4, "ls": "-"}
ACCEL_LINE = {"lw": 0.55, "ls": "-", "alpha": 0.75}
GYRO_LIM_DPS = 2100.0  # the IMU clips at ±2000 °/s
ACCEL_LIM_MSS = 30.0  # symmetric like the gyro axis, so both zeros lie on the same line


def class_text(motors: tuple[int, ...]) -> str:
    """``(1, 3)`` → ``"1+3"``, the form ``--fault`` takes."""
    return "+".join(str(m) for m in motors)


def class_title(motors: tuple[int, ...]) -> str:
    """``(1, 3)`` → ``"M1+3 (FR,FL)"``."""
    return f"M{class_text(motors)} ({','.join(MOTOR_NAMES[m] for m in motors)})"


def fly(motors: tuple[int, ...], seed: int, imu_hz: float, tlog: Path) -> None:
    """Fly the calm hover with this propeller loss and record it; its summary goes to stderr."""
    argv = [
        "fly",
        "--fault",
        class_text(motors),
        "--at",
        f"{ONSET_S:g}",
        "--duration",
        f"{DURATION_S:g}",
        "--seed",
        str(seed),
        "--imu-hz",
        f"{imu_hz:g}",
        "--record",
        str(tlog),
    ]
    with contextlib.redirect_stdout(sys.stderr):
        rc = cli.main(argv)
    if rc != 0:
        raise SystemExit(f"signatures: firmware-sim {' '.join(argv)} failed (exit status {rc})")


def read_flight(tlog: Path) -> dict[str, np.ndarray | dict]:
    """HIGHRES_IMU samples of a recorded flight, time in ms from the labelled onset."""
    label = json.loads(tlog.with_suffix(".json").read_text())
    onset_usec = label["fault"]["onset_time_usec"]
    if onset_usec is None:
        raise SystemExit(f"signatures: {tlog.with_suffix('.json')} has no fault onset")
    mlog = mav.mavutil().mavlink_connection(str(tlog), dialect="common")
    rows = []
    try:
        while (msg := mlog.recv_match(type="HIGHRES_IMU")) is not None:
            rows.append(
                (
                    msg.time_usec,
                    msg.xgyro,
                    msg.ygyro,
                    msg.zgyro,
                    msg.xacc,
                    msg.yacc,
                    msg.zacc,
                )
            )
    finally:
        mlog.close()
    if not rows:
        raise SystemExit(f"signatures: no HIGHRES_IMU messages in {tlog}")
    a = np.array(rows, dtype=float)
    return {
        "label": label,
        "t_ms": (a[:, 0] - onset_usec) / 1000.0,
        "gyro_dps": np.degrees(a[:, 1:4]),
        "accel_mss": a[:, 4:7],
    }


def mean_between(t_ms: np.ndarray, y: np.ndarray, lo: float, hi: float) -> float:
    """Mean of ``y`` over the samples with ``lo <= t < hi`` (NaN when there are none)."""
    sel = (t_ms >= lo) & (t_ms < hi)
    return float(np.mean(y[sel])) if np.any(sel) else math.nan


def signs(flight: dict) -> dict[str, float]:
    """The numbers of the sign table for one flight."""
    t, g, a = flight["t_ms"], flight["gyro_dps"], flight["accel_mss"]
    h = AVG_HALF_MS
    return {
        "p_0_60": mean_between(t, g[:, 0], 0.0, 60.0),
        "q_0_60": mean_between(t, g[:, 1], 0.0, 60.0),
        "r_300": mean_between(t, g[:, 2], 300.0 - h, 300.0 + h),
        "az_m100": mean_between(t, a[:, 2], -100.0 - h, -100.0 + h),
        "az_p100": mean_between(t, a[:, 2], 100.0 - h, 100.0 + h),
    }


def sign_table(results: list[tuple[tuple[int, ...], dict[str, float]]]) -> str:
    """Markdown table of the signs (body FRD axes: p > 0 rolls right, q < 0 pitches nose down)."""
    lines = [
        "| class | p 0–60 ms (°/s) | q 0–60 ms (°/s) | r +300 ms (°/s) "
        "| a_z −100 ms (m/s²) | a_z +100 ms (m/s²) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for motors, s in results:
        lines.append(
            f"| {class_title(motors)} | {s['p_0_60']:+.1f} | {s['q_0_60']:+.1f} "
            f"| {s['r_300']:+.0f} | {s['az_m100']:+.2f} | {s['az_p100']:+.2f} |"
        )
    return "\n".join(lines)


def plot(flights: list[tuple[tuple[int, ...], dict]], out: Path, imu_hz: float, seed: int) -> None:
    """The 3×5 grid of panels, one per class."""
    plt.rcParams.update(
        {
            "font.size": 8,
            "axes.titlesize": 9,
            "axes.labelsize": 8,
            "xtick.labelsize": 7,
            "ytick.labelsize": 7,
            "legend.fontsize": 8.5,
        }
    )
    nrows, ncols = 3, 5
    fig, axes = plt.subplots(nrows, ncols, figsize=(16, 8), sharex=True, sharey=True)
    lo, hi = WINDOW_MS
    twins = []
    for idx, (motors, flight) in enumerate(flights):
        ax = axes.flat[idx]
        t = flight["t_ms"]
        sel = (t >= lo) & (t <= hi)
        t = t[sel]
        g = flight["gyro_dps"][sel]
        a = flight["accel_mss"][sel]
        ax.axhline(0.0, color="0.75", lw=0.6, zorder=0)
        ax.axvline(0.0, color="0.2", lw=1.0, ls="--", zorder=1, label="propeller loss (onset)")
        impact_s = flight["label"].get("impact_s")
        if impact_s is not None:
            impact_ms = (impact_s - flight["label"]["fault"]["onset_s"]) * 1000.0
            if lo < impact_ms < hi:
                ax.axvspan(impact_ms, hi, color="0.9", zorder=0, label="on the ground")
        tw = ax.twinx()
        for j, (name, color) in enumerate(ACCEL_STYLE.items()):
            tw.plot(t, a[:, j], color=color, label=f"accel {name} (m/s², right)", **ACCEL_LINE)
        tw.set_ylim(-ACCEL_LIM_MSS, ACCEL_LIM_MSS)
        for j, (name, color) in enumerate(GYRO_STYLE.items()):
            ax.plot(t, g[:, j], color=color, label=f"gyro {name} (°/s, left)", **GYRO_LINE)
        # gyro lines drawn above the twin's accel lines
        ax.set_zorder(tw.get_zorder() + 1)
        ax.patch.set_visible(False)
        ax.set_xlim(lo, hi)
        ax.set_ylim(-GYRO_LIM_DPS, GYRO_LIM_DPS)
        ax.set_xticks([-250, 0, 250, 500, 750])  # none at the edges: neighbours' labels collide
        ax.set_title(class_title(motors), pad=3, fontweight="bold")
        ax.grid(True, lw=0.3, alpha=0.5)
        twins.append(tw)
        row, col = divmod(idx, ncols)
        if col == 0:
            ax.set_ylabel("body rate p, q, r (°/s)")
        if col == ncols - 1:
            tw.set_ylabel("specific force x, y, z (m/s²)")
        else:
            tw.tick_params(right=False, labelright=False)
        if row == nrows - 1:
            ax.set_xlabel("time from onset (ms)")
    # one legend for the figure, gathered from the panels
    handles, labels = [], []
    for ax in list(axes.flat) + twins:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    order = sorted(range(len(labels)), key=lambda i: (labels[i][:4] != "gyro", labels[i]))
    legend = fig.legend(
        [handles[i] for i in order],
        [labels[i] for i in order],
        loc="lower center",
        ncol=len(labels),
        frameon=False,
    )
    for line in legend.get_lines():
        line.set_linewidth(2.0)
        line.set_alpha(1.0)
    fig.suptitle(
        "Simulated F450: IMU signatures of the 15 propeller-loss classes (calm hover, HIGHRES_IMU "
        f"at {imu_hz:g} Hz from the recorded tlogs, seed {seed}; body axes FRD)",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0.035, 1, 0.975), h_pad=0.5, w_pad=0.3)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="signatures.py",
        description="Fly a calm hover with each of the 15 propeller losses (onset "
        f"{ONSET_S:g} s), decode the recorded tlogs, draw their IMU signatures around the "
        "onset and print a markdown table of the signs.",
    )
    p.add_argument(
        "--out", type=Path, default=ROOT / "docs" / "signatures.png", help="PNG to write"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of every flight (default 0)")
    p.add_argument("--imu-hz", type=float, default=200.0, help="IMU rate, 25..1000 (default 200)")
    p.add_argument(
        "--keep", type=Path, metavar="DIR", help="keep the tlogs and labels in DIR (default: temp)"
    )
    args = p.parse_args(argv)
    if not 25.0 <= args.imu_hz <= 1000.0:
        p.error(f"--imu-hz {args.imu_hz:g}: expected 25..1000")
    flights = []
    with tempfile.TemporaryDirectory(prefix="fdid-signatures-") as tmp:
        tmpdir = args.keep or Path(tmp)
        tmpdir.mkdir(parents=True, exist_ok=True)
        for motors in PROP_LOSS_CLASSES:
            tlog = tmpdir / f"M{class_text(motors)}.tlog"
            fly(motors, args.seed, args.imu_hz, tlog)
            flights.append((motors, read_flight(tlog)))
    plot(flights, args.out, args.imu_hz, args.seed)
    print(
        f"Calm hover, propeller loss at {ONSET_S:g} s, seed {args.seed}, HIGHRES_IMU at "
        f"{args.imu_hz:g} Hz; p and q are means over 0–60 ms after onset, r and a_z means over "
        f"±{AVG_HALF_MS:g} ms around the time given. Body axes FRD.\n"
    )
    print(sign_table([(m, signs(f)) for m, f in flights]))
    print(f"\nwrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
