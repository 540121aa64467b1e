"""The fdid MAVLink dialect: generated code matches the XML, FDID_FAULT collides with nothing in
pymavlink's all.xml, and it goes through a real pymavlink connection."""

from __future__ import annotations

import math
import os
import socket
import time
import xml.etree.ElementTree as ET
from pathlib import Path

from fdid import dialect
from fdid.daemon.outputs import Outputs
from fdid.dialect.generate import generate_source, pymavlink_xml_dir
from fdid.events import Event
from fdid.mav import mavutil


def included_xmls(name: str, folder: Path, seen: set[str] | None = None) -> set[str]:
    """``name`` and every XML it includes, recursively."""
    seen = set() if seen is None else seen
    if name in seen:
        return seen
    seen.add(name)
    root = ET.parse(folder / name).getroot()
    for inc in root.findall("include"):
        included_xmls(inc.text.strip(), folder, seen)
    return seen


def test_generated_module_matches_the_xml():
    assert generate_source() == dialect.MODULE_PATH.read_text(), (
        "fdid/dialect/fdid_v20.py is stale: run python -m fdid.dialect.generate"
    )


def test_fdid_fault_collides_with_nothing_in_all_xml():
    folder = pymavlink_xml_dir()
    files = included_xmls("all.xml", folder)
    assert {"common.xml", "ardupilotmega.xml", "storm32.xml"} <= files
    ids, names, enums = set(), set(), set()
    for name in files:
        root = ET.parse(folder / name).getroot()
        for msg in root.iter("message"):
            ids.add(int(msg.get("id")))
            names.add(msg.get("name"))
        for enum in root.iter("enum"):
            enums.add(enum.get("name"))
    ours = ET.parse(dialect.XML_PATH).getroot()
    assert [i.text for i in ours.findall("include")] == ["common.xml"]
    for msg in ours.iter("message"):
        assert int(msg.get("id")) not in ids and msg.get("name") not in names
        assert 255 < int(msg.get("id")) < 2**24
    for enum in ours.iter("enum"):
        assert enum.get("name") not in enums
    # the allocated ranges of notes/mavlink.md
    fid = dialect.FDID_FAULT_ID
    for lo, hi in ((300, 10000), (10001, 10999), (11000, 11999), (42000, 42999), (60000, 60049)):
        assert not lo <= fid <= hi
    assert fid == dialect.module().MAVLINK_MSG_ID_FDID_FAULT
    assert dialect.module().MAVLink_fdid_fault_message.unpacker.size <= 255


def test_fdid_fault_round_trip_through_a_pymavlink_connection():
    """Outputs packs FDID_FAULT; a ground station's mavutil connection decodes it."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    gcs = dialect.attach(mavutil().mavlink_connection(f"udpin:127.0.0.1:{port}"))
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        out = Outputs(
            dialect.new_mavlink(1, 191),
            [lambda b: sender.sendto(b, ("127.0.0.1", port))],
        )
        ev = Event("fault", 123_456_789, 12.5, 3.25, "prop_loss", (1, 3), 0.97, None, 123_000_000)
        out.event(ev, target_system=1, imu_rate_hz=200.0)
        got = {}
        deadline = time.monotonic() + 5
        while len(got) < 2 and time.monotonic() < deadline:
            m = gcs.recv_match(type=["FDID_FAULT", "STATUSTEXT"], blocking=True, timeout=1)
            if m is not None:
                got[m.get_type()] = m
    finally:
        sender.close()
        gcs.close()
    f = got["FDID_FAULT"]
    assert f.get_srcSystem() == 1 and f.get_srcComponent() == 191
    assert (f.time_usec, f.onset_time_usec) == (123_456_789, 123_000_000)
    assert f.event == dialect.module().FDID_EVENT_FAULT
    assert f.kind == dialect.module().FDID_FAULT_KIND_PROP_LOSS
    assert f.motors == dialect.module().FDID_MOTOR_1 | dialect.module().FDID_MOTOR_3
    assert math.isclose(f.score, 12.5) and math.isclose(f.threshold, 3.25)
    assert math.isclose(f.confidence, 0.97, rel_tol=1e-6) and f.imu_rate == 200.0
    assert f.target_system == 1 and f.event_seq == 1
    assert got["STATUSTEXT"].text == "FDID: PROP LOSS M1+3 (FR,FL) 97%"
    assert got["STATUSTEXT"].severity == 0


def test_missing_values_go_as_nan():
    mav = dialect.new_mavlink(1, 191)
    sent: list[bytes] = []
    Outputs(mav, [sent.append], send_statustext=False).event(Event("clear", 5))
    (m,) = dialect.new_mavlink().parse_buffer(sent[0])
    assert m.event == 3 and m.kind == 0 and m.motors == 0
    assert math.isnan(m.score) and math.isnan(m.confidence) and m.onset_time_usec == 0


def test_dialect_needs_no_environment():
    """The generated module is MAVLink 2 whatever MAVLINK20 says."""
    assert dialect.module().WIRE_PROTOCOL_VERSION == "2.0"
    assert os.environ.get("MAVLINK20") in (None, "1")


def test_fdid_fault_travels_in_a_tunnel():
    """ArduPilot drops message ids it does not know but routes TUNNEL: the daemon sends its
    FDID_FAULT in one too, and fault_from_tunnel gives the same message back."""
    from fdid import dialect

    m = dialect.module()
    mav = dialect.new_mavlink(1, 191)
    fault = m.MAVLink_fdid_fault_message(123, 100, 9.5, 3.0, 0.875, 200.0, 7, 1, 2, 1, 0b101)
    tunnel = dialect.new_mavlink().decode(bytearray(dialect.fault_tunnel(fault, mav).pack(mav)))
    assert tunnel.get_type() == "TUNNEL" and tunnel.payload_type == dialect.TUNNEL_PAYLOAD_TYPE
    assert tunnel.target_system == 0  # a broadcast: routed to every link
    back = dialect.fault_from_tunnel(tunnel)
    assert back.get_type() == "FDID_FAULT" and (back.get_srcSystem(), back.get_srcComponent()) == (
        1,
        191,
    )
    for f in ("time_usec", "onset_time_usec", "score", "threshold", "confidence", "imu_rate",
              "event_seq", "target_system", "event", "kind", "motors"):  # fmt: skip
        assert getattr(back, f) == getattr(fault, f)
    other = m.MAVLink_tunnel_message(0, 0, 5, 3, [1, 2, 3] + [0] * 125)
    assert dialect.fault_from_tunnel(other) is None
