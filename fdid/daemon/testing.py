"""Test support for the daemon: a pipeline stand-in that records what it is fed, and a packer for
the vehicle-side MAVLink frames tests send. Not used by the daemon itself."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

from fdid import dialect
from fdid.events import Event
from fdid.imu import ImuSample

MAV_TYPE_QUADROTOR = 2
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_LANDED_STATE_ON_GROUND, MAV_LANDED_STATE_IN_AIR = 1, 2


@dataclass
class FakePipeline:
    """Records every sample; ``script`` maps a sample count to the events to return then."""

    rate_hz: float = 100.0
    samples: list[ImuSample] = field(default_factory=list)
    script: dict[int, list[Event]] = field(default_factory=dict)
    resets: int = 0
    state: str = "filling"
    channels: tuple[int, ...] | None = None  # what the models read; None: all nine
    window_usec: int | None = None  # no windows: the daemon's pacer never sleeps
    window_period_s: float = 0.02

    def push(self, sample: ImuSample) -> list[Event]:
        self.samples.append(sample)
        return self.script.get(len(self.samples), [])

    def reset(self) -> None:
        self.resets += 1

    @property
    def stats(self) -> dict[str, int]:
        return {"samples": len(self.samples), "resets": self.resets}


class VehiclePacker:
    """Packs what an autopilot sends (MAVLink 2 unless ``mavlink1``), for tests."""

    def __init__(
        self,
        system_id: int = 1,
        component_id: int = 1,
        signing_key: bytes | None = None,
        signing_stamp: int = 0,
    ) -> None:
        self.mav = dialect.new_mavlink(system_id, component_id)
        self.m = dialect.module()
        self.sent: deque[bytes] = deque()
        if signing_key is not None:  # MAVLink 2 frames signed from here on
            self.mav.signing.secret_key = signing_key
            self.mav.signing.link_id = 0
            self.mav.signing.timestamp = signing_stamp
            self.mav.signing.sign_outgoing = True

    def pack(self, msg: Any, mavlink1: bool = False) -> bytes:
        buf = bytes(msg.pack(self.mav, force_mavlink1=mavlink1))
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        return buf

    def heartbeat(self, armed: bool = True, mavlink1: bool = False) -> bytes:
        base = MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
        msg = self.m.MAVLink_heartbeat_message(
            MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA, base, 0, 4, 3
        )
        return self.pack(msg, mavlink1)

    def landed(self, in_air: bool = True) -> bytes:
        state = MAV_LANDED_STATE_IN_AIR if in_air else MAV_LANDED_STATE_ON_GROUND
        return self.pack(self.m.MAVLink_extended_sys_state_message(0, state))

    def highres_imu(
        self,
        time_usec: int,
        accel: tuple[float, float, float] = (0.0, 0.0, -9.81),
        mag: tuple[float, float, float] = (0.2, 0.0, 0.4),
    ) -> bytes:
        msg = self.m.MAVLink_highres_imu_message(
            time_usec, *accel, 0.01, -0.02, 0.003, *mag, 1000.0, 0.0, 0.0, 25.0, 0x1FFF, 0
        )
        return self.pack(msg)

    def statustext(self, text: str, severity: int = 4) -> bytes:
        return self.pack(self.m.MAVLink_statustext_message(severity, text.encode(), 0, 0))

    def raw_imu(self, time_usec: int, mavlink1: bool = False) -> bytes:
        msg = self.m.MAVLink_raw_imu_message(time_usec, 0, 0, -1000, 10, -20, 3, 200, 0, 400, 0, 0)
        return self.pack(msg, mavlink1)

    def attitude(self, time_boot_ms: int, mavlink1: bool = False) -> bytes:
        msg = self.m.MAVLink_attitude_message(time_boot_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        return self.pack(msg, mavlink1)

    def command_ack(self, command: int, result: int = 0) -> bytes:
        return self.pack(self.m.MAVLink_command_ack_message(command, result, 0, 0, 0, 0))


def decode_all(chunks: list[bytes]) -> list[Any]:
    """Every MAVLink message in ``chunks`` (what a fake transport was sent), bad data left out."""
    mav = dialect.new_mavlink()
    out: list[Any] = []
    for c in chunks:
        out.extend(mav.parse_buffer(c) or [])
    return [m for m in out if m.get_type() != "BAD_DATA"]


def sign_frame(frame: bytes, key: bytes, stamp: int, link_id: int = 0) -> bytes:
    """A MAVLink 2 frame (unsigned) signed with ``key`` at ``stamp``: the signed flag set, its
    CRC computed again, the 13-byte signature appended (to sign recorded flights for tests)."""
    import hashlib
    import struct

    import fastcrc

    from fdid.daemon.framer import crc_extras

    if frame[0] != 0xFD or frame[2] & 0x01:
        raise ValueError("not an unsigned MAVLink 2 frame")
    msg_id = frame[7] | (frame[8] << 8) | (frame[9] << 16)
    body = bytearray(frame[:-2])
    body[2] |= 0x01
    crc = fastcrc.crc16.mcrf4xx(bytes(body[1:]) + bytes((crc_extras()[msg_id],)))
    out = bytes(body) + struct.pack("<H", crc) + struct.pack("<BQ", link_id, stamp)[:7]
    return out + hashlib.sha256(key + out).digest()[:6]
