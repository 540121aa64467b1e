"""``python -m fdid.bench.chaos`` (``make chaos``): the chaos bench of issue 18. Each row flies
the simulated vehicle's fault flight (M1+3 at 6 s) through a UDP relay that disturbs the stream
(:mod:`fdid.bench.chaos_disturb`) into a real ``fdid run`` with the shipped models, one row at a
time, and prints a table: daemon alive, fault detected, motors right, delay against the
undisturbed row, false alarms, what the daemon said (its ``stream`` events). A kill -9 row
checks the alert log under 1000 random kills (:mod:`fdid.bench.chaos_kill`). ``--soak S``
streams a fault-free flight at 1000 Hz for S seconds through a cycle of disturbances and reports
the daemon's RSS and open file descriptors over it.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from fdid.bench import chaos_disturb as cd
from fdid.bench import chaos_rows as cr


def kill_row(work: Path, kills: int) -> dict[str, Any]:
    """The kill -9 harness in its own process (it forks)."""
    cmd = [sys.executable, "-m", "fdid.bench.chaos_kill", "--file", str(work / "killed.jsonl")]
    cmd += ["--kills", str(kills)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False)
    if done.returncode != 0:
        return {"ok": False, "error": done.stderr.strip().splitlines()[-1:]}
    return json.loads(done.stdout)


def _said_text(r: cr.RowResult) -> str:
    parts = [k + (f"×{n}" if n > 1 else "") for k, n in r.said.items()]
    return ", ".join(parts) or "-"


def _yes(v: bool) -> str:
    return "yes" if v else "NO"


def table(results: list[cr.RowResult], ref_ms: float | None, kill: dict[str, Any] | None) -> str:
    """The bench's table (plain text, one row a line)."""
    head = ("row", "alive", "detected", "motors", "delay ms", "vs ref", "false", "said", "met")
    lines: list[tuple[str, ...]] = [head]
    for r in results:
        delay = "-" if r.delay_ms is None else f"{r.delay_ms:.1f}"
        if r.return_delay_ms is not None:
            delay += f" (return +{r.return_delay_ms:.0f})"
        if r.monitoring_after_s is not None:
            delay += f" (monitoring {r.monitoring_after_s:.2f} s)"
        vs = "-" if r.delay_ms is None or ref_ms is None else f"{r.delay_ms - ref_ms:+.1f}"
        miss = cr.verdict(r, ref_ms)
        motors = "M" + "+".join(map(str, r.identified)) if r.identified else "-"
        met = "yes" if not miss else "; ".join(miss)
        ident = f"{motors} {'right' if r.right else 'WRONG'}"
        cells = (r.name, _yes(r.alive), _yes(r.detected), ident, delay, vs, str(r.false_alarms))
        lines.append((*cells, _said_text(r), met))
    if kill is not None:
        txt = (f"{kill.get('kills')} kills, {kill.get('valid')} lines valid, "
               f"{kill.get('bad_lines')} bad, {kill.get('torn_left')} torn tails ended on restart "
               f"({kill.get('torn_by_kill')} by a kill itself)")  # fmt: skip
        lines.append(("kill -9 during alert writes", "-", "-", "-", "-", "-", "-", txt,
                      "yes" if kill.get("ok") else "NO"))  # fmt: skip
    widths = [max(len(x[i]) for x in lines) for i in range(len(head))]
    out = ["  ".join(c.ljust(w) for c, w in zip(x, widths, strict=True)).rstrip() for x in lines]
    out.insert(1, "-" * len(out[0]))
    return "\n".join(out)


def soak(models: Path, work: Path, seconds: float, imu_hz: float = 1000.0) -> dict[str, Any]:
    """A fault-free flight at ``imu_hz`` for ``seconds`` through a cycle of disturbances (5 s
    each, 10 s of clean stream between): the daemon's RSS and open fds sampled every 10 s."""
    from fdid.bench.chaos_relay import Relay
    from fdid.bench.loopback import (
        ChainError,
        Daemon,
        FlightSpec,
        Vehicle,
        alerts_of,
        free_udp_port,
        memory_mb,
    )

    parts = [cd.LinkLoss(0.0, 1e12), cd.Duplicate(), cd.StrayFrames(imu_hz, from_s=0.0)]
    parts += [cd.Flood(imu_hz, from_s=0.0), cd.RandomPorts(imu_hz, from_s=0.0), cd.Reorder()]
    dist = cd.Cycle(parts, on_s=5.0, off_s=10.0)
    spec = FlightSpec(seed=cr.SEED, motors=None, imu_hz=imu_hz, duration_s=seconds + 5.0)
    work.mkdir(parents=True, exist_ok=True)
    gcs_port, daemon_port = free_udp_port(), free_udp_port()
    listener = cr.GroundStation(gcs_port)
    daemon = Daemon(models, daemon_port, gcs_port, work)
    samples: list[dict[str, float]] = []
    relay = vehicle = None
    try:
        daemon.wait_ready()
        relay = Relay(daemon_port, dist, record=False)
        vehicle = Vehicle(spec.vehicle_args(relay.port), work)
        t0 = time.monotonic()
        while vehicle.proc.poll() is None and daemon.proc.poll() is None:
            time.sleep(10.0 - (time.monotonic() - t0) % 10.0)
            if daemon.proc.poll() is not None:
                break
            m = memory_mb(daemon.pid)
            fds = len(os.listdir(f"/proc/{daemon.pid}/fd"))
            samples.append({"t_s": round(time.monotonic() - t0, 1), "rss_mb": round(m["VmRSS"], 2),
                            "fds": fds, "flight_s": round(relay.t_s, 1)})  # fmt: skip
        alive = daemon.proc.poll() is None
        if vehicle.proc.poll() is not None:
            vehicle.wait(1.0)  # a ChainError saying why, where the vehicle failed
    finally:
        if vehicle is not None:
            vehicle.stop()
        rc = daemon.stop()
        if relay is not None:
            relay.close()
        listener.close()
    flown = relay.t_s if relay is not None else 0.0
    if flown < 0.95 * seconds:
        raise ChainError(
            f"soak: {flown:.0f} s of the {seconds:g} streamed (fdid run "
            f"{'alive' if alive else f'exited with status {rc}'})"
        )
    warm = [s for s in samples if s["t_s"] >= 60.0] or samples
    alerts = alerts_of(listener.received)
    said: dict[str, int] = {}
    for e in daemon.events():
        if e.get("event") == "stream":
            said[cr._key(e)] = said.get(cr._key(e), 0) + 1
    return {
        "seconds": seconds,
        "flight_s": round(flown, 1),
        "imu_hz": imu_hz,
        "alive": alive,
        "exit": rc,
        "rss_mb_after_60s": warm[0]["rss_mb"] if warm else None,
        "rss_mb_end": samples[-1]["rss_mb"] if samples else None,
        "rss_mb_max": max((s["rss_mb"] for s in samples), default=None),
        "rss_growth_mb": round(warm[-1]["rss_mb"] - warm[0]["rss_mb"], 2) if warm else None,
        "fds": sorted({s["fds"] for s in samples}),
        "false_alarms": len(alerts),
        "said": said,
        "relay": dict(relay.counts) if relay else {},
        "distinct_ports": len(relay.ports) if relay else 0,
        "samples": samples,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m fdid.bench.chaos", description=__doc__)
    p.add_argument("--models", metavar="DIR", help="model bundle (default: the shipped models/)")
    p.add_argument("--quick", action="store_true", help="a subset of the rows (~2 minutes)")
    p.add_argument("--rows", metavar="WORDS", help="only rows whose name contains one of these "
                   "comma-separated words (the undisturbed reference always runs)")  # fmt: skip
    p.add_argument("--kills", type=int, help="kill -9 row: kills (default 1000; --quick 200)")
    p.add_argument("--soak", type=float, metavar="SECONDS", help="also soak for this long")
    p.add_argument("--soak-only", action="store_true", help="only the soak")
    p.add_argument("--out", type=Path, default=Path("build/chaos.json"), metavar="FILE.json")
    p.add_argument("--keep", type=Path, metavar="DIR", help="keep every row's logs here")
    args = p.parse_args(argv)

    from fdid.bench.loopback import ChainError, interruptible
    from firmware_sim.demo import check_models, default_models

    models = Path(args.models) if args.models else default_models()
    problem = check_models(models)
    if problem:
        print(f"chaos: error: {problem}", file=sys.stderr)
        return 2
    models = models.resolve()
    tmp = None if args.keep else tempfile.TemporaryDirectory(prefix="fdid-chaos-")
    work = args.keep.resolve() if args.keep else Path(tmp.name)  # type: ignore[union-attr]
    work.mkdir(parents=True, exist_ok=True)
    chosen = [r for r in cr.rows() if r.quick or not args.quick]
    if args.rows:
        words = [w.strip() for w in args.rows.split(",") if w.strip()]
        chosen = [r for i, r in enumerate(chosen) if i == 0 or any(w in r.name for w in words)]
    results: list[cr.RowResult] = []
    out: dict[str, Any] = {"started": time.strftime("%Y-%m-%d %H:%M:%S"),
                           "loadavg_start": list(os.getloadavg())}  # fmt: skip
    kill = None
    try:
        with interruptible():
            if not args.soak_only:
                ref = None
                for i, row in enumerate(chosen):
                    r = cr.run_row(row, models, work / f"row{i:02d}", ref)
                    if i == 0:
                        ref = r.delay_ms
                    results.append(r)
                    miss = cr.verdict(r, ref)
                    met = "met" if not miss else "; ".join(miss)
                    print(f"  {row.name}: delay {r.delay_ms} ms, said {_said_text(r)}; {met} "
                          f"({r.wall_s} s)", flush=True)  # fmt: skip
                kills = args.kills if args.kills is not None else (200 if args.quick else 1000)
                kill = kill_row(work, kills)
                print(f"  kill -9 × {kills}: {kill}", flush=True)
                ref_ms = results[0].delay_ms if results else None
                text = table(results, ref_ms, kill)
                print()
                print(text)
                out.update(reference_delay_ms=ref_ms, rows=[r.as_dict() for r in results],
                           kill=kill, table=text.splitlines())  # fmt: skip
            if args.soak:
                print(f"soak: {args.soak:g} s at 1000 Hz, a cycle of disturbances", flush=True)
                s = soak(models, work / "soak", args.soak)
                out["soak"] = s
                print(f"soak: alive {s['alive']}, RSS {s['rss_mb_after_60s']} MB after 60 s → "
                      f"{s['rss_mb_end']} MB at the end (growth {s['rss_growth_mb']} MB, max "
                      f"{s['rss_mb_max']}), fds {s['fds']}, false alarms {s['false_alarms']}, "
                      f"said {s['said']}")  # fmt: skip
    except KeyboardInterrupt:
        print("chaos: interrupted", file=sys.stderr)
        return 130
    except ChainError as e:
        print(f"chaos: error: {e}", file=sys.stderr)
        return 1
    finally:
        if tmp is not None:
            tmp.cleanup()
    out["loadavg_end"] = list(os.getloadavg())
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1, default=str) + "\n")
    print(f"\nchaos: wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
