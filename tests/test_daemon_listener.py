"""The ground-station listener sees what the daemon sends, over real UDP and pymavlink."""

from __future__ import annotations

import socket
import threading
import time

from fdid import dialect
from fdid.daemon.listener import fault_dict, listen
from fdid.daemon.outputs import Outputs
from fdid.events import Event


def test_listener_shows_fdid_messages_only():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    got: list = []
    started = threading.Event()

    def gcs() -> None:
        started.set()
        got.extend(m for _, m in listen(f"udpin:127.0.0.1:{port}", seconds=3.0))

    thread = threading.Thread(target=gcs)
    thread.start()
    started.wait()
    time.sleep(1.0)  # the listener binds its port (slower under load)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        out = Outputs(dialect.new_mavlink(1, 191), [lambda b: sock.sendto(b, ("127.0.0.1", port))])
        out.heartbeat(4)
        out.heartbeat(4)  # shown once
        out.statustext(6, "not ours")
        out.event(Event("fault", 42, 9.0, 3.0, "partial", (4,), 0.5, None, 40))
    finally:
        sock.close()
    thread.join(5)
    kinds = [m.get_type() for m in got]
    assert kinds == ["HEARTBEAT", "STATUSTEXT", "FDID_FAULT"]  # its TUNNEL copy shown once
    assert got[1].text == "FDID: PARTIAL LOSS M4 (RR) 50%"
    d = fault_dict(got[2])
    assert d["event"] == "fault" and d["kind"] == "partial" and d["motors"] == [4]
    assert d["time_usec"] == 42 and d["onset_time_usec"] == 40 and d["confidence"] == 0.5
