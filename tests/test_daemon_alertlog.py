"""The alert log: appended and flushed per event, reopened by name, and a kill -9 of the writer
loses at most the line being written."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from fdid.daemon.alertlog import AlertLog
from fdid.events import Event


def test_append_flush_and_reopen(tmp_path: Path):
    path = tmp_path / "alerts.jsonl"
    log = AlertLog(path)
    log.write(Event("fault", 10, 9.0, 3.0, "prop_loss", (1,), 0.9, 1700000000.5))
    # flushed at once: another reader sees it while the file is still open
    (line,) = path.read_text().splitlines()
    obj = json.loads(line)
    assert obj["event"] == "fault" and obj["motors"] == [1] and obj["wall_time"] == 1700000000.5
    assert {"time_usec", "score", "threshold", "kind", "confidence"} <= obj.keys()
    rotated = tmp_path / "alerts.jsonl.1"
    path.rename(rotated)  # logrotate moves it away ...
    log.write(Event("clear", 20))  # ... the open file still gets this
    log.reopen()  # SIGHUP
    log.write(Event("stream", 30, detail={"status": "lost"}))
    log.close()
    assert [json.loads(x)["event"] for x in rotated.read_text().splitlines()] == ["fault", "clear"]
    assert [json.loads(x)["event"] for x in path.read_text().splitlines()] == ["stream"]
    # appending, not truncating
    again = AlertLog(path)
    again.write(Event("clear", 40))
    again.close()
    assert len(path.read_text().splitlines()) == 2


WRITER = """
import sys
from fdid.daemon.alertlog import AlertLog
from fdid.events import Event
log = AlertLog(sys.argv[1])
i = 0
while True:
    log.write(Event("anomaly", i, float(i), 3.0, "unknown", detail={"pad": "x" * 200}))
    i += 1
"""


def test_kill_9_loses_at_most_the_line_being_written(tmp_path: Path):
    path = tmp_path / "alerts.jsonl"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)])
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            if path.exists() and path.stat().st_size > 30_000:
                break
            time.sleep(0.02)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    lines = path.read_text().split("\n")
    complete, last = lines[:-1], lines[-1]
    assert len(complete) > 50
    for i, line in enumerate(complete):  # every earlier line is whole, in order
        assert json.loads(line)["time_usec"] == i
    assert last == "" or not last.endswith("}")  # at most one torn line, the last
    # the next writer ends a torn line before appending, so every new line parses
    log = AlertLog(path)
    log.write(Event("clear", 10**9))
    log.close()
    assert json.loads(path.read_text().split("\n")[-2])["event"] == "clear"
