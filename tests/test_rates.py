"""Stream rates: the IMU messages go out evenly at the IMU rate, and a companion computer can change
any message's rate over the link (MAV_CMD_SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM), answered with
COMMAND_ACK like an autopilot."""

import os
import socket
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from fdid import mav
from firmware_sim.environment import Environment
from firmware_sim.flight import FlightConfig
from firmware_sim.mavlink_out import (
    ATTITUDE,
    HEARTBEAT,
    HIGHRES_IMU,
    IMU_MESSAGES,
    RAW_IMU,
    SCALED_IMU,
    SCALED_IMU2,
    SYS_STATUS,
    Streamer,
)

MAV_RESULT_ACCEPTED = 0
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
SCRIPT = Path(sys.executable).parent / "firmware-sim"


# --- IMU sample timing -------------------------------------------------------------------------


def _imu_times(sim, imu_hz, duration_s=30.0):
    cfg = FlightConfig(
        mission="hover", duration_s=duration_s, environment=Environment(), imu_hz=imu_hz
    )
    run = sim(cfg)
    return run, np.array([s[0] for s in run.samples], dtype=np.int64)


UNEVEN = (
    "IMU rate whose period is not a whole number of µs: Streamer.due books the next sample "
    "round(1e6/imu_hz) µs after the last due time, which drifts against the physics steps' own "
    "times (boot + round(k*1e6/physics_hz)) until a sample comes one physics step early or late"
)


@pytest.mark.parametrize(
    "imu_hz",
    [
        200.0,
        250.0,
        1000.0,
        400.0,
        25.0,
        300.0,
        120.0,
        150.0,
        240.0,
        700.0,
    ],
)
def test_imu_samples_are_evenly_spaced(sim, imu_hz):
    """Every accepted IMU rate (25..1000 Hz) gives one sample per period, evenly spaced within the
    1 µs of rounding, for a whole 30 s flight."""
    run, t = _imu_times(sim, imu_hz)
    period = 1e6 / imu_hz
    d = np.diff(t)
    assert d.min() >= period - 1.0 and d.max() <= period + 1.0, (
        f"{imu_hz:g} Hz: sample intervals {d.min()}..{d.max()} µs (period {period:.2f})"
    )
    assert abs(len(t) - 30.0 * imu_hz) <= 1
    # and the samples sit on physics steps
    step = 1e6 / run.flight.physics_hz
    k = (t - run.label["boot_time_usec"]) / step
    assert np.all(np.abs(k - np.round(k)) * step <= 0.5 + 1e-6)


# --- Streamer.handle, in process ---------------------------------------------------------------


def _command(command, p1=0.0, p2=0.0, target=1):
    return SimpleNamespace(
        get_type=lambda: "COMMAND_LONG",
        target_system=target,
        target_component=1,
        command=command,
        confirmation=0,
        param1=p1,
        param2=p2,
        param3=0.0,
        param4=0.0,
        param5=0.0,
        param6=0.0,
        param7=0.0,
        get_srcSystem=lambda: 255,
        get_srcComponent=lambda: 190,
    )


def _data_stream(stream_id, rate_hz, start=1, target=1):
    return SimpleNamespace(
        get_type=lambda: "REQUEST_DATA_STREAM",
        target_system=target,
        target_component=1,
        req_stream_id=stream_id,
        req_message_rate=rate_hz,
        start_stop=start,
        get_srcSystem=lambda: 255,
        get_srcComponent=lambda: 190,
    )


@pytest.fixture
def streamer():
    """A 200 Hz streamer (physics 400 Hz) whose output is parsed back by pymavlink."""
    s = Streamer(200.0, 400.0)
    parser = mav.common().MAVLink(None)
    parser.robust_parsing = False
    s.sent = []  # type: ignore[attr-defined]
    s.sinks.append(lambda t, buf: s.sent.extend(parser.parse_buffer(buf) or []))
    return s


def _acks(s):
    return [m for m in s.sent if m.get_type() == "COMMAND_ACK"]


def test_defaults(streamer):
    assert all(streamer.interval_us[m] == 5000 for m in IMU_MESSAGES)
    assert streamer.interval_us[HEARTBEAT] == 1_000_000
    assert streamer.interval_us[ATTITUDE] == 20_000


def test_set_message_interval_is_accepted(streamer):
    streamer.handle(_command(511, HIGHRES_IMU, 20000), 1_000_000)
    assert streamer.interval_us[HIGHRES_IMU] == 20000
    assert streamer.interval_us[RAW_IMU] == 5000  # the others keep theirs
    (ack,) = _acks(streamer)
    assert ack.command == 511 and ack.result == MAV_RESULT_ACCEPTED
    assert ack.target_system == 255 and ack.target_component == 190


def test_set_message_interval_unknown_message_is_denied(streamer):
    before = dict(streamer.interval_us)
    streamer.handle(_command(511, 9999, 20000), 1_000_000)
    (ack,) = _acks(streamer)
    assert ack.command == 511 and ack.result == MAV_RESULT_DENIED
    assert streamer.interval_us == before


def test_set_message_interval_zero_and_minus_one(streamer):
    streamer.handle(_command(511, RAW_IMU, -1), 0)
    assert streamer.interval_us[RAW_IMU] == -1
    assert not streamer.due(RAW_IMU, 10_000_000)
    streamer.handle(_command(511, RAW_IMU, 0), 0)
    assert streamer.interval_us[RAW_IMU] == 5000  # back to the default
    assert [a.result for a in _acks(streamer)] == [MAV_RESULT_ACCEPTED] * 2


def test_set_message_interval_is_capped_at_the_physics_rate(streamer):
    streamer.handle(_command(511, HIGHRES_IMU, 100), 0)  # 10 kHz asked
    assert streamer.interval_us[HIGHRES_IMU] == 2500  # 400 Hz physics


def test_other_target_system_is_ignored(streamer):
    streamer.handle(_command(511, HIGHRES_IMU, 20000, target=42), 0)
    assert streamer.interval_us[HIGHRES_IMU] == 5000
    assert streamer.sent == []
    streamer.handle(_command(511, HIGHRES_IMU, 20000, target=0), 0)  # broadcast
    assert streamer.interval_us[HIGHRES_IMU] == 20000


def test_get_message_interval(streamer):
    streamer.handle(_command(511, SCALED_IMU2, 10000), 0)
    streamer.handle(_command(510, SCALED_IMU2), 0)
    replies = [m for m in streamer.sent if m.get_type() == "MESSAGE_INTERVAL"]
    assert len(replies) == 1
    assert replies[0].message_id == SCALED_IMU2 and replies[0].interval_us == 10000
    assert [(a.command, a.result) for a in _acks(streamer)] == [(511, 0), (510, 0)]
    streamer.handle(_command(510, 9999), 0)
    assert _acks(streamer)[-1].result == MAV_RESULT_DENIED


def test_unsupported_command(streamer):
    streamer.handle(_command(400, 1.0), 0)  # MAV_CMD_COMPONENT_ARM_DISARM
    (ack,) = _acks(streamer)
    assert ack.command == 400 and ack.result == MAV_RESULT_UNSUPPORTED


def test_request_data_stream(streamer):
    streamer.handle(_data_stream(1, 10), 0)  # RAW_SENSORS at 10 Hz
    assert all(streamer.interval_us[m] == 100_000 for m in IMU_MESSAGES)
    assert streamer.interval_us[ATTITUDE] == 20_000
    assert streamer.sent == []  # no ACK for REQUEST_DATA_STREAM, as ArduPilot
    streamer.handle(_data_stream(1, 10, start=0), 0)  # stop
    assert all(streamer.interval_us[m] == -1 for m in IMU_MESSAGES)
    streamer.handle(_data_stream(0, 4), 0)  # all streams
    assert streamer.interval_us[SYS_STATUS] == 250_000
    assert streamer.interval_us[SCALED_IMU] == 250_000
    streamer.handle(_data_stream(99, 4), 0)  # unknown stream: nothing changes
    streamer.handle(_data_stream(1, 50, target=9), 0)  # not for us
    assert streamer.interval_us[SCALED_IMU] == 250_000


def test_other_messages_are_ignored(streamer):
    streamer.handle(SimpleNamespace(get_type=lambda: "HEARTBEAT"), 0)
    assert streamer.sent == [] and streamer.commands_seen == 0


def test_due_schedules_at_the_interval(streamer):
    """A message at 50 Hz is due every 20 ms of vehicle time, checked every 2.5 ms step."""
    streamer.set_interval(HIGHRES_IMU, 20000, 1_000_000)
    hits = [t for t in range(1_000_000, 2_000_000, 2500) if streamer.due(HIGHRES_IMU, t)]
    assert len(hits) == 50
    assert set(np.diff(hits).tolist()) == {20000}


# --- over a real loopback UDP link -------------------------------------------------------------


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Listener:
    """A GCS-side pymavlink connection that keeps every message with its wall time."""

    def __init__(self, port: int) -> None:
        self.conn = mav.mavutil().mavlink_connection(
            f"udpin:127.0.0.1:{port}", dialect="common", source_system=255, source_component=190
        )

    def messages(self, seconds: float):
        """Yield messages for ``seconds`` of wall time."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            msg = self.conn.recv_match(blocking=True, timeout=0.2)
            if msg is not None and msg.get_type() != "BAD_DATA":
                yield msg

    def wait_for(self, pred, seconds: float, what: str):
        for msg in self.messages(seconds):
            if pred(msg):
                return msg
        raise AssertionError(f"no {what} within {seconds} s")

    def rate(self, kind: str, vehicle_s: float, wall_limit_s: float = 6.0):
        """Vehicle-time rate of ``kind`` (by its time_usec) over ``vehicle_s``, and wall rate."""
        times, wall0 = [], time.monotonic()
        for msg in self.messages(wall_limit_s):
            if msg.get_type() == kind:
                times.append(msg.time_usec)
                if times[-1] - times[0] >= vehicle_s * 1e6:
                    break
        wall = time.monotonic() - wall0
        assert len(times) >= 3, f"only {len(times)} {kind} in {wall:.1f} s"
        span = (times[-1] - times[0]) / 1e6
        return (len(times) - 1) / span, len(times) / wall

    def close(self) -> None:
        self.conn.close()


@pytest.fixture
def vehicle():
    """``firmware-sim fly --connect udpout:127.0.0.1:PORT --realtime --duration 8``, listened to."""
    port = _free_udp_port()
    listener = Listener(port)  # bind before the vehicle starts sending
    cmd = [str(SCRIPT)] if SCRIPT.exists() else [sys.executable, "-m", "firmware_sim.cli"]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [*cmd, "fly", "--connect", f"udpout:127.0.0.1:{port}", "--realtime", "--duration", "8"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
    )
    try:
        yield listener, proc
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)
        for f in (proc.stdout, proc.stderr):
            if f is not None:
                f.close()
        listener.close()


def test_rate_requests_over_udp(vehicle):
    listener, proc = vehicle
    first = listener.wait_for(lambda m: m.get_type() == "HIGHRES_IMU", 20.0, "HIGHRES_IMU")
    assert first.get_srcSystem() == 1

    vehicle_hz, wall_hz = listener.rate("HIGHRES_IMU", 1.5)
    assert vehicle_hz == pytest.approx(200.0, rel=0.02)
    assert 100.0 < wall_hz < 300.0  # --realtime: paced to the wall clock

    conn = listener.conn
    conn.mav.command_long_send(1, 1, 511, 0, HIGHRES_IMU, 20000, 0, 0, 0, 0, 0)  # 50 Hz
    ack = listener.wait_for(
        lambda m: m.get_type() == "COMMAND_ACK" and m.command == 511, 3.0, "COMMAND_ACK 511"
    )
    assert ack.result == MAV_RESULT_ACCEPTED
    assert ack.target_system == 255
    vehicle_hz, wall_hz = listener.rate("HIGHRES_IMU", 1.0)
    assert vehicle_hz == pytest.approx(50.0, rel=0.15)
    assert 25.0 < wall_hz < 75.0

    # RAW_SENSORS at 10 Hz; GET_MESSAGE_INTERVAL right behind it marks when it has been applied
    conn.mav.request_data_stream_send(1, 1, 1, 10, 1)
    conn.mav.command_long_send(1, 1, 510, 0, RAW_IMU, 0, 0, 0, 0, 0, 0)
    interval = listener.wait_for(
        lambda m: m.get_type() == "MESSAGE_INTERVAL", 3.0, "MESSAGE_INTERVAL"
    )
    assert interval.message_id == RAW_IMU and interval.interval_us == 100_000
    vehicle_hz, _ = listener.rate("RAW_IMU", 1.0)
    assert vehicle_hz == pytest.approx(10.0, rel=0.15)

    conn.mav.command_long_send(1, 1, 511, 0, 9999, 20000, 0, 0, 0, 0, 0)
    ack = listener.wait_for(
        lambda m: m.get_type() == "COMMAND_ACK" and m.command == 511,
        3.0,
        "COMMAND_ACK 511 for 9999",
    )
    assert ack.result == MAV_RESULT_DENIED
    assert proc.poll() is None  # still flying
