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
