"""MAVLink 2 framing for the simulated autopilot: one frame at a time (``Framer``, several times
quicker than pymavlink's ``msg.pack`` on the hot paths) and many frames of one message kind at
once (``frame_rows``: payloads packed as numpy records, headers and CRCs written column by column),
so that a block of IMU samples costs a few numpy calls instead of Python work per frame. Both give
the bytes pymavlink's own packing gives; the tests hold them to it and to pymavlink's parser."""

from __future__ import annotations

from typing import Any

import numpy as np

# what the simulated autopilot's messages carry
HIGHRES_FIELDS = 0x01FF | 0x1000  # accel, gyro, mag and temperature are fresh in every message
OUTPUT_CHANNELS = 4  # outputs 1-4 are motors 1-4 (ArduPilot SERVOn_FUNCTION 33-36, PX4 Quad-X)
UINT32_WRAP = 1 << 32  # SERVO_OUTPUT_RAW.time_usec is a uint32: it wraps after 71.6 minutes

_STRUCT_TO_NUMPY = {
    "Q": "u8", "q": "i8", "I": "u4", "i": "i4", "H": "u2", "h": "i2",
    "B": "u1", "b": "i1", "f": "f4", "d": "f8", "c": "S1",
}  # fmt: skip


def payload_dtype(cls: type) -> np.dtype:
    """A numpy record type laid out as ``cls``'s MAVLink payload (wire order, packed), so many
    payloads pack in one ``tobytes`` as ``struct.pack`` packs one."""
    fmt = cls.unpacker.format
    if not fmt.startswith("<"):
        raise ValueError(f"{cls.__name__}: not a little-endian MAVLink payload ({fmt!r})")
    fields, count = [], ""
    names = iter(cls.ordered_fieldnames)
    for ch in fmt[1:]:
        if ch.isdigit():
            count += ch
            continue
        n = int(count or 1)
        count = ""
        kind = f"S{n}" if ch == "s" else "<" + _STRUCT_TO_NUMPY[ch]
        fields.append((next(names), kind) if n == 1 or ch == "s" else (next(names), kind, (n,)))
    return np.dtype(fields)


class Framer:
    """MAVLink 2 framing with pymavlink's own message definitions (wire order, struct format,
    CRC extra) and fastcrc; several times quicker than ``msg.pack`` for the hot IMU path, and
    checked against pymavlink's parser in the tests. Signing is not supported here."""

    def __init__(self, mav_obj: Any) -> None:
        import fastcrc

        self.mav = mav_obj
        self.crc = self._crc = fastcrc.crc16.mcrf4xx
        self._layouts: dict[type, tuple] = {}

    def layout(self, cls: type) -> tuple:
        """(pack, field order or None, CRC extra byte, the header's last five bytes) of ``cls``."""
        return self._layouts.get(cls) or self._layout(cls)

    def _layout(self, cls: type) -> tuple:
        """(pack, field order or None, CRC extra byte, the header's last five bytes). The source
        system and component are read here once: a Streamer never changes them."""
        layout = self._layouts.get(cls)
        if layout is None:
            order = [cls.fieldnames.index(n) for n in cls.ordered_fieldnames]
            identity = order == list(range(len(order)))
            msg_id = cls.id
            mav_obj = self.mav
            tail = bytes(
                (
                    mav_obj.srcSystem,
                    mav_obj.srcComponent,
                    msg_id & 0xFF,
                    (msg_id >> 8) & 0xFF,
                    msg_id >> 16,
                )
            )
            layout = (cls.unpacker.pack, None if identity else order, bytes((cls.crc_extra,)), tail)
            self._layouts[cls] = layout
        return layout

    def frame(self, cls: type, *values: Any) -> bytes:
        """Pack ``cls``'s fields (given in declaration order) into one MAVLink 2 frame."""
        pack, order, _crc_extra, _tail = self._layouts.get(cls) or self._layout(cls)
        payload = pack(*values) if order is None else pack(*[values[i] for i in order])
        return self.frame_payload(cls, payload, self._next_seq())

    def frame_wire(self, cls: type, *values: Any) -> bytes:
        """As ``frame``, with the fields given in wire order (``cls.ordered_fieldnames``): no
        reordering on the hot path of a message whose wire order differs."""
        pack = (self._layouts.get(cls) or self._layout(cls))[0]
        return self.frame_payload(cls, pack(*values), self._next_seq())

    def frame_payload(self, cls: type, payload: bytes, seq: int) -> bytes:
        """One MAVLink 2 frame around an already packed payload, numbered ``seq``."""
        _pack, _order, crc_extra, tail = self._layouts.get(cls) or self._layout(cls)
        payload = payload.rstrip(b"\x00") or payload[:1]
        body = bytes((0xFD, len(payload), 0, 0, seq)) + tail + payload
        return body + self._crc(body[1:] + crc_extra).to_bytes(2, "little")

    def _next_seq(self) -> int:
        mav_obj = self.mav
        seq = mav_obj.seq
        mav_obj.seq = (seq + 1) & 0xFF
        return seq


def frame_rows(framer: Framer, cls: type, rec: np.ndarray, seq: np.ndarray) -> np.ndarray | None:
    """Whole MAVLink 2 frames of ``cls``, one per row of ``rec`` (records of ``payload_dtype(cls)``)
    with sequence numbers ``seq``: (m, 12 + payload length) uint8. None when the rows' payloads
    truncate (MAVLink 2 drops trailing zero bytes) to different lengths: frame those one by one."""
    _pack, _order, crc_extra, tail = framer.layout(cls)
    m, size = len(rec), rec.dtype.itemsize
    pay = rec.view(np.uint8).reshape(m, size)
    nonzero = pay != 0
    last = np.where(nonzero.any(axis=1), size - np.argmax(nonzero[:, ::-1], axis=1), 1)
    n = int(last[0])
    if (last != n).any():
        return None
    out = np.empty((m, 12 + n), np.uint8)
    out[:, 0] = 0xFD
    out[:, 1] = n
    out[:, 2:4] = 0
    out[:, 4] = seq
    out[:, 5:10] = np.frombuffer(tail, np.uint8)
    out[:, 10 : 10 + n] = pay[:, :n]
    out[:, 10 + n] = crc_extra[0]  # the CRC covers the header after the magic, payload, extra
    data = memoryview(out.tobytes())
    crc, width = framer.crc, 12 + n
    crcs = np.fromiter(
        (crc(data[i + 1 : i + 11 + n]) for i in range(0, m * width, width)), np.uint16, m
    )
    out[:, 10 + n] = crcs & 0xFF
    out[:, 11 + n] = crcs >> 8
    return out
