"""MAVLink 2 message signing: the key file, checking incoming frames, signing outgoing ones.

A signed frame carries 13 more bytes: a link id, a 48-bit timestamp (10 µs units since
2015-01-01 UTC) and the first 6 bytes of SHA-256(key + the frame up to them). A frame is
accepted when its signature matches and its timestamp is newer than the last one of its stream
(link id, system, component), or, for a stream not seen before, no more than a minute older
than ours (the MAVLink signing specification; pymavlink's own check does the same, but records
a stream's timestamp before the signature is checked, so a forged frame could move it on).
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import os
import stat
import struct
from pathlib import Path
from typing import Any

from fdid.errors import ConfigError

log = logging.getLogger(__name__)

EPOCH_2015_S = 1_420_070_400  # 2015-01-01T00:00:00Z
NEW_STREAM_SLACK = 60 * 100_000  # a minute, in signing timestamp units (10 µs)
KEY_BYTES = 32
SIGNATURE_BYTES = 13
_STAMP = struct.Struct("<IH")
# why a frame was not accepted (counted under these names)
UNSIGNED, BAD_SIGNATURE, REPLAYED, STALE = (
    "unsigned",
    "bad_signature",
    "signature_replayed",
    "signature_stale",
)


def timestamp_now(wall_s: float) -> int:
    """The signing timestamp of a Unix time: 10 µs units since 2015-01-01."""
    return max(0, int((wall_s - EPOCH_2015_S) * 100_000))


def load_key(path: str | Path) -> bytes:
    """The 32-byte key in ``path`` (32 raw bytes, or 64 hex digits); a ConfigError when it is
    missing, malformed, or readable by anyone but its owner."""
    p = Path(path)
    try:
        st = p.stat()
        raw = p.read_bytes()
    except OSError as e:
        raise ConfigError(f"signing.key_file {p}: cannot read ({e.strerror})") from None
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ConfigError(
            f"signing.key_file {p}: readable by others (mode {stat.S_IMODE(st.st_mode):o}); "
            f"chmod 600 {p} and make it the service user's"
        )
    if len(raw) == KEY_BYTES:
        return raw
    text = raw.strip()
    try:
        key = bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        key = b""
    if len(key) != KEY_BYTES:
        raise ConfigError(
            f"signing.key_file {p}: expected {KEY_BYTES} bytes or {2 * KEY_BYTES} hex digits "
            f"(make one with: fdid signing keygen {p})"
        )
    return key


def write_key(path: str | Path) -> bytes:
    """A new random key, written to ``path`` as 64 hex digits, readable by its owner only."""
    key = os.urandom(KEY_BYTES)
    p = Path(path)
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(key.hex() + "\n")
    return key


class SignatureCheck:
    """``check(frame)`` → None (accept) or why not (:data:`UNSIGNED` and the others).

    ``require``: unsigned frames (and MAVLink 1, which cannot be signed) are not accepted;
    otherwise they are, and only signed ones are checked."""

    def __init__(self, key: bytes, require: bool, now_stamp: int) -> None:
        self.key = key
        self.require = require
        self.timestamp = now_stamp  # ours: the latest of the clock and what was accepted
        self._streams: dict[tuple[int, int, int], int] = {}

    def tick(self, now_stamp: int) -> None:
        """The clock moved on (timestamps of new streams are judged against it)."""
        if now_stamp > self.timestamp:
            self.timestamp = now_stamp

    def check(self, frame: bytes, mavlink1: bool) -> str | None:
        if mavlink1 or not frame[2] & 0x01:
            return UNSIGNED if self.require else None
        sig = frame[-SIGNATURE_BYTES:]
        link_id = sig[0]
        low, high = _STAMP.unpack_from(sig, 1)
        stamp = low | (high << 32)
        stream = (link_id, frame[5], frame[6])
        last = self._streams.get(stream)
        if last is not None and stamp <= last:
            return REPLAYED
        if last is None and stamp + NEW_STREAM_SLACK < self.timestamp:
            return STALE
        digest = hashlib.sha256(self.key + frame[:-6]).digest()[:6]
        if not hmac.compare_digest(digest, frame[-6:]):
            return BAD_SIGNATURE
        self._streams[stream] = stamp
        if stamp > self.timestamp:
            self.timestamp = stamp
        return None


def sign_outgoing(mav: Any, key: bytes, link_id: int, now_stamp: int) -> None:
    """Make pymavlink's ``mav`` sign what it packs from now on."""
    mav.signing.secret_key = key
    mav.signing.link_id = link_id
    mav.signing.timestamp = now_stamp
    mav.signing.sign_outgoing = True
