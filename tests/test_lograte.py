"""The daemon's log is bounded (fdid.daemon.lograte): a flood of lines is cut to the rate, the
number dropped is said, errors always pass."""

from __future__ import annotations

import logging

from fdid.daemon.lograte import RateLimit


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_a_flood_is_cut_to_the_rate_and_the_drop_said():
    clock = Clock()
    limit = RateLimit(per_s=20, burst=50, clock=clock)
    log = logging.getLogger("test.lograte")
    kept: list[logging.LogRecord] = []

    def emit(level: int, msg: str) -> None:
        rec = log.makeRecord(log.name, level, __file__, 0, msg, None, None)
        if limit.filter(rec):
            kept.append(rec)

    for k in range(10_000):  # 10,000 lines in 10 s
        clock.t = k / 1000
        emit(logging.INFO, "peer %d")
    assert 50 + 20 * 10 - 2 <= len(kept) <= 50 + 20 * 10 + 2
    said = [r.getMessage() for r in kept if "dropped" in r.getMessage()]
    assert said and all("over 20/s" in m for m in said)
    # warnings have a budget of their own, errors always pass
    emit(logging.WARNING, "an alert")
    emit(logging.ERROR, "an error")
    for _ in range(100):
        emit(logging.ERROR, "more")
    assert kept[-102].getMessage() == "an alert" and kept[-1].getMessage() == "more"
