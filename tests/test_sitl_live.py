"""Against a real autopilot: ArduCopter SITL (ArduPilot's own firmware) with ``fdid run`` on its
SERIAL1 and a ground station on SERIAL0; a motor fails, and the ground station hears fdid's
HEARTBEAT, STATUSTEXT and FDID_FAULT through ArduPilot's MAVLink routing (fdid.bench.sitl)."""

from __future__ import annotations

import pytest

from fdid.bench.sitl import find_sitl, fly

SITL = find_sitl()
pytestmark = pytest.mark.skipif(
    SITL is None,
    reason="ArduCopter SITL is not here (../shared/tools/ardupilot-sitl/arducopter beside the "
    "repository, or $FDID_SITL_DIR)",
)


def test_a_motor_failure_reaches_the_ground_station_through_arducopter():
    assert SITL is not None
    flight = fly(SITL, motor=3, speedup=4, hover_s=3.0, post_s=3.0, instance=5)  # its own ports
    kinds = [m.get_type() for _, m in flight.received]
    assert "HEARTBEAT" in kinds, "fdid's HEARTBEAT was not routed to the ground station"
    first = flight.first_alert()
    assert first is not None, f"no alert at the ground station; it got {kinds}"
    assert first[1].text.startswith("FDID: PROP LOSS M3")
    faults = flight.faults()
    assert faults, "no FDID_FAULT (in a TUNNEL) reached the ground station"
    assert faults[0].motors == 1 << 2 and faults[0].kind == 1
    assert flight.onset_usec is not None
    assert 0 < faults[0].time_usec - flight.onset_usec < 300_000  # named within 300 ms
    assert flight.alerts and flight.routing_delay_s() is not None
