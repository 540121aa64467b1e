"""The vehicle's MAVLink 2 side: which messages go out when, packed once and written to every sink
(a live link, a ``.tlog``), and the rate requests a companion computer may send
(``MAV_CMD_SET_MESSAGE_INTERVAL``, ``MAV_CMD_GET_MESSAGE_INTERVAL``, ``REQUEST_DATA_STREAM``),
answered with ``COMMAND_ACK`` like a real autopilot."""

from __future__ import annotations

import logging
import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

from fdid import mav
from fdid.units import accel_to_mg, gyro_to_mrads, mag_to_mgauss
from firmware_sim.imu import ImuSample

log = logging.getLogger(__name__)

Sink = Callable[[int, bytes], None]  # (vehicle time_usec, packed message)


@dataclass(slots=True)
class Telemetry:
    """What the low-rate messages report (SI; MAVLink enums for mode and landed state)."""

    armed: bool
    mode: int
    landed_state: int
    pos_ned_m: tuple[float, float, float]
    vel_ned_ms: tuple[float, float, float]
    euler_rad: tuple[float, float, float]
    rate_body_rads: tuple[float, float, float]
    battery_v: float
    battery_a: float
    battery_pct: float


# message ids (MAVLink common)
HEARTBEAT = 0
SYS_STATUS = 1
RAW_IMU = 27
SCALED_IMU = 26
ATTITUDE = 30
LOCAL_POSITION_NED = 32
SCALED_IMU2 = 116
HIGHRES_IMU = 105
EXTENDED_SYS_STATE = 245
IMU_MESSAGES = (RAW_IMU, SCALED_IMU, HIGHRES_IMU, SCALED_IMU2)
TELEMETRY_MESSAGES = (HEARTBEAT, SYS_STATUS, EXTENDED_SYS_STATE, ATTITUDE, LOCAL_POSITION_NED)
HIGHRES_FIELDS = 0x01FF | 0x1000  # accel, gyro, mag and temperature are fresh in every message

# REQUEST_DATA_STREAM groups, as ArduPilot maps them
DATA_STREAMS = {
    1: (RAW_IMU, SCALED_IMU, HIGHRES_IMU, SCALED_IMU2),  # MAV_DATA_STREAM_RAW_SENSORS
    2: (SYS_STATUS, EXTENDED_SYS_STATE),  # MAV_DATA_STREAM_EXTENDED_STATUS
    6: (LOCAL_POSITION_NED,),  # MAV_DATA_STREAM_POSITION
    10: (ATTITUDE,),  # MAV_DATA_STREAM_EXTRA1
}
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_GET_MESSAGE_INTERVAL = 510
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3

# tlog timestamps: a fixed epoch plus vehicle time, so recordings are reproducible
_INF = float("inf")
TLOG_EPOCH_USEC = 1_767_225_600_000_000  # 2026-01-01T00:00:00Z


def default_intervals_us(imu_hz: float) -> dict[int, float]:
    """Stream intervals at start-up: the IMU messages at the IMU rate, the rest at typical rates.
    Kept in exact (float) µs so a period like 3333.3 µs does not drift against the physics steps."""
    imu_us = 1e6 / imu_hz
    return {
        HEARTBEAT: 1_000_000,
        SYS_STATUS: 500_000,
        EXTENDED_SYS_STATE: 200_000,
        ATTITUDE: 20_000,
        LOCAL_POSITION_NED: 33_333,
        **{m: imu_us for m in IMU_MESSAGES},
    }


def _imu_ints(sample: ImuSample) -> tuple[int, ...]:
    """An IMU sample in the integer units of RAW_IMU/SCALED_IMU*: mG, mrad/s, mgauss."""
    a, g, b = sample.accel_mss, sample.gyro_rads, sample.mag_gauss
    return (
        accel_to_mg(a[0]), accel_to_mg(a[1]), accel_to_mg(a[2]),
        gyro_to_mrads(g[0]), gyro_to_mrads(g[1]), gyro_to_mrads(g[2]),
        mag_to_mgauss(b[0]), mag_to_mgauss(b[1]), mag_to_mgauss(b[2]),
    )  # fmt: skip


class TlogWriter:
    """pymavlink's telemetry-log format: each message preceded by a big-endian uint64 of µs."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._f: BinaryIO = open(path, "wb")  # noqa: SIM115 - closed by close()
        self._pack = struct.Struct(">Q").pack

    def __call__(self, time_usec: int, buf: bytes) -> None:
        self._f.write(self._pack(TLOG_EPOCH_USEC + time_usec) + buf)

    def close(self) -> None:
        self._f.close()


class Framer:
    """MAVLink 2 framing with pymavlink's own message definitions (wire order, struct format,
    CRC extra) and fastcrc; several times quicker than ``msg.pack`` for the hot IMU path, and
    checked against pymavlink's parser in the tests. Signing is not supported here."""

    _HEADER = struct.Struct("<BBBBBBBBBB")

    def __init__(self, mav_obj: Any) -> None:
        import fastcrc

        self.mav = mav_obj
        self._crc = fastcrc.crc16.mcrf4xx
        self._layouts: dict[type, tuple] = {}

    def _layout(self, cls: type) -> tuple:
        layout = self._layouts.get(cls)
        if layout is None:
            order = [cls.fieldnames.index(n) for n in cls.ordered_fieldnames]
            identity = order == list(range(len(order)))
            layout = (cls.unpacker.pack, None if identity else order, cls.crc_extra, cls.id)
            self._layouts[cls] = layout
        return layout

    def frame(self, cls: type, *values: Any) -> bytes:
        """Pack ``cls``'s fields (given in declaration order) into one MAVLink 2 frame."""
        pack, order, crc_extra, msg_id = self._layout(cls)
        payload = pack(*values) if order is None else pack(*[values[i] for i in order])
        payload = payload.rstrip(b"\x00") or payload[:1]
        mav_obj = self.mav
        seq = mav_obj.seq
        mav_obj.seq = (seq + 1) & 0xFF
        head = self._HEADER.pack(
            0xFD,
            len(payload),
            0,
            0,
            seq,
            mav_obj.srcSystem,
            mav_obj.srcComponent,
            msg_id & 0xFF,
            (msg_id >> 8) & 0xFF,
            msg_id >> 16,
        )
        body = head + payload
        crc = self._crc(body[1:] + bytes((crc_extra,)))
        return body + struct.pack("<H", crc)


class Streamer:
    """Packs the vehicle's messages on schedule and hands the bytes to every sink."""

    def __init__(self, imu_hz: float, max_hz: float, system_id: int = 1, component_id: int = 1):
        common = mav.common()
        self._m = common
        self.mav = common.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.framer = Framer(self.mav)
        self.system_id = system_id
        self.sinks: list[Sink] = []
        self.defaults = default_intervals_us(imu_hz)
        self.interval_us: dict[int, float] = dict(self.defaults)
        self._min_interval_us = 1e6 / max_hz
        self._next_due: dict[int, float] = dict.fromkeys(self.interval_us, 0.0)
        self._imu_next = 0.0
        self._tel_next = 0.0
        self.slack_us = 0.5e6 / max_hz  # a message is due within half a physics step
        self.counts: dict[int, int] = dict.fromkeys(self.interval_us, 0)
        self.commands_seen = 0

    # --- scheduling ----------------------------------------------------------------------------
    def due(self, msg_id: int, t_usec: float) -> bool:
        """True (and the next slot booked) when ``msg_id`` should go out at ``t_usec``."""
        interval = self.interval_us[msg_id]
        if interval < 0:
            return False
        nxt = self._next_due[msg_id]
        if t_usec + self.slack_us < nxt:
            return False
        nxt += interval
        self._next_due[msg_id] = nxt if nxt > t_usec else t_usec + interval
        return True

    def imu_due(self, t_usec: float) -> bool:
        """Whether any IMU message is due now (cheap; checked every physics step)."""
        return t_usec + self.slack_us >= self._imu_next

    def telemetry_due(self, t_usec: float) -> bool:
        """Whether any low-rate message is due now (cheap; checked every few physics steps)."""
        return t_usec + self.slack_us >= self._tel_next

    def _refresh_next(self) -> None:
        nd, iv = self._next_due, self.interval_us
        self._imu_next = min([nd[m] for m in IMU_MESSAGES if iv[m] >= 0] or [_INF])
        self._tel_next = min([nd[m] for m in TELEMETRY_MESSAGES if iv[m] >= 0] or [_INF])

    def set_interval(self, msg_id: int, interval_us: float, now_usec: float = 0.0) -> bool:
        """Apply a rate request: 0 = default, -1 = off, else µs (capped at the physics rate)."""
        if msg_id not in self.interval_us:
            return False
        if interval_us == 0:
            value = self.defaults[msg_id]
        elif interval_us < 0:
            value = -1
        else:
            value = max(float(interval_us), self._min_interval_us)
        self.interval_us[msg_id] = value
        self._next_due[msg_id] = now_usec
        self._refresh_next()
        log.info("message %d interval now %.0f us", msg_id, value)
        return True

    # --- output --------------------------------------------------------------------------------
    def _emit(self, t_usec: int, msg: Any, msg_id: int) -> None:
        """Pack a pymavlink message object (the general, slower path) and send it."""
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        self._write(t_usec, buf, msg_id)

    def _write(self, t_usec: int, buf: bytes, msg_id: int) -> None:
        self.counts[msg_id] = self.counts.get(msg_id, 0) + 1
        for sink in self.sinks:
            sink(t_usec, buf)

    def send_imu(self, t_usec: int, imu0: ImuSample, imu1: ImuSample) -> None:
        """Emit whichever IMU messages are due, from IMU 0 (and IMU 1 as SCALED_IMU2)."""
        m = self._m
        fr = self.framer.frame
        a, g, b = imu0.accel_mss, imu0.gyro_rads, imu0.mag_gauss
        boot_ms = t_usec // 1000
        temp_cdeg = round(imu0.temperature_degc * 100)
        raw, scaled = self.due(RAW_IMU, t_usec), self.due(SCALED_IMU, t_usec)
        if raw or scaled:
            ints = _imu_ints(imu0)
            if raw:
                buf = fr(m.MAVLink_raw_imu_message, t_usec, *ints, 0, temp_cdeg)
                self._write(t_usec, buf, RAW_IMU)
            if scaled:
                buf = fr(m.MAVLink_scaled_imu_message, boot_ms, *ints, temp_cdeg)
                self._write(t_usec, buf, SCALED_IMU)
        if self.due(HIGHRES_IMU, t_usec):
            buf = fr(
                m.MAVLink_highres_imu_message,
                t_usec,
                a[0],
                a[1],
                a[2],
                g[0],
                g[1],
                g[2],
                b[0],
                b[1],
                b[2],
                1013.25,
                0.0,
                0.0,
                imu0.temperature_degc,
                HIGHRES_FIELDS,
                0,
            )
            self._write(t_usec, buf, HIGHRES_IMU)
        if self.due(SCALED_IMU2, t_usec):
            buf = fr(
                m.MAVLink_scaled_imu2_message,
                boot_ms,
                *_imu_ints(imu1),
                round(imu1.temperature_degc * 100),
            )
            self._write(t_usec, buf, SCALED_IMU2)
        self._refresh_next()

    def send_telemetry(self, t_usec: int, tel: Telemetry) -> None:
        """Emit whichever of HEARTBEAT, ATTITUDE, LOCAL_POSITION_NED, SYS_STATUS and
        EXTENDED_SYS_STATE are due."""
        m = self._m
        boot_ms = t_usec // 1000
        if self.due(HEARTBEAT, t_usec):
            base = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | m.MAV_MODE_FLAG_GUIDED_ENABLED
            base |= m.MAV_MODE_FLAG_STABILIZE_ENABLED
            if tel.armed:
                base |= m.MAV_MODE_FLAG_SAFETY_ARMED
            status = m.MAV_STATE_ACTIVE if tel.armed else m.MAV_STATE_STANDBY
            msg = m.MAVLink_heartbeat_message(
                m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_GENERIC, base, tel.mode, status, 3
            )
            self._emit(t_usec, msg, HEARTBEAT)
        if self.due(ATTITUDE, t_usec):
            e, w = tel.euler_rad, tel.rate_body_rads
            buf = self.framer.frame(m.MAVLink_attitude_message, boot_ms, *e, *w)
            self._write(t_usec, buf, ATTITUDE)
        if self.due(LOCAL_POSITION_NED, t_usec):
            p, v = tel.pos_ned_m, tel.vel_ned_ms
            msg = m.MAVLink_local_position_ned_message(boot_ms, *p, *v)
            self._emit(t_usec, msg, LOCAL_POSITION_NED)
        if self.due(SYS_STATUS, t_usec):
            sensors = (
                m.MAV_SYS_STATUS_SENSOR_3D_GYRO
                | m.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                | m.MAV_SYS_STATUS_SENSOR_3D_MAG
                | m.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                | m.MAV_SYS_STATUS_SENSOR_BATTERY
            )
            msg = m.MAVLink_sys_status_message(
                sensors,
                sensors,
                sensors,
                250,
                round(tel.battery_v * 1000),
                round(tel.battery_a * 100),
                max(0, min(100, round(tel.battery_pct))),
                0,
                0,
                0,
                0,
                0,
                0,
            )
            self._emit(t_usec, msg, SYS_STATUS)
        if self.due(EXTENDED_SYS_STATE, t_usec):
            msg = m.MAVLink_extended_sys_state_message(0, tel.landed_state)
            self._emit(t_usec, msg, EXTENDED_SYS_STATE)
        self._refresh_next()

    # --- input ---------------------------------------------------------------------------------
    def handle(self, msg: Any, t_usec: int) -> None:
        """Act on a message from the link: rate requests, answered as an autopilot does."""
        kind = msg.get_type()
        if kind == "COMMAND_LONG":
            if msg.target_system not in (0, self.system_id):
                return
            self.commands_seen += 1
            if msg.command == MAV_CMD_SET_MESSAGE_INTERVAL:
                ok = self.set_interval(int(msg.param1), msg.param2, t_usec)
                self._ack(t_usec, msg, MAV_RESULT_ACCEPTED if ok else MAV_RESULT_DENIED)
            elif msg.command == MAV_CMD_GET_MESSAGE_INTERVAL:
                msg_id = int(msg.param1)
                if msg_id in self.interval_us:
                    reply = self._m.MAVLink_message_interval_message(
                        msg_id, round(self.interval_us[msg_id])
                    )
                    self._emit(t_usec, reply, reply.get_msgId())
                    self._ack(t_usec, msg, MAV_RESULT_ACCEPTED)
                else:
                    self._ack(t_usec, msg, MAV_RESULT_DENIED)
            else:
                self._ack(t_usec, msg, MAV_RESULT_UNSUPPORTED)
        elif kind == "REQUEST_DATA_STREAM":
            if msg.target_system not in (0, self.system_id):
                return
            groups = (
                DATA_STREAMS.values()
                if msg.req_stream_id == 0
                else (
                    [DATA_STREAMS[msg.req_stream_id]] if msg.req_stream_id in DATA_STREAMS else []
                )
            )
            for group in groups:
                for msg_id in group:
                    if not msg.start_stop or msg.req_message_rate <= 0:
                        self.set_interval(msg_id, -1, t_usec)
                    else:
                        self.set_interval(msg_id, 1e6 / msg.req_message_rate, t_usec)

    def _ack(self, t_usec: int, cmd: Any, result: int) -> None:
        ack = self._m.MAVLink_command_ack_message(
            cmd.command, result, 0, 0, cmd.get_srcSystem(), cmd.get_srcComponent()
        )
        self._emit(t_usec, ack, ack.get_msgId())
