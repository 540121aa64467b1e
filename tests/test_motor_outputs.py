"""Motor outputs decoded, scaled and paired with IMU time (fdid.motor_outputs): both messages,
the PWM range and channel map, the uint32 wrap, jitter, duplicates, drops, a stale stream and
bad input."""

from __future__ import annotations

import math

import pytest

from fdid import dialect
from fdid.motor_outputs import (
    WRAP_USEC,
    OutputAligner,
    OutputDecodeError,
    OutputIdle,
    OutputMap,
    OutputSample,
    from_actuator_output_status,
    from_servo_output_raw,
    unwrap_usec,
)

M = dialect.module()


def servo(t32: int, pulses: list[int], port: int = 0):
    pulses = pulses + [0] * (16 - len(pulses))
    return M.MAVLink_servo_output_raw_message(t32, port, *pulses)


def test_servo_output_raw_is_scaled_through_the_pwm_range_and_channel_map():
    s = from_servo_output_raw(servo(5_000, [1000, 1500, 2000, 1250]), OutputMap(), 5_000)
    assert s.motors == (0.0, 0.5, 1.0, 0.25) and s.time_usec == 5_000
    # motors on outputs 5-8, ESCs calibrated 1100-1900 µs
    omap = OutputMap(channels=(5, 6, 7, 8), pwm_min_us=1100, pwm_max_us=1900)
    s = from_servo_output_raw(servo(7, [0, 0, 0, 0, 1100, 1500, 1900, 2000]), omap, 7)
    assert s.motors == (0.0, 0.5, 1.0, 1.0)  # clipped above the range
    with pytest.raises(OutputIdle, match="output 1 is not driven"):
        from_servo_output_raw(servo(7, [0, 1500, 1500, 1500]), OutputMap(), 7)  # not driven
    with pytest.raises(OutputDecodeError, match="port 1"):
        from_servo_output_raw(servo(7, [1500] * 4, port=1), OutputMap(), 7)
    with pytest.raises(OutputDecodeError, match="not a motor pulse"):
        from_servo_output_raw(servo(7, [1500, 65000, 1500, 1500]), OutputMap(), 7)


def test_actuator_output_status_counts_only_its_active_outputs():
    vals = [1200.0, 1400.0, 1600.0, 1800.0] + [0.0] * 28
    msg = M.MAVLink_actuator_output_status_message(123_456_789_000, 4, vals)
    s = from_actuator_output_status(msg, OutputMap())
    assert s.time_usec == 123_456_789_000 and s.motors == pytest.approx((0.2, 0.4, 0.6, 0.8))
    msg = M.MAVLink_actuator_output_status_message(1, 3, vals)
    with pytest.raises(OutputDecodeError, match="no output 4"):
        from_actuator_output_status(msg, OutputMap())
    nan = M.MAVLink_actuator_output_status_message(1, 4, [math.nan, *vals[1:]])
    with pytest.raises(OutputDecodeError):
        from_actuator_output_status(nan, OutputMap())


@pytest.mark.parametrize("imu_usec", [10_000, WRAP_USEC - 3_000, WRAP_USEC + 2_000, 5 * WRAP_USEC])
def test_the_uint32_time_is_put_on_the_imu_clock(imu_usec: int):
    for offset in (-4_000, 0, 1_500):  # outputs a little older or newer than the IMU sample
        true = imu_usec + offset
        assert unwrap_usec(true % WRAP_USEC, imu_usec) == true


def test_alignment_with_jitter_duplicates_drops_and_a_stale_stream():
    a = OutputAligner(stale_s=0.1)
    times = [0, 5_000, 15_000, 10_000, 15_000, 20_000]  # late-by-jitter and a duplicate
    for t in times:
        a.push(OutputSample(t, (t / 1e5,) * 4, "x"))
    assert a.duplicates == 1 and a.late == 0
    assert a.at(-1) is None  # nothing at or before
    assert a.at(12_000).time_usec == 10_000  # the latest at or before, in vehicle time
    assert a.at(15_000).time_usec == 15_000
    assert a.at(20_000 + 100_000).time_usec == 20_000  # just within the staleness limit
    assert a.at(20_000 + 100_001) is None  # stale: missing, never waited for
    for t in range(25_000, 25_000 + 64 * 5_000, 5_000):  # the buffer rolls on
        a.push(OutputSample(t, (0.5,) * 4, "x"))
    a.push(OutputSample(1_000, (0.5,) * 4, "x"))  # older than anything kept
    assert a.late == 1


def test_batch_pairing_is_the_aligners():
    """pair_with_imu (datasets) gives what OutputAligner.at gives live, sample for sample."""
    import numpy as np

    from fdid.motor_outputs import pair_with_imu

    rng = np.random.default_rng(1)
    out_t = np.cumsum(rng.integers(3_000, 7_000, 200)) + 1_000_000
    out_t = np.concatenate([out_t[:50], out_t[100:], [out_t[60]], [out_t[10]]])  # drop, dup
    out_v = rng.random((len(out_t), 4))
    imu_t = np.arange(900_000, int(out_t.max()) + 300_000, 5_000)
    got = pair_with_imu(imu_t, out_t, out_v, stale_s=0.1)
    aligner = OutputAligner(stale_s=0.1, keep=1000)
    for t, v in zip(out_t.tolist(), out_v, strict=True):
        aligner.push(OutputSample(int(t), tuple(v), "SERVO_OUTPUT_RAW"))
    for k, t in enumerate(imu_t.tolist()):
        s = aligner.at(int(t))
        if s is None:
            assert np.isnan(got[k]).all(), t
        else:
            assert tuple(got[k]) == s.motors, t
    assert np.isnan(got[0]).all()  # before the first output
    assert np.isnan(got[-1]).all()  # 300 ms after the last: stale
    assert np.isnan(got).any(axis=1).sum() > 5  # the dropped stretch is longer than 0.1 s


def test_arrival_order_pairing_holds_a_sample_for_its_outputs_as_the_daemon_does():
    """pair_as_arrived: an output sent just after the IMU sample stamped with its time is paired
    with it (the daemon holds the sample until then); one sent only after the next IMU sample
    is not; the array path and the aligner's sample-by-sample path agree, with jitter too."""
    import numpy as np

    from fdid.motor_outputs import _pair_as_the_daemon, pair_as_arrived

    rng = np.random.default_rng(2)
    imu_t = np.arange(1_000_000, 3_000_000, 5_000)
    out_t = imu_t[5:-5].copy()  # the same stamps as the IMU samples, as the simulator sends
    out_v = rng.random((len(out_t), 4))
    imu_at = np.arange(len(imu_t)) * 10  # the file: each IMU sample, then its output
    out_at = np.searchsorted(imu_t, out_t) * 10 + 5
    got = pair_as_arrived(imu_t, imu_at, out_t, out_at, out_v, stale_s=0.1)
    assert np.isnan(got[:6]).all()  # the 6th was run before the first output: none was live
    np.testing.assert_array_equal(got[6:-5], out_v[1:])  # each with the output stamped with it
    assert (got[-5:] == out_v[-1]).all()  # the last one, not yet stale

    late_at = out_at.copy()
    late_at[100] += 10  # sent after the next IMU sample: that one gets it, its own does not
    late = pair_as_arrived(imu_t, imu_at, out_t, late_at, out_v, stale_s=0.1)
    np.testing.assert_array_equal(late[105], out_v[99])
    np.testing.assert_array_equal(late[106], out_v[101])

    def slow(o_t: np.ndarray, o_at: np.ndarray, o_v: np.ndarray) -> np.ndarray:
        empty = np.full((len(imu_t), 4), np.nan)
        return _pair_as_the_daemon(imu_t, imu_at, o_t, o_at, o_v, 100_000, 64, empty)

    np.testing.assert_array_equal(slow(out_t, out_at, out_v), got)
    np.testing.assert_array_equal(slow(out_t, late_at, out_v), late)
    jit_t = out_t.copy()  # two outputs swapped and one duplicated: the aligner's path
    jit_t[[40, 41]] = jit_t[[41, 40]]
    jit_t, jit_at = np.append(jit_t, jit_t[30]), np.append(out_at, out_at[30] + 1)
    jit_v = np.vstack([out_v, out_v[:1]])
    jit = pair_as_arrived(imu_t, imu_at, jit_t, jit_at, jit_v, stale_s=0.1)
    np.testing.assert_array_equal(jit[:40], got[:40])
    np.testing.assert_array_equal(jit[50:], got[50:])
    np.testing.assert_array_equal(jit[46], out_v[40])  # both in by then, each in its place


def test_a_uint32_series_is_unwrapped_across_the_wrap():
    """A recording's SERVO_OUTPUT_RAW crossing the uint32 wrap stays on the IMU's clock
    (fdid.tlog.outputs_of_frames: each time unwrapped against the one before it)."""
    import numpy as np

    from fdid.daemon.testing import VehiclePacker
    from fdid.tlog import outputs_of_frames, scan_frames

    true = np.arange(WRAP_USEC - 20_000, WRAP_USEC + 20_000, 5_000, dtype=np.int64)
    car = VehiclePacker()
    data = b"".join(
        int(t).to_bytes(8, "big") + car.pack(servo(int(t) % WRAP_USEC, [1500] * 4))
        for t in true.tolist()
    )
    got = outputs_of_frames(data, scan_frames(data), 1, reference_usec=WRAP_USEC - 21_000)
    assert got is not None and got.rejected == 0
    assert got.time_usec.tolist() == true.tolist()


def test_the_daemons_feed_rejects_nan_and_out_of_range_and_measures_the_rate():
    """fdid.daemon.motorfeed: NaN actuator values and implausible pulses are rejected with the
    reason; outputs slower than 0.9 × the model's rate count as missing."""
    from fdid.daemon.config import DaemonConfig
    from fdid.daemon.motorfeed import MotorFeed
    from fdid.motor_outputs import ACTUATOR_OUTPUT_STATUS_ID as ACTUATOR_OUTPUT_STATUS

    def actuator(t: int, values: list[float]):
        return M.MAVLink_actuator_output_status_message(t, 4, values + [0.0] * (32 - len(values)))

    feed = MotorFeed(DaemonConfig(), model_rate_hz=100.0)
    why = feed.push(ACTUATOR_OUTPUT_STATUS, actuator(1_000_000, [float("nan"), 1500, 1500, 1500]))
    assert why is not None and "nan" in why.lower()
    assert feed.push(ACTUATOR_OUTPUT_STATUS, actuator(1_005_000, [1500, 1500, 3000, 1500]))
    assert feed.counts["outputs_rejected"] == 2 and feed.at(1_006_000) is None
    for k in range(300):  # 200 Hz of good ones
        good = actuator(1_010_000 + k * 5_000, [1500] * 4)
        assert feed.push(ACTUATOR_OUTPUT_STATUS, good) is None
    assert feed.rate_hz == pytest.approx(200.0)
    assert feed.at(1_010_000 + 299 * 5_000 + 1_000) == (0.5, 0.5, 0.5, 0.5)
    slow = MotorFeed(DaemonConfig(), model_rate_hz=100.0)
    for k in range(30):  # 20 Hz: fresh enough for the stale limit, too slow for the model
        slow.push(ACTUATOR_OUTPUT_STATUS, actuator(2_000_000 + k * 50_000, [1500] * 4))
    assert slow.rate_hz == pytest.approx(20.0) and slow.at(2_000_000 + 29 * 50_000) is None


@pytest.mark.parametrize("mavlink1", [False, True])
def test_the_frame_decoder_reads_what_pymavlink_reads(mavlink1: bool):
    """fdid.motor_outputs.from_frame (the daemon's path, straight from the bytes, MAVLink 2's
    trailing zeros dropped) gives what the pymavlink message gives."""
    from fdid.daemon.testing import VehiclePacker
    from fdid.motor_outputs import from_frame

    car = VehiclePacker()
    omap = OutputMap(channels=(1, 2, 3, 9))
    pulses = [1100, 1900, 1500, 1000, 0, 0, 0, 0, 1700, 0, 0, 0, 0, 0, 0, 0]
    servo_msg = M.MAVLink_servo_output_raw_message(WRAP_USEC - 7, 0, *pulses)
    frame = car.pack(servo_msg, mavlink1=mavlink1)
    want = from_servo_output_raw(servo_msg, omap, WRAP_USEC + 5)
    assert from_frame(frame, 36, mavlink1, omap, WRAP_USEC + 5) == want
    assert want.motors == (0.1, 0.9, 0.5, 0.7) and want.time_usec == WRAP_USEC - 7
    if mavlink1:
        return  # ACTUATOR_OUTPUT_STATUS is a MAVLink 2 message
    values = [1200.0, 1300.0, 1400.0, 1500.0, 1600.0, 0.0, 0.0, 0.0, 1800.0] + [0.0] * 23
    act = M.MAVLink_actuator_output_status_message(123_456_789_012, 9, values)
    frame = car.pack(act)
    assert frame[1] < 140  # the trailing zeros dropped on the wire
    want = from_actuator_output_status(act, omap)
    assert from_frame(frame, 375, False, omap, 0) == want
    assert want.motors[3] == pytest.approx(0.8) and want.time_usec == 123_456_789_012
