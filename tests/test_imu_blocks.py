"""The block path of a recording (IMU samples computed ``IMU_BLOCK`` at a time, messages framed as
numpy matrices) gives the bytes of the sample-by-sample path it replaces: the models' arithmetic,
the frames, the order and the sequence numbers."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from fdid import mav
from fdid.units import MG_PER_MSS, accel_to_mg, gyro_to_mrads, mag_to_mgauss, to_int16_units
from firmware_sim.faults import parse_prop_loss
from firmware_sim.flight import Flight, FlightConfig
from firmware_sim.framing import Framer, frame_rows, payload_dtype
from firmware_sim.imu import EARTH_FIELD_NED_GAUSS, body_from_ned, body_from_ned_block
from firmware_sim.mavlink_out import SCALED_IMU2, Streamer, TlogWriter


def _inputs(n: int, hover_w: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    sf = rng.normal(0.0, 5.0, (n, 3))
    rate = rng.normal(0.0, 1.0, (n, 3))
    euler = rng.uniform(-1.0, 1.0, (n, 3))
    speeds = rng.uniform(0.0, 3.0 * hover_w, (n, 4))
    speeds[100:200, 1] = 0.0  # a stopped rotor: no vibration from it
    phase = rng.uniform(0.0, 2.0 * np.pi, (n, 4))
    vib = np.ones((n, 4))
    vib[n // 2 :, 2] = 0.0  # a lost propeller
    vib[3 * n // 4 :, 3] = 4.0  # a damaged one
    return sf, rate, euler, speeds, phase, vib


@pytest.mark.parametrize("vehicle", ["f450", "camera14", "heavy18", "random:3"])
def test_sample_block_equals_sample_by_sample(vehicle):
    """Both IMUs of a vehicle, fed the same inputs: every sample identical bit for bit (blocks
    of uneven size, across the noise draws' own blocks)."""
    n = 2500
    a = Flight(FlightConfig(mission="hover", duration_s=5, seed=5, vehicle=vehicle))
    b = Flight(FlightConfig(mission="hover", duration_s=5, seed=5, vehicle=vehicle))
    sf, rate, euler, speeds, phase, vib = _inputs(n, a.rotors.hover_speed_rads)
    field = body_from_ned_block(euler, EARTH_FIELD_NED_GAUSS)
    for imu_a, imu_b in zip(a.imus, b.imus, strict=True):
        one = [
            imu_a.sample(
                k,
                tuple(sf[k]),
                tuple(rate[k]),
                body_from_ned(tuple(euler[k]), EARTH_FIELD_NED_GAUSS),
                list(speeds[k]),
                list(phase[k]),
                list(vib[k]),
            )
            for k in range(n)
        ]
        blocks = []
        for lo, hi in [(0, 1), (1, 300), (300, 1100), (1100, 2500)]:
            s = slice(lo, hi)
            blocks.append(imu_b.sample_block(sf[s], rate[s], field[s], speeds[s], phase[s], vib[s]))
        for name in ("accel_mss", "gyro_rads", "mag_gauss"):
            got = np.concatenate([getattr(blk, name) for blk in blocks])
            want = np.array([getattr(x, name) for x in one])
            assert got.view(np.uint64).tolist() == want.view(np.uint64).tolist(), name


def test_int16_units_match_the_scalar_conversions():
    x = np.array([0.0, -0.0, 0.5, 1.5, 2.5, -2.5, 1e9, -1e9, 12.345, -0.0004])
    for fn, per_si in ((accel_to_mg, MG_PER_MSS), (gyro_to_mrads, 1000.0), (mag_to_mgauss, 1000.0)):
        scaled = x / per_si  # so that the products land on the half-way values
        assert to_int16_units(scaled, per_si).tolist() == [fn(float(v)) for v in scaled]


def test_payload_dtypes_pack_as_struct():
    """Every message of the dialect: the record type is as long as pymavlink's struct."""
    m = mav.common()
    classes = [
        c
        for c in vars(m).values()
        if isinstance(c, type) and getattr(c, "unpacker", None) and c.unpacker.format
    ]
    assert len(classes) > 100
    for cls in classes:
        assert payload_dtype(cls).itemsize == struct.calcsize(cls.unpacker.format), cls.__name__


def test_frame_rows_match_framer():
    m = mav.common()
    framer = Framer(m.MAVLink(None, srcSystem=7, srcComponent=3))
    cls = m.MAVLink_raw_imu_message
    rng = np.random.default_rng(1)
    rec = np.zeros(50, dtype=payload_dtype(cls))
    rec["time_usec"] = rng.integers(0, 2**40, 50)
    rec["xacc"] = rng.integers(-2000, 2000, 50)
    rec["temperature"] = 3500
    seq = (np.arange(50) * 7 + 250) & 0xFF
    rows = frame_rows(framer, cls, rec, seq)
    assert rows is not None
    for i in range(50):
        framer.mav.seq = int(seq[i])
        want = framer.frame(cls, *[rec[f][i].item() for f in cls.ordered_fieldnames])
        assert rows[i].tobytes() == want
    rec["temperature"][10] = 0  # this row's payload truncates further: not one matrix
    rec["id"][10] = 0
    assert frame_rows(framer, cls, rec, seq) is None


class _ListSink:
    """A sink that is not a tlog: frames one by one."""

    def __init__(self) -> None:
        self.frames: list[tuple[int, bytes]] = []

    def __call__(self, t_usec: int, buf: bytes) -> None:
        self.frames.append((t_usec, buf))


def _fly(cfg: FlightConfig, path, live: bool, listed: _ListSink | None = None, **streamer_kw):
    """Fly ``cfg`` into a tlog (and ``listed``): ``live`` samples each instant as it comes (an
    ``on_sample`` hook), else the recording's block path (a tlog alone takes whole records)."""
    flight = Flight(cfg)
    streamer = Streamer(flight.imu_hz, flight.physics_hz, **streamer_kw)
    writer = TlogWriter(path)
    streamer.sinks.append(writer)
    if listed is not None:
        streamer.sinks.append(listed)
    try:
        label = flight.run(streamer, on_sample=(lambda *a: None) if live else None)
    finally:
        writer.close()
    return path.read_bytes(), label


@pytest.mark.parametrize(
    ("vehicle", "outputs", "fault"),
    [
        ("f450", "servo", "none"),
        ("random:2", "actuator", "2"),  # a family member (jittered stamps, dropped samples)
        ("racer250", "none", "1+3"),
    ],
)
def test_recording_block_path_gives_the_live_bytes(tmp_path, vehicle, outputs, fault):
    fault_spec = parse_prop_loss(fault) if fault != "none" else FlightConfig().fault
    cfg = FlightConfig(
        mission="aggressive", duration_s=6.0, seed=21, vehicle=vehicle, fault=fault_spec
    )
    kw = {"outputs": outputs, "output_hz": 100.0 if outputs != "none" else None}
    live_frames, block_frames = _ListSink(), _ListSink()
    live, live_label = _fly(cfg, tmp_path / "live.tlog", True, live_frames, **kw)
    block, block_label = _fly(cfg, tmp_path / "block.tlog", False, block_frames, **kw)
    records, records_label = _fly(cfg, tmp_path / "records.tlog", False, **kw)
    assert len(live) > 50_000
    assert block == live  # frame by frame to every sink
    assert block_frames.frames == live_frames.frames
    assert records == live  # whole records to a lone tlog
    assert block_label == live_label == records_label


def test_block_path_with_uneven_imu_messages(tmp_path):
    """SCALED_IMU2 at a third of the IMU rate: instants carry different messages, so the tlog
    is built frame by frame; the bytes are still the live path's."""
    cfg = FlightConfig(mission="velocity", duration_s=4.0, seed=3, vehicle="camera14")
    out = []
    for live in (True, False):
        flight = Flight(cfg)
        streamer = Streamer(flight.imu_hz, flight.physics_hz)
        streamer.set_interval(SCALED_IMU2, 3e6 / flight.imu_hz)
        path = tmp_path / f"{live}.tlog"
        writer = TlogWriter(path)
        streamer.sinks.append(writer)
        flight.run(streamer, on_sample=(lambda *a: None) if live else None)
        writer.close()
        out.append(path.read_bytes())
        counts = streamer.counts
    assert out[0] == out[1]
    assert 0 < counts[SCALED_IMU2] < counts[27] / 2


def test_held_block_frames_rows_that_truncate_differently(tmp_path):
    """Motor outputs of 0 µs (a payload MAVLink 2 truncates further) among ordinary ones: that
    kind is framed one by one; the tlog and a second sink still get the live path's bytes."""
    from firmware_sim.imu import ImuBlock, ImuSample

    rng = np.random.default_rng(4)
    n = 40
    blocks = [
        ImuBlock(rng.normal(0, 3, (n, 3)), rng.normal(0, 1, (n, 3)), rng.normal(0, 0.3, (n, 3)), t)
        for t in (35.0, 38.0)
    ]
    pwm = [[0, 0, 0, 0] if k % 7 == 0 else [1100 + k, 1200, 1300, 1400] for k in range(n)]
    out = {}
    for mode in ("live", "held", "held-tlog"):
        streamer = Streamer(200.0, 400.0, outputs="servo", output_hz=200.0)
        writer = TlogWriter(tmp_path / f"{mode}.tlog")
        listed = _ListSink()
        streamer.sinks += [writer] if mode == "held-tlog" else [writer, listed]
        for k in range(n):
            t_usec = 10_000_000 + 5000 * k
            if mode == "live":
                s0, s1 = (
                    ImuSample(
                        t_usec,
                        tuple(b.accel_mss[k]),
                        tuple(b.gyro_rads[k]),
                        tuple(b.mag_gauss[k]),
                        b.temperature_degc,
                    )
                    for b in blocks
                )
                streamer.send_imu(t_usec, s0, s1)
            else:
                streamer.defer_imu(t_usec, k)
            streamer.send_outputs(t_usec, pwm[k])
        if mode != "live":
            streamer.flush_imu(*blocks)
        writer.close()
        out[mode] = ((tmp_path / f"{mode}.tlog").read_bytes(), listed.frames, streamer.counts)
    assert out["held"] == out["live"]  # frame by frame to both sinks
    assert out["held-tlog"][0] == out["live"][0]  # whole records to a lone tlog
    frames = out["live"][1]
    assert len(frames) == 5 * n
    assert len({len(f) for _t, f in frames[4::5]}) == 2  # the outputs: two payload lengths
