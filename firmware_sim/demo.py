"""``firmware-sim demo`` (``make demo``): the whole chain on loopback, live.

The simulated F450 flies in real time and loses the propellers of a random motor set (seeded;
``--fault`` chooses) at a moment nobody is told; its MAVLink 2 stream goes over UDP to ``fdid run``
(a subprocess, with the shipped bundle in ``models/`` or ``--models``), whose alerts go over UDP to
a ground-station listener here (pymavlink with the fdid dialect) that prints what it receives:
the daemon's HEARTBEAT, STATUSTEXT and FDID_FAULT. A summary follows: the fault injected at vehicle
time t, the first alert at +Δ ms, identified as M…, right or wrong.

Δ is measured on the one wall clock the processes share: the STATUSTEXT's arrival at the
listener minus the wall time of the onset, which the vehicle gives as the departure of its first
IMU sample after the onset less the vehicle time between the two (see
:mod:`fdid.bench.vehicle`). The truth comes from the vehicle's label, never from the link.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

SEVERITIES = ["EMERGENCY", "ALERT", "CRITICAL", "ERROR", "WARNING", "NOTICE", "INFO", "DEBUG"]
HOW_TO_GET_MODELS = (
    "the shipped bundle (manifest.json, detector.onnx, classifier.onnx) belongs in models/: "
    "`make models` trains and exports it (campaign, `fdid train`, `fdid export --out models`), "
    "or give any exported bundle with --models DIR"
)


OUTPUT_WORDS = {
    "none": "no motor outputs",
    "servo": "its motor outputs (SERVO_OUTPUT_RAW)",
    "actuator": "its motor outputs (ACTUATOR_OUTPUT_STATUS, as PX4)",
}


@contextlib.contextmanager
def vehicle_outputs(outputs: str) -> Iterator[None]:
    """Tell the vehicle process, which the chain starts for us and which takes no ``--outputs``
    of its own, which outputs to stream: through ``$FIRMWARE_SIM_OUTPUTS``, for this block."""
    from firmware_sim.mavlink_out import OUTPUTS_ENV, output_mode

    output_mode(outputs)  # a bad name fails here, not in the vehicle
    saved = os.environ.get(OUTPUTS_ENV)
    os.environ[OUTPUTS_ENV] = outputs
    try:
        yield
    finally:
        if saved is None:
            os.environ.pop(OUTPUTS_ENV, None)
        else:
            os.environ[OUTPUTS_ENV] = saved


def default_models() -> Path:
    from fdid.daemon.cli_run import default_models_dir

    return default_models_dir()


def check_models(path: Path) -> str | None:
    """None when ``path`` holds a bundle manifest, else what is wrong and how to fix it."""
    if not (path / "manifest.json").is_file():
        where = "no such folder" if not path.is_dir() else "no manifest.json in it"
        return f"no model bundle at {path} ({where}): {HOW_TO_GET_MODELS}"
    return None


class Printer:
    """Thread-safe printing of the three parties' lines, stamped relative to the onset."""

    def __init__(self, onset_s: float) -> None:
        self.lock = threading.Lock()
        self.onset_wall: float | None = None
        self.onset_flight_s = onset_s
        self._status_key = ""
        self._boot_usec = 0

    def say(self, who: str, text: str) -> None:
        with self.lock:
            print(f"  {who:<8} {text}", flush=True)

    def _stamp(self, wall: float) -> str:
        if self.onset_wall is None:
            ms = int(wall * 1e3) % 1000
            return time.strftime("%H:%M:%S", time.localtime(wall)) + f".{ms:03d}"
        return f"onset {(wall - self.onset_wall) * 1e3:+7.1f} ms"

    def vehicle(self, line: dict[str, Any]) -> None:
        ev = line.get("event")
        if ev == "start":
            self._boot_usec = int(line["boot_time_usec"])
        elif ev == "tick":
            t = (line["time_usec"] - self._boot_usec) / 1e6
            self.say("vehicle", f"t={t:5.1f} s  altitude {line['alt_m']:6.2f} m  tilt "
                     f"{line['tilt_deg']:5.1f}°")  # fmt: skip
        elif ev == "onset":
            self.onset_wall = float(line["onset_wall"])
            t = (line["onset_time_usec"] - self._boot_usec) / 1e6
            self.say("vehicle", f"t={t:5.2f} s  ** propeller loss injected ** "
                     "(the vehicle says nothing about it)")  # fmt: skip

    def status(self, text: str) -> None:
        key = re.sub(r"\d+", "#", text)
        if key != self._status_key:
            self._status_key = key
            self.say("fdid", f"STATUS={text}")

    def message(self, r: Any) -> None:
        stamp = self._stamp(r.wall)
        if r.type == "HEARTBEAT":
            self.say("gcs", f"{stamp}  HEARTBEAT  fdid online: system {r.src[0]} component "
                     f"{r.src[1]} (onboard controller)")  # fmt: skip
        elif r.type == "STATUSTEXT":
            sev = SEVERITIES[r.severity] if r.severity is not None and r.severity < 8 else "?"
            self.say("gcs", f"{stamp}  STATUSTEXT {sev}: {r.text}")
        else:
            f = r.fault
            motors = "M" + "+".join(map(str, f["motors"])) if f["motors"] else "-"
            conf = "" if f["confidence"] is None else f" confidence {f['confidence']:.2f}"
            score = ""
            if f["score"] is not None and f["threshold"] is not None:
                rel = ">" if f["score"] > f["threshold"] else "<"
                score = f" score {f['score']:.3g} {rel} threshold {f['threshold']:.3g}"
            t = (f["time_usec"] - self._boot_usec) / 1e6
            self.say("gcs", f"{stamp}  FDID_FAULT {f['event']} {f['kind'] or '-'} {motors}"
                     f"{conf}{score} (window ending t={t:.3f} s)")  # fmt: skip


def run_demo(
    seed: int | None = None,
    port: int = 14560,
    fault: str | None = None,
    models: str | Path | None = None,
    outputs: str = "servo",
) -> int:
    """Fly the demo flight through the chain and print what a ground station sees; 0 on success
    (the chain ran and an alert arrived, whether the identification was right or not).
    ``outputs``: the motor outputs the vehicle streams (none, servo, actuator)."""
    import random

    from fdid.bench.loopback import ChainError, FlightSpec, fly, interruptible, motors_text
    from fdid.bundle import MANIFEST
    from firmware_sim.faults import parse_motor_set

    chosen = parse_motor_set(fault) if fault else None
    models_path = Path(models) if models else default_models()
    problem = check_models(models_path)
    if problem:
        print(f"demo: error: {problem}", file=sys.stderr)
        return 2
    seed = random.SystemRandom().randrange(1, 10_000) if seed is None else seed
    spec = FlightSpec.random(seed, chosen)
    assert spec.motors is not None
    out = Printer(spec.at)
    print(
        f"demo: seed {seed}: the simulated F450 flies a {spec.mission} mission in real time "
        f"(wind {spec.wind_ms:g} m/s) and loses propellers at a moment nobody is told."
    )
    print(
        f"demo: vehicle --udp:{port + 1}--> fdid run ({models_path}) --udp:{port}--> "
        "ground station (this terminal), all on 127.0.0.1"
    )
    print(f"demo: the vehicle streams {OUTPUT_WORDS[outputs]} beside its IMU")

    def ready(seconds: float) -> None:
        out.say("fdid", f"READY=1 after {seconds:.2f} s (link open, models loaded)")

    with (
        tempfile.TemporaryDirectory(prefix="fdid-demo-") as tmp,
        interruptible(),
        vehicle_outputs(outputs),
    ):
        try:
            r = fly(
                spec,
                models_path,
                Path(tmp),
                on_message=out.message,
                on_vehicle=out.vehicle,
                on_status=out.status,
                on_ready=ready,
                ports=(port, port + 1),
            )
        except ChainError as e:
            print(f"demo: error: {e}", file=sys.stderr)
            return 1
        except OSError as e:
            print(f"demo: error: {e} (is port {port} or {port + 1} in use? try --port)",
                  file=sys.stderr)  # fmt: skip
            return 1
        except KeyboardInterrupt:
            print("demo: interrupted; the vehicle and fdid run were stopped", file=sys.stderr)
            return 130
    label = r.label
    print()
    print("summary")
    onset_s = label["fault"]["onset_s"]
    print(
        f"  fault injected : propeller loss {motors_text(r.truth)} at vehicle time "
        f"{r.onset_time_usec / 1e6:.3f} s ({onset_s:.2f} s into the flight)"
    )
    first = r.first_alert
    if first is None:
        print("  first alert    : NONE arrived at the ground station")
        print("demo: error: the daemon raised no alert for this propeller loss", file=sys.stderr)
        return 1
    parts = r.latency_parts_ms or {}
    print(f'  first alert    : +{r.latency_ms:.1f} ms after the onset: "{first.text}"')
    if parts:
        print(
            f"                   (the deciding window ends {parts['model_ms']:+.1f} ms after the "
            f"onset in vehicle time; {parts['wire_ms']:.1f} ms from its last sample leaving the "
            "vehicle to the STATUSTEXT arriving"
            + (
                f"; the simulator fell {r.simulator_lag_ms:.0f} ms behind real time meanwhile)"
                if r.simulator_lag_ms is not None and r.simulator_lag_ms > 5
                else ")"
            )
        )
    if r.early_alerts:
        print(f"  false alarms   : {len(r.early_alerts)} alert(s) before the onset")
    got = r.identified
    conf = next((a.fault["confidence"] for a in reversed(r.alerts) if a.motors == got), None)
    pct = "" if conf is None or not math.isfinite(conf) else f", {100 * conf:.0f} % confident"
    verdict = "RIGHT" if r.right else f"WRONG (truth {motors_text(r.truth)})"
    what = motors_text(got) if got else "no motors named (cause unknown)"
    print(f"  identified as  : {what}{pct}: {verdict}")
    if r.first_identified and r.first_identified != got:
        print(f"                   (first named {motors_text(r.first_identified)}, then revised)")
    mem = r.memory_mb.get("VmHWM") or r.memory_mb.get("VmRSS")
    print(
        f"  daemon         : READY {r.ready_s:.2f} s after start"
        + (f", peak RSS {mem:.0f} MB" if mem else "")
        + f", stopped cleanly on SIGTERM in {r.daemon_stop_s or 0:.2f} s"
    )
    print(f"  bundle         : {models_path / MANIFEST}")
    return 0
