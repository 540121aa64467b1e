"""``report.md``'s "Flights to look at": the flights behind a figure that misses are named,
with what was said, so a user can replay them."""

from __future__ import annotations

from fdid.evaluation.report import _look_at_lines


def _row(flight: str, factor: float, named: bool, said: str | None, delay: float | None) -> dict:
    return {
        "flight": flight, "campaign": "dev-partial", "label": "partial", "mission": "hover",
        "fault": "P4", "thrust_factor": factor, "partial_named": named, "named_at_500ms": said,
        "delay_ms": delay, "false_alarms": 0,
    }  # fmt: skip


def test_strong_partial_losses_not_named_in_time_are_listed_and_others_are_not():
    rows = [
        _row("flight_00001", 0.44, False, None, 937.5),  # detected late: listed
        _row("flight_00002", 0.30, False, "M1+2", 60.0),  # named wrong: listed, with what
        _row("flight_00003", 0.30, True, "P4", 45.0),  # named: not listed
        _row("flight_00004", 0.60, False, None, None),  # a mild one: not scored, not listed
    ]
    text = "\n".join(_look_at_lines({"per_flight": rows}))
    line = next(x for x in text.splitlines() if x.startswith("- Partial losses of ≥ 50 %"))
    assert (
        "`dev-partial/flight_00001` (hover) P4 at 0.44, first alert 937.5 ms, said nothing" in line
    )
    assert "flight_00002` (hover) P4 at 0.30, first alert 60 ms, said M1+2" in line
    assert "flight_00003" not in line and "flight_00004" not in line


def test_no_partial_line_when_every_strong_one_is_named():
    text = "\n".join(_look_at_lines({"per_flight": [_row("f", 0.3, True, "P4", 40.0)]}))
    assert "Partial losses" not in text
