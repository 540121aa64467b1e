"""Recorded flights, whatever the file: MAVLink telemetry logs (``.tlog``), ArduPilot dataflash
logs (``.bin``) and PX4 ULogs (``.ulg``), read into one :class:`Recording` type
(:func:`open_recording`), and a recording turned back into the MAVLink stream the daemon reads
(:mod:`fdid.recording.mavlink_stream`)."""

from __future__ import annotations

from pathlib import Path

from fdid.errors import DataError
from fdid.recording.model import Attitude, MotorOutputs, Recording

__all__ = ["SUFFIXES", "Attitude", "MotorOutputs", "Recording", "kind_of", "open_recording"]

SUFFIXES = (".tlog", ".bin", ".ulg")
_ULOG_MAGIC = b"ULog\x01\x12\x35"


def kind_of(path: str | Path) -> str:
    """``tlog``, ``bin`` or ``ulg``, by the file's first bytes where they say (a ULog header, a
    dataflash FMT record), else by its suffix; anything else is a DataError."""
    p = Path(path)
    try:
        with p.open("rb") as f:
            head = f.read(8)
    except OSError as e:
        raise DataError(f"{p}: cannot read ({e.strerror})") from None
    if head.startswith(_ULOG_MAGIC):
        return "ulg"
    if head[:3] == b"\xa3\x95\x80":
        return "bin"
    suffix = p.suffix.lower()
    if suffix in SUFFIXES:
        return suffix[1:]
    raise DataError(f"{p}: not a flight log fdid reads (.tlog, ArduPilot .bin, PX4 .ulg)")


def open_recording(path: str | Path, details: bool = True) -> Recording:
    """Read any recording (``details``: for a tlog, also its motors, attitude and states)."""
    kind = kind_of(path)
    if kind == "tlog":
        from fdid.recording.tlog_reader import read_tlog

        return read_tlog(path, details)
    if kind == "bin":
        from fdid.recording.bin_reader import read_bin

        return read_bin(path)
    from fdid.recording.ulg_reader import read_ulg

    return read_ulg(path)
