"""What the daemon learnt about its vehicle and stream, kept on disk so that a restart (crash,
``kill -9``, the watchdog) is monitoring again within one window instead of after seconds of
probing: the vehicle's ids and armed/landed state, the IMU source and its rate. Written
atomically (a temporary file renamed over the old), at most every ``every_s``; read back only
when fresh and for the same link."""

from __future__ import annotations

import json
import logging
import os
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)
FORMAT = "fdid-state/1"


@dataclass(frozen=True)
class Learnt:
    """The vehicle and stream as last seen (``wall_time``: Unix seconds when written)."""

    url: str
    system_id: int
    component_id: int
    mav_type: int
    autopilot: int
    armed: bool
    landed_state: int | None
    source: str | None
    rate_hz: float
    wall_time: float


class StateFile:
    """``load`` once at start, ``save`` whenever (it writes only when something changed, and
    at most every ``every_s``)."""

    def __init__(self, path: str | Path, max_age_s: float = 60.0, every_s: float = 1.0) -> None:
        self.path = Path(path)
        self.max_age_s = max_age_s
        self.every_s = every_s
        self._written: dict[str, Any] | None = None
        self._next = 0.0

    def load(self, url: str, now_wall: float) -> Learnt | None:
        """The state written for ``url`` no longer than ``max_age_s`` ago, else None."""
        try:
            raw = json.loads(self.path.read_text())
        except FileNotFoundError:
            return None
        except (OSError, ValueError) as e:
            log.warning("state file %s unreadable (%s): starting afresh", self.path, e)
            return None
        try:
            if raw.pop("format") != FORMAT:
                raise ValueError("another format")
            learnt = Learnt(**raw)
        except (KeyError, TypeError, ValueError) as e:
            log.warning("state file %s not understood (%s): starting afresh", self.path, e)
            return None
        age = now_wall - learnt.wall_time
        if learnt.url != url or not 0 <= age <= self.max_age_s:
            log.info("state file %s is for %s, %.0f s old: not used", self.path, learnt.url, age)
            return None
        return learnt

    def save(self, learnt: Learnt, now: float, force: bool = False) -> bool:
        """Write ``learnt`` if it differs from what was written (``wall_time`` aside) and the
        last write is ``every_s`` old (or ``force``); True when written."""
        d = asdict(learnt)
        key = {k: v for k, v in d.items() if k not in ("wall_time", "rate_hz")}
        key["rate_hz"] = round(d["rate_hz"])
        if key == self._written or (now < self._next and not force):
            return False
        self._next = now + self.every_s
        tmp = None
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=".state.", dir=self.path.parent)
            with os.fdopen(fd, "w") as f:
                json.dump({"format": FORMAT, **d}, f)
            os.replace(tmp, self.path)
        except OSError as e:
            log.warning("cannot write the state file %s: %s", self.path, e)
            if tmp is not None:
                Path(tmp).unlink(missing_ok=True)
            return False
        self._written = key
        return True
