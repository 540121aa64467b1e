"""Links over real sockets and a pseudo-terminal: reading, writing back, a peer that drops, a
serial port that vanishes, and the back-off between reopen attempts."""

from __future__ import annotations

import logging
import os
import socket
import time

import pytest

from fdid.daemon.link import FakeTransport, Link, LinkLost, MavTransport, PeerList


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def read_until(link: Link, want: int, timeout: float = 3.0) -> bytes:
    got = b""
    deadline = time.monotonic() + timeout
    while len(got) < want and time.monotonic() < deadline:
        got += b"".join(link.read(time.monotonic()))
        time.sleep(0.005)
    return got


def test_udpin_reads_datagrams_and_answers_the_peer():
    port = free_port(socket.SOCK_DGRAM)
    link = Link(f"udpin:127.0.0.1:{port}")
    assert link.poll(0.0) and link.datagram
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.settimeout(2)
    try:
        peer.sendto(b"one", ("127.0.0.1", port))
        peer.sendto(b"two", ("127.0.0.1", port))
        deadline = time.monotonic() + 2
        chunks: list[bytes] = []
        while len(chunks) < 2 and time.monotonic() < deadline:
            chunks += link.read(time.monotonic())
        assert chunks == [b"one", b"two"]  # one chunk per datagram
        link.write(b"nothing")  # not a MAVLink frame: the sender is not replied to
        link.valid_from(1)  # ... until the service finds a valid frame in what it sent
        link.write(b"back")
        assert peer.recv(100) == b"back"
    finally:
        peer.close()
        link.close()


def test_peer_list_keeps_the_most_recent_senders():
    peers = PeerList(3)
    assert [peers.heard(a) for a in "abc"] == [(True, None)] * 3
    assert peers.heard("a") == (False, None)  # heard again: now the most recent
    assert peers.heard("d") == (True, "b")  # b was heard longest ago
    assert list(peers) == ["c", "a", "d"] and peers.dropped == 1


def test_random_datagrams_from_new_ports_do_not_become_peers():
    """Random bytes from a new source port each time once grew the reply list without bound
    (16,000 peers in 12 s, every alert sent to each); only a valid frame's sender is a peer."""
    from fdid.daemon.config import DaemonConfig
    from fdid.daemon.service import Service
    from fdid.daemon.testing import FakePipeline, VehiclePacker

    port = free_port(socket.SOCK_DGRAM)
    link = Link(f"udpin:127.0.0.1:{port}", max_peers=4)
    svc = Service(DaemonConfig(connect=link.url, heartbeat_hz=0), FakePipeline(), link)
    link.poll(0.0)
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(60)]
    v = VehiclePacker()
    try:
        rng = __import__("random").Random(1)
        for s in socks[:50]:  # garbage, each from its own port
            s.sendto(bytes(rng.randrange(256) for _ in range(40)), ("127.0.0.1", port))
        for s in socks[50:]:  # ten valid senders: the last four are kept
            s.sendto(v.heartbeat(), ("127.0.0.1", port))
            time.sleep(0.002)
        deadline = time.monotonic() + 3
        while svc.scanner.stats.frames < 10 and time.monotonic() < deadline:
            svc._wait_and_read([link], time.monotonic)
        peers = link.transport.peers
        assert svc.scanner.stats.frames == 10
        assert len(peers) == 4 and peers.dropped == 6
        assert {p[1] for p in peers} == {s.getsockname()[1] for s in socks[56:]}
        assert link.transport.conn.clients == set(peers)
    finally:
        for s in socks:
            s.close()
        link.close()


def test_tcpin_peer_drops_and_a_new_one_connects(caplog: pytest.LogCaptureFixture):
    port = free_port()
    link = Link(f"tcpin:127.0.0.1:{port}")
    assert link.poll(0.0)
    try:
        for round_ in range(2):
            with socket.create_connection(("127.0.0.1", port), timeout=2) as peer:
                peer.sendall(b"hello %d" % round_)
                assert read_until(link, 7) == b"hello %d" % round_
                link.write(b"ack")
                assert peer.recv(3) == b"ack"
            with caplog.at_level(logging.WARNING):
                deadline = time.monotonic() + 2
                while "listening for a new peer" not in caplog.text:
                    assert time.monotonic() < deadline
                    link.read(time.monotonic())
            assert link.is_open  # a server keeps listening
            caplog.clear()
    finally:
        link.close()


def test_tcp_client_reopens_with_backoff(caplog: pytest.LogCaptureFixture):
    port = free_port()
    link = Link(f"tcp:127.0.0.1:{port}", min_backoff_s=0.05, max_backoff_s=0.2)
    caplog.set_level(logging.INFO, logger="fdid.daemon.link")
    # nobody listens: each failed try doubles the wait, up to the maximum
    now = 0.0
    waits = []
    for _ in range(4):
        assert not link.poll(now)
        waits.append(round(link.next_try - now, 3))
        now = link.next_try
    assert waits == [0.05, 0.1, 0.2, 0.2]
    assert "cannot open" in caplog.text and "retrying in" in caplog.text
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    server.bind(("127.0.0.1", port))
    server.listen(1)
    server.settimeout(2)
    try:
        assert link.poll(now)
        assert "reopened" in caplog.text
        conn, _ = server.accept()
        conn.sendall(b"data")
        assert read_until(link, 4) == b"data"
        assert link.backoff_s == 0.05  # data arrived: the back-off starts over
        conn.close()  # the peer drops
        deadline = time.monotonic() + 2
        while link.is_open:
            assert time.monotonic() < deadline
            link.read(time.monotonic())
        assert link.losses == 1 and "peer closed the connection" in caplog.text
        time.sleep(0.06)
        assert link.poll(time.monotonic())  # the server is still there: reopened
        conn2, _ = server.accept()
        conn2.close()
    finally:
        server.close()
        link.close()


def test_serial_port_that_vanishes(caplog: pytest.LogCaptureFixture):
    pytest.importorskip("serial", reason="serial links need pyserial")
    master, slave = os.openpty()
    name = os.ttyname(slave)
    os.close(slave)
    link = Link(f"{name},115200", min_backoff_s=0.05)
    try:
        assert link.poll(0.0) and not link.datagram
        os.write(master, b"\xfd\x09serial")
        assert read_until(link, 8) == b"\xfd\x09serial"
        caplog.set_level(logging.WARNING, logger="fdid.daemon.link")
        os.close(master)  # the USB adapter is pulled
        master = -1
        deadline = time.monotonic() + 2
        while link.is_open:
            assert time.monotonic() < deadline
            link.read(time.monotonic())
        assert "serial port lost" in caplog.text
        time.sleep(0.06)
        assert not link.poll(time.monotonic())  # the device is gone: back off and retry
        assert "cannot open" in caplog.text
    finally:
        if master >= 0:
            os.close(master)
        link.close()


def test_fake_transport_loss_schedules_a_reopen():
    t = FakeTransport()
    link = Link("fake", opener=lambda url: t, min_backoff_s=1.0)
    assert link.poll(0.0)
    t.inbox.append(b"x")
    assert link.read(0.1) == [b"x"]
    t.lose = "gone"
    assert link.read(0.2) == [] and not link.is_open and t.closed
    assert not link.poll(0.5) and link.poll(1.3)


def test_transport_raises_linklost_directly():
    t = FakeTransport()
    t.lose = "x"
    with pytest.raises(LinkLost):
        t.read()


def test_refused_udpout_is_not_fatal():
    port = free_port(socket.SOCK_DGRAM)
    tr = MavTransport(f"udpout:127.0.0.1:{port}")
    try:
        tr.write(b"nobody there")
        time.sleep(0.05)
        assert tr.read() == []  # ECONNREFUSED is not a lost link
    finally:
        tr.close()
