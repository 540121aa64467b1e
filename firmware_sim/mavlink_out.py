"""The vehicle's MAVLink 2 side: which messages go out when, packed once and written to every sink
(a live link, a ``.tlog``), and the rate requests a companion computer may send
(``MAV_CMD_SET_MESSAGE_INTERVAL``, ``MAV_CMD_GET_MESSAGE_INTERVAL``, ``REQUEST_DATA_STREAM``),
answered with ``COMMAND_ACK`` like a real autopilot."""

from __future__ import annotations

import logging
import os
import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from fdid import mav
from fdid.units import accel_to_mg, gyro_to_mrads, mag_to_mgauss
from firmware_sim.errors import ConfigError
from firmware_sim.framing import HIGHRES_FIELDS, OUTPUT_CHANNELS, UINT32_WRAP, Framer
from firmware_sim.held_block import HeldBlock
from firmware_sim.imu import ImuBlock, ImuSample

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
SERVO_OUTPUT_RAW = 36
ACTUATOR_OUTPUT_STATUS = 375
IMU_MESSAGES = (RAW_IMU, SCALED_IMU, HIGHRES_IMU, SCALED_IMU2)  # the order sent in an instant
TELEMETRY_MESSAGES = (HEARTBEAT, SYS_STATUS, EXTENDED_SYS_STATE, ATTITUDE, LOCAL_POSITION_NED)

# Motor outputs: "servo" is ArduPilot's (and PX4's) SERVO_OUTPUT_RAW, "actuator" a PX4-like
# vehicle's ACTUATOR_OUTPUT_STATUS instead, "none" a vehicle that streams neither.
OUTPUT_MODES = {"none": None, "servo": SERVO_OUTPUT_RAW, "actuator": ACTUATOR_OUTPUT_STATUS}
OUTPUT_NAMES = {
    SERVO_OUTPUT_RAW: "SERVO_OUTPUT_RAW",
    ACTUATOR_OUTPUT_STATUS: "ACTUATOR_OUTPUT_STATUS",
}
# For a vehicle process started by another program (the demo's), which cannot pass --outputs.
OUTPUTS_ENV = "FIRMWARE_SIM_OUTPUTS"
# ArduPilot's RC_CHAN stream group (SERVO_OUTPUT_RAW, RC_CHANNELS): Copter ships SRn_RC_CHAN = 0
# (nothing until a ground station asks), Plane and Rover 1 Hz, Sub 2 Hz
# (GCS_MAVLink_Parameters.cpp); the simulated autopilot streams 2 Hz until asked for more.
RC_CHAN_DEFAULT_HZ = 2.0

# REQUEST_DATA_STREAM groups, as ArduPilot maps them
DATA_STREAMS = {
    1: (RAW_IMU, SCALED_IMU, HIGHRES_IMU, SCALED_IMU2),  # MAV_DATA_STREAM_RAW_SENSORS
    2: (SYS_STATUS, EXTENDED_SYS_STATE),  # MAV_DATA_STREAM_EXTENDED_STATUS
    3: (SERVO_OUTPUT_RAW, ACTUATOR_OUTPUT_STATUS),  # MAV_DATA_STREAM_RC_CHANNELS (the one streamed)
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


_ZEROS_13 = (0,) * 13  # SERVO_OUTPUT_RAW servo5..8, port 0, servo9..16 (no function on them)
_ZEROS_28 = (0.0,) * 28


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


_STAMP = struct.Struct(">Q").pack


def tlog_stamp(time_usec: int) -> bytes:
    """The 8 bytes before a message in a tlog: a big-endian uint64 of µs."""
    return _STAMP(TLOG_EPOCH_USEC + time_usec)


def tlog_stamps(time_usec: np.ndarray) -> np.ndarray:
    """``tlog_stamp`` of many instants: (m, 8) uint8."""
    stamps = (time_usec.astype(np.uint64) + np.uint64(TLOG_EPOCH_USEC)).astype(">u8")
    return stamps.view(np.uint8).reshape(len(time_usec), 8)


class TlogWriter:
    """pymavlink's telemetry-log format: each message preceded by a big-endian uint64 of µs.

    Records are gathered in memory and written a megabyte at a time (a file write per message
    cost a few per cent of a campaign); ``flush`` and ``close`` write what is gathered."""

    FLUSH_BYTES = 1 << 20

    def __init__(self, path: Path) -> None:
        self.path = path
        self._f: BinaryIO = open(path, "wb")  # noqa: SIM115 - closed by close()
        self._buf = bytearray()

    def __call__(self, time_usec: int, buf: bytes) -> None:
        b = self._buf
        b += tlog_stamp(time_usec)
        b += buf
        if len(b) >= self.FLUSH_BYTES:
            self.flush()

    def write_batch(self, time_usec: int, bufs: list[bytes]) -> None:
        """Several messages of one instant (one timestamp packed for all)."""
        b = self._buf
        stamp = tlog_stamp(time_usec)
        for buf in bufs:
            b += stamp
            b += buf
        if len(b) >= self.FLUSH_BYTES:
            self.flush()

    def write_records(self, data: bytes) -> None:
        """Whole tlog records, already stamped (``tlog_stamp``, ``tlog_stamps``)."""
        b = self._buf
        b += data
        if len(b) >= self.FLUSH_BYTES:
            self.flush()

    def flush(self) -> None:
        """Write out what is gathered."""
        self._f.write(self._buf)
        self._buf.clear()
        self._f.flush()

    def close(self) -> None:
        if not self._f.closed:
            self.flush()
            self._f.close()


def output_mode(outputs: str | None) -> str:
    """``outputs`` checked; None takes ``$FIRMWARE_SIM_OUTPUTS``, else "servo"."""
    mode = os.environ.get(OUTPUTS_ENV, "servo") if outputs is None else outputs
    if mode not in OUTPUT_MODES:
        raise ConfigError(f"outputs {mode!r}: expected one of {', '.join(OUTPUT_MODES)}")
    return mode


class Streamer:
    """Packs the vehicle's messages on schedule and hands the bytes to every sink.

    ``outputs`` picks the motor-output message (``OUTPUT_MODES``; None: ``$FIRMWARE_SIM_OUTPUTS``
    or "servo"), streamed at ``RC_CHAN_DEFAULT_HZ`` unless ``output_hz`` says otherwise (as if a
    companion computer had asked; None or 0: the default); rate requests may set any rate up to
    the IMU rate."""

    def __init__(
        self,
        imu_hz: float,
        max_hz: float,
        system_id: int = 1,
        component_id: int = 1,
        outputs: str | None = None,
        output_hz: float | None = None,
    ):
        common = mav.common()
        self._m = common
        self.mav = common.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.framer = Framer(self.mav)
        self.system_id = system_id
        self.sinks: list[Sink] = []
        self.defaults = default_intervals_us(imu_hz)
        self.outputs = output_mode(outputs)
        self.output_id = OUTPUT_MODES[self.outputs]
        self._min_interval_us: dict[int, float] = {}
        if self.output_id is not None:
            self.defaults[self.output_id] = 1e6 / RC_CHAN_DEFAULT_HZ
            self._min_interval_us[self.output_id] = 1e6 / imu_hz  # no faster than the IMU
        self.interval_us: dict[int, float] = dict(self.defaults)
        self._max_rate_interval_us = 1e6 / max_hz
        self._next_due: dict[int, float] = dict.fromkeys(self.interval_us, 0.0)
        self._imu_next = 0.0
        self._tel_next = 0.0
        self._out_next = _INF if self.output_id is None else 0.0
        self._imu_on = list(IMU_MESSAGES)
        self._imu_bits = [(1 << i, m) for i, m in enumerate(IMU_MESSAGES)]  # (bit, id), on ones
        self._tel_on = list(TELEMETRY_MESSAGES)
        self.slack_us = 0.5e6 / max_hz  # a message is due within half a physics step
        self.counts: dict[int, int] = dict.fromkeys(self.interval_us, 0)
        self.commands_seen = 0
        self._held: HeldBlock | None = None  # deferred IMU samples: held until flush_imu
        self._dtypes: dict[type, np.dtype] = {}
        if output_hz:  # None or 0: the default rate
            if self.output_id is None:
                raise ConfigError("an output rate needs outputs (servo or actuator), not none")
            if not output_hz > 0:
                raise ConfigError(f"output rate {output_hz:g} Hz: must be positive")
            self.set_interval(self.output_id, 1e6 / output_hz)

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

    def outputs_due(self, t_usec: float) -> bool:
        """Whether the motor-output message is due now (cheap; checked every physics step)."""
        return t_usec + self.slack_us >= self._out_next

    def _refresh_next(self) -> None:
        """Recompute which messages are on and when each group is next due (after a request)."""
        iv = self.interval_us
        self._imu_on = [m for m in IMU_MESSAGES if iv[m] >= 0]
        self._imu_bits = [(1 << i, m) for i, m in enumerate(IMU_MESSAGES) if iv[m] >= 0]
        self._tel_on = [m for m in TELEMETRY_MESSAGES if iv[m] >= 0]
        self._refresh_imu()
        self._refresh_tel()
        out = self.output_id
        self._out_next = self._next_due[out] if out is not None and iv[out] >= 0 else _INF

    def _refresh_imu(self) -> None:
        nd = self._next_due
        self._imu_next = min([nd[m] for m in self._imu_on]) if self._imu_on else _INF

    def _refresh_tel(self) -> None:
        nd = self._next_due
        self._tel_next = min([nd[m] for m in self._tel_on]) if self._tel_on else _INF

    def output_rate_hz(self) -> float:
        """The motor-output message's rate now (0 when off or not streamed)."""
        if self.output_id is None or self.interval_us[self.output_id] < 0:
            return 0.0
        return 1e6 / self.interval_us[self.output_id]

    def outputs_label(self) -> dict[str, Any]:
        """What the label says about the output stream."""
        out = self.output_id
        return {
            "mode": self.outputs,
            "message": None if out is None else OUTPUT_NAMES[out],
            "msg_id": out,
            "rate_hz": round(self.output_rate_hz(), 6),
            "default_rate_hz": 0.0 if out is None else RC_CHAN_DEFAULT_HZ,
            "channels": list(range(1, OUTPUT_CHANNELS + 1)) if out is not None else [],
            "port": 0 if out == SERVO_OUTPUT_RAW else None,
            "units": None if out is None else "us",
            "sent": 0 if out is None else self.counts.get(out, 0),
        }

    def set_interval(self, msg_id: int, interval_us: float, now_usec: float = 0.0) -> bool:
        """Apply a rate request: 0 = default, -1 = off, else µs (capped at the physics rate; the
        motor outputs at the IMU rate)."""
        if msg_id not in self.interval_us:
            return False
        if interval_us == 0:
            value = self.defaults[msg_id]
        elif interval_us < 0:
            value = -1
        else:
            floor = self._min_interval_us.get(msg_id, self._max_rate_interval_us)
            value = max(float(interval_us), floor)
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
        if self._held is not None:
            self._held.add_ready(t_usec, [buf])
            return
        for sink in self.sinks:
            sink(t_usec, buf)

    def _write_batch(self, t_usec: int, bufs: list[bytes]) -> None:
        """Several frames of one instant to every sink; a sink with ``write_batch`` (the tlog)
        takes them in one call, any other sink frame by frame, in order."""
        if self._held is not None:
            self._held.add_ready(t_usec, bufs)
            return
        self._to_sinks(t_usec, bufs)

    def _to_sinks(self, t_usec: int, bufs: list[bytes]) -> None:
        for sink in self.sinks:
            batch = getattr(sink, "write_batch", None)
            if batch is not None:
                batch(t_usec, bufs)
            else:
                for buf in bufs:
                    sink(t_usec, buf)

    def skip_imu(self, t_usec: int) -> None:
        """Book the IMU messages due now without sending them (a sample the logger dropped)."""
        for msg_id in self._imu_on:
            self.due(msg_id, t_usec)
        self._refresh_imu()

    def send_imu(
        self, t_usec: int, imu0: ImuSample, imu1: ImuSample, stamp_usec: int | None = None
    ) -> None:
        """Emit whichever IMU messages are due, from IMU 0 (and IMU 1 as SCALED_IMU2).
        ``stamp_usec`` is the time the messages carry (a jittered stamp), ``t_usec`` when they
        are due and sent."""
        m = self._m
        fr = self.framer.frame
        counts = self.counts
        bufs = []
        a, g, b = imu0.accel_mss, imu0.gyro_rads, imu0.mag_gauss
        stamp = t_usec if stamp_usec is None else stamp_usec
        boot_ms = stamp // 1000
        temp_cdeg = round(imu0.temperature_degc * 100)
        raw, scaled = self.due(RAW_IMU, t_usec), self.due(SCALED_IMU, t_usec)
        if raw or scaled:
            ints = _imu_ints(imu0)
            if raw:
                bufs.append(fr(m.MAVLink_raw_imu_message, stamp, *ints, 0, temp_cdeg))
                counts[RAW_IMU] += 1
            if scaled:
                bufs.append(fr(m.MAVLink_scaled_imu_message, boot_ms, *ints, temp_cdeg))
                counts[SCALED_IMU] += 1
        if self.due(HIGHRES_IMU, t_usec):
            bufs.append(
                fr(
                    m.MAVLink_highres_imu_message,
                    stamp,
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
            )
            counts[HIGHRES_IMU] += 1
        if self.due(SCALED_IMU2, t_usec):
            temp2_cdeg = round(imu1.temperature_degc * 100)
            bufs.append(fr(m.MAVLink_scaled_imu2_message, boot_ms, *_imu_ints(imu1), temp2_cdeg))
            counts[SCALED_IMU2] += 1
        if bufs:
            self._write_batch(t_usec, bufs)
        self._refresh_imu()

    # --- IMU samples computed a block at a time (a recording with no live link) ---------------
    def defer_imu(self, t_usec: int, slot: int, stamp_usec: int | None = None) -> None:
        """``send_imu`` for sample ``slot`` of a block not computed yet: the messages due now are
        booked and numbered, and they and everything sent after them are held until
        ``flush_imu``; the sinks then get the same bytes in the same order as from ``send_imu``."""
        mask = n = 0
        counts, nd, iv = self.counts, self._next_due, self.interval_us
        soon = t_usec + self.slack_us
        first = _INF
        for bit, msg_id in self._imu_bits:  # due() and _refresh_imu() written out
            nxt = nd[msg_id]
            if soon >= nxt:
                interval = iv[msg_id]
                nxt += interval
                if nxt <= t_usec:
                    nxt = t_usec + interval
                nd[msg_id] = nxt
                mask |= bit
                n += 1
                counts[msg_id] += 1
            if nxt < first:
                first = nxt
        self._imu_next = first
        if not n:
            return
        held = self._held
        if held is None:
            held = self._held = HeldBlock(self.framer, self._m, self._dtypes)
        mav_obj = self.mav
        seq = mav_obj.seq
        mav_obj.seq = (seq + n) & 0xFF
        held.add_imu(t_usec, t_usec if stamp_usec is None else stamp_usec, mask, seq, slot)

    def flush_imu(self, imu0: ImuBlock, imu1: ImuBlock) -> None:
        """Frame the deferred IMU messages from the block's samples (IMU 1 as SCALED_IMU2) and
        write everything held, in order: a tlog takes the block's records in one piece."""
        held, self._held = self._held, None
        if not held:
            return
        sinks = self.sinks
        if sinks and all(type(sink) is TlogWriter for sink in sinks):
            data = held.tlog_bytes(imu0, imu1, tlog_stamps, tlog_stamp)
            for sink in sinks:
                sink.write_records(data)
            return
        for t_usec, frames in held.frames(imu0, imu1):
            self._to_sinks(t_usec, frames)

    def send_outputs(self, t_usec: int, pwm_us: list[int]) -> None:
        """Emit the motor-output message if due: the PWM the autopilot last wrote to outputs 1-4.

        SERVO_OUTPUT_RAW (port 0) carries µs as ArduPilot does, its uint32 ``time_usec`` wrapping
        as on the wire. ACTUATOR_OUTPUT_STATUS carries what PX4 puts there: its
        ``actuator_outputs`` values, which for PWM ESCs are the pulse widths in µs (as floats, not
        normalised), and ``active`` the number of outputs (PX4 sends its ``noutputs``)."""
        out = self.output_id
        if out is None or t_usec + self.slack_us < self._out_next:
            return
        interval = self.interval_us[out]  # (booked as due() does; _out_next is INF when off)
        nxt = self._next_due[out] + interval
        nxt = nxt if nxt > t_usec else t_usec + interval
        self._next_due[out] = self._out_next = nxt
        if self._held is not None:  # framed with the IMU block it falls in
            self.counts[out] = self.counts.get(out, 0) + 1
            mav_obj = self.mav
            self._held.add_outputs(t_usec, mav_obj.seq, out == SERVO_OUTPUT_RAW, pwm_us)
            mav_obj.seq = (mav_obj.seq + 1) & 0xFF
            return
        m = self._m
        p0, p1, p2, p3 = pwm_us
        if out == SERVO_OUTPUT_RAW:  # wire order: time, servo1..8, port (0), servo9..16
            buf = self.framer.frame_wire(
                m.MAVLink_servo_output_raw_message,
                t_usec % UINT32_WRAP, p0, p1, p2, p3, *_ZEROS_13,
            )  # fmt: skip
        else:
            buf = self.framer.frame(
                m.MAVLink_actuator_output_status_message,
                t_usec, OUTPUT_CHANNELS, float(p0), float(p1), float(p2), float(p3), *_ZEROS_28,
            )  # fmt: skip
        self._write(t_usec, buf, out)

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
            buf = self.framer.frame(m.MAVLink_local_position_ned_message, boot_ms, *p, *v)
            self._write(t_usec, buf, LOCAL_POSITION_NED)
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
        self._refresh_tel()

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
