"""The one place that imports pymavlink, so that MAVLink 2 is chosen before ``mavutil`` picks
its dialect and wire version (it does so at import time, from the ``MAVLINK20`` variable)."""

from __future__ import annotations

import os
from types import ModuleType


def mavutil() -> ModuleType:
    """pymavlink's ``mavutil``, set up for MAVLink 2."""
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil as _mavutil

    return _mavutil


def common() -> ModuleType:
    """The generated MAVLink 2 ``common`` dialect module."""
    os.environ["MAVLINK20"] = "1"
    from pymavlink.dialects.v20 import common as _common

    return _common
