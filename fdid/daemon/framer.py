"""Finding MAVLink frames in received bytes, with the CRC checked before anything is trusted.

pymavlink's own parser drops a whole claimed frame when its CRC is bad, so a corrupt header can
swallow the intact frames behind it. This scanner instead moves on by one byte after any bad
candidate, so every intact frame is found, and it checks CRCs with fastcrc. Only the frames the
daemon acts on are decoded (see :mod:`fdid.daemon.service`).

A datagram that is exactly one frame (what autopilots and routers send) takes a short path. Once
the daemon knows which message ids it acts on (``used_ids``), such a datagram of another id is
only counted (``unchecked``), its CRC not checked, if no other frame could start inside it (no
magic byte after its first): nothing in it is used and nothing behind it can be lost.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

_V2, _V1 = 0xFD, 0xFE
_MAGIC = re.compile(rb"[\xfd\xfe]")
_MAGIC_V2 = re.compile(rb"\xfd")
MAX_FRAME = 12 + 255 + 13  # MAVLink 2 header + payload + CRC + signature


class Frame(NamedTuple):
    """One CRC-checked frame: ids from its header and its bytes as received."""

    msg_id: int
    system_id: int
    component_id: int
    mavlink1: bool
    data: bytes


@dataclass
class FramerStats:
    """What the scanner found besides good frames."""

    frames: int = 0
    mavlink1: int = 0  # good MAVLink 1 frames (decoded only where accepted)
    bad_crc: int = 0  # candidates whose CRC did not match
    unknown_id: int = 0  # candidates with a message id no dialect knows
    bad_header: int = 0  # MAVLink 2 candidates with unknown incompatibility flags
    junk_bytes: int = 0  # bytes that belong to no frame
    truncated: int = 0  # candidates cut off by the end of a datagram
    unchecked: int = 0  # whole-datagram frames of unused ids, counted without a CRC check

    def bad_total(self) -> int:
        return self.bad_crc + self.unknown_id + self.bad_header + self.truncated


def crc_extras() -> dict[int, int]:
    """Message id → CRC extra for every message of pymavlink's ``all`` dialect and ours."""
    from fdid.dialect import module
    from fdid.mav import mavutil

    mavutil()  # sets MAVLINK20 before any pymavlink dialect is imported
    from pymavlink.dialects.v20 import all as all_dialect

    table = {i: cls.crc_extra for i, cls in all_dialect.mavlink_map.items()}
    table.update({i: cls.crc_extra for i, cls in module().mavlink_map.items()})
    return table


class FrameScanner:
    """Incremental scanner: ``feed(bytes, datagram)`` returns the good frames completed.

    ``datagram=True`` (UDP) means frames never span two calls, so an incomplete candidate at the
    end is junk at once; otherwise (TCP, serial) the tail is kept for the next call.
    """

    def __init__(self, extras: dict[int, int] | None = None, accept_mavlink1: bool = True) -> None:
        import fastcrc

        self._crc = fastcrc.crc16.mcrf4xx
        self._extras = crc_extras() if extras is None else extras
        self._magic = _MAGIC if accept_mavlink1 else _MAGIC_V2
        self._v1 = accept_mavlink1
        self._tail = b""
        self.stats = FramerStats()
        # the ids the caller acts on; None: all (every frame is CRC-checked and returned)
        self.used_ids: frozenset[int] | None = None
        # told (system id, component id, sequence) of each frame counted unchecked, so that a
        # caller following a sender's sequence sees all of its frames
        self.on_unchecked: Callable[[int, int, int], None] | None = None

    def reset(self) -> None:
        """Forget a partial frame (after the link was reopened)."""
        self._tail = b""

    def feed(self, data: bytes, datagram: bool = False) -> list[Frame]:
        if datagram and not self._tail:
            whole = self._whole(data)
            if whole is not None:
                return whole
        buf = self._tail + data if self._tail else data
        self._tail = b""
        out: list[Frame] = []
        st = self.stats
        extras = self._extras
        crc = self._crc
        search = self._magic.search
        n = len(buf)
        i = 0
        while i < n:
            m = search(buf, i)
            if m is None:
                st.junk_bytes += n - i
                return out
            j = m.start()
            st.junk_bytes += j - i
            i = j
            if buf[i] == _V2:
                if n - i < 12:
                    if datagram:  # frames never span datagrams: not a frame
                        st.truncated += 1
                        i += 1
                        continue
                    break
                flags = buf[i + 2]
                if flags & 0xFE:
                    st.bad_header += 1
                    i += 1
                    continue
                end = i + 12 + buf[i + 1] + (13 if flags & 1 else 0)
                if end > n:
                    if datagram:
                        st.truncated += 1
                        i += 1
                        continue
                    break
                msg_id = buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16)
                crc_end = end - (15 if flags & 1 else 2)
                v1 = False
            else:
                end = i + 8 + buf[i + 1] if n - i >= 8 else n + 1
                if end > n:
                    if datagram:
                        st.truncated += 1
                        i += 1
                        continue
                    break
                msg_id = buf[i + 5]
                crc_end = end - 2
                v1 = True
            extra = extras.get(msg_id)
            if extra is None:
                st.unknown_id += 1
                i += 1
                continue
            if crc(bytes(buf[i + 1 : crc_end]) + bytes((extra,))) != (
                buf[crc_end] | (buf[crc_end + 1] << 8)
            ):
                st.bad_crc += 1
                i += 1
                continue
            st.frames += 1
            if v1:
                st.mavlink1 += 1
                out.append(Frame(msg_id, buf[i + 3], buf[i + 4], True, bytes(buf[i:end])))
            else:
                out.append(Frame(msg_id, buf[i + 5], buf[i + 6], False, bytes(buf[i:end])))
            i = end
        if i < n:  # an incomplete candidate: wait for the rest (stream links only)
            self._tail = bytes(buf[i:])
        return out

    def _whole(self, data: bytes) -> list[Frame] | None:
        """A datagram that is exactly one good frame (or one frame of an unused id with no magic
        byte inside): its frames; None for anything else, which the byte scanner then takes
        (and counts) as before."""
        n = len(data)
        if n < 8:
            return None
        if data[0] == _V2:
            if n < 12 or data[2] & 0xFE:
                return None
            sig = 13 if data[2] & 1 else 0
            if 12 + data[1] + sig != n:
                return None
            msg_id = data[7] | (data[8] << 8) | (data[9] << 16)
            crc_end = n - 2 - sig
            v1 = False
        elif data[0] == _V1 and self._v1:
            if 8 + data[1] != n:
                return None
            msg_id = data[5]
            crc_end = n - 2
            v1 = True
        else:
            return None
        extra = self._extras.get(msg_id)
        if extra is None:
            return None
        st = self.stats
        used = self.used_ids
        if used is not None and msg_id not in used and self._magic.search(data, 1) is None:
            st.unchecked += 1
            st.mavlink1 += v1
            if self.on_unchecked is not None:
                if v1:
                    self.on_unchecked(data[3], data[4], data[2])
                else:
                    self.on_unchecked(data[5], data[6], data[4])
            return []
        if self._crc(data[1:crc_end] + bytes((extra,))) != data[crc_end] | (data[crc_end + 1] << 8):
            return None
        st.frames += 1
        data = bytes(data)
        if v1:
            st.mavlink1 += 1
            return [Frame(msg_id, data[3], data[4], True, data)]
        return [Frame(msg_id, data[5], data[6], False, data)]
