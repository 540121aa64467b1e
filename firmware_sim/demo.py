"""``firmware-sim demo``: the simulated F450 flies in real time with a propeller loss of a random
motor set, streaming MAVLink 2 over loopback UDP to a ground-station listener here, which prints
what it receives (message rates, then the IMU signature around the fault) and a summary.

The vehicle never announces the fault: the summary's truth comes from the flight's label file.
"""

from __future__ import annotations

import json
import math
import random
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

from fdid import mav
from firmware_sim.faults import MOTOR_NAMES, PROP_LOSS_CLASSES

DURATION_S = 14.0


def _motors_text(motors: list[int]) -> str:
    return "M" + "+".join(map(str, motors)) + " (" + ",".join(MOTOR_NAMES[m] for m in motors) + ")"


def run_demo(seed: int | None = None, port: int = 14560) -> int:
    """Fly the demo flight and print what a ground station sees; 0 on success."""
    seed = random.SystemRandom().randrange(1, 10_000) if seed is None else seed
    rnd = random.Random(seed)
    motors = list(rnd.choice(PROP_LOSS_CLASSES))
    onset = round(rnd.uniform(7.0, 10.0), 2)
    mission = rnd.choice(["hover", "waypoints", "velocity"])
    listener = mav.mavutil().mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="common")
    with tempfile.TemporaryDirectory(prefix="fdid-demo-") as tmp:
        record = Path(tmp) / "demo.tlog"
        cmd = [
            sys.executable,
            "-m",
            "firmware_sim.cli",
            "fly",
            "--mission",
            mission,
            "--fault",
            "+".join(map(str, motors)),
            "--at",
            str(onset),
            "--seed",
            str(seed),
            "--duration",
            str(DURATION_S),
            "--realtime",
            "--wind",
            "3",
            "--connect",
            f"udpout:127.0.0.1:{port}",
            "--record",
            str(record),
        ]
        print(
            f"demo: seed {seed}; the simulated F450 flies a {mission} mission in real time and "
            f"streams MAVLink 2 to udp:127.0.0.1:{port}"
        )
        print("demo: a propeller loss will be injected at a moment the ground station is not told")
        sim = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        imu: list[tuple[int, tuple[float, ...]]] = []
        counts: Counter[str] = Counter()
        window: Counter[str] = Counter()
        texts: list[str] = []
        tick = time.monotonic()
        try:
            while sim.poll() is None or (m := listener.recv_msg()) is not None:
                m = listener.recv_match(blocking=True, timeout=0.2)
                if m is not None:
                    kind = m.get_type()
                    counts[kind] += 1
                    window[kind] += 1
                    if kind == "HIGHRES_IMU":
                        imu.append(
                            (m.time_usec, (m.xgyro, m.ygyro, m.zgyro, m.xacc, m.yacc, m.zacc))
                        )
                    elif kind == "STATUSTEXT":
                        texts.append(m.text)
                now = time.monotonic()
                if now - tick >= 2.0:
                    rates = ", ".join(
                        f"{k} {v / (now - tick):.0f}/s" for k, v in sorted(window.items())
                    )
                    print(f"  gcs <- {rates}")
                    window.clear()
                    tick = now
        finally:
            if sim.poll() is None:
                sim.terminate()
            out, err = sim.communicate(timeout=10)
            listener.close()
        if sim.returncode != 0:
            print(f"demo: the simulator failed: {err.strip().splitlines()[-1:]}", file=sys.stderr)
            return 1
        label = json.loads(record.with_suffix(".json").read_text())
    _print_signature(imu, label)
    onset_usec = label["fault"]["onset_time_usec"]
    print()
    print("summary")
    print(
        f"  fault injected : propeller loss {_motors_text(motors)} at vehicle time "
        f"{onset_usec / 1e6:.3f} s (flight time {onset:.2f} s)"
    )
    print(f"  vehicle        : {out.strip()}")
    print(
        f"  ground station : received {sum(counts.values())} messages "
        f"({', '.join(f'{k} {v}' for k, v in counts.most_common(6))})"
    )
    silent = "nothing: the autopilot streams IMU data but says nothing of the fault"
    print(f"  fault reported : {'; '.join(texts) if texts else silent}")
    return 0


def _print_signature(imu: list[tuple[int, tuple[float, ...]]], label: dict) -> None:
    onset = label["fault"]["onset_time_usec"]
    if onset is None or not imu:
        return
    print()
    print("IMU signature around the fault, as the ground station received it (HIGHRES_IMU):")
    print("   t-onset   p deg/s  q deg/s  r deg/s   ax m/s2  ay m/s2  az m/s2")
    step_us = 50_000
    for rel in range(-500_000, 1_000_001, step_us):
        near = [s for t, s in imu if abs(t - (onset + rel)) <= 2_500]
        if not near:
            continue
        g, a = near[0][:3], near[0][3:]
        mark = "  <- onset" if rel == 0 else ""
        print(
            f"  {rel / 1000:+7.0f} ms {math.degrees(g[0]):8.1f} {math.degrees(g[1]):8.1f} "
            f"{math.degrees(g[2]):8.1f}  {a[0]:8.2f} {a[1]:8.2f} {a[2]:8.2f}{mark}"
        )
