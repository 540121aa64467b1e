"""The chaos relay: a UDP hop between the simulated vehicle and ``fdid run`` that applies a
:class:`fdid.bench.chaos_disturb.Disturbance` to what the vehicle sends, and optionally signs
the vehicle's frames (MAVLink 2 signing, as a keyed autopilot would).

    vehicle --udpout--> relay.port | relay --> daemon's udpin port
    vehicle <---------- relay      | relay <-- daemon's replies (HEARTBEAT, rate requests, …)

Real sockets on 127.0.0.1, one thread. It notes, per forwarded IMU sample, the flight time and
the wall time it left (for "delay after the stream's return" and the restart row).
"""

from __future__ import annotations

import logging
import select
import socket
import threading
import time
from collections import deque

from fdid.bench.chaos_disturb import Disturbance
from fdid.bench.chaos_frames import HIGHRES_IMU, MAGIC_V2, TIME_FIELDS, Frame, sign

log = logging.getLogger(__name__)
EPOCH_2015_S = 1420070400  # the signing timestamp's epoch
RECENT_PORTS = 128  # senders of from_new_port held open: the last 128 ports are all different


class Relay:
    """Forward ``vehicle -> daemon_port`` through ``disturbance``; replies go back unchanged
    (unless the disturbance cuts the link). ``sign_key``: sign every MAVLink 2 frame of the
    vehicle (not what the disturbance injects)."""

    def __init__(
        self,
        daemon_port: int,
        disturbance: Disturbance | None = None,
        sign_key: bytes | None = None,
        record: bool = True,
    ) -> None:
        self.dest = ("127.0.0.1", daemon_port)
        self.disturbance = disturbance or Disturbance()
        self.sign_key = sign_key
        self.record = record
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.port = int(self.front.getsockname()[1])
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.back.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4 * 1024 * 1024)
        self.vehicle_addr: tuple[str, int] | None = None
        self.boot_usec: int | None = None  # the vehicle time of flight time 0
        self.t_s = 0.0  # flight time of the latest frame that carried a time
        self.counts = {"in": 0, "forwarded": 0, "injected": 0, "new_ports": 0, "back": 0,
                       "back_dropped": 0, "send_errors": 0}  # fmt: skip
        self.ports: set[int] = set()
        # the latest senders stay bound, so the kernel cannot hand one of their ports out again
        self._recent: deque[socket.socket] = deque()
        self.imu_sent: list[tuple[float, float]] = []  # (flight s, wall s) per forwarded sample
        self._stamp = 0
        self._pending: list[bytes] = []
        self._stop = False
        self._thread = threading.Thread(target=self._run, name="chaos-relay", daemon=True)
        self._thread.start()

    # --- Injector ----------------------------------------------------------------------------
    def inject(self, data: bytes) -> None:
        self._pending.append(data)

    def from_new_port(self, data: bytes) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind(("127.0.0.1", 0))
            self.ports.add(int(s.getsockname()[1]))
            s.sendto(data, self.dest)
            self.counts["new_ports"] += 1
        except OSError:
            self.counts["send_errors"] += 1
        self._recent.append(s)
        while len(self._recent) > RECENT_PORTS:
            self._recent.popleft().close()

    # --- the loop ----------------------------------------------------------------------------
    def _send(self, data: bytes) -> None:
        try:
            self.back.sendto(data, self.dest)
        except OSError:  # the daemon not there yet (restart row), a full buffer under a flood
            self.counts["send_errors"] += 1

    def _signed(self, data: bytes) -> bytes:
        if self.sign_key is None or data[0] != MAGIC_V2 or data[2] & 0x01:
            return data
        self._stamp = max(self._stamp + 1, int((time.time() - EPOCH_2015_S) * 100_000))
        return sign(data, self.sign_key, self._stamp)

    def _from_vehicle(self, data: bytes, addr: tuple[str, int]) -> None:
        self.vehicle_addr = addr
        self.counts["in"] += 1
        frame = Frame.parse(data)
        if frame is not None and frame.msgid in TIME_FIELDS:
            t = frame.time_usec
            if t is not None:
                if self.boot_usec is None:
                    self.boot_usec = t
                self.t_s = (t - self.boot_usec) / 1e6
        outs = self.disturbance.vehicle(data, frame, self.t_s, self)
        for out in outs:
            self._send(self._signed(out))
            self.counts["forwarded"] += 1
        if self.record and outs and frame is not None and frame.msgid == HIGHRES_IMU:
            self.imu_sent.append((self.t_s, time.time()))
        pending, self._pending = self._pending, []
        for p in pending:
            self._send(p)
        self.counts["injected"] += len(pending)

    def _run(self) -> None:
        socks = [self.front, self.back]
        while not self._stop:
            try:
                ready, _, _ = select.select(socks, [], [], 0.05)
            except (OSError, ValueError):
                return
            for s in ready:
                try:
                    data, addr = s.recvfrom(65536)
                except OSError:
                    continue
                if s is self.front:
                    self._from_vehicle(data, addr)
                elif self.vehicle_addr is not None:
                    if self.disturbance.back(self.t_s):
                        self.counts["back"] += 1
                        try:
                            self.front.sendto(data, self.vehicle_addr)
                        except OSError:
                            self.counts["send_errors"] += 1
                    else:
                        self.counts["back_dropped"] += 1

    def first_sample_after(self, *, flight_s: float | None = None, wall: float | None = None):
        """(flight s, wall s) of the first IMU sample forwarded at or after a flight time or a
        wall time, or None."""
        for t, w in self.imu_sent:
            if (flight_s is None or t >= flight_s) and (wall is None or w >= wall):
                return t, w
        return None

    def close(self) -> None:
        self._stop = True
        self._thread.join(2.0)
        self.front.close()
        self.back.close()
        while self._recent:
            self._recent.popleft().close()
