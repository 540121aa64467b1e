"""IMU decoding at the MAVLink edge (fdid.imu.decode_imu): each IMU message type, built and packed
with pymavlink's MAVLink 2 common dialect and parsed back, gives the right SI values."""

import math

import pytest

from fdid import mav
from fdid.imu import ImuDecodeError, decode_imu

G = 9.80665
SYSID = 42


def _wire(msg, sysid: int = SYSID):
    """Pack with MAVLink 2 as vehicle ``sysid`` and parse back, as a live link would."""
    common = mav.common()
    sender = common.MAVLink(None, srcSystem=sysid, srcComponent=1)
    buf = msg.pack(sender)
    assert buf[0] == 0xFD  # MAVLink 2
    return common.MAVLink(None).decode(bytearray(buf))


def _highres(**over):
    values = dict(
        time_usec=123_456_789,
        xacc=0.25,
        yacc=-0.5,
        zacc=-9.75,
        xgyro=0.125,
        ygyro=-0.0625,
        zgyro=1.5,
        xmag=0.2,
        ymag=-0.05,
        zmag=0.4,
        abs_pressure=1013.0,
        diff_pressure=0.0,
        pressure_alt=10.0,
        temperature=25.0,
        fields_updated=0x1FF,
    )
    values.update(over)
    return mav.common().MAVLink_highres_imu_message(**values)


def _integer(kind: str, t: int, **over):
    values = dict(xacc=12, yacc=-34, zacc=-1002, xgyro=150, ygyro=-75, zgyro=2000, xmag=210)
    values.update(ymag=-48, zmag=395)
    values.update(over)
    cls = getattr(mav.common(), f"MAVLink_{kind.lower()}_message")
    key = "time_usec" if kind == "RAW_IMU" else "time_boot_ms"
    return cls(**{key: t}, **values)


def test_highres_imu_is_already_si():
    s = decode_imu(_wire(_highres()))
    assert s.source == "HIGHRES_IMU"
    assert s.time_usec == 123_456_789
    assert s.system_id == SYSID
    assert s.accel_mss == pytest.approx((0.25, -0.5, -9.75), rel=1e-6)
    assert s.gyro_rads == pytest.approx((0.125, -0.0625, 1.5), rel=1e-6)
    assert s.mag_gauss == pytest.approx((0.2, -0.05, 0.4), rel=1e-6)
    assert s.values() == (*s.accel_mss, *s.gyro_rads, *s.mag_gauss)


def _assert_integer_si(s):
    assert s.accel_mss == pytest.approx((0.012 * G, -0.034 * G, -1.002 * G), rel=1e-12)
    assert s.gyro_rads == pytest.approx((0.150, -0.075, 2.000), rel=1e-12)
    assert s.mag_gauss == pytest.approx((0.210, -0.048, 0.395), rel=1e-12)


def test_raw_imu_uses_ardupilot_units_and_time_usec():
    s = decode_imu(_wire(_integer("RAW_IMU", 987_654_321_000)))
    assert s.source == "RAW_IMU"
    assert s.time_usec == 987_654_321_000
    assert s.system_id == SYSID
    _assert_integer_si(s)


@pytest.mark.parametrize("kind", ["SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3"])
def test_scaled_imu_time_boot_ms_becomes_usec(kind):
    s = decode_imu(_wire(_integer(kind, 4_321_987), sysid=7))
    assert s.source == kind
    assert s.time_usec == 4_321_987_000
    assert s.system_id == 7
    _assert_integer_si(s)


def test_one_g_down_is_gravity():
    s = decode_imu(_wire(_integer("SCALED_IMU", 1, xacc=0, yacc=0, zacc=-1000)))
    assert s.accel_mss == (0.0, 0.0, pytest.approx(-G, rel=1e-12))


def test_other_messages_are_not_imu():
    common = mav.common()
    hb = common.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3)
    att = common.MAVLink_attitude_message(1000, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
    assert decode_imu(_wire(hb)) is None
    assert decode_imu(_wire(att)) is None


@pytest.mark.parametrize(
    "field",
    ["xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro", "xmag", "ymag", "zmag"],
)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_highres_non_finite_values_are_rejected(field, bad):
    with pytest.raises(ImuDecodeError):
        decode_imu(_wire(_highres(**{field: bad})))


@pytest.mark.parametrize(
    "over",
    [
        {"zacc": -200.0},  # 20 g: beyond a ±16 g sensor
        {"xgyro": 40.0},  # 2290 °/s
        {"ymag": 9.0},  # 9 gauss
    ],
)
def test_highres_impossible_values_are_rejected(over):
    with pytest.raises(ImuDecodeError):
        decode_imu(_wire(_highres(**over)))


@pytest.mark.parametrize("over", [{"xacc": 20_000}, {"zacc": -32_767}, {"zmag": 9_000}])
def test_integer_impossible_values_are_rejected(over):
    with pytest.raises(ImuDecodeError):
        decode_imu(_wire(_integer("RAW_IMU", 1000, **over)))
    with pytest.raises(ImuDecodeError):
        decode_imu(_wire(_integer("SCALED_IMU2", 1, **over)))


def test_values_at_the_sensor_limits_are_accepted():
    s = decode_imu(_wire(_integer("RAW_IMU", 1000, xacc=16_000, xgyro=-32_767, xmag=7_999)))
    assert s.accel_mss[0] == pytest.approx(16 * G)
    assert s.gyro_rads[0] == pytest.approx(-32.767)
    assert s.mag_gauss[0] == pytest.approx(7.999)


def test_decode_error_is_a_value_error():
    assert issubclass(ImuDecodeError, ValueError)
