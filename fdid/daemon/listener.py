"""A ground-station listener for the daemon's outputs (the demo's other end): prints every
STATUSTEXT from an fdid, every FDID_FAULT, and the first HEARTBEAT of each onboard controller.

``python -m fdid.daemon.listener udpin:0.0.0.0:14551 [--json] [--seconds S]``
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import time
from collections.abc import Callable, Iterator
from typing import Any

from fdid import dialect
from fdid.mav import mavutil

WANTED = ["STATUSTEXT", "FDID_FAULT", "HEARTBEAT", "TUNNEL"]


def fault_dict(msg: Any) -> dict[str, Any]:
    """An FDID_FAULT message as a JSON-ready dict (NaN → None, the bitmask → motor list)."""
    m = dialect.module()
    events = {m.FDID_EVENT_ANOMALY: "anomaly", m.FDID_EVENT_FAULT: "fault",
              m.FDID_EVENT_CLEAR: "clear", m.FDID_EVENT_STREAM: "stream"}  # fmt: skip
    kinds = {0: None, 1: "prop_loss", 2: "partial", 3: "unknown"}

    def num(v: float) -> float | None:
        return None if not math.isfinite(v) else round(float(v), 4)

    return {
        "time_usec": msg.time_usec,
        "event": events.get(msg.event, str(msg.event)),
        "kind": kinds.get(msg.kind, str(msg.kind)),
        "motors": [n for n in range(1, 9) if msg.motors & (1 << (n - 1))],
        "confidence": num(msg.confidence),
        "score": num(msg.score),
        "threshold": num(msg.threshold),
        "onset_time_usec": msg.onset_time_usec or None,
        "imu_rate": num(msg.imu_rate),
        "target_system": msg.target_system,
        "event_seq": msg.event_seq,
        "from": [msg.get_srcSystem(), msg.get_srcComponent()],
    }


def listen(
    url: str, seconds: float | None = None, clock: Callable[[], float] = time.monotonic
) -> Iterator[tuple[float, Any]]:
    """(receive time, message) for the messages a ground station would show of an fdid: its
    STATUSTEXT, its first HEARTBEAT, and each FDID_FAULT once (directly, or carried in a TUNNEL
    through an autopilot that does not know the dialect). It sends a HEARTBEAT of its own every
    second, as ground stations do: ArduPilot routes to a link only once it has heard from it."""
    conn = dialect.attach(
        mavutil().mavlink_connection(url, source_system=255, source_component=190)
    )
    seen_controllers: set[tuple[int, int]] = set()
    seen_events: set[tuple[int, int, int]] = set()
    next_heartbeat = 0.0
    end = None if seconds is None else clock() + seconds
    try:
        while end is None or clock() < end:
            if clock() >= next_heartbeat:
                next_heartbeat = clock() + 1.0
                _heartbeat(conn)
            msg = conn.recv_match(type=WANTED, blocking=True, timeout=0.2)
            if msg is None:
                continue
            if msg.get_type() == "TUNNEL":
                msg = dialect.fault_from_tunnel(msg)
                if msg is None:
                    continue
            ids = (msg.get_srcSystem(), msg.get_srcComponent())
            if msg.get_type() == "FDID_FAULT":
                key = (*ids, msg.event_seq)
                if key in seen_events:  # the same event over another path
                    continue
                seen_events.add(key)
            if msg.get_type() == "HEARTBEAT":
                if msg.type != 18 or ids in seen_controllers:  # MAV_TYPE_ONBOARD_CONTROLLER
                    continue
                seen_controllers.add(ids)
            elif msg.get_type() == "STATUSTEXT" and not msg.text.startswith("FDID:"):
                continue
            yield time.time(), msg
    finally:
        conn.close()


def _heartbeat(conn: Any) -> None:
    """A ground station's HEARTBEAT (MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID); a link that is not
    up yet (a udpin: with no peer) is not an error."""
    with contextlib.suppress(OSError):
        conn.mav.heartbeat_send(6, 8, 0, 0, 4, 3)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m fdid.daemon.listener", description=__doc__)
    p.add_argument("url", help="where the daemon's outputs arrive, e.g. udpin:0.0.0.0:14551")
    p.add_argument("--json", action="store_true", help="FDID_FAULT as JSON Lines only")
    p.add_argument("--seconds", type=float, help="stop after this long (default: never)")
    args = p.parse_args(argv)
    try:
        for t, msg in listen(args.url, args.seconds):
            kind = msg.get_type()
            if args.json:
                if kind == "FDID_FAULT":
                    print(json.dumps(fault_dict(msg)), flush=True)
                continue
            stamp = time.strftime("%H:%M:%S", time.localtime(t)) + f".{int(t * 1000) % 1000:03d}"
            if kind == "HEARTBEAT":
                text = (
                    f"fdid online: system {msg.get_srcSystem()} component {msg.get_srcComponent()}"
                )
            elif kind == "STATUSTEXT":
                text = f"STATUSTEXT severity {msg.severity}: {msg.text}"
            else:
                text = "FDID_FAULT " + json.dumps(fault_dict(msg))
            print(f"{stamp} {text}", flush=True)
    except KeyboardInterrupt:
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
