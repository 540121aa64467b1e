"""Vehicle time checked, not trusted: stray frames, reboots, clock steps, duplicates and late
samples, each injected at a known place and found there (fdid.timeguard, and the daemon through
``fdid replay`` of a crafted recording)."""

from __future__ import annotations

import io
import json
import struct
from pathlib import Path

import pytest

from fdid import timeguard as tg
from fdid.daemon import config
from fdid.daemon.cli_replay import Replay
from fdid.daemon.cli_run import load_pipeline
from fdid.daemon.testing import VehiclePacker
from fdid.tlog import scan_frames

REPO = Path(__file__).resolve().parent.parent
GOLDEN = REPO / "tests" / "data" / "golden" / "prop_loss_m13.tlog"
HZ = 200
STEP_US = 1_000_000 // HZ


def run(times: list[int], arrivals: list[float] | None = None):
    """Push (time, arrival) pairs, the sample being its index; returns (fed indices, verdicts)."""
    g: tg.TimeGuard[int] = tg.TimeGuard()
    arrivals = arrivals or [k / HZ for k in range(len(times))]
    fed: list[int] = []
    verdicts: list[tg.Verdict[int]] = []
    for k, (t, now) in enumerate(zip(times, arrivals, strict=True)):
        v = g.push(t, now, k)
        fed.extend(v.samples)
        verdicts.append(v)
    return g, fed, verdicts


def stream(n: int, t0: int = 10_000_000) -> list[int]:
    return [t0 + k * STEP_US for k in range(n)]


def test_stray_frames_near_zero_are_dropped_and_the_stream_is_untouched():
    times = stream(400)
    strays = list(range(7, 400, 18))  # ~11 a second, stamped near zero
    for i in strays:
        times[i] = 3_000 + i
    g, fed, verdicts = run(times)
    assert fed == [k for k in range(400) if k not in strays]
    assert g.counts[tg.OUTLIERS] == len(strays)
    assert not any(v.what in tg.JUMPS for v in verdicts)


def test_reboot_is_confirmed_by_five_samples_and_loses_none():
    times = stream(100) + stream(100, t0=2_000_000)  # 10.5 s → 2 s: the vehicle rebooted
    g, fed, verdicts = run(times)
    assert fed == list(range(200))  # the held samples come back after the restart
    jumps = [(k, v) for k, v in enumerate(verdicts) if v.what in tg.JUMPS]
    assert [(k, v.what, v.samples) for k, v in jumps] == [
        (104, tg.REBOOT, [100, 101, 102, 103, 104])
    ]
    assert jumps[0][1].to_usec == 2_000_000 and g.counts[tg.REBOOT] == 1


@pytest.mark.parametrize(
    ("jump_us", "what"), [(-500_000, tg.STEP_BACK), (700_000, tg.STEP_FORWARD)]
)
def test_clock_steps_under_a_second_discard_nothing(jump_us: int, what: str):
    times = stream(100) + [t + jump_us for t in stream(100, t0=10_000_000 + 100 * STEP_US)]
    _, fed, verdicts = run(times)
    assert fed == list(range(200))
    assert [v.what for v in verdicts if v.what in tg.JUMPS] == [what]


def test_a_forward_jump_after_silence_is_a_gap_not_a_step():
    times = stream(50) + stream(50, t0=13_000_000)  # 3 s of vehicle time, 3 s of silence
    arrivals = [k / HZ for k in range(50)] + [3.25 + k / HZ for k in range(50)]
    _, fed, verdicts = run(times, arrivals)
    assert fed == list(range(100)) and all(v.what == tg.PASS for v in verdicts)


def test_duplicates_and_late_samples_are_counted():
    times = stream(20)
    times[5] = times[4]  # duplicate
    times[12] = times[10] - 1_000  # late
    g, fed, _ = run(times)
    assert fed == [k for k in range(20) if k not in (5, 12)]
    assert g.counts[tg.DUPLICATE] == 1 and g.counts[tg.LATE] == 1


def test_a_slow_stream_in_bursts_is_one_track():
    # a ~1 Hz telemetry log whose frames arrive in bursts: steps of 0.5-2.5 s, arrivals 1 ms apart
    steps = [500_000, 2_100_000, 700_000, 620_000, 2_500_000, 660_000] * 10
    times = [1_000_000]
    for s in steps:
        times.append(times[-1] + s)
    arrivals = [k * 0.001 for k in range(len(times))]
    g, fed, _ = run(times, arrivals)
    assert len(fed) >= len(times) - 6  # at most the first few, before the track is learnt
    assert g.counts[tg.REBOOT] == g.counts[tg.STEP_BACK] == 0


def _with_strays(src: Path, dst: Path, every_s: float = 0.09) -> int:
    """The golden flight with HIGHRES_IMU frames from the vehicle's own ids stamped near zero
    inserted about 11 times a second; returns how many."""
    data = src.read_bytes()
    v = VehiclePacker(1, 1)
    out = bytearray()
    n, next_s = 0, None
    for _, start, end in scan_frames(data):
        (stamp,) = struct.unpack_from(">Q", data, start - 8)
        out += data[start - 8 : end]
        if next_s is None:
            next_s = stamp / 1e6 + 2.0
        if stamp / 1e6 >= next_s:
            next_s += every_s
            out += struct.pack(">Q", stamp) + v.highres_imu(1_000 + n, accel=(3.0, -2.0, -20.0))
            n += 1
    dst.write_bytes(bytes(out))
    return n


def _replay(path: Path) -> tuple[list[dict], Replay]:
    cfg = config.load(None, {"models": str(REPO / "models")})
    out = io.StringIO()
    r = Replay(cfg, load_pipeline(cfg), out)
    r.feed_file(path)
    return [json.loads(x) for x in out.getvalue().splitlines()], r


@pytest.mark.skipif(not (REPO / "models" / "manifest.json").is_file(), reason="no shipped bundle")
def test_stray_frames_do_not_blind_the_daemon(tmp_path: Path):
    clean, r0 = _replay(GOLDEN)
    n = _with_strays(GOLDEN, tmp_path / "strays.tlog")
    assert n > 20
    got, r1 = _replay(tmp_path / "strays.tlog")
    faults = [e for e in got if e["event"] == "fault"]
    assert faults and faults[0]["motors"] == [1, 3]
    first_clean = next(e for e in clean if e["event"] == "fault")
    assert faults[0]["time_usec"] == first_clean["time_usec"]  # not a window later
    assert r1.service.pipeline.stats["windows"] == r0.service.pipeline.stats["windows"]
    assert r1.service.counts["imu"] > 0.95 * r0.service.counts["imu"]
    # the strays have a MAVLink sequence of their own: another sender (fdid.daemon.seqlanes),
    # said once; one that slips through is a time outlier (fdid.timeguard)
    said = [e["detail"] for e in got if _disturbance(e)]
    conflict = {"status": "conflict", "reason": "two senders claim system 1 component 1"}
    assert said.count(conflict) == 1  # the first strays pass to the time check, said once too
    assert all(d in (conflict, {"status": "clock", "reason": tg.OUTLIERS}) for d in said)
    svc = r1.service
    caught = svc.counts["frames_other_sender"] + svc.counts["frames_ambiguous"]
    assert caught + svc.time_guard.counts[tg.OUTLIERS] >= n


def _with_impostor(src: Path, dst: Path, offset_usec: int) -> int:
    """The golden flight with an impostor from 1 s on: HIGHRES_IMU with the vehicle's ids and
    its own MAVLink sequence, one after each real one, stamped ``offset_usec`` later, rotating
    violently. Returns how many it sent."""
    from fdid.daemon.testing import VehiclePacker as Packer

    data = src.read_bytes()
    fake = Packer(1, 1)
    m = fake.m
    out = bytearray()
    n, t_start = 0, None
    for mid, start, end in scan_frames(data):
        (stamp,) = struct.unpack_from(">Q", data, start - 8)
        out += data[start - 8 : end]
        t_start = stamp if t_start is None else t_start
        if mid == 105 and stamp - t_start > 1_000_000:
            (t_usec,) = struct.unpack_from("<Q", data, start + 10)
            msg = m.MAVLink_highres_imu_message(
                t_usec + offset_usec, 0.0, 0.0, -9.8, 6.0, -6.0, 3.0, 0.2, 0.0, 0.4,
                1000.0, 0.0, 0.0, 25.0, 0x1FFF, 0,
            )  # fmt: skip
            out += struct.pack(">Q", stamp) + fake.pack(msg)
            n += 1
    dst.write_bytes(bytes(out))
    return n


@pytest.mark.skipif(not (REPO / "models" / "manifest.json").is_file(), reason="no shipped bundle")
@pytest.mark.parametrize("offset_usec", [5_000, 2_500])
def test_an_impostor_is_said_once_and_neither_alarms_nor_hides_the_fault(
    tmp_path: Path, offset_usec: int
):
    clean, _ = _replay(GOLDEN)
    n = _with_impostor(GOLDEN, tmp_path / "impostor.tlog", offset_usec)
    assert n > 200
    got, r = _replay(tmp_path / "impostor.tlog")
    alerts = [e for e in got if e["event"] in ("anomaly", "fault")]
    want = [e for e in clean if e["event"] in ("anomaly", "fault")]
    assert [(e["event"], e["time_usec"], e["motors"]) for e in alerts] == [
        (e["event"], e["time_usec"], e["motors"]) for e in want
    ]
    said = [e["detail"] for e in got if _disturbance(e)]
    assert said == [{"status": "conflict", "reason": "two senders claim system 1 component 1"}]
    svc = r.service
    assert svc.counts["frames_other_sender"] + svc.counts["frames_ambiguous"] >= n - 5


def _disturbance(e: dict) -> bool:
    """A stream event about the stream, not the motor-outputs path's (which models decide)."""
    return e["event"] == "stream" and e["detail"].get("status") != "outputs"
