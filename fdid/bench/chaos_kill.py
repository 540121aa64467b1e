"""The chaos bench's kill -9 row: the daemon's alert-log writer (:class:`fdid.daemon.alertlog.
AlertLog`, fsync per event, as ``fdid run`` writes it) killed with SIGKILL at random moments
while it writes, ``kills`` times, each time started again on the same file.

A killed writer can leave a torn last line; the next start must end it before writing, so the
next event is never glued to it. Whether a kill can tear a line depends on where it lands (one
``write(2)`` per line is not torn by a signal), so a share ``torn_p`` of the writers also
leaves a torn line on purpose (half an event, written raw) before it is killed: that checks the
recovery every run, not only when chance gives a tear.

Checked after every kill, on the part of the file written since the last check: every complete
line is a valid JSON event, or exactly a torn fragment left by the previous kill (ended by the
restart). Run as its own process (``python -m fdid.bench.chaos_kill``, prints one JSON object)
because it forks, and forking a process with threads (the bench has some) is unsafe.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import sys
import time
from pathlib import Path
from typing import Any


def _writer(path: Path, writer: int, torn: bool) -> None:
    """The child: write events until killed (never returns)."""
    from fdid.daemon.alertlog import AlertLog
    from fdid.events import Event

    log = AlertLog(path)
    n = 0
    while True:
        detail = {"writer": writer, "n": n, "pad": "x" * (n % 40)}
        ev = Event("fault", 1_000_000 * writer + n, 3.2, 1.0, "prop_loss", (1, 3), 0.97,
                   time.time(), detail=detail)  # fmt: skip
        if torn and n == 2:
            line = ev.to_json()
            fd = os.open(path, os.O_WRONLY | os.O_APPEND)
            os.write(fd, line[: len(line) // 2].encode())
            os.close(fd)
            time.sleep(10)  # killed here
        log.write(ev)
        n += 1


def _wait_for_growth(path: Path, size: int, timeout_s: float = 2.0) -> None:
    """Until the file is longer than ``size`` bytes (the writer has begun: on a loaded machine
    a child may not run at all within the kill's random delay), or ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if path.stat().st_size > size:
                return
        except FileNotFoundError:
            pass
        time.sleep(0.0005)


def run(path: Path, kills: int, seed: int = 7, torn_p: float = 0.1, max_delay_s: float = 0.01):
    """Kill ``kills`` writers at random moments; returns what the file showed."""
    from fdid import events  # noqa: F401
    from fdid.daemon import alertlog  # noqa: F401 - imported before forking, so a child writes at once

    rnd = random.Random(seed)
    size = 0
    path.unlink(missing_ok=True)
    checked = 0  # bytes of complete lines already checked
    torn_left: str | None = None  # the torn tail the last kill left
    out: dict[str, Any] = {"kills": 0, "lines": 0, "valid": 0, "torn_left": 0,
                           "torn_forced": 0, "torn_by_kill": 0, "bad_lines": 0,
                           "bad_examples": []}  # fmt: skip
    t0 = time.monotonic()
    for k in range(kills):
        torn = rnd.random() < torn_p
        pid = os.fork()
        if pid == 0:  # the child
            try:
                _writer(path, k, torn)
            finally:
                os._exit(1)
        _wait_for_growth(path, size)  # a writer killed before its first line tests nothing
        time.sleep(rnd.uniform(0.0, max_delay_s) + (0.05 if torn else 0.0))
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        out["kills"] += 1
        out["torn_forced"] += torn
        data = path.read_bytes() if path.exists() else b""
        grew, size = len(data) > size, len(data)
        new = data[checked:]
        end = new.rfind(b"\n") + 1
        for raw in new[:end].split(b"\n")[:-1]:
            out["lines"] += 1
            text = raw.decode("utf-8", errors="replace")
            if torn_left is not None and text == torn_left:
                torn_left = None  # the previous kill's torn line, ended by this writer's start
                continue
            try:
                obj = json.loads(text)
                ok = isinstance(obj, dict) and obj.get("event") == "fault"
            except json.JSONDecodeError:
                ok = False
            if ok:
                out["valid"] += 1
            else:
                out["bad_lines"] += 1
                if len(out["bad_examples"]) < 3:
                    out["bad_examples"].append(text[:120])
        checked += end
        tail = new[end:]
        if tail and grew:
            out["torn_left"] += 1
            out["torn_by_kill"] += not torn
            torn_left = tail.decode("utf-8", errors="replace")
    out["seconds"] = round(time.monotonic() - t0, 2)
    out["ok"] = out["bad_lines"] == 0 and out["valid"] > 0
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m fdid.bench.chaos_kill", description=__doc__)
    p.add_argument("--file", type=Path, required=True, metavar="ALERTS.jsonl")
    p.add_argument("--kills", type=int, default=1000)
    p.add_argument("--seed", type=int, default=7)
    args = p.parse_args(argv)
    print(json.dumps(run(args.file, args.kills, args.seed)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
