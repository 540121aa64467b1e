"""The main loop's poller: readable descriptors come back, a descriptor number reused by a new
socket (a reopened link) is watched again, a closed one is forgotten."""

from __future__ import annotations

import socket

from fdid.daemon.poller import Poller


def _udp() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s


def test_readable_and_reused_descriptors():
    p = Poller()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    a, b = _udp(), _udp()
    try:
        p.watch({a.fileno(): a, b.fileno(): b})
        assert p.wait(0.01) == []
        tx.sendto(b"x", b.getsockname())
        assert p.wait(1.0) == [b.fileno()]
        b.recv(10)
        fd = a.fileno()
        a.close()  # the link is lost; its number comes back for the reopened socket
        c = _udp()
        assert c.fileno() == fd
        p.watch({c.fileno(): c, b.fileno(): b})
        tx.sendto(b"y", c.getsockname())
        assert p.wait(1.0) == [fd]
        c.close()
        p.watch({b.fileno(): b})
        assert p.wait(0.01) == []
    finally:
        for s in (a, b, tx):
            s.close()
        p.close()
