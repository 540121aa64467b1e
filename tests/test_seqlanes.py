"""Two senders claiming one vehicle, told apart by their MAVLink sequences (fdid.daemon.seqlanes):
an interleaved impostor's frames are never used, a vehicle that restarts or changes what it
sends loses nothing."""

from __future__ import annotations

import random

import pytest

from fdid.daemon import seqlanes as sl


def run(seqs: list[int], imu: list[bool] | None = None) -> tuple[sl.SeqLanes, list[str]]:
    lanes = sl.SeqLanes()
    imu = imu or [False] * len(seqs)
    return lanes, [lanes.frame(s, i) for s, i in zip(seqs, imu, strict=True)]


def used(verdicts: list[str]) -> list[int]:
    """Indices of the frames a caller uses: MAIN, and on SWITCHED the held ones and itself."""
    out, held = [], []
    for k, v in enumerate(verdicts):
        if v == sl.MAIN:
            out.append(k)
            held.clear()
        elif v == sl.HOLD:
            held.append(k)
        elif v == sl.SWITCHED:
            out += [*held, k]
            held.clear()
    return out


def vehicle(n: int, start: int, rng: random.Random, loss: float = 0.02) -> list[int]:
    """The numbers of ``n`` frames of one sender as received: +1 each, a few lost."""
    out, s = [], start
    for _ in range(n):
        s = (s + (1 + rng.randrange(1, 4) if rng.random() < loss else 1)) & 0xFF
        out.append(s)
    return out


def test_one_sender_with_losses_is_one_lane():
    lanes, v = run(vehicle(5000, 17, random.Random(1)))
    assert set(v) == {sl.MAIN} and not lanes.conflict


@pytest.mark.parametrize("every", [2, 3, 5, 10])
def test_an_interleaved_impostor_is_never_used(every: int):
    """An impostor sending IMU frames (its own counter) between the vehicle's, one after every
    2nd to 10th of the vehicle's frames (at the IMU rate, the vehicle sends 5-10 frames for each
    IMU one). An injector that numbers its frames in step with the vehicle's, frame for frame,
    would not be told apart: signing shuts that out."""
    rng = random.Random(2)
    real = vehicle(20_000, 40, rng)
    fake = iter(vehicle(20_000, 200, rng, loss=0.0))
    seqs, owner, imu = [], [], []
    for k, r in enumerate(real):
        seqs.append(r)
        owner.append("real")
        imu.append(k % 5 == 0)  # the vehicle's IMU among everything else it sends
        if k > 300 and k % every == 0:  # the vehicle alone first
            seqs.append(next(fake))
            owner.append("fake")
            imu.append(True)
    lanes, v = run(seqs, imu)
    use = used(v)
    assert not any(owner[k] == "fake" for k in use)
    real_used = sum(owner[k] == "real" for k in use) / owner.count("real")
    assert real_used > 0.99  # the few that either could have sent are dropped, not guessed
    assert lanes.conflict and lanes.stats.switches == 0


def test_a_restart_or_a_long_loss_loses_nothing():
    rng = random.Random(3)
    seqs = vehicle(300, 10, rng)
    seqs += vehicle(300, 123, rng)  # rebooted: numbering starts elsewhere
    seqs += vehicle(300, (seqs[-1] + 100) & 0xFF, rng)  # 100 frames lost on the way
    lanes, v = run(seqs)
    assert used(v) == list(range(len(seqs)))
    assert lanes.stats.switches == 2 and not lanes.conflict


def test_a_repeated_frame_is_a_duplicate():
    _, v = run([5, 6, 6, 7])
    assert v == [sl.MAIN, sl.MAIN, sl.DUPLICATE, sl.MAIN]


def test_reordered_and_doubled_frames_are_the_vehicles_not_a_second_sender():
    rng = random.Random(4)
    seqs = vehicle(3000, 9, rng, loss=0.0)
    for k in range(100, 2900, 37):  # swap neighbours: reordered on the way
        seqs[k], seqs[k + 1] = seqs[k + 1], seqs[k]
    lanes, v = run(seqs)
    assert not lanes.conflict and lanes.stats.other == 0
    assert v.count(sl.LATE) == lanes.stats.late == len(range(100, 2900, 37))
    doubled = [s for s in vehicle(1000, 3, rng, loss=0.0) for _ in (0, 1)]
    lanes, v = run(doubled)
    assert v.count(sl.DUPLICATE) == 1000 and v.count(sl.MAIN) == 1000 and not lanes.conflict


def test_a_lone_stray_frame_is_forgotten_and_costs_the_vehicle_nothing():
    """A stray frame starts an other lane; the vehicle's numbers pass its number every 256
    frames, and must not be taken for its copies once it has gone quiet."""
    rng = random.Random(5)
    seqs = [*vehicle(400, 0, rng, loss=0.0), 77, *vehicle(5000, 144, rng, loss=0.0)]
    lanes, v = run(seqs)
    assert v.count(sl.MAIN) == len(seqs) - 1 and not lanes.conflict
