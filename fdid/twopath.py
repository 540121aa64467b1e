"""Two model paths side by side: the motor-outputs bundle while the vehicle's outputs come in, the
IMU-only bundle whenever they do not (issue "Motor outputs"; docs/daemon.md, "Motor outputs").

Both pipelines see every IMU sample, so either can decide at once: the one in use runs its models,
the other only keeps its window filled. The IMU path never waits for the outputs. The outputs
path takes over once its models can run on its outputs (a whole window of them, or the part of
one that :class:`~fdid.pipeline.PipelineConfig` ``partial_window_s`` asks for; so a flapping
stream does not switch back and forth faster than that), deciding at once from the window that
sample completed, and hands back at the first sample whose outputs are missing or stale. Each
change is a :class:`PathChange` for the daemon to say once.
"""

from __future__ import annotations

from dataclasses import dataclass

from fdid.events import Event
from fdid.imu import ImuSample
from fdid.pipeline import Pipeline

IMU, OUTPUTS = "imu", "outputs"
ABSENT_AFTER_S = 2.0  # no outputs this long after the first sample: said once


@dataclass(frozen=True)
class PathChange:
    """The path that decides from ``time_usec`` on, and why (``status``: ``in_use``, ``lost``,
    ``absent``)."""

    time_usec: int
    path: str
    status: str
    reason: str


class TwoPathPipeline:
    """A :class:`Pipeline` look-alike over an IMU-only and a motor-outputs pipeline."""

    def __init__(self, imu: Pipeline, outputs: Pipeline) -> None:
        if imu.needs_outputs or not outputs.needs_outputs:
            raise ValueError("TwoPathPipeline: an IMU-only and a motor-outputs pipeline")
        if imu.rate_hz != outputs.rate_hz:
            raise ValueError("TwoPathPipeline: the two bundles must have the same rate")
        self.imu = imu
        self.outputs = outputs
        self.path = IMU
        self.changes: list[PathChange] = []
        self.counts = {"outputs_missing": 0, "switches": 0}
        self._first_usec: int | None = None
        self._last_usec = 0
        self._absent_said = False
        self._outputs_fed = False  # the outputs pipeline has samples since its last reset
        self._quiet = False  # on the IMU path since a restart, unsaid

    # what the service reads, as of Pipeline
    @property
    def rate_hz(self) -> float:
        return self.imu.rate_hz

    @property
    def window_usec(self) -> int | None:
        """The latest window's end either path has reached."""
        ends = [t for t in (self.imu.window_usec, self.outputs.window_usec) if t is not None]
        return max(ends) if ends else None

    @property
    def window_period_s(self) -> float:
        return self._active.window_period_s

    @property
    def fresh_s(self) -> float:
        return max(self.imu.fresh_s, self.outputs.fresh_s)

    @property
    def channels(self) -> tuple[int, ...]:
        return tuple(sorted(set(self.imu.channels) | set(self.outputs.channels)))

    @property
    def wants_outputs(self) -> bool:
        return True

    @property
    def torque_rate_hz(self) -> float | None:
        """The rate the outputs bundle's torque trigger reads samples at (the IMU's own), which
        the outputs are asked for at; None without one (fdid.torque)."""
        t = self.outputs.bundle.torque
        return None if t is None else t.rate_hz

    @property
    def state(self) -> str:
        return self._active.state

    @property
    def last_score(self) -> float | None:
        return self._active.last_score

    @property
    def stats(self) -> dict[str, int]:
        out = dict(self.imu.stats)
        out.update({f"outputs_{k}": v for k, v in self.outputs.stats.items()})
        out.update(self.counts)
        return out

    @property
    def _active(self) -> Pipeline:
        return self.outputs if self.path == OUTPUTS else self.imu

    def take_changes(self) -> list[PathChange]:
        out, self.changes = self.changes, []
        return out

    def reset(self) -> None:
        self.imu.reset()
        self.outputs.reset()
        self._outputs_fed = False
        if self.path == OUTPUTS:
            # a restart (a take-off, a clock jump): the IMU path decides until the outputs fill
            # a window again, unsaid, since the outputs did not stop; said if they do
            self.path = IMU
            self._quiet = True
        self._first_usec = None

    def push(self, sample: ImuSample, motors: tuple[float, ...] | None = None) -> list[Event]:
        t = self._last_usec = sample.time_usec
        if self._first_usec is None:
            self._first_usec = t
        if motors is None:
            self.counts["outputs_missing"] += 1
            if self.path == OUTPUTS or self._quiet:
                self._switch(IMU, "lost", "motor outputs missing or stale", self.imu, t)
            if self._outputs_fed:
                self.outputs.reset()  # its window would hold a gap
                self._outputs_fed = False
        events = self.imu.push(sample, infer=self.path == IMU)
        if motors is not None:
            self._outputs_fed = True
            events += self.outputs.push(sample, motors, infer=self.path == OUTPUTS)
            if self.path == IMU and self.outputs.ready():
                why = "a whole window" if self.outputs.full() else "the fresh part of a window"
                self._switch(OUTPUTS, "in_use", f"{why} of motor outputs", self.outputs, t)
                events += self.outputs.run_skipped()  # the window it completed, at once
        waited = t - self._first_usec > ABSENT_AFTER_S * 1e6
        if self.path == IMU and not self._absent_said and waited:
            self._absent_said = True
            self.changes.append(PathChange(t, IMU, "absent", "no motor outputs from the vehicle"))
        return events

    def _switch(self, path: str, status: str, reason: str, to: Pipeline, t: int) -> None:
        quiet, self._quiet = self._quiet, False
        self._absent_said = True  # said by this change
        if quiet and path == IMU:  # already deciding since the restart: only say why
            self.changes.append(PathChange(t, path, status, reason))
            return
        self.path = path
        self.counts["switches"] += 1
        to.restart_decision()
        if not quiet:  # back on the outputs after a restart: nothing was said, nothing to say
            self.changes.append(PathChange(t, path, status, reason))
