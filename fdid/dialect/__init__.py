"""The fdid MAVLink dialect: ``common.xml`` plus ``FDID_FAULT`` (``fdid.xml`` beside this file).

``fdid_v20`` is the module pymavlink's mavgen generates from the XML (committed; a test checks that
regenerating gives the same code). Use :func:`new_mavlink` to encode and decode FDID_FAULT, and
:func:`attach` to make a pymavlink connection decode it::

    conn = fdid.mav.mavutil().mavlink_connection("udpin:0.0.0.0:14550")
    fdid.dialect.attach(conn)
    msg = conn.recv_match(type="FDID_FAULT", blocking=True)
"""

from __future__ import annotations

import importlib
from pathlib import Path
from types import ModuleType
from typing import Any

XML_PATH = Path(__file__).with_name("fdid.xml")
MODULE_PATH = Path(__file__).with_name("fdid_v20.py")
FDID_FAULT_ID = 16100


def module() -> ModuleType:
    """The generated MAVLink 2 module of the dialect (``fdid.dialect.fdid_v20``)."""
    return importlib.import_module("fdid.dialect.fdid_v20")


def new_mavlink(src_system: int = 0, src_component: int = 0) -> Any:
    """A MAVLink object of the dialect with no file: ``.decode(frame)``, ``msg.pack(obj)``."""
    mav = module().MAVLink(None, srcSystem=src_system, srcComponent=src_component)
    mav.robust_parsing = True
    return mav


def attach(conn: Any) -> Any:
    """Give a ``mavutil`` connection the dialect's parser (keeping its ids), so it decodes
    FDID_FAULT as well as every common message; returns the connection."""
    old = conn.mav
    mav = module().MAVLink(conn, srcSystem=old.srcSystem, srcComponent=old.srcComponent)
    mav.robust_parsing = old.robust_parsing
    conn.mav = mav
    return conn


# TUNNEL.payload_type of an FDID_FAULT carried in a TUNNEL message: a code above 32767, which
# the MAVLink spec leaves to local use. An autopilot that does not know the dialect (ArduPilot
# drops message ids it cannot check) still routes TUNNEL, so a ground station behind it gets the
# event (fdid's STATUSTEXT and HEARTBEAT are routed anyway).
TUNNEL_PAYLOAD_TYPE = 0xFD1D


def fault_tunnel(fault: Any, mav: Any) -> Any:
    """A TUNNEL message (broadcast) carrying ``fault``'s MAVLink 2 payload."""
    frame = bytes(fault.pack(mav))
    payload = frame[10 : 10 + frame[1]]
    data = list(payload) + [0] * (128 - len(payload))
    return module().MAVLink_tunnel_message(0, 0, TUNNEL_PAYLOAD_TYPE, len(payload), data)


def fault_from_tunnel(msg: Any) -> Any | None:
    """The FDID_FAULT a TUNNEL message carries (with the TUNNEL's sender ids), else None."""
    if msg.get_type() != "TUNNEL" or msg.payload_type != TUNNEL_PAYLOAD_TYPE:
        return None
    m = module()
    cls = m.mavlink_map[FDID_FAULT_ID]
    n = min(int(msg.payload_length), cls.unpacker.size, len(msg.payload))
    payload = bytes(msg.payload[:n])
    header = bytes((0xFD, n, 0, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
    body = header + FDID_FAULT_ID.to_bytes(3, "little") + payload
    crc = m.x25crc(body[1:])
    crc.accumulate(bytes((cls.crc_extra,)))
    try:
        return new_mavlink().decode(bytearray(body + crc.crc.to_bytes(2, "little")))
    except (m.MAVError, ValueError):
        return None
