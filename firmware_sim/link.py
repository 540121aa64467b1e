"""A live MAVLink link for the vehicle: a pymavlink connection opened from a connection string."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from fdid import mav
from firmware_sim.errors import ConfigError

KNOWN_PREFIXES = ("udpin:", "udpout:", "udp:", "udpbcast:", "tcp:", "tcpin:")


@dataclass
class Link:
    """An open connection; ``sink`` writes packed bytes, ``conn.recv_msg()`` reads."""

    conn: Any

    def sink(self, time_usec: int, buf: bytes) -> None:
        self.conn.write(buf)

    def close(self) -> None:
        self.conn.close()


def open_link(url: str, system_id: int = 1) -> Link:
    """Open ``url`` (``udpout:HOST:PORT``, ``udpin:``, ``tcp:``, ``tcpin:``, ``/dev/tty…,BAUD``)."""
    mavutil = mav.mavutil()
    if not url.startswith(KNOWN_PREFIXES) and not url.startswith("/dev/") and ":" in url:
        raise ConfigError(
            f"connection {url!r}: unknown scheme (udpin:, udpout:, tcp:, tcpin:, "
            "or a serial device like /dev/ttyUSB0,921600)"
        )
    try:
        conn = mavutil.mavlink_connection(
            url, source_system=system_id, source_component=1, dialect="common", autoreconnect=True
        )
    except (OSError, ValueError) as exc:
        raise ConfigError(f"connection {url!r}: {exc}") from None
    conn.mav.robust_parsing = True
    return Link(conn)
