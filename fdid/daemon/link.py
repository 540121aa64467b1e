"""Byte transports to MAVLink endpoints, opened from pymavlink connection strings, and a
:class:`Link` that reopens a lost one with exponential back-off.

pymavlink's ``mavutil.mavlink_connection`` opens the endpoint (``udpin:``, ``udpout:``, ``tcp:``,
``tcpin:``, ``udpbcast:``, a serial ``DEVICE[,BAUD]``); the daemon then moves raw bytes itself,
because the frames are found by :mod:`fdid.daemon.framer`, and because pymavlink's own reconnect
paths print to stdout and miss some losses (a ``tcpin:`` peer closing, a vanished serial port).
"""

from __future__ import annotations

import logging
import re
import socket
import time
from collections import OrderedDict, deque
from collections.abc import Callable
from typing import Any, Protocol

from fdid import mav
from fdid.errors import ConfigError, LinkError

log = logging.getLogger(__name__)

_WINDOWS_PORT = re.compile(r"COM[0-9]+", re.IGNORECASE)
_HOST = re.compile(r"[A-Za-z0-9][A-Za-z0-9.\-]*")  # a host name or an IPv4 address
NETWORK_PREFIXES = ("udpin:", "udpout:", "udpbcast:", "udp:", "tcpin:", "tcp:")
_MAX_READS = 256  # datagrams or chunks taken per read() before the loop gets a turn
_CHUNK = 65536


class LinkLost(LinkError):
    """The endpoint went away (peer closed, port vanished); the link should be reopened."""


class Transport(Protocol):
    """What the service needs of an open endpoint."""

    name: str
    datagram: bool  # True: every read is one datagram and frames never span two

    def fileno(self) -> int | None: ...

    def read(self) -> list[bytes]:
        """What has arrived, without blocking; raises :class:`LinkLost`."""
        ...

    def write(self, data: bytes) -> None:
        """Best effort: never blocks and never raises."""
        ...

    def close(self) -> None: ...


def check_url(url: str) -> str:
    """``url`` if it is a connection string the daemon can open, else a ConfigError."""
    if not url or not isinstance(url, str):
        raise ConfigError("connect: empty connection string")
    if url.startswith(NETWORK_PREFIXES):
        rest = url.split(":", 1)[1]
        _host, sep, port = rest.rpartition(":")
        if not sep or not port.isdigit() or not 0 < int(port) < 65536:
            raise ConfigError(f"connection {url!r}: expected {url.split(':')[0]}:HOST:PORT")
        return url
    device, _, baud = url.partition(",")
    if ":" in device and not device.startswith("/"):
        _host, _, port = device.rpartition(":")
        if not baud and _HOST.fullmatch(_host) and port.isdigit() and 0 < int(port) < 65536:
            return url  # HOST:PORT, which pymavlink opens as udpin:HOST:PORT
        raise ConfigError(
            f"connection {url!r}: unknown scheme (udpin:, udpout:, udpbcast:, tcp:, tcpin:, "
            "HOST:PORT, or a serial device like /dev/ttyAMA0,921600)"
        )
    if not (device.startswith("/") or _WINDOWS_PORT.fullmatch(device)):
        raise ConfigError(
            f"connection {url!r}: not a device path, a scheme or HOST:PORT; did you mean "
            f"udpout:{device}:14550 or tcp:{device}:5760 (a network autopilot), "
            "udpin:0.0.0.0:14550 (listen), or /dev/ttyAMA0,921600 (a serial port)?"
        )
    if baud and not baud.isdigit():
        raise ConfigError(f"connection {url!r}: baud rate {baud!r} is not a number")
    return url


class PeerList:
    """The addresses a ``udpin:`` link replies to: only senders of a valid MAVLink frame, at
    most ``max_peers``, the one heard from longest ago dropped first (random datagrams from new
    source ports must not grow the list, nor the cost of every alert)."""

    def __init__(self, max_peers: int = 8) -> None:
        self.max_peers = max(1, max_peers)
        self._peers: OrderedDict[Any, None] = OrderedDict()
        self.dropped = 0

    def heard(self, addr: Any) -> tuple[bool, Any]:
        """``addr`` sent a valid frame: (it is new, the address it pushed out or None)."""
        peers = self._peers
        if addr in peers:
            peers.move_to_end(addr)
            return False, None
        peers[addr] = None
        if len(peers) > self.max_peers:
            old, _ = peers.popitem(last=False)
            self.dropped += 1
            return True, old
        return True, None

    def __iter__(self):
        return iter(self._peers)

    def __len__(self) -> int:
        return len(self._peers)


class MavTransport:
    """One endpoint opened by ``mavutil.mavlink_connection``; raw bytes in and out."""

    def __init__(self, url: str, rcvbuf_bytes: int = 0, max_peers: int = 8) -> None:
        check_url(url)
        self.name = url
        self.peers = PeerList(max_peers)
        self.sources: list[Any] = []  # the sender of each chunk of the last read (udp)
        self.kind = _kind(url)
        self.datagram = self.kind == "udp"
        mavutil = mav.mavutil()
        try:
            self.conn: Any = mavutil.mavlink_connection(
                url, source_system=255, source_component=0, autoreconnect=False, retries=0
            )
        except ImportError as e:
            raise LinkError(f"{url}: serial links need pyserial ({e})") from None
        except ValueError as e:
            raise ConfigError(f"connection {url!r}: {e}") from None
        # OSError (refused, no such device, address in use) goes to the caller, who backs off
        if self.datagram and rcvbuf_bytes:
            try:
                self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf_bytes)
            except OSError as e:
                log.debug("%s: cannot set the receive buffer: %s", url, e)

    def fileno(self) -> int | None:
        if self.kind == "serial":
            return self.conn.port.fileno()
        if self.kind == "tcpin":
            port = self.conn.port
            return port.fileno() if port is not None else self.conn.listen.fileno()
        return self.conn.port.fileno()

    def read(self) -> list[bytes]:
        kind = self.kind
        if kind == "udp":
            return self._read_udp()
        if kind == "serial":
            return self._read_serial()
        if kind == "tcpin" and self.conn.port is None and not self._accept():
            return []
        return self._read_tcp()

    def _read_udp(self) -> list[bytes]:
        """What ``mavudp.recv`` does, minus its per-datagram bookkeeping for known peers: the
        peers are recorded so that ``udpin:`` writes go back to them."""
        out: list[bytes] = []
        conn = self.conn
        recvfrom = conn.port.recvfrom
        sources = self.sources = []
        for _ in range(_MAX_READS):
            try:
                data, addr = recvfrom(_CHUNK)
            except (BlockingIOError, InterruptedError, ConnectionRefusedError):
                break  # nothing more, or a udpout: peer that is not there (yet)
            except OSError as e:
                raise LinkLost(f"{self.name}: {e.strerror or e}") from None
            if conn.broadcast and not conn.udp_server:
                conn.last_address = addr
            sources.append(addr)
            out.append(data)
        return out

    def valid_from(self, index: int) -> None:
        """Chunk ``index`` of the last read held a valid frame: its sender (``udpin:``) becomes
        a peer that alerts and heartbeats go to (see :class:`PeerList`)."""
        conn = self.conn
        if self.kind != "udp" or not conn.udp_server or index >= len(self.sources):
            return
        addr = self.sources[index]
        new, old = self.peers.heard(addr)
        conn.clients_last_alive[addr] = time.time()
        if not new:
            return
        conn.clients.add(addr)
        log.info("%s: peer %s:%s", self.name, *addr[:2])
        if old is not None:
            conn.clients.discard(old)
            conn.clients_last_alive.pop(old, None)
            log.info(
                "%s: peer %s:%s dropped (more than %d; %d dropped so far)",
                self.name,
                *old[:2],
                self.peers.max_peers,
                self.peers.dropped,
            )

    def _read_serial(self) -> list[bytes]:
        port = self.conn.port
        try:
            waiting = port.in_waiting
            data = port.read(max(waiting, 1))
        except Exception as e:  # pyserial raises SerialException, OSError, TypeError
            raise LinkLost(f"{self.name}: serial port lost ({e})") from None
        return [bytes(data)] if data else []

    def _accept(self) -> bool:
        try:
            sock, addr = self.conn.listen.accept()
        except OSError:
            return False
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.conn.port = sock
        log.info("%s: peer %s:%s connected", self.name, *addr[:2])
        return True

    def _read_tcp(self) -> list[bytes]:
        sock = self.conn.port
        out: list[bytes] = []
        for _ in range(_MAX_READS):
            try:
                data = sock.recv(_CHUNK)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as e:
                self._peer_gone(f"{e.strerror or e}")
                break
            if not data:
                self._peer_gone("peer closed the connection")
                break
            out.append(data)
        return out

    def _peer_gone(self, why: str) -> None:
        if self.kind == "tcpin":  # a server keeps listening for the next peer
            try:
                self.conn.port.close()
            finally:
                self.conn.port = None
            log.warning("%s: %s; listening for a new peer", self.name, why)
            return
        raise LinkLost(f"{self.name}: {why}")

    def write(self, data: bytes) -> None:
        conn = self.conn
        try:
            if self.kind == "udp":
                conn.write(data)  # to the peers heard from (udpin:) or the destination
            elif self.kind == "serial":
                conn.port.write(data)
            elif conn.port is not None:
                conn.port.send(data)
        except (BlockingIOError, InterruptedError):
            pass  # a full buffer: the message is dropped, as a radio would
        except Exception as e:  # socket and pyserial errors alike
            log.debug("%s: write failed: %s", self.name, e)

    def close(self) -> None:
        try:
            self.conn.close()
        except Exception as e:  # closing a dead port may fail in many ways
            log.debug("%s: close: %s", self.name, e)


def _kind(url: str) -> str:
    if url.startswith("tcpin:"):
        return "tcpin"
    if url.startswith("tcp:"):
        return "tcp"
    if url.startswith(("udpin:", "udpout:", "udpbcast:", "udp:")):
        return "udp"
    return "serial"


Opener = Callable[[str], Transport]


class Link:
    """A transport that is (re)opened on demand with exponential back-off.

    ``poll(now)`` opens it when due; ``read(now)`` returns the chunks read and turns a loss into
    a scheduled reopen (logged); ``write`` goes nowhere while the link is down.
    """

    def __init__(
        self,
        url: str,
        opener: Opener | None = None,
        min_backoff_s: float = 0.5,
        max_backoff_s: float = 30.0,
        rcvbuf_bytes: int = 0,
        max_peers: int = 8,
    ) -> None:
        self.url = check_url(url) if opener is None else url
        self._opener: Opener = opener or (lambda u: MavTransport(u, rcvbuf_bytes, max_peers))
        self.min_backoff_s = min_backoff_s
        self.max_backoff_s = max_backoff_s
        self.transport: Transport | None = None
        self.backoff_s = min_backoff_s
        self.next_try = 0.0
        self.opens = 0
        self.losses = 0
        self._failing = False
        self._healthy = False  # data arrived since the last open: the back-off starts over

    @property
    def is_open(self) -> bool:
        return self.transport is not None

    @property
    def datagram(self) -> bool:
        return self.transport is not None and self.transport.datagram

    def poll(self, now: float) -> bool:
        """Open the transport if it is closed and a try is due; True when it is open."""
        if self.transport is not None:
            return True
        if now < self.next_try:
            return False
        try:
            self.transport = self._opener(self.url)
        except OSError as e:
            self._schedule(now, f"cannot open ({e.strerror or e})")
            return False
        self.opens += 1
        self._healthy = False
        if self.opens > 1 or self._failing:
            log.warning("link %s: reopened", self.url)
        else:
            log.info("link %s: open", self.url)
        self._failing = False
        return True

    def read(self, now: float) -> list[bytes]:
        if self.transport is None:
            return []
        try:
            chunks = self.transport.read()
        except LinkLost as e:
            self.lost(now, str(e))
            return []
        if chunks and not self._healthy:
            self._healthy = True
            self.backoff_s = self.min_backoff_s
        return chunks

    def write(self, data: bytes) -> None:
        if self.transport is not None:
            self.transport.write(data)

    def valid_from(self, index: int) -> None:
        """Chunk ``index`` of the last read held a valid frame (its sender may be replied to)."""
        valid_from = getattr(self.transport, "valid_from", None)
        if valid_from is not None:
            valid_from(index)

    def fileno(self) -> int | None:
        return self.transport.fileno() if self.transport is not None else None

    def lost(self, now: float, why: str) -> None:
        """Close the transport and schedule a reopen."""
        self.losses += 1
        self.close()
        self._schedule(now, why)

    def _schedule(self, now: float, why: str) -> None:
        delay = self.backoff_s
        self.next_try = now + delay
        self.backoff_s = min(self.max_backoff_s, max(self.min_backoff_s, delay * 2))
        self._failing = True
        log.warning("link %s: %s; retrying in %.1f s", self.url, why, delay)

    def close(self) -> None:
        if self.transport is not None:
            transport, self.transport = self.transport, None
            transport.close()


class FakeTransport:
    """An in-memory transport for unit tests: ``inbox`` is read, ``sent`` collects writes;
    ``lose`` makes the next read raise :class:`LinkLost`."""

    def __init__(self, name: str = "fake", datagram: bool = True) -> None:
        self.name = name
        self.datagram = datagram
        self.inbox: deque[bytes] = deque()
        self.sent: list[bytes] = []
        self.lose: str | None = None
        self.closed = False

    def fileno(self) -> int | None:
        return None

    def read(self) -> list[bytes]:
        if self.lose:
            why, self.lose = self.lose, None
            raise LinkLost(why)
        out = list(self.inbox)
        self.inbox.clear()
        return out

    def write(self, data: bytes) -> None:
        self.sent.append(bytes(data))

    def close(self) -> None:
        self.closed = True
