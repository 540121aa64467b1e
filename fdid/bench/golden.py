"""The golden replay's data (``tests/data/golden/``): short tlogs recorded by our simulator and the
alerts ``fdid replay --json`` gives for them with the shipped bundle.

    python -m fdid.bench.golden            # regenerate NAME.expected.json with models/
    python -m fdid.bench.golden --record   # re-record the tlog first (then regenerate)

Run it after retraining (``models/`` changed: ``tests/test_golden_replay.py`` skips, naming the
bundle's sha256, until the expected file is regenerated), look at the diff of the expected events,
and commit the new file with the bundle. ``--models DIR`` and ``--dir DIR`` write elsewhere (for
trying a development bundle without touching the committed files).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

FORMAT = "fdid-golden/1"
REPO = Path(__file__).resolve().parent.parent.parent
GOLDEN_DIR = REPO / "tests" / "data" / "golden"
# name → the firmware-sim fly arguments that recorded it (a 4.5 s flight: ~190 kB at 200 Hz).
# The first two stream no motor outputs (the IMU-only path decides), the last streams
# SERVO_OUTPUT_RAW at the IMU rate (the outputs bundle in models/outputs/ decides).
FLIGHTS: dict[str, list[str]] = {
    "prop_loss_m13": [
        "--fault", "1+3", "--at", "3", "--duration", "4.5", "--seed", "21",
        "--mission", "hover", "--wind", "2", "--outputs", "none",
    ],
    # a strong partial loss: its motor comes from the first windows of the evidence run
    "partial_p3": [
        "--partial", "3:0.25", "--at", "3", "--duration", "4.5", "--seed", "21",
        "--mission", "hover", "--wind", "2", "--outputs", "none",
    ],
    "outputs_m2": [
        "--fault", "2", "--at", "3", "--duration", "4.5", "--seed", "22",
        "--mission", "velocity", "--wind", "2", "--outputs", "servo",
    ],
}  # fmt: skip
# name → what it was cut from: flights of ArduPilot's own ArduCopter firmware in SITL, recorded by
# ``python -m fdid.bench.sitl_campaign`` (SERVO_OUTPUT_RAW at 200 Hz beside the IMU, so the
# outputs bundle decides). SITL is not run again here: ``--cut-sitl FLIGHT.tlog NAME`` cuts a new
# one from a campaign flight (``CUT_BEFORE_S`` before its onset to ``CUT_AFTER_S`` after).
SITL_FLIGHTS = ("sitl_m2",)
CUT_BEFORE_S, CUT_AFTER_S = 8.0, 1.5
# compared exactly; the float fields to a tolerance (ONNX Runtime on another CPU)
EXACT_FIELDS = ("time_usec", "wall_time", "event", "kind", "motors", "onset_time_usec", "detail")
CLOSE_FIELDS = ("score", "threshold", "confidence")
REL_TOL, ABS_TOL = 1e-3, 1e-3


def bundle_sha256(models: Path) -> str:
    """The models folder's identity: the sha256 of its manifest (which holds the ONNX files'
    sha256), and with an outputs bundle in ``outputs/``, of both manifests."""
    import hashlib

    from fdid.bundle import MANIFEST, sha256_file
    from fdid.bundles import outputs_bundle_dir

    own = sha256_file(models / MANIFEST)
    sub = outputs_bundle_dir(models)
    if sub is None:
        return own
    return hashlib.sha256(f"{own}+{sha256_file(sub / MANIFEST)}".encode()).hexdigest()


def replay_json(tlog: Path, models: Path) -> list[dict[str, Any]]:
    """``fdid replay TLOG --json --models MODELS``, as a user runs it; its JSON objects."""
    cmd = [sys.executable, "-m", "fdid.cli", "replay", str(tlog), "--json", "--models", str(models)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if p.returncode != 0:
        raise RuntimeError(f"fdid replay exited {p.returncode}: {p.stderr.strip()[-500:]}")
    return [json.loads(line) for line in p.stdout.splitlines() if line.strip()]


def compare(got: list[dict[str, Any]], want: list[dict[str, Any]]) -> list[str]:
    """What differs between two event lists (empty when they agree)."""
    import math

    problems: list[str] = []
    if len(got) != len(want):
        problems.append(f"{len(got)} events, expected {len(want)}")
    for i, (g, w) in enumerate(zip(got, want, strict=False)):
        for k in EXACT_FIELDS:
            if g.get(k) != w.get(k):
                problems.append(f"event {i}: {k} {g.get(k)!r}, expected {w.get(k)!r}")
        for k in CLOSE_FIELDS:
            a, b = g.get(k), w.get(k)
            if (a is None) != (b is None) or (
                a is not None and not math.isclose(a, b, rel_tol=REL_TOL, abs_tol=ABS_TOL)
            ):
                problems.append(f"event {i}: {k} {a!r}, expected {b!r} (±{REL_TOL:g} relative)")
    return problems


def _sha(path: Path) -> str:
    from fdid.bundle import sha256_file

    return sha256_file(path)


def _rel(path: Path) -> Path:
    try:
        return path.resolve().relative_to(REPO)
    except ValueError:
        return path


def record(name: str, folder: Path) -> Path:
    tlog = folder / f"{name}.tlog"
    cmd = [sys.executable, "-m", "firmware_sim.cli", "fly", *FLIGHTS[name], "--record", str(tlog)]
    subprocess.run(cmd, check=True, timeout=300, stdout=subprocess.DEVNULL)
    return tlog


def _imu_time_ids() -> tuple[int, ...]:
    """HIGHRES_IMU and RAW_IMU: their payloads start with a uint64 ``time_usec``."""
    from fdid.imu import IMU_MSG_IDS

    return (IMU_MSG_IDS["HIGHRES_IMU"], IMU_MSG_IDS["RAW_IMU"])


def cut_tlog(src: Path, dst: Path, from_usec: int, to_usec: int) -> int:
    """Write the records of ``src`` from the first IMU frame stamped ``from_usec`` or later up to
    the last one before ``to_usec`` (vehicle time), with everything between them; return how
    many records were kept."""
    import struct

    from fdid.tlog import scan_frames

    data = src.read_bytes()
    imu_ids = _imu_time_ids()
    kept: list[bytes] = []
    started = False
    for msg_id, start, end in scan_frames(data):
        if msg_id in imu_ids:
            pay = start + (10 if data[start] == 0xFD else 6)
            (t_usec,) = struct.unpack_from("<Q", data[pay : pay + 8].ljust(8, b"\0"))
            if t_usec >= to_usec:
                break
            started = started or t_usec >= from_usec
        if started:
            kept.append(data[start - 8 : end])
    if not kept:
        raise ValueError(f"{src}: no IMU frame between {from_usec} and {to_usec} µs")
    dst.write_bytes(b"".join(kept))
    return len(kept)


def cut_sitl(src: Path, name: str, folder: Path) -> Path:
    """``name``.tlog and its label, cut from a SITL campaign flight around its onset."""
    label = json.loads(src.with_suffix(".json").read_text())
    onset = label["fault"]["onset_time_usec"]
    if onset is None:
        raise ValueError(f"{src}: a normal flight has no onset to cut around")
    tlog = folder / f"{name}.tlog"
    cut_tlog(src, tlog, onset - int(CUT_BEFORE_S * 1e6), onset + int(CUT_AFTER_S * 1e6))
    label["cut"] = {
        "from": f"{src.parent.name}/{src.name}",
        "before_onset_s": CUT_BEFORE_S,
        "after_onset_s": CUT_AFTER_S,
    }
    tlog.with_suffix(".json").write_text(json.dumps(label, indent=1) + "\n")
    return tlog


def _recorded_with(name: str, label: dict[str, Any], rel_tlog: Path) -> str:
    if name in FLIGHTS:
        return "firmware-sim fly " + " ".join(FLIGHTS[name]) + f" --record {rel_tlog}"
    spec = label.get("simulator", {}).get("spec", {})
    cut = label.get("cut", {})
    return (
        f"python -m fdid.bench.sitl_campaign --seed {label.get('seed')} (flight "
        f"{spec.get('index')}, {cut.get('from')}), then python -m fdid.bench.golden --cut-sitl "
        f"FLIGHT.tlog {name}"
    )


def regenerate(name: str, folder: Path, models: Path) -> dict[str, Any]:
    tlog = folder / f"{name}.tlog"
    label = json.loads(tlog.with_suffix(".json").read_text())
    events = replay_json(tlog, models)
    rel_tlog, rel_models = _rel(tlog), _rel(models)
    manifest = json.loads((models / "manifest.json").read_text())
    return {
        "format": FORMAT,
        "tlog": tlog.name,
        "tlog_sha256": _sha(tlog),
        "recorded_with": _recorded_with(name, label, rel_tlog),
        "truth": {k: label["fault"][k] for k in ("kind", "motors", "onset_time_usec")},
        "bundle_sha256": bundle_sha256(models),
        "bundle_trained_with": manifest.get("training", {}).get("command"),
        "command": f"fdid replay {rel_tlog} --json --models {rel_models}",
        "regenerate": "python -m fdid.bench.golden",
        "events": events,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m fdid.bench.golden", description=__doc__)
    p.add_argument("--models", type=Path, help="model bundle (default: the shipped models/)")
    p.add_argument("--dir", type=Path, default=GOLDEN_DIR, help="where the golden files are")
    p.add_argument("--record", action="store_true", help="re-record the tlog(s) first")
    p.add_argument(
        "--cut-sitl",
        nargs=2,
        metavar=("FLIGHT.tlog", "NAME"),
        help="cut NAME.tlog from a SITL campaign flight (its label beside it) around its onset",
    )
    args = p.parse_args(argv)
    models = args.models or REPO / "models"
    if not (models / "manifest.json").is_file():
        print(f"golden: error: no model bundle at {models}", file=sys.stderr)
        return 2
    args.dir.mkdir(parents=True, exist_ok=True)
    if args.cut_sitl:
        src, name = Path(args.cut_sitl[0]), args.cut_sitl[1]
        try:
            cut_sitl(src, name, args.dir)
        except (OSError, ValueError, KeyError) as e:
            print(f"golden: error: {e}", file=sys.stderr)
            return 2
    for name in [*FLIGHTS, *SITL_FLIGHTS]:
        tlog = args.dir / f"{name}.tlog"
        if name in SITL_FLIGHTS and not tlog.is_file():
            print(f"golden: {tlog} is missing (cut it with --cut-sitl)", file=sys.stderr)
            continue
        if name in FLIGHTS and (args.record or not tlog.is_file()):
            if not args.record and args.dir == GOLDEN_DIR:
                print(f"golden: {tlog} is missing: recording it", file=sys.stderr)
            record(name, args.dir)
        exp = regenerate(name, args.dir, models)
        out = args.dir / f"{name}.expected.json"
        out.write_text(json.dumps(exp, indent=1) + "\n")
        truth = exp["truth"]["motors"]
        named = [e["motors"] for e in exp["events"] if e["event"] == "fault" and e["motors"]]
        verdict = "right" if named and named[-1] == truth else "WRONG or none"
        kinds = ", ".join(e["event"] for e in exp["events"]) or "none"
        print(
            f"golden: {out}: {len(exp['events'])} events ({kinds}); truth {truth}, identified "
            f"{named[-1] if named else '-'} ({verdict}); tlog {tlog.stat().st_size} bytes"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
