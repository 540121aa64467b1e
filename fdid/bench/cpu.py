"""``python -m fdid.bench.cpu``: where ``fdid run``'s CPU goes, measured two ways.

``live`` (the default) is make bench's (b) on its own: a fault-free hover streamed in real time to
``fdid run``, the daemon's user and system time from ``/proc`` over a steady window, plus its
context switches a second; ``--py-spy FILE`` samples the daemon meanwhile (a raw py-spy profile,
native frames included) and ``--record TLOG`` keeps the flight.

``replay TLOG`` feeds a recorded flight through the daemon's own ``Service.handle_bytes`` in this
process, datagram by datagram (alert log, a UDP alert link, the daemon's log to a file), and
reports CPU seconds per vehicle second: ``--paced`` sleeps between bursts of 10 ms of the tlog's
stamps, as the bench's vehicle sends them, otherwise it runs flat out. ``--stub-models`` plays
the models' outputs back (what is left is the daemon's own cost), ``--stride N`` asks what a
bundle with that stride would cost, ``--cprofile FILE`` writes a cProfile of the run (pstats).
"""

from __future__ import annotations

import argparse
import logging
import re
import resource
import socket
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)
BURST_S = 0.01  # the bench's vehicle computes 10 ms of flight, sends what it produced, sleeps


def context_switches(pid: int) -> tuple[int, int]:
    """(voluntary, involuntary) context switches of a process so far."""
    text = Path(f"/proc/{pid}/status").read_text()
    vol = re.search(r"^voluntary_ctxt_switches:\s+(\d+)", text, re.M)
    inv = re.search(r"^nonvoluntary_ctxt_switches:\s+(\d+)", text, re.M)
    return (int(vol.group(1)) if vol else 0, int(inv.group(1)) if inv else 0)


def user_system_seconds(pid: int) -> tuple[float, float]:
    """User and system CPU seconds of a process (all threads)."""
    from fdid.bench.loopback import CLK_TCK

    fields = _stat_fields(pid)
    return int(fields[11]) / CLK_TCK, int(fields[12]) / CLK_TCK


def minor_faults(pid: int) -> int:
    """Minor page faults of a process so far (memory the kernel had to map in)."""
    return int(_stat_fields(pid)[7])


def _stat_fields(pid: int) -> list[str]:
    """``/proc/PID/stat`` after the command name: field 3 (state) first."""
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()


def _self_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


class _Recorded:
    """An ONNX session stand-in: records a real session's outputs, then plays them back in the
    same order (the replay is deterministic), so a run without the models' cost decides alike."""

    def __init__(self, session: Any) -> None:
        self.session = session
        self.outputs: list[Any] = []
        self.playing = -1

    def run(self, names: Any, feeds: dict[str, Any]) -> Any:
        if self.playing < 0:
            out = self.session.run(names, feeds)
            self.outputs.append(out)
            return out
        self.playing += 1
        return self.outputs[self.playing - 1]


def replay(
    models: Path,
    tlog: Path,
    paced: bool,
    work: Path,
    stub_models: bool = False,
    stride: int | None = None,
) -> dict[str, Any]:
    """CPU seconds per vehicle second of ``Service.handle_bytes`` (and ``tick``) over ``tlog``;
    ``stub_models``: the ONNX sessions' outputs recorded in a first pass and played back, so
    that what is left is the daemon's own cost; ``stride``: what if the bundle's stride were
    this (the decisions are not the bundle's then, the cost is)."""
    from fdid.bundles import load_models

    loaded = load_models(models, threads=1, batch=1)  # both paths where there are two
    bundles = [b for b in (loaded.imu, loaded.outputs) if b is not None]
    if stride is not None:
        for b in bundles:
            b.stride = stride
    if stub_models:
        sessions = ("detector", "classifier", "first_member", "rest_members")
        for b in bundles:
            for name in sessions:
                if getattr(b, name) is not None:
                    setattr(b, name, _Recorded(getattr(b, name)))
        _replay(loaded, tlog, False, work)
        for b in bundles:
            for name in sessions:
                if getattr(b, name) is not None:
                    getattr(b, name).playing = 0
        out = _replay(loaded, tlog, paced, work)
        out["mode"] += ", models' outputs played back"
        return out
    out = _replay(loaded, tlog, paced, work)
    if stride is not None:
        out["mode"] += f", what if the stride were {stride}"
    return out


def _replay(models: Any, tlog: Path, paced: bool, work: Path) -> dict[str, Any]:
    from fdid.daemon import config as config_mod
    from fdid.daemon.alertlog import AlertLog
    from fdid.daemon.link import Link
    from fdid.daemon.service import Service
    from fdid.tlog import scan_frames

    root = logging.getLogger()
    handler = logging.FileHandler(work / "replay-daemon.log")
    root.handlers[:] = [handler]
    root.setLevel(logging.INFO)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setblocking(False)
    link = Link(f"udpout:127.0.0.1:{sink.getsockname()[1]}")
    link.poll(0.0)
    pipe = models.pipeline()  # as fdid run builds it
    alert_log = AlertLog(work / "replay-alerts.jsonl")
    svc = Service(config_mod.load(None), pipe, None, [link], alert_log)
    data = tlog.read_bytes()
    # the datagrams in bursts of BURST_S by their stamps, as the bench's vehicle sends them
    bursts: list[tuple[float, list[bytes]]] = []
    for _msgid, start, end in scan_frames(data):
        stamp = int.from_bytes(data[start - 8 : start], "big") / 1e6
        if bursts and stamp - bursts[-1][0] < BURST_S - 1e-4:
            bursts[-1][1].append(data[start:end])
        else:
            bursts.append((stamp, [data[start:end]]))
    t_first = bursts[0][0]
    wall0 = time.monotonic()
    c0 = _self_cpu()
    busy = 0.0  # thread CPU time inside the daemon's code, without the sleeps
    thread_time = time.thread_time
    for stamp, frames in bursts:
        if paced:
            delay = wall0 + (stamp - t_first) - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        b0 = thread_time()
        for frame in frames:
            svc.handle_bytes(frame, stamp, True)
        svc.tick(stamp)
        busy += thread_time() - b0
        try:
            while sink.recv(4096):
                pass
        except BlockingIOError:
            pass
    cpu = _self_cpu() - c0
    wall = time.monotonic() - wall0
    alert_log.close()
    link.close()
    sink.close()
    root.handlers[:] = []
    handler.close()
    vehicle_s = bursts[-1][0] - t_first
    return {
        "mode": "replay, paced" if paced else "replay, flat out",
        "vehicle_s": round(vehicle_s, 2),
        "wall_s": round(wall, 2),
        "cpu_s": round(cpu, 3),
        "cpu_pct_of_vehicle_time": round(100 * cpu / vehicle_s, 2),
        "daemon_code_pct_of_vehicle_time": round(100 * busy / vehicle_s, 2),
        "frames": svc.scanner.stats.frames,
        "imu_samples": svc.counts["imu"],
        "path": getattr(pipe, "path", "imu"),  # the path deciding at the end
        **{k: v for k, v in pipe.stats.items() if k.endswith(("windows", "classified", "calm"))},
        "events": len(svc.events),
    }


def live(
    models: Path,
    hz: float,
    window_s: float,
    py_spy: Path | None,
    record: Path | None,
    config: Path | None = None,
    mission: str = "hover",
) -> dict[str, Any]:
    """make bench's CPU run with context switches, the user/system split and optional py-spy."""
    import shutil
    import subprocess

    from fdid.bench.run import cpu_run

    extra: dict[str, Any] = {}

    def probe(daemon: Any, phase: str) -> None:
        if phase == "start":
            extra["t0"] = time.monotonic()
            extra["ctx0"] = context_switches(daemon.pid)
            extra["us0"] = user_system_seconds(daemon.pid)
            extra["flt0"] = minor_faults(daemon.pid)
            if py_spy is not None:
                exe = shutil.which("py-spy") or str(Path(sys.executable).with_name("py-spy"))
                cmd = [exe, "record", "--pid", str(daemon.pid), "-d", f"{window_s:g}", "-r", "397",
                       "-f", "raw", "--native", "-o", str(py_spy)]  # fmt: skip
                extra["spy"] = subprocess.Popen(
                    cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
                )
            return
        dt = time.monotonic() - extra["t0"]
        c1, u1 = context_switches(daemon.pid), user_system_seconds(daemon.pid)
        extra["voluntary_switches_per_s"] = round((c1[0] - extra["ctx0"][0]) / dt, 1)
        extra["involuntary_switches_per_s"] = round((c1[1] - extra["ctx0"][1]) / dt, 1)
        extra["user_pct"] = round(100 * (u1[0] - extra["us0"][0]) / dt, 2)
        extra["system_pct"] = round(100 * (u1[1] - extra["us0"][1]) / dt, 2)
        extra["minor_faults_per_s"] = round((minor_faults(daemon.pid) - extra["flt0"]) / dt, 1)

    out = cpu_run(models, Path(tempfile.mkdtemp(prefix="fdid-cpu-")), hz, 3.0, window_s,
                  probe=probe, record=record,
                  daemon_args=["--config", str(config)] if config else None,
                  mission=mission)  # fmt: skip
    spy = extra.pop("spy", None)
    if spy is not None:
        spy.wait(30)
    for k in ("t0", "ctx0", "us0", "flt0"):
        extra.pop(k, None)
    out.update(extra)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m fdid.bench.cpu", description=__doc__.split("\n")[0])
    p.add_argument("mode", nargs="?", choices=("live", "replay"), default="live")
    p.add_argument("tlog", nargs="?", type=Path, help="replay: the recorded flight")
    p.add_argument("--models", type=Path, help="model bundle (default: the shipped models/)")
    p.add_argument("--hz", type=float, default=200.0, help="live: IMU rate (default 200)")
    p.add_argument("--window", type=float, default=10.0, help="live: steady window, s")
    p.add_argument("--py-spy", type=Path, metavar="FILE", help="live: raw py-spy profile here")
    p.add_argument("--record", type=Path, metavar="TLOG", help="live: keep the flight's tlog")
    p.add_argument("--config", type=Path, metavar="FILE", help="live: fdid run --config FILE")
    p.add_argument("--mission", default="hover", choices=("hover", "aggressive"),
                   help="live: the fault-free flight's mission (default hover)")  # fmt: skip
    p.add_argument("--paced", action="store_true", help="replay: at the tlog's own pace")
    p.add_argument("--stub-models", action="store_true",
                   help="replay: the models' outputs recorded first, then played back")  # fmt: skip
    p.add_argument("--stride", type=int, help="replay: what if the bundle's stride were N")
    p.add_argument("--cprofile", type=Path, metavar="FILE", help="replay: cProfile stats here")
    args = p.parse_args(argv)
    from firmware_sim.demo import default_models

    models = (args.models or default_models()).resolve()
    load = Path("/proc/loadavg").read_text().split()[:3]
    if args.mode == "live":
        out = live(
            models, args.hz, args.window, args.py_spy, args.record, args.config, args.mission
        )
    else:
        if args.tlog is None:
            p.error("replay needs a TLOG")
        with tempfile.TemporaryDirectory(prefix="fdid-cpu-") as tmp:
            run = (models, args.tlog, args.paced, Path(tmp), args.stub_models, args.stride)
            if args.cprofile:
                import cProfile

                prof = cProfile.Profile()
                out = prof.runcall(replay, *run)
                prof.dump_stats(args.cprofile)
            else:
                out = replay(*run)
    out["loadavg_before"] = " ".join(load)
    out["loadavg_after"] = " ".join(Path("/proc/loadavg").read_text().split()[:3])
    for k, v in out.items():
        if k != "status_during_window":
            print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
