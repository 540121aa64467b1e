"""MAVLink 2 frames taken apart and put back together by the chaos relay: a new sequence number,
a new time stamp, a new gyroscope reading, a signature. Bytes in, bytes out, the CRC computed
again, so what the relay sends is what a real (if misbehaving) vehicle or impostor would send.

Only what the relay needs: the header, the payload (MAVLink 2 truncates trailing zero bytes; they
are put back while editing and taken off again), the time field every message the simulator sends
carries first, and HIGHRES_IMU's gyroscope.
"""

from __future__ import annotations

import functools
import hashlib
import struct
from dataclasses import dataclass

import fastcrc

MAGIC_V2 = 0xFD
HEADER_LEN = 10
SIGNATURE_LEN = 13
HIGHRES_IMU = 105
HEARTBEAT = 0
# message id -> (offset, struct code, µs per unit) of the time field each message starts with
TIME_FIELDS: dict[int, tuple[int, str, int]] = {
    105: (0, "<Q", 1),  # HIGHRES_IMU.time_usec
    27: (0, "<Q", 1),  # RAW_IMU.time_usec
    26: (0, "<I", 1000),  # SCALED_IMU.time_boot_ms
    116: (0, "<I", 1000),  # SCALED_IMU2.time_boot_ms
    129: (0, "<I", 1000),  # SCALED_IMU3.time_boot_ms
    30: (0, "<I", 1000),  # ATTITUDE.time_boot_ms
    32: (0, "<I", 1000),  # LOCAL_POSITION_NED.time_boot_ms
    33: (0, "<I", 1000),  # GLOBAL_POSITION_INT.time_boot_ms
    36: (0, "<I", 1),  # SERVO_OUTPUT_RAW.time_usec (uint32)
    375: (0, "<Q", 1),  # ACTUATOR_OUTPUT_STATUS.time_usec
}
HIGHRES_GYRO_OFFSET = 20  # time_usec (8) + xacc, yacc, zacc (3 × 4): xgyro, ygyro, zgyro follow


@functools.cache
def _crc_extras() -> dict[int, int]:
    from fdid.daemon.framer import crc_extras

    return crc_extras()


@dataclass
class Frame:
    """One unsigned-or-signed MAVLink 2 frame, taken apart (the signature is dropped: edit, then
    :meth:`pack` and, if wanted, :func:`sign`)."""

    seq: int
    sysid: int
    compid: int
    msgid: int
    payload: bytes
    incompat: int = 0
    compat: int = 0

    @staticmethod
    def parse(data: bytes) -> Frame | None:
        """The frame that ``data`` is exactly (one datagram, one frame), else None."""
        if len(data) < HEADER_LEN + 2 or data[0] != MAGIC_V2:
            return None
        n = data[1]
        signed = data[2] & 0x01
        if len(data) != HEADER_LEN + n + 2 + (SIGNATURE_LEN if signed else 0):
            return None
        msgid = data[7] | (data[8] << 8) | (data[9] << 16)
        payload = bytes(data[HEADER_LEN : HEADER_LEN + n])
        return Frame(data[4], data[5], data[6], msgid, payload, data[2] & ~0x01, data[3])

    def pack(self) -> bytes:
        """The unsigned frame, payload truncated as MAVLink 2 requires, CRC computed again."""
        payload = self.payload.rstrip(b"\x00") or b"\x00"
        head = bytes((MAGIC_V2, len(payload), self.incompat & ~0x01, self.compat, self.seq & 0xFF))
        head += bytes((self.sysid, self.compid))
        head += struct.pack("<I", self.msgid)[:3]
        body = head + payload
        crc = fastcrc.crc16.mcrf4xx(body[1:] + bytes((_crc_extras()[self.msgid],)))
        return body + struct.pack("<H", crc)

    @property
    def time_usec(self) -> int | None:
        """The message's time field in µs (``time_boot_ms`` × 1000), or None if it has none."""
        spec = TIME_FIELDS.get(self.msgid)
        if spec is None:
            return None
        off, code, unit = spec
        raw = self.payload.ljust(off + struct.calcsize(code), b"\x00")
        return int(struct.unpack_from(code, raw, off)[0]) * unit

    def with_time_usec(self, time_usec: int) -> Frame:
        """The same frame stamped ``time_usec`` (clamped to what the field holds)."""
        spec = TIME_FIELDS.get(self.msgid)
        if spec is None:
            return self
        off, code, unit = spec
        size = struct.calcsize(code)
        value = max(0, min(time_usec // unit, (1 << (8 * size)) - 1))
        raw = bytearray(self.payload.ljust(off + size, b"\x00"))
        struct.pack_into(code, raw, off, value)
        return Frame(self.seq, self.sysid, self.compid, self.msgid, bytes(raw), self.incompat)

    def with_gyro_rads(self, gyro: tuple[float, float, float]) -> Frame:
        """A HIGHRES_IMU frame with another gyroscope reading (rad/s)."""
        if self.msgid != HIGHRES_IMU:
            return self
        raw = bytearray(self.payload.ljust(HIGHRES_GYRO_OFFSET + 12, b"\x00"))
        struct.pack_into("<3f", raw, HIGHRES_GYRO_OFFSET, *gyro)
        return Frame(self.seq, self.sysid, self.compid, self.msgid, bytes(raw), self.incompat)

    def with_seq(self, seq: int) -> Frame:
        return Frame(seq & 0xFF, self.sysid, self.compid, self.msgid, self.payload, self.incompat)


def sign(frame: bytes, key: bytes, stamp: int, link_id: int = 0) -> bytes:
    """An unsigned MAVLink 2 frame signed at ``stamp`` (10 µs units since 2015): the signed flag
    set, the CRC computed again, link id, 48-bit stamp and the 6-byte SHA-256 signature appended
    (as :func:`fdid.daemon.testing.sign_frame`, with the CRC table cached)."""
    if frame[0] != MAGIC_V2 or frame[2] & 0x01:
        raise ValueError("not an unsigned MAVLink 2 frame")
    msgid = frame[7] | (frame[8] << 8) | (frame[9] << 16)
    body = bytearray(frame[:-2])
    body[2] |= 0x01
    crc = fastcrc.crc16.mcrf4xx(bytes(body[1:]) + bytes((_crc_extras()[msgid],)))
    out = bytes(body) + struct.pack("<H", crc) + struct.pack("<BQ", link_id, stamp)[:7]
    return out + hashlib.sha256(key + out).digest()[:6]
