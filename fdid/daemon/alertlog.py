"""The alert log: JSON Lines, one event a line, appended, flushed and fsynced as it happens, so a
``kill -9`` loses at most the line being written; reopened on SIGHUP for logrotate."""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import TextIO

from fdid.errors import FdidError
from fdid.events import Event

log = logging.getLogger(__name__)


class AlertLog:
    """Append-only JSON Lines file of :class:`fdid.events.Event` objects."""

    def __init__(self, path: str | Path, fsync: bool = True) -> None:
        self.path = Path(path)
        self.fsync = fsync
        self._f: TextIO | None = None
        self.written = 0
        self.open()

    def open(self) -> None:
        """Open (creating) for appending; a torn last line from a crash is ended first."""
        try:
            f = open(self.path, "a+", encoding="utf-8")  # noqa: SIM115 - kept open, see close()
        except OSError as e:
            raise FdidError(f"alert log {self.path}: cannot open ({e.strerror})") from None
        if f.tell() > 0:
            with open(self.path, "rb") as rb:
                rb.seek(-1, os.SEEK_END)
                torn = rb.read(1) != b"\n"
            if torn:
                f.write("\n")
                f.flush()
        self._f = f

    def write(self, event: Event) -> None:
        """One line, written in one call, flushed and (by default) fsynced."""
        self.write_line(event.to_json())

    def write_line(self, line: str) -> None:
        f = self._f
        if f is None:
            return
        try:
            f.write(line + "\n")
            f.flush()
            if self.fsync:
                os.fsync(f.fileno())
        except OSError as e:
            log.error("alert log %s: write failed (%s)", self.path, e.strerror)
            return
        self.written += 1

    def reopen(self) -> None:
        """Close and open again by name (after logrotate moved the file away)."""
        self.close()
        try:
            self.open()
        except FdidError as e:
            log.error("%s", e)
            return
        log.info("alert log %s: reopened", self.path)

    def close(self) -> None:
        if self._f is not None:
            f, self._f = self._f, None
            try:
                f.flush()
                os.fsync(f.fileno())
            except OSError:
                pass
            f.close()
