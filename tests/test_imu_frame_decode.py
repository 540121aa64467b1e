"""The daemon's IMU decoding straight from frame bytes (fdid.imu.FrameImuDecoder) gives exactly
what pymavlink's decoder followed by fdid.imu.decode_imu gives: every IMU message type, MAVLink 2
with its trailing zeros dropped, MAVLink 1, signed frames, rejected values, the golden flight."""

from __future__ import annotations

import math
import random
from pathlib import Path

import pytest

from fdid import dialect
from fdid.imu import IMU_MSG_IDS, FrameImuDecoder, ImuDecodeError, decode_imu
from fdid.tlog import scan_frames

GOLDEN = Path(__file__).parent / "data" / "golden" / "prop_loss_m13.tlog"
NINE = ("xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro", "xmag", "ymag", "zmag")


def _both(frame: bytes):
    """(reference, fast): a sample or the exception type of each path."""
    mid = frame[7] | (frame[8] << 8) | (frame[9] << 16) if frame[0] == 0xFD else frame[5]
    results = []
    for path in ("reference", "fast"):
        try:
            if path == "reference":
                msg = dialect.new_mavlink().decode(bytearray(frame))
                results.append(decode_imu(msg))
            else:
                fast = FrameImuDecoder(dialect.module().mavlink_map)
                results.append(fast.decode(frame, mid, frame[0] == 0xFE))
        except ImuDecodeError:
            results.append(ImuDecodeError)
    return results


def _message(kind: str, rng: random.Random, zero_tail: bool = False, bad: float | None = None):
    m = dialect.module()
    cls = getattr(m, f"MAVLink_{kind.lower()}_message")
    values = {}
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        if ftype == "float":
            values[name] = rng.uniform(-5.0, 5.0) if name in NINE else rng.uniform(0, 1000)
        elif ftype.startswith("int16"):
            values[name] = rng.randrange(-1500, 1500)
        elif ftype.startswith("uint64"):
            values[name] = rng.randrange(0, 1 << 40)
        elif ftype.startswith("uint32"):
            values[name] = rng.randrange(0, 1 << 31)
        else:
            values[name] = rng.randrange(0, 200)
    if zero_tail:  # the last wire fields zero: MAVLink 2 drops them from the payload
        for name in cls.ordered_fieldnames[-4:]:
            values[name] = 0
    if bad is not None:
        values[rng.choice(NINE[:3])] = bad
    return cls(**values)


@pytest.mark.parametrize("kind", list(IMU_MSG_IDS))
@pytest.mark.parametrize("variant", ["v2", "v2-zero-tail", "v1", "signed", "bad"])
def test_frame_decoder_equals_pymavlink_and_decode_imu(kind, variant):
    rng = random.Random(f"{kind}{variant}")
    for k in range(40):
        mav = dialect.new_mavlink(rng.randrange(1, 255), 1)
        if variant == "signed":
            mav.signing.secret_key = bytes(range(32))
            mav.signing.link_id = 1
            mav.signing.sign_outgoing = True
        bad = None
        if variant == "bad":
            integer = kind != "HIGHRES_IMU"
            bad = rng.choice([30_000, -20_000] if integer else [math.nan, math.inf, 1e6])
        msg = _message(kind, rng, zero_tail=variant == "v2-zero-tail", bad=bad)
        frame = bytes(msg.pack(mav, force_mavlink1=variant == "v1"))
        if variant == "v2-zero-tail":
            assert frame[1] < msg.unpacker.size
        ref, fast = _both(frame)
        assert fast == ref, (kind, variant, k)
        if variant == "bad":
            assert ref is ImuDecodeError
        else:
            assert ref is not None and ref is not ImuDecodeError


def test_frame_decoder_equals_reference_on_the_golden_flight():
    data = GOLDEN.read_bytes()
    ids = set(IMU_MSG_IDS.values())
    n = 0
    for msgid, start, end in scan_frames(data):
        if msgid in ids:
            ref, fast = _both(data[start:end])
            assert fast == ref
            n += 1
    assert n > 1000


def test_other_messages_are_not_imu_frames():
    fast = FrameImuDecoder(dialect.module().mavlink_map)
    m = dialect.module()
    frame = bytes(m.MAVLink_attitude_message(1, 0, 0, 0, 0, 0, 0).pack(dialect.new_mavlink(1, 1)))
    assert fast.decode(frame, 30, False) is None
