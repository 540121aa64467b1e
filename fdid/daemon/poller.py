"""Waiting for the links' descriptors: epoll where there is one (Linux), else poll(2).

The descriptors stay registered from one wait to the next and are registered again only when a
link's descriptor changes (a reopen, a TCP peer accepted), instead of being passed in full to the
kernel at every turn of the loop as select(2) needs.
"""

from __future__ import annotations

import logging
import select

log = logging.getLogger(__name__)


class Poller:
    """``watch({fd: owner})`` before each ``wait(timeout_s)``, which returns the readable fds."""

    def __init__(self) -> None:
        self._epoll = select.epoll() if hasattr(select, "epoll") else None
        self._poll = select.poll() if self._epoll is None else None
        self._watched: dict[int, object] = {}

    def watch(self, fds: dict[int, object]) -> None:
        """The descriptors to wait for, each with the object it belongs to (its transport): an
        fd whose owner changed is registered afresh (the number may have been reused)."""
        if fds == self._watched:
            return
        for fd, owner in self._watched.items():
            if fds.get(fd) is not owner:
                self._unregister(fd)
        for fd, owner in fds.items():
            if self._watched.get(fd) is not owner:
                self._register(fd)
        self._watched = dict(fds)

    def wait(self, timeout_s: float) -> list[int]:
        """The watched descriptors that are readable (or in error: reading says why)."""
        if self._epoll is not None:
            return [fd for fd, _ in self._epoll.poll(timeout_s)]
        assert self._poll is not None
        return [fd for fd, _ in self._poll.poll(timeout_s * 1000.0)]

    def _register(self, fd: int) -> None:
        try:
            if self._epoll is not None:
                self._epoll.register(fd, select.EPOLLIN)
            else:
                assert self._poll is not None
                self._poll.register(fd, select.POLLIN)
        except FileExistsError:  # still registered under its old owner: the same open file
            pass
        except OSError as e:  # closed under us: the link is reopened next turn
            log.debug("poller: cannot watch fd %d: %s", fd, e)

    def _unregister(self, fd: int) -> None:
        try:
            if self._epoll is not None:
                self._epoll.unregister(fd)
            else:
                assert self._poll is not None
                self._poll.unregister(fd)
        except (OSError, KeyError) as e:  # closed already (epoll forgets closed files itself)
            log.debug("poller: fd %d: %s", fd, e)

    def close(self) -> None:
        if self._epoll is not None:
            self._epoll.close()
