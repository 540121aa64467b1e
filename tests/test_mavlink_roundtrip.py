"""The vehicle's MAVLink 2 output, decoded by pymavlink, is the IMU's samples: a recorded hover
with an ideal IMU matches the JSBSim truth to within quantisation, in every IMU message; and the
fast framer packs exactly what pymavlink's own ``pack`` does."""

import math
from collections import Counter
from itertools import pairwise

import numpy as np
import pytest

from fdid import mav
from fdid.units import mg_to_accel, mgauss_to_mag, mrads_to_gyro
from firmware_sim.environment import Environment
from firmware_sim.flight import FlightConfig
from firmware_sim.imu import (
    ACCEL_LSB_MSS,
    EARTH_FIELD_NED_GAUSS,
    GYRO_LSB_RADS,
    MAG_LSB_GAUSS,
    body_from_ned,
)
from firmware_sim.mavlink_out import IMU_MESSAGES, RC_CHAN_DEFAULT_HZ, Streamer, TlogWriter

DURATION_S = 3.0
IMU_HZ = 200.0
F32 = 2.0**-24  # float32 relative rounding


@pytest.fixture(scope="module")
def hover(sim, ideal_imu):
    cfg = FlightConfig(
        mission="hover", duration_s=DURATION_S, environment=Environment(), imu_spec=ideal_imu
    )
    run = sim(cfg, tlog=True)
    truth = {s[0]: s for s in run.samples}  # time_usec -> (t, state, imu0, imu1, ...)
    assert len(truth) == len(run.samples)
    return run, truth


@pytest.fixture(scope="module")
def records(hover, read_tlog):
    run, _ = hover
    return read_tlog(run.tlog)


def _by_type(records, kind):
    return [(t, m) for t, m in records if m.get_type() == kind]


def _truth_mag(state):
    return body_from_ned(state.euler_rad, EARTH_FIELD_NED_GAUSS)


def test_tlog_parses_cleanly_with_mavlink_connection(hover, records):
    """pymavlink's own tlog reader sees every frame, with no CRC or framing error."""
    run, _ = hover
    conn = mav.mavutil().mavlink_connection(str(run.tlog), dialect="common")
    n = 0
    sizes = 0
    while (msg := conn.recv_match()) is not None:
        assert msg.get_type() != "BAD_DATA", msg
        n += 1
        sizes += len(msg.get_msgbuf()) + 8
    assert n > 4 * 600
    assert conn.mav.total_receive_errors == 0
    assert n == len(records)
    assert sizes == run.tlog.stat().st_size  # nothing skipped, nothing extra


def test_every_frame_is_mavlink2_from_system_1_in_sequence(records, hover):
    run, _ = hover
    seqs = []
    for _, msg in records:
        header = msg.get_header()
        assert msg.get_msgbuf()[0] == 0xFD  # MAVLink 2
        assert header.srcSystem == 1 and header.srcComponent == 1
        assert header.incompat_flags == 0  # unsigned
        seqs.append(header.seq)
    # one sequence over all messages, however they were packed (fast framer or pymavlink)
    assert all((b - a) % 256 == 1 for a, b in pairwise(seqs))
    # tlog stamps are vehicle time, non-decreasing, all after boot
    times = [t for t, _ in records]
    assert times == sorted(times)
    assert times[0] >= run.label["boot_time_usec"]


def test_message_counts(records):
    counts = Counter(m.get_type() for _, m in records)
    for kind in ("HIGHRES_IMU", "RAW_IMU", "SCALED_IMU", "SCALED_IMU2"):
        assert abs(counts[kind] - IMU_HZ * DURATION_S) <= 2, (kind, counts[kind])
    assert 2 <= counts["HEARTBEAT"] <= 4
    assert abs(counts["ATTITUDE"] - 50 * DURATION_S) <= 2
    # the motor outputs at ArduPilot's RC_CHAN rate until a companion computer asks for more
    assert abs(counts["SERVO_OUTPUT_RAW"] - RC_CHAN_DEFAULT_HZ * DURATION_S) <= 1
    assert set(counts) <= {
        "SERVO_OUTPUT_RAW",
        "HEARTBEAT",
        "SYS_STATUS",
        "EXTENDED_SYS_STATE",
        "ATTITUDE",
        "LOCAL_POSITION_NED",
        "HIGHRES_IMU",
        "RAW_IMU",
        "SCALED_IMU",
        "SCALED_IMU2",
    }


def test_streamer_counts_match_the_tlog(records, hover):
    run, _ = hover
    ids = Counter(m.get_msgId() for _, m in records)
    for msg_id in IMU_MESSAGES:
        assert run.streamer.counts[msg_id] == ids[msg_id]


def test_heartbeat_is_an_armed_quadrotor(records):
    common = mav.common()
    beats = [m for _, m in _by_type(records, "HEARTBEAT")]
    assert beats
    for hb in beats:
        assert hb.type == common.MAV_TYPE_QUADROTOR
        assert hb.base_mode & common.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.system_status == common.MAV_STATE_ACTIVE
        assert hb.mavlink_version == 3


def _close(decoded, want, lsb, what):
    bound = lsb / 2 * (1 + 1e-9) + abs(want) * 2 * F32 + 1e-9
    assert abs(decoded - want) <= bound, f"{what}: {decoded!r} vs truth {want!r} (bound {bound:g})"


def test_highres_imu_is_the_truth_within_quantisation(records, hover):
    _, truth = hover
    msgs = _by_type(records, "HIGHRES_IMU")
    assert len(msgs) >= 598
    for t_tlog, m in msgs:
        assert m.time_usec == t_tlog
        t_usec, state, imu0, *_ = truth[m.time_usec]
        sf, rate, field = state.specific_force_body_mss, state.rate_body_rads, _truth_mag(state)
        acc = (m.xacc, m.yacc, m.zacc)
        gyr = (m.xgyro, m.ygyro, m.zgyro)
        mag = (m.xmag, m.ymag, m.zmag)
        for i in range(3):
            _close(acc[i], sf[i], ACCEL_LSB_MSS, f"accel[{i}] at {t_usec}")
            _close(gyr[i], rate[i], GYRO_LSB_RADS, f"gyro[{i}] at {t_usec}")
            _close(mag[i], field[i], MAG_LSB_GAUSS, f"mag[{i}] at {t_usec}")
            # and exactly the IMU's sample, rounded to float32
            assert acc[i] == float(np.float32(imu0.accel_mss[i]))
            assert gyr[i] == float(np.float32(imu0.gyro_rads[i]))
            assert mag[i] == float(np.float32(imu0.mag_gauss[i]))
        assert m.temperature == pytest.approx(imu0.temperature_degc)
        assert m.fields_updated & 0x1FF == 0x1FF  # accel, gyro and mag are fresh
    # a hover reads about -1 g on z
    assert np.mean([m.zacc for _, m in msgs]) == pytest.approx(-9.80665, abs=0.05)


def _check_int_imu(m, state, imu, what):
    sf, rate, field = state.specific_force_body_mss, state.rate_body_rads, _truth_mag(state)
    acc = (m.xacc, m.yacc, m.zacc)
    gyr = (m.xgyro, m.ygyro, m.zgyro)
    mag = (m.xmag, m.ymag, m.zmag)
    for i in range(3):
        # one MAVLink LSB (1 mG, 1 mrad/s, 1 mgauss) plus half an IMU LSB
        assert abs(mg_to_accel(acc[i]) - sf[i]) <= 9.80665e-3 / 2 + ACCEL_LSB_MSS / 2 + 1e-9, what
        assert abs(mrads_to_gyro(gyr[i]) - rate[i]) <= 1e-3 / 2 + GYRO_LSB_RADS / 2 + 1e-9, what
        assert abs(mgauss_to_mag(mag[i]) - field[i]) <= 1e-3 / 2 + MAG_LSB_GAUSS / 2 + 1e-9, what
        # and exactly the IMU's sample in MAVLink's integer units
        assert acc[i] == round(imu.accel_mss[i] / 9.80665 * 1000.0), what
        assert gyr[i] == round(imu.gyro_rads[i] * 1000.0), what
        assert mag[i] == round(imu.mag_gauss[i] * 1000.0), what
    assert m.temperature == round(imu.temperature_degc * 100), what


def test_raw_imu_is_the_truth_within_1_lsb(records, hover):
    _, truth = hover
    msgs = _by_type(records, "RAW_IMU")
    assert len(msgs) >= 598
    for t_tlog, m in msgs:
        assert m.time_usec == t_tlog
        _, state, imu0, *_ = truth[m.time_usec]
        _check_int_imu(m, state, imu0, f"RAW_IMU at {m.time_usec}")


@pytest.mark.parametrize(("kind", "imu_index"), [("SCALED_IMU", 2), ("SCALED_IMU2", 3)])
def test_scaled_imu_is_the_truth_within_1_lsb(records, hover, kind, imu_index):
    _, truth = hover
    msgs = _by_type(records, kind)
    assert len(msgs) >= 598
    for t_tlog, m in msgs:
        # only milliseconds on the wire; the tlog stamp is the sample's exact vehicle time
        assert m.time_boot_ms == t_tlog // 1000
        sample = truth[t_tlog]
        _check_int_imu(m, sample[1], sample[imu_index], f"{kind} at {t_tlog}")


def test_imu_messages_of_one_sample_share_its_time(records):
    """RAW_IMU, SCALED_IMU, HIGHRES_IMU and SCALED_IMU2 of a sample go out together."""
    by_time: dict[int, dict[str, int]] = {}
    for t, m in records:
        kind = m.get_type()
        if kind in ("RAW_IMU", "HIGHRES_IMU"):
            by_time.setdefault(t, {})[kind] = m.time_usec
        elif kind in ("SCALED_IMU", "SCALED_IMU2"):
            by_time.setdefault(t, {})[kind] = m.time_boot_ms
    full = [v for v in by_time.values() if len(v) == 4]
    assert len(full) >= 598
    for v in full:
        assert v["RAW_IMU"] == v["HIGHRES_IMU"]
        assert v["SCALED_IMU"] == v["SCALED_IMU2"] == v["RAW_IMU"] // 1000
    # the samples are evenly spaced at the IMU rate
    times = sorted(v["HIGHRES_IMU"] for v in full)
    assert set(np.diff(times).tolist()) == {round(1e6 / IMU_HZ)}


def test_attitude_matches_the_truth(records, hover):
    """ATTITUDE goes out between IMU samples; in a steady hover the nearest sample is close."""
    _, truth = hover
    times = np.array(sorted(truth))
    msgs = _by_type(records, "ATTITUDE")
    assert len(msgs) >= 148
    for t, m in msgs:
        assert m.time_boot_ms == t // 1000
        near = int(times[np.abs(times - t).argmin()])
        assert abs(near - t) <= 2500
        state = truth[near][1]
        for got, want in zip((m.roll, m.pitch, m.yaw), state.euler_rad, strict=True):
            assert got == pytest.approx(want, abs=2e-3)


# --- the fast framer against pymavlink's pack ---------------------------------------------------


def _framer_cases(m):
    return [
        (
            "HIGHRES_IMU",
            m.MAVLink_highres_imu_message,
            (
                123456789,
                0.1,
                -0.2,
                -9.81,
                0.01,
                -0.02,
                0.03,
                0.18,
                -0.004,
                0.52,
                1013.25,
                0.0,
                0.0,
                35.0,
                0x11FF,
                0,
            ),
        ),
        (
            "HIGHRES_IMU trailing zeros",
            m.MAVLink_highres_imu_message,
            (5_000_000, 0.0, 0.0, -9.81, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0),
        ),
        (
            "RAW_IMU",
            m.MAVLink_raw_imu_message,
            (123456789, 10, -20, -1000, 1, -2, 3, 180, -4, 520, 0, 3500),
        ),
        (
            "RAW_IMU trailing zeros",
            m.MAVLink_raw_imu_message,
            (42, 0, 0, -1000, 0, 0, 0, 0, 0, 0, 0, 0),
        ),
        (
            "SCALED_IMU2",
            m.MAVLink_scaled_imu2_message,
            (123456, -32767, 32767, -1000, 5, -6, 7, 180, -4, 520, 3800),
        ),
        (
            "SCALED_IMU2 trailing zeros",
            m.MAVLink_scaled_imu2_message,
            (123456, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0),
        ),
        (
            "ATTITUDE",
            m.MAVLink_attitude_message,
            (4_000_000, 0.01, -0.02, 3.1, 0.001, -0.002, 0.5),
        ),
        ("ATTITUDE all zero", m.MAVLink_attitude_message, (0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
        # a message whose wire order differs from its declaration order
        ("HEARTBEAT", m.MAVLink_heartbeat_message, (2, 0, 209, 3, 4, 3)),
        ("COMMAND_ACK", m.MAVLink_command_ack_message, (511, 0, 0, 0, 255, 190)),
    ]


@pytest.mark.parametrize("case", range(10))
@pytest.mark.parametrize("seq", [0, 77, 255])
def test_framer_matches_pymavlink_pack(case, seq):
    streamer = Streamer(200.0, 400.0, system_id=7, component_id=3)
    m = mav.common()
    name, cls, values = _framer_cases(m)[case]
    streamer.mav.seq = seq
    fast = streamer.framer.frame(cls, *values)
    assert streamer.mav.seq == (seq + 1) % 256  # the framer books its sequence number
    ref_mav = m.MAVLink(None, srcSystem=7, srcComponent=3)
    ref_mav.seq = seq
    slow = cls(*values).pack(ref_mav)
    assert fast == slow, f"{name}: {fast.hex()} != {slow.hex()}"
    # and pymavlink's parser reads back the values
    parser = m.MAVLink(None)
    parser.robust_parsing = False
    (decoded,) = parser.parse_buffer(fast)
    assert decoded.get_type() == cls.msgname
    assert decoded.get_seq() == seq
    for fname, want in zip(cls.fieldnames, values, strict=True):
        got = getattr(decoded, fname)
        if isinstance(want, float):
            assert got == float(np.float32(want)), (name, fname)
        else:
            assert got == want, (name, fname)


def test_framer_strips_trailing_zeros_like_mavlink2():
    m = mav.common()
    streamer = Streamer(200.0, 400.0)
    full = streamer.framer.frame(m.MAVLink_attitude_message, 1, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
    short = streamer.framer.frame(m.MAVLink_attitude_message, 1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    zero = streamer.framer.frame(m.MAVLink_attitude_message, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert full[1] == 28  # payload length byte: 4 + 6 * 4
    assert short[1] == 1  # time_boot_ms = 1, then zeros
    assert zero[1] == 1  # an all-zero payload keeps one byte
    assert len(zero) == 12 + 1


def test_tlog_writer_format(tmp_path):
    """Big-endian uint64 of µs (a fixed epoch plus vehicle time) before each frame."""
    from firmware_sim.mavlink_out import TLOG_EPOCH_USEC

    path = tmp_path / "w.tlog"
    w = TlogWriter(path)
    w(1_000_000, b"\xfd\x01")
    w(2_500_000, b"\xfd\x02\x03")
    w.close()
    data = path.read_bytes()
    assert data == (
        (TLOG_EPOCH_USEC + 1_000_000).to_bytes(8, "big")
        + b"\xfd\x01"
        + (TLOG_EPOCH_USEC + 2_500_000).to_bytes(8, "big")
        + b"\xfd\x02\x03"
    )
    assert math.isclose(TLOG_EPOCH_USEC / 1e6, 1_767_225_600)  # 2026-01-01T00:00:00Z
