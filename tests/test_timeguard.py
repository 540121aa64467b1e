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
    said = [e for e in got if e["event"] == "stream"]
    assert [e["detail"] for e in said] == [{"status": "clock", "reason": tg.OUTLIERS}]
    assert r1.service.time_guard.counts[tg.OUTLIERS] == n
