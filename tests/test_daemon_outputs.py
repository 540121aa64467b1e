"""STATUSTEXT wording, severity and length; HEARTBEAT as an onboard controller."""

from __future__ import annotations

import pytest

from fdid import dialect
from fdid.classes import PROP_LOSS_SETS
from fdid.daemon.outputs import ALERT, CRITICAL, EMERGENCY, INFO, WARNING, Outputs, statustext
from fdid.events import Event


def test_prop_loss_text():
    ev = Event("fault", 1, 9.0, 3.0, "prop_loss", (1, 3), 0.97)
    assert statustext(ev) == (EMERGENCY, "FDID: PROP LOSS M1+3 (FR,FL) 97%")


@pytest.mark.parametrize("motors", PROP_LOSS_SETS)
def test_every_motor_set_fits(motors: tuple[int, ...]):
    severity, text = statustext(Event("fault", 1, 1e9, 3.0, "prop_loss", motors, 1.0))
    assert severity == EMERGENCY and len(text) <= 50 and text.startswith("FDID: PROP LOSS M")
    assert text.endswith(" 100%") and text.isascii()


LOST = Event("stream", 1, detail={"status": "lost"})
RESUMED = Event("stream", 1, detail={"status": "resumed", "rate_hz": 200.0})


@pytest.mark.parametrize(
    ("event", "severity", "text"),
    [
        (Event("fault", 1, 9, 3, "partial", (2,), 0.8), ALERT, "FDID: PARTIAL LOSS M2 (RL) 80%"),
        (Event("fault", 1, 9.5, None, "unknown"), CRITICAL, "FDID: FAULT, CAUSE UNKNOWN (score 9.5)"),  # noqa: E501
        (Event("anomaly", 1, 12.3, 8.1, "unknown"), CRITICAL, "FDID: ANOMALY (score 12.3/8.1)"),
        (Event("clear", 1, 1.0, 8.1), INFO, "FDID: CLEAR, IMU NORMAL AGAIN"),
        (
            Event("stream", 1, detail={"status": "too_slow", "rate_hz": 1.02, "required_hz": 90}),
            WARNING,
            "FDID: IMU 1.0Hz < 90Hz, NOT MONITORING",
        ),
        (LOST, WARNING, "FDID: IMU STREAM LOST, NOT MONITORING"),
        (RESUMED, INFO, "FDID: IMU 200Hz OK, MONITORING"),
    ],
)  # fmt: skip
def test_other_texts(event: Event, severity: int, text: str):
    assert statustext(event) == (severity, text)
    assert len(text) <= 50


def test_huge_numbers_are_cut_to_50():
    _, text = statustext(Event("anomaly", 1, 1.23456e300, 8.1e299, "unknown"))
    assert len(text) <= 50 and text.startswith("FDID: ANOMALY")


def test_heartbeat_and_statustext_decode():
    sent: list[bytes] = []
    out = Outputs(dialect.new_mavlink(1, 191), [sent.append, sent.append])
    out.heartbeat(4)
    out.statustext(EMERGENCY, "FDID: PROP LOSS M1+2+3+4 (FR,RL,FL,RR) 100%")
    assert len(sent) == 4 and sent[0] == sent[1]  # the same bytes to every sink
    msgs = dialect.new_mavlink().parse_buffer(b"".join(sent[::2]))
    hb, st = msgs
    assert hb.type == 18 and hb.autopilot == 8 and hb.system_status == 4
    assert hb.get_srcComponent() == 191
    assert st.text == "FDID: PROP LOSS M1+2+3+4 (FR,RL,FL,RR) 100%"
    assert hb.get_seq() + 1 == st.get_seq()
