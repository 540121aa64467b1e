"""A bound on the daemon's log: at most ``per_s`` lines a second (a burst of ``burst``), the rest
dropped and counted, their number said in the next line that goes through. Alerts (WARNING and
above from the service) are never the ones a flood of input crowds out: ERROR and above always
pass, and each level has its own budget."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable


class RateLimit(logging.Filter):
    """A token bucket per level band (below WARNING, WARNING), ERROR and above unlimited."""

    def __init__(
        self, per_s: float = 20.0, burst: int = 50, clock: Callable[[], float] = time.monotonic
    ) -> None:
        super().__init__()
        self.per_s = per_s
        self.burst = burst
        self.clock = clock
        self._tokens = {"info": float(burst), "warning": float(burst)}
        self._last = {"info": clock(), "warning": clock()}
        self.dropped = {"info": 0, "warning": 0}

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno >= logging.ERROR:
            return True
        band = "warning" if record.levelno >= logging.WARNING else "info"
        now = self.clock()
        tokens = min(self.burst, self._tokens[band] + (now - self._last[band]) * self.per_s)
        self._last[band] = now
        if tokens < 1.0:
            self._tokens[band] = tokens
            self.dropped[band] += 1
            return False
        self._tokens[band] = tokens - 1.0
        n = self.dropped[band]
        if n:
            self.dropped[band] = 0
            record.msg = f"{record.msg} [{n} log lines dropped before this: over {self.per_s:g}/s]"
        return True


def install(per_s: float = 20.0, burst: int = 50) -> RateLimit:
    """Put the bound on every handler of the root logger (``fdid run`` calls it once)."""
    limit = RateLimit(per_s, burst)
    for handler in logging.getLogger().handlers:
        handler.addFilter(limit)
    return limit
