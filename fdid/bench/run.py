"""``python -m fdid.bench`` (``make bench``): the issue's numbers, measured, printed as a table with
their targets and written as JSON.

(a) End to end over loopback UDP, the simulator in real time: fault onset (vehicle time) to the
    first alert STATUSTEXT arriving at the ground-station listener, over ``--flights`` flights
    (different seeds, every one of the 15 motor sets in turn), and whether the motors were right.
    Flights run one at a time: the machine may have 2 cores, and a second flight would queue the
    daemon behind it and distort the latency.
(b) CPU of ``fdid run`` (its user + system time from ``/proc``, all threads, as % of one core) over
    a steady window of a fault-free flight streaming at 200 Hz and at 1000 Hz (``--imu-hz``; the
    vehicle sends HIGHRES_IMU, RAW_IMU, SCALED_IMU and SCALED_IMU2 at that rate, so the daemon
    frames and CRC-checks four IMU messages per sample).
(c) Processing latency, packet in → alert out: the daemon does not time itself per message, so
    it is measured in-process around ``Service.handle_bytes`` (the daemon's own code: framing,
    decoding, pipeline with both ONNX models, alert log with fsync, STATUSTEXT and FDID_FAULT
    packed and sent over UDP) while the flights of (a) are replayed from their tlogs; and over the
    wire in (a), from the departure of the last IMU sample of the deciding window to the
    STATUSTEXT's arrival (transport, the daemon, and the listener's decoding).
(d) RSS of the daemon: the peak (VmHWM) of every daemon run above.
(e) Start to READY: ``fdid run`` spawned with a ``NOTIFY_SOCKET`` of ours; from ``Popen`` to the
    READY=1 datagram, for every daemon run above.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

TARGETS = {
    "latency_median_ms": 100.0,
    "right_of_20": 19,
    "cpu_200hz_pct": 5.0,
    "cpu_200hz_aggressive_pct": 10.0,
    "cpu_1000hz_pct": 25.0,
    "processing_p99_ms": 10.0,
    "rss_mb": 150.0,
    "ready_s": 3.0,
}


def _pct(values: list[float], q: float) -> float | None:
    return None if not values else float(np.percentile(np.asarray(values, np.float64), q))


# with the motor-outputs bundle deciding (issue "Motor outputs")
OUTPUTS_TARGETS = {"latency_median_ms": 60.0, "right_of_20": 20}


def _windows(pipe: Any) -> int:
    """Windows the models ran on, over both paths of a two-path pipeline."""
    st = pipe.stats
    return int(st.get("windows", 0)) + int(st.get("outputs_windows", 0))


def _median_with_misses(values: list[float | None]) -> float | None:
    """The median where a flight without an alert counts as infinitely late."""
    if not values:
        return None
    m = statistics.median([math_inf if v is None else v for v in values])
    return None if m == math_inf else float(m)


math_inf = float("inf")


def environment(models: Path) -> dict[str, Any]:
    from fdid.bundle import MANIFEST, sha256_file

    def cpu_model() -> str:
        try:
            for line in Path("/proc/cpuinfo").read_text().splitlines():
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
        except OSError:
            pass
        return platform.processor() or "?"

    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5
        ).stdout.strip()
    except OSError:
        commit = ""
    import onnxruntime

    manifest = json.loads((models / MANIFEST).read_text())
    return {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "loadavg_start": list(os.getloadavg()),
        "python": platform.python_version(),
        "onnxruntime": onnxruntime.__version__,
        "git_commit": commit,
        "models": str(models),
        "bundle_sha256": sha256_file(models / MANIFEST),
        "bundle_training": manifest.get("training", {}).get("command"),
        "started": time.strftime("%Y-%m-%d %H:%M:%S"),
    }


# --- (a) end to end ----------------------------------------------------------------------------
def end_to_end(models: Path, work: Path, flights: int, seed: int) -> list[Any]:
    from fdid.bench.loopback import FlightSpec, fly, motors_text
    from firmware_sim.faults import PROP_LOSS_CLASSES

    results = []
    for i in range(flights):
        spec = FlightSpec.random(seed + i, PROP_LOSS_CLASSES[i % len(PROP_LOSS_CLASSES)])
        r = fly(spec, models, work / f"flight{i:02d}", record=True)
        results.append(r)
        parts = r.latency_parts_ms or {}
        lat = "no alert" if r.latency_ms is None else f"{r.latency_ms:6.1f} ms"
        wire = ""
        if parts:
            wire = f" (model {parts['model_ms']:+.0f}, wire {parts['wire_ms']:.1f}"
            wire += f"; direct {r.latency_direct_ms:.1f})"
        ident = motors_text(r.identified) if r.identified else "-"
        print(
            f"  flight {i + 1:2d}/{flights} seed {spec.seed} {motors_text(r.truth):17s} "
            f"{spec.mission:9s} wind {spec.wind_ms:3.1f}: first alert {lat}{wire}, identified "
            f"{ident} {'right' if r.right else 'WRONG'}"
            + (f", {len(r.early_alerts)} EARLY" if r.early_alerts else "")
            + f"; READY {r.ready_s:.2f} s",
            flush=True,
        )
    return results


# --- (b) CPU -----------------------------------------------------------------------------------
def cpu_run(
    models: Path,
    work: Path,
    imu_hz: float,
    warm_s: float,
    window_s: float,
    probe: Any = None,
    record: Path | None = None,
    daemon_args: list[str] | None = None,
    mission: str = "hover",
) -> dict:
    """``probe(daemon, "start" | "end")``, if given, is called at both ends of the window;
    ``record`` keeps the flight's tlog there; ``daemon_args`` go to ``fdid run``; ``mission``:
    the fault-free flight's (hover; aggressive for the hardest manoeuvres, more windows
    through the models)."""
    import shutil

    from fdid.bench.loopback import FlightSpec, cpu_seconds, fly

    spec = FlightSpec(seed=11, motors=None, mission=mission, imu_hz=imu_hz,
                      duration_s=warm_s + window_s + 1.5)  # fmt: skip
    out: dict[str, Any] = {"imu_hz": imu_hz, "mission": mission}
    tag = f"{imu_hz:g}" + ("" if mission == "hover" else f"-{mission}")
    statuses: list[str] = []

    def during(daemon: Any, vehicle: Any) -> None:
        while vehicle.line("start") is None and vehicle.proc.poll() is None:
            time.sleep(0.01)
        time.sleep(warm_s)
        if probe is not None:
            probe(daemon, "start")
        c0, v0, w0 = daemon.cpu_seconds(), cpu_seconds(vehicle.proc.pid), time.monotonic()
        n0 = len(statuses)
        per_s: list[float] = []
        c_prev, w_prev = c0, w0
        while time.monotonic() < w0 + window_s - 1e-3:
            time.sleep(max(0.0, min(1.0, w0 + window_s - time.monotonic())))
            c, w = daemon.cpu_seconds(), time.monotonic()
            per_s.append(100 * (c - c_prev) / (w - w_prev))
            c_prev, w_prev = c, w
        c1, v1, w1 = daemon.cpu_seconds(), cpu_seconds(vehicle.proc.pid), time.monotonic()
        if probe is not None:
            probe(daemon, "end")
        out["window_s"] = round(w1 - w0, 3)
        out["cpu_pct"] = round(100 * (c1 - c0) / (w1 - w0), 2)
        out["cpu_pct_per_second"] = {
            "median": round(statistics.median(per_s), 2),
            "min": round(min(per_s), 2),
            "max": round(max(per_s), 2),
        }
        out["loadavg_1min"] = round(os.getloadavg()[0], 2)
        out["vehicle_cpu_pct"] = round(100 * (v1 - v0) / (w1 - w0), 1)
        out["memory_mb"] = {k: round(v, 1) for k, v in daemon.memory().items()}
        out["status_during_window"] = sorted(set(statuses[n0:] or statuses[-1:]))

    r = fly(spec, models, work / f"cpu{tag}", on_status=statuses.append, during=during,
            record=record is not None, daemon_args=daemon_args)  # fmt: skip
    if record is not None and r.tlog is not None:
        shutil.copyfile(r.tlog, record)
    log = (r.events, (work / f"cpu{tag}" / "fdid-run.log").read_text(errors="replace"))
    out["paths_said"] = [
        e["detail"]["outputs"]["path"]
        for e in r.events
        if (e.get("detail") or {}).get("status") == "outputs"
    ]
    m = re.search(r"stopped: (\d+) IMU samples, (\d+) events, (\d+) frames(?: \(and (\d+))?",
                  log[1])  # fmt: skip
    if m:
        out["daemon_imu_samples"], out["daemon_events"] = int(m.group(1)), int(m.group(2))
        out["daemon_frames"] = int(m.group(3)) + int(m.group(4) or 0)
        out["daemon_frames_crc_checked"] = int(m.group(3))
        out["frames_per_s"] = round(out["daemon_frames"] / spec.duration, 0)
    out["alerts"] = len(r.alerts)
    out["ready_s"] = round(r.ready_s or 0.0, 3)
    out["peak_rss_mb"] = round(r.memory_mb.get("VmHWM", 0.0), 1)
    ps = out.get("cpu_pct_per_second", {})
    print(
        f"  {imu_hz:5.0f} Hz {mission}: fdid run {out.get('cpu_pct')} % of a core over "
        f"{out.get('window_s')} s (each second: median {ps.get('median')}, {ps.get('min')}.."
        f"{ps.get('max')}); {out.get('frames_per_s', '?')} frames/s in; the vehicle used "
        f"{out.get('vehicle_cpu_pct')} %; load {out.get('loadavg_1min')}; "
        f"{len(out.get('status_during_window', []))} STATUS= texts, "
        f"{out.get('status_during_window', ['?'])[0]!r}…",
        flush=True,
    )
    return out


# --- (c) processing latency in-process ---------------------------------------------------------
class _TimedLink:
    """An ``--alerts-to`` link that notes when the first STATUSTEXT of an alert was written."""

    def __init__(self, link: Any) -> None:
        self.link = link
        self.first_write: float | None = None

    def write(self, data: bytes) -> None:
        if self.first_write is None:
            self.first_write = time.perf_counter()
        self.link.write(data)

    def close(self) -> None:
        self.link.close()


def processing_latency(
    models: Path, tlogs: list[Path], work: Path, repeat: int = 5
) -> dict[str, Any]:
    """Per-datagram time in ``Service.handle_bytes`` over recorded flights, as ``fdid run`` runs
    it: the alert log fsynced to disk, STATUSTEXT and FDID_FAULT sent over UDP, the daemon's log
    written to a file (as to journald)."""
    import logging
    import socket

    from fdid.bundles import load_models
    from fdid.daemon import config as config_mod
    from fdid.daemon.alertlog import AlertLog
    from fdid.daemon.link import Link
    from fdid.daemon.service import Service
    from fdid.tlog import scan_frames

    root = logging.getLogger()
    saved = (root.level, list(root.handlers))
    handler = logging.FileHandler(work / "latency-daemon.log")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    root.handlers[:] = [handler]
    root.setLevel(logging.INFO)
    loaded = load_models(models, threads=1, batch=1)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setblocking(False)
    link = Link(f"udpout:127.0.0.1:{sink.getsockname()[1]}")
    link.poll(0.0)
    timed = _TimedLink(link)
    cfg = config_mod.load(None)
    imu_ms: list[float] = []
    window_ms: list[float] = []
    alert_out_ms: list[float] = []
    alert_all_ms: list[float] = []
    other_ms: list[float] = []
    perf = time.perf_counter
    try:
        for k, path in enumerate(tlogs * repeat):
            pipe = loaded.pipeline()
            log = AlertLog(work / f"latency{k}.jsonl")
            svc = Service(cfg, pipe, None, [timed], log)  # type: ignore[list-item]
            data = path.read_bytes()
            for msgid, start, end in scan_frames(data):
                now = int.from_bytes(data[start - 8 : start], "big") / 1e6
                frame = data[start:end]
                n_ev, n_win = len(svc.events), _windows(pipe)
                timed.first_write = None
                t0 = perf()
                svc.handle_bytes(frame, now, True)
                t1 = perf()
                new = svc.events[n_ev:]
                if any(e.event in ("anomaly", "fault") for e in new):
                    assert timed.first_write is not None
                    alert_out_ms.append((timed.first_write - t0) * 1e3)
                    alert_all_ms.append((t1 - t0) * 1e3)
                elif _windows(pipe) > n_win:
                    window_ms.append((t1 - t0) * 1e3)
                elif msgid == svc._imu_id:
                    imu_ms.append((t1 - t0) * 1e3)
                else:
                    other_ms.append((t1 - t0) * 1e3)
                svc.tick(now)
                try:
                    while sink.recv(4096):
                        pass
                except BlockingIOError:
                    pass
            log.close()
    finally:
        link.close()
        sink.close()
        root.handlers[:] = saved[1]
        root.setLevel(saved[0])
        handler.close()
    imu_all = imu_ms + window_ms + alert_out_ms

    def summary(v: list[float]) -> dict[str, Any]:
        return {
            "n": len(v),
            "p50_ms": _r(_pct(v, 50), 3),
            "p99_ms": _r(_pct(v, 99), 3),
            "max_ms": _r(max(v) if v else None, 3),
        }

    out = {
        "flights": len(tlogs),
        "repeat": repeat,
        "method": "in-process: Service.handle_bytes per datagram over the recorded flights of (a), "
        "each replayed `repeat` times",
        "imu_datagrams": summary(imu_all),
        "imu_without_window": summary(imu_ms),
        "imu_with_detector_window": summary(window_ms),
        "alert_datagrams_to_statustext_sent": summary(alert_out_ms),
        "alert_datagrams_whole": summary(alert_all_ms),
        "other_datagrams": summary(other_ms),
    }
    a = out["alert_datagrams_to_statustext_sent"]
    print(
        f"  in-process, {len(tlogs)} recorded flights × {repeat}: every IMU datagram (to its "
        f"outputs) p99 "
        f"{out['imu_datagrams']['p99_ms']} ms (n={len(imu_all)}); with a detector window p99 "
        f"{out['imu_with_detector_window']['p99_ms']} ms; alert datagrams in → STATUSTEXT sent "
        f"p99 {a['p99_ms']} ms, max {a['max_ms']} ms (n={a['n']}); with the alert log's fsync "
        f"max {out['alert_datagrams_whole']['max_ms']} ms",
        flush=True,
    )
    return out


def _r(v: float | None, nd: int = 1) -> float | None:
    return None if v is None else round(float(v), nd)


# --- the table ---------------------------------------------------------------------------------
def table(res: dict[str, Any]) -> str:
    t = dict(TARGETS)
    if res.get("outputs_bundle"):
        t.update(OUTPUTS_TARGETS)
    e2e, cpu, proc = res["end_to_end"], res["cpu"], res["processing"]
    rows: list[tuple[str, str, str, bool | None]] = []
    n = e2e["flights"]
    med = e2e["latency_median_ms"]
    rows.append(
        (
            f"fault onset → STATUSTEXT at the listener, median of {n} flights",
            f"≤ {t['latency_median_ms']:.0f} ms",
            "no alert" if med is None else
            f"{med:.1f} ms (p90 {e2e['latency_p90_ms']}, max {e2e['latency_max_ms']}; vehicle "
            f"time to the deciding window: median {e2e['model_delay_median_ms']})",
            med is not None and med <= t["latency_median_ms"] and n >= 20,
        )
    )  # fmt: skip
    rows.append(
        (
            "  the same straight off the wall clock (adds the simulator's lag)",
            "(context)",
            f"median {e2e['latency_direct_median_ms']} ms, max {e2e['latency_direct_max_ms']} "
            f"(the simulator fell up to {e2e['simulator_lag_max_ms']} ms behind real time)",
            None,
        )
    )
    need = t["right_of_20"] * n / 20
    rows.append(
        (
            "motors right (last identification)",
            f"≥ {t['right_of_20']}/20",
            f"{e2e['right']}/{n} (first named right {e2e['first_right']}/{n}; "
            f"no alert {e2e['missed']}; alerts before the onset {e2e['early_alerts']}; "
            f"decided by {e2e.get('deciding_path') or '-'})",
            e2e["right"] >= need and n >= 20,
        )
    )
    for hz, key, what in (
        ("200", "cpu_200hz_pct", "200 Hz IMU stream, hover"),
        ("1000", "cpu_1000hz_pct", "1000 Hz IMU stream, hover"),
        ("200-aggressive", "cpu_200hz_aggressive_pct", "200 Hz, aggressive manoeuvres"),
    ):
        c = cpu.get(hz)
        rows.append(
            (
                f"CPU of fdid run, {what} (% of one core)",
                f"≤ {t[key]:g} %",
                "not run"
                if c is None
                else f"{c['cpu_pct']:.2f} % (1-s windows {c['cpu_pct_per_second']['min']}.."
                f"{c['cpu_pct_per_second']['max']}; {c.get('frames_per_s') or 0:.0f} frames/s; "
                f"load {c.get('loadavg_1min')})",
                None if c is None else c["cpu_pct"] <= t[key],
            )
        )
    a = proc.get("alert_datagrams_to_statustext_sent", {})
    imu = proc.get("imu_datagrams", {})
    wire = e2e.get("wire_ms", {})
    worst = max((v for v in (a.get("p99_ms"), imu.get("p99_ms")) if v is not None), default=None)
    rows.append(
        (
            "packet in → alert out, p99 (in-process, Service.handle_bytes)",
            f"≤ {t['processing_p99_ms']:g} ms",
            f"alert datagrams {a.get('p99_ms')} ms (n={a.get('n')}); all IMU datagrams "
            f"{imu.get('p99_ms')} ms (n={imu.get('n')})",
            None if worst is None else worst <= t["processing_p99_ms"],
        )
    )
    rows.append(
        (
            "  over the wire: last sample of the deciding window → STATUSTEXT",
            "(context)",
            f"median {wire.get('median')} ms, max {wire.get('max')} ms (n={wire.get('n')})",
            None,
        )
    )
    rss = res["rss_peak_mb"]
    rows.append(
        (
            "RSS of fdid run (peak VmHWM over all runs)",
            f"≤ {t['rss_mb']:.0f} MB",
            f"{rss:.1f} MB",
            rss <= t["rss_mb"],
        )
    )
    rd = res["ready"]
    rows.append(
        (
            "start → READY=1 (NOTIFY_SOCKET)",
            f"≤ {t['ready_s']:g} s",
            f"median {rd['median_s']:.2f} s, max {rd['max_s']:.2f} s (n={rd['n']})",
            rd["max_s"] <= t["ready_s"],
        )
    )
    w = max(len(r[0]) for r in rows)
    wt = max(len(r[1]) for r in rows)
    wm = max(len(r[2]) for r in rows)
    lines = [f"{'measure':<{w}}  {'target':<{wt}}  {'measured':<{wm}}  met"]
    lines.append("-" * len(lines[0]))
    for name, target, measured, ok in rows:
        verdict = "" if ok is None else ("yes" if ok else "NO")
        lines.append(f"{name:<{w}}  {target:<{wt}}  {measured:<{wm}}  {verdict}")
    return "\n".join(lines)


def summarise_e2e(results: list[Any]) -> dict[str, Any]:
    lats = [r.latency_ms for r in results]
    got = [v for v in lats if v is not None]
    direct = [r.latency_direct_ms for r in results]
    lag = [v for r in results if (v := r.simulator_lag_ms) is not None]
    wire = [p["wire_ms"] for r in results if (p := r.latency_parts_ms)]
    model = [p["model_ms"] for r in results if (p := r.latency_parts_ms)]
    return {
        "flights": len(results),
        "latency_median_ms": _r(_median_with_misses(lats)),
        "latency_p90_ms": _r(_pct(got, 90)),
        "latency_max_ms": _r(max(got) if got else None),
        "latency_min_ms": _r(min(got) if got else None),
        "latency_direct_median_ms": _r(_median_with_misses(direct)),
        "latency_direct_max_ms": _r(max((v for v in direct if v is not None), default=None)),
        "simulator_lag_max_ms": _r(max(lag, default=None)),
        "latency_definition": "vehicle time from the onset to the end of the deciding window + "
        "wall time from that window's last sample leaving the vehicle to the STATUSTEXT arriving",
        "model_delay_median_ms": _r(_pct(model, 50)),
        "wire_ms": {
            "n": len(wire),
            "median": _r(_pct(wire, 50), 2),
            "p99": _r(_pct(wire, 99), 2),
            "max": _r(max(wire) if wire else None, 2),
        },
        "deciding_path": _deciding_paths(results),
        "right": sum(r.right for r in results),
        "first_right": sum(bool(r.truth) and r.first_identified == r.truth for r in results),
        "missed": sum(r.first_alert is None for r in results),
        "early_alerts": sum(len(r.early_alerts) for r in results),
        "per_flight": [r.as_dict() for r in results],
    }


def _deciding_paths(results: list[Any]) -> dict[str, int]:
    """How many flights' first alert each path decided (``detail.path`` of the daemon's event)."""
    out: dict[str, int] = {}
    for r in results:
        first = next((e for e in r.events if e.get("event") in ("anomaly", "fault")), None)
        if first is not None:
            path = (first.get("detail") or {}).get("path", "?")
            out[path] = out.get(path, 0) + 1
    return out


def _measure(models: Path, work: Path, args: argparse.Namespace, res: dict[str, Any]) -> list:
    print(f"(a) end to end, {args.flights} flights in real time, one at a time")
    flights = end_to_end(models, work, args.flights, args.seed)
    res["end_to_end"] = summarise_e2e(flights)
    print("(b) CPU of fdid run on a steady fault-free stream")
    res["cpu"] = {
        str(int(hz)): cpu_run(models, work, hz, 3.0, args.cpu_window) for hz in (200, 1000)
    }
    res["cpu"]["200-aggressive"] = cpu_run(
        models, work, 200, 3.0, args.cpu_window, mission="aggressive"
    )
    print("(c) processing latency, packet in → alert out")
    tlogs = [r.tlog for r in flights if r.tlog is not None and r.tlog.is_file()]
    res["processing"] = processing_latency(models, tlogs, work)
    return flights


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m fdid.bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--models", metavar="DIR", help="model bundle (default: the shipped models/)")
    p.add_argument("--flights", type=int, default=20, help="end-to-end flights (default 20)")
    p.add_argument("--seed", type=int, default=5000, help="seed of the first flight (default 5000)")
    p.add_argument("--cpu-window", type=float, default=10.0, metavar="S",
                   help="steady window of the CPU runs (default 10 s)")  # fmt: skip
    p.add_argument("--out", type=Path, default=Path("build/bench.json"), metavar="FILE.json")
    p.add_argument("--keep", type=Path, metavar="DIR", help="keep the flights' logs and tlogs here")
    args = p.parse_args(argv)

    from fdid.bench.loopback import ChainError, interruptible
    from firmware_sim.demo import check_models, default_models

    models = Path(args.models) if args.models else default_models()
    problem = check_models(models)
    if problem:
        print(f"bench: error: {problem}", file=sys.stderr)
        return 2
    models = models.resolve()
    from fdid.bundles import outputs_bundle_dir

    outputs = outputs_bundle_dir(models) is not None
    targets = {**TARGETS, **(OUTPUTS_TARGETS if outputs else {})}
    res: dict[str, Any] = {
        "environment": environment(models),
        "targets": targets,
        "outputs_bundle": outputs,
    }
    print(f"bench: bundle {models} (manifest sha256 {res['environment']['bundle_sha256'][:12]}…), "
          f"{res['environment']['cores']} cores, load {os.getloadavg()[0]:.2f}")  # fmt: skip
    tmp = None if args.keep else tempfile.TemporaryDirectory(prefix="fdid-bench-")
    # absolute: NOTIFY_SOCKET must be an absolute path (or abstract), as systemd gives it
    work = args.keep.resolve() if args.keep else Path(tmp.name)  # type: ignore[union-attr]
    work.mkdir(parents=True, exist_ok=True)
    try:
        with interruptible():
            flights = _measure(models, work, args, res)
    except ChainError as e:
        print(f"bench: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("bench: interrupted", file=sys.stderr)
        return 130
    finally:
        if tmp is not None:
            tmp.cleanup()
    readies = [r.ready_s for r in flights if r.ready_s is not None]
    readies += [c["ready_s"] for c in res["cpu"].values()]
    res["ready"] = {"n": len(readies), "median_s": round(statistics.median(readies), 3),
                    "max_s": round(max(readies), 3)}  # fmt: skip
    peaks = [r.memory_mb.get("VmHWM", 0.0) for r in flights]
    peaks += [c["peak_rss_mb"] for c in res["cpu"].values()]
    res["rss_peak_mb"] = round(max(peaks), 1)
    res["environment"]["loadavg_end"] = list(os.getloadavg())
    text = table(res)
    res["table"] = text.splitlines()
    print()
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=1) + "\n")
    print(f"\nbench: wrote {args.out}")
    return 0
