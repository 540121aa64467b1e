"""The daemon's main loop and message handling, shared by ``fdid run`` (a live link) and
``fdid replay`` (a recorded tlog fed through :meth:`Service.handle_bytes` with its timestamps).

Bytes → CRC-checked frames (:mod:`fdid.daemon.framer`) → only the messages the daemon acts on are
decoded: the vehicle's HEARTBEAT and EXTENDED_SYS_STATE and COMMAND_ACK by pymavlink, the chosen
IMU message by :class:`fdid.imu.FrameImuDecoder` straight from the frame's bytes (the numbers of
:func:`fdid.imu.decode_imu`, without pymavlink's message objects) into a sample for
``Pipeline.push``. The pipeline's events are forwarded (alert log, STATUSTEXT, FDID_FAULT) only
while the stream is fast enough and, by default, while the vehicle is armed and airborne. Bad
input is counted and logged at a limited rate; it never raises out of here.
"""

from __future__ import annotations

import dataclasses
import logging
import struct
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Protocol

from fdid import dialect
from fdid import timeguard as tg
from fdid.daemon import seqlanes as sl
from fdid.daemon import signing as sg
from fdid.daemon import vehicle as vmod
from fdid.daemon.alertlog import AlertLog
from fdid.daemon.config import DaemonConfig
from fdid.daemon.framer import Frame, FrameScanner
from fdid.daemon.link import Link
from fdid.daemon.motorfeed import MAV_DATA_STREAM_RC_CHANNELS, MotorFeed
from fdid.daemon.notify import Notifier
from fdid.daemon.outputs import (
    MAV_STATE_ACTIVE,
    MAV_STATE_CRITICAL,
    MAV_STATE_STANDBY,
    Outputs,
    statustext,
)
from fdid.daemon.pacer import ReadPacer
from fdid.daemon.poller import Poller
from fdid.daemon.statefile import Learnt, StateFile
from fdid.daemon.vehicle import ImuSelector, StreamMonitor, VehicleTracker
from fdid.events import Event
from fdid.imu import IMU_MSG_IDS, FrameImuDecoder, ImuDecodeError, ImuSample
from fdid.motor_outputs import ACTUATOR_OUTPUT_STATUS_ID as ACTUATOR_OUTPUT_STATUS
from fdid.motor_outputs import OUTPUT_MESSAGES as OUTPUT_IDS
from fdid.motor_outputs import SERVO_OUTPUT_RAW_ID as SERVO_OUTPUT_RAW

log = logging.getLogger(__name__)

HEARTBEAT, COMMAND_ACK, EXTENDED_SYS_STATE, STATUSTEXT = 0, 77, 245, 253
# why an event was not forwarded at once; those in WAIT_FOR wait that long to be decided again
CHECKING_REASON = "stream not yet trusted"
TOO_SLOW_REASON = "stream too slow"
NOT_AIRBORNE_REASON = "not armed and airborne"
NOT_FORWARDED_REASON = "its event was not forwarded"
# not airborne is not waited on: spool-up and handling on the ground are what it keeps out,
# and the pipeline starts afresh at take-off, so a fault that persists is found again
WAIT_FOR = {CHECKING_REASON: 5.0}
MAX_WAITING = 64
RESTORE_CONFIRM_S = 5.0  # a restored vehicle not heard from in this long is forgotten
RESTORED_CHECK_S = 0.25  # after a restart the stream is trusted this soon (its rate was known)
TIME_WORDS = {
    tg.REBOOT: "went back (vehicle reboot)",
    tg.STEP_BACK: "stepped back",
    tg.STEP_FORWARD: "stepped forward",
    tg.DUPLICATE: "repeated (duplicate time_usec)",
    tg.LATE: "out of order (older than the last)",
    tg.OUTLIERS: "off the stream's time (stray frames)",
}
REFUSAL_TEXT_S = 2.0  # a vehicle STATUSTEXT this soon after a refused rate request gives why
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_DATA_STREAM_RAW_SENSORS = 1
MAV_RESULT_ACCEPTED = 0
HOLD_MAX_S = 0.01  # an IMU sample waits at most this long (wall) for the outputs stamped with it
TICK_S = 0.05  # timers (heartbeat, rate checks, watchdog, status) run at most this often
STATUS_REFRESH_S = 5.0  # STATUS= with only a new rate figure is sent at most this often
ACK_TIMEOUT_S = 1.5
REQUEST_EVERY_S = 10.0  # rate requests are repeated at most this often
IMU_NAMES = {v: k for k, v in IMU_MSG_IDS.items()}
# the counters that mean something was wrong with the input
BAD_COUNTERS = (
    "bad_crc",
    "unknown_id",
    "bad_header",
    "truncated",
    "junk_bytes",
    "imu_rejected",
    "imu_other_system",
    "imu_other_component",
    "decode_errors",
    "mavlink1_dropped",
    "outputs_rejected",
    "outputs_other_system",
)


class PipelineLike(Protocol):
    """What the service needs of :class:`fdid.pipeline.Pipeline`."""

    @property
    def rate_hz(self) -> float: ...

    @property
    def state(self) -> str: ...

    @property
    def stats(self) -> dict[str, int]: ...

    @property
    def window_usec(self) -> int | None: ...  # the latest window's end reached

    @property
    def window_period_s(self) -> float: ...  # vehicle seconds between two windows

    def push(self, sample: ImuSample) -> list[Event]: ...

    def reset(self) -> None: ...


class State(StrEnum):
    """The daemon's states, as ``STATUS=`` shows them."""

    WAITING_LINK = "waiting for link"
    WAITING_VEHICLE = "waiting for vehicle"
    WAITING_IMU = "waiting for IMU"
    MONITORING = "monitoring"
    ALERT = "alert"
    TOO_SLOW = "stream too slow"
    STOPPED = "stopped"


@dataclass
class RunFlags:
    """Set by signal handlers, acted on by the main loop."""

    stop: bool = False
    reopen_log: bool = False


class Service:
    """One watched link: message handling (:meth:`handle_bytes`), timers (:meth:`tick`) and the
    live main loop (:meth:`run`)."""

    def __init__(
        self,
        config: DaemonConfig,
        pipeline: PipelineLike,
        link: Link | None = None,
        alert_links: list[Link] | None = None,
        alert_log: AlertLog | None = None,
        notifier: Notifier | None = None,
        event_sink: Callable[[Event], None] | None = None,
        wall_clock: Callable[[], float] = time.time,
        state_file: StateFile | None = None,
    ) -> None:
        cfg = config
        self.cfg = cfg
        self.pipeline = pipeline
        self.link = link
        self.alert_links = list(alert_links or [])
        self.alert_log = alert_log
        self.notifier = notifier or Notifier({})
        self.event_sink = event_sink
        self.wall_clock = wall_clock
        self.state_file = state_file
        self._restored_at: float | None = None  # a restart took up the state file then
        self.scanner = FrameScanner(accept_mavlink1=True)
        self.accept_mavlink1 = cfg.accept_mavlink1
        self._decoder = dialect.new_mavlink()
        # the sensors the models read: only those can reject a sample
        self._imu_decoder = FrameImuDecoder(
            dialect.module().mavlink_map, getattr(pipeline, "channels", None)
        )
        self._suspect_said: set[str] = set()
        self._mav_error = dialect.module().MAVError
        own_sys = cfg.own_system_id if isinstance(cfg.own_system_id, int) else 1
        sinks = [lk.write for lk in ([link] if link else []) + self.alert_links]
        self.outputs = Outputs(
            dialect.new_mavlink(own_sys, cfg.own_component_id),
            sinks,
            send_statustext=cfg.statustext,
            send_fdid_fault=cfg.fdid_fault,
            send_fault_tunnel=cfg.fdid_fault_tunnel,
        )
        wanted = cfg.system_id if isinstance(cfg.system_id, int) else None
        self.tracker = VehicleTracker(wanted, (own_sys, cfg.own_component_id))
        self.selector = ImuSelector(cfg.imu_source, cfg.source_probe_s)
        self.min_rate_hz = cfg.min_rate(pipeline.rate_hz)
        # the motor outputs, where a bundle reads them (fdid.twopath)
        self.motor_feed: MotorFeed | None = None
        if getattr(pipeline, "wants_outputs", False) and cfg.motor_outputs_use:
            torque_hz = getattr(pipeline, "torque_rate_hz", None)  # outputs at the IMU's rate
            self.motor_feed = MotorFeed(cfg, pipeline.rate_hz, torque_hz)
        self.outputs_path: dict[str, Any] = {}  # the latest path change said (status, path)
        # the latest IMU sample while the outputs stamped with its time may still come (they
        # follow it on the link): paired and run once they are in (_release_held)
        self._held: ImuSample | None = None
        self._held_at = 0.0
        # an event after a gap waits for as much of the returned stream as the first window
        # after a gap reads (fdid.pipeline.PipelineConfig), at the rate the models need
        self.stream = StreamMonitor(
            self.min_rate_hz,
            cfg.rate_window_s,
            cfg.rate_grace_s,
            cfg.imu_timeout_s,
            provisional_s=float(getattr(pipeline, "fresh_s", 0.1)),
        )
        self.counts: Counter[str] = Counter()
        self.events: list[Event] = []  # everything forwarded, in order
        self.withheld: Counter[str] = Counter()  # events written withheld, per reason
        self._waiting: deque[tuple[Event, str, float]] = deque()  # (event, reason, since)
        self._last_withheld = ""
        self._now = 0.0  # the time of the input being handled
        self.time_guard: tg.TimeGuard[ImuSample] = tg.TimeGuard()
        self.signer: sg.SignatureCheck | None = None
        if cfg.signing_key_file:
            key = sg.load_key(cfg.signing_key_file)
            stamp = sg.timestamp_now(wall_clock())
            self.signer = sg.SignatureCheck(key, cfg.signing_require, stamp)
            sg.sign_outgoing(self.outputs.mav, key, cfg.signing_link_id, stamp)
            self.outputs.signing_clock = lambda: sg.timestamp_now(self.wall_clock())
        self.lanes = sl.SeqLanes()
        self.scanner.on_unchecked = self._unchecked_seq
        self._held_frames: list[tuple[Frame, float]] = []  # while a lane is in doubt
        self._conflict_said = False
        self._order_said: set[str] = set()
        self._time_said: set[str] = set()
        self.state = State.WAITING_LINK if link is not None else State.WAITING_VEHICLE
        self.last_time_usec = 0
        self._imu_id: int | None = None
        self._imu_ids = frozenset(IMU_MSG_IDS.values())
        self._flying = False
        self._alert_open = False
        self._alert_text = ""
        self._ready = False
        self._next_tick = 0.0
        self._next_heartbeat = 0.0
        self._next_bad_log = 0.0
        self._bad_logged: dict[str, int] = dict.fromkeys(BAD_COUNTERS, 0)
        self._first_bad: set[str] = set()
        self._pending_ack: tuple[float, str] | None = None
        self._refused_until = 0.0  # a vehicle STATUSTEXT before this says why a rate was refused
        self.refusal_reason = ""
        self._next_request = 0.0
        self._next_error_log = 0.0
        self._status_words = ""
        self._poller: Poller | None = None  # the live loop's, made by run()
        self.pacer = ReadPacer() if cfg.pace_reads else None  # the live loop's wake-ups
        self._next_status = 0.0

    # --- input -------------------------------------------------------------------------------
    def handle_bytes(self, data: bytes, now: float, datagram: bool = True) -> None:
        """Everything received in one read (one datagram, or a chunk of a stream)."""
        for frame in self.scanner.feed(data, datagram):
            self.handle_frame(frame, now)

    def handle_frame(self, f: Frame, now: float) -> None:
        self._now = now
        if self.signer is not None:
            why = self.signer.check(f.data, f.mavlink1)
            if why is not None:
                self.counts[why] += 1
                self._first_bad_note(why, f"message id {f.msg_id} from system {f.system_id}")
                return
        if f.mavlink1 and not self.accept_mavlink1:
            self.counts["mavlink1_dropped"] += 1
            return
        v = self.tracker.vehicle
        if v is not None and f.system_id == v.system_id and f.component_id == v.component_id:
            lane = self.lanes.frame(
                f.data[2] if f.mavlink1 else f.data[4], f.msg_id in self._imu_ids
            )
            self._settle_held(lane)
            if lane != sl.MAIN and not self._on_lane(lane, f, now):
                return
        self._dispatch(f, now)

    def _dispatch(self, f: Frame, now: float) -> None:
        """One frame, to what acts on its message."""
        mid = f.msg_id
        if mid == self._imu_id:
            v = self.tracker.vehicle
            if v is None:
                self.counts["imu_before_vehicle"] += 1
            elif f.system_id != v.system_id:
                self.counts["imu_other_system"] += 1
            elif f.component_id != v.component_id:
                self.counts["imu_other_component"] += 1
            else:
                self._on_imu(f, now)
            return
        if mid in self._imu_ids:
            v = self.tracker.vehicle
            if v is None:
                self.counts["imu_before_vehicle"] += 1
            elif f.system_id == v.system_id and f.component_id == v.component_id:
                self.selector.saw(IMU_NAMES[mid])  # a source to fall back on
                self.counts["imu_unused"] += 1
            else:
                self.counts["imu_other_system"] += 1
            return
        if mid == HEARTBEAT:
            msg = self._decode(f)
            if msg is not None:
                self._on_heartbeat(msg, now)
        elif mid == EXTENDED_SYS_STATE:
            msg = self._decode(f)
            if msg is not None:
                self.tracker.on_extended_sys_state(msg)
                self._update_flying(now)
        elif mid == COMMAND_ACK:
            msg = self._decode(f)
            if msg is not None:
                self._on_command_ack(msg, now)
        elif mid in OUTPUT_IDS and self.motor_feed is not None:
            self._on_outputs(f)
        elif mid == STATUSTEXT and now < self._refused_until:
            msg = self._decode(f)
            if msg is not None:
                self._on_refusal_text(msg)
        else:
            self.counts["other"] += 1

    def _on_outputs(self, f: Frame) -> None:
        """A motor-output message: the watched vehicle's go to the feed, others are counted."""
        v = self.tracker.vehicle
        if v is None:
            self.counts["outputs_before_vehicle"] += 1
            return
        if f.system_id != v.system_id or f.component_id != v.component_id:
            self.counts["outputs_other_system"] += 1
            return
        if self.motor_feed is None:
            return
        try:
            why = self.motor_feed.push_frame(f.msg_id, f.data, f.mavlink1)
        except (struct.error, ValueError, TypeError) as e:
            self.counts["decode_errors"] += 1
            self._first_bad_note("decode_errors", str(e))
            return
        if why is not None:
            self.counts["outputs_rejected"] += 1
            self._first_bad_note("outputs_rejected", why)
        elif self._held is not None and self.motor_feed.covers(self._held.time_usec):
            self._release_held()

    def _on_path_changes(self) -> None:
        """Which models decide, said once per change: log, STATUSTEXT, a ``stream`` event."""
        for c in self.pipeline.take_changes():
            feed = self.motor_feed
            detail = {
                "status": c.status,
                "path": c.path,
                "reason": c.reason,
                "source": feed.source if feed else None,
                "rate_hz": round(feed.rate_hz, 1) if feed else 0.0,
                "required_hz": round(feed.min_rate_hz, 1) if feed else 0.0,
            }
            self.outputs_path = detail
            if c.path == "outputs":
                log.info("motor outputs in use (%s at %.0f Hz): the outputs models decide",
                         detail["source"], detail["rate_hz"])  # fmt: skip
            else:
                log.warning("%s: the IMU-only models decide", c.reason)
            self.emit(Event("stream", c.time_usec, detail={"status": "outputs", "outputs": detail}))

    def _decode(self, f: Frame) -> Any:
        try:
            return self._decoder.decode(bytearray(f.data))
        except (self._mav_error, struct.error, ValueError, TypeError) as e:
            self.counts["decode_errors"] += 1
            self._first_bad_note("decode_errors", str(e))
            return None

    def _on_imu(self, f: Frame, now: float) -> None:
        try:
            sample = self._imu_decoder.decode(f.data, f.msg_id, f.mavlink1)
        except ImuDecodeError as e:
            self.counts["imu_rejected"] += 1
            self._first_bad_note("imu_rejected", str(e))
            if self.selector.rejected(now, str(e)):
                self._fall_back(now)
            return
        except (struct.error, ValueError, TypeError) as e:
            self.counts["decode_errors"] += 1
            self._first_bad_note("decode_errors", str(e))
            return
        finally:
            if self._imu_decoder.suspect:
                self._note_suspect()
        if sample is None:
            return
        self.selector.accepted()
        self.counts["imu"] += 1
        self.stream.sample(now)
        verdict = self.time_guard.push(sample.time_usec, now, sample)
        self._release_held()  # a newer IMU sample: the held one's outputs are what they will be
        if verdict.what != tg.PASS:
            self._on_time_verdict(verdict)
        feed = self.motor_feed
        for s in verdict.samples:
            self.last_time_usec = s.time_usec
            if feed is None:
                events = self.pipeline.push(s)
                if events:
                    self._on_pipeline_events(events)
                continue
            self._release_held()  # an earlier sample of the same verdict
            if feed.live(s.time_usec) and not feed.covers(s.time_usec):
                self._held, self._held_at = s, now
            else:
                self._push_paired(s)

    def _push_paired(self, s: ImuSample) -> None:
        """One IMU sample into both model paths, with the outputs paired with it now."""
        feed = self.motor_feed
        events = self.pipeline.push(s, None if feed is None else feed.at(s.time_usec))
        if self.pipeline.changes:
            self._on_path_changes()
        if events:
            self._on_pipeline_events(events)

    def _release_held(self) -> None:
        """The IMU sample held for its outputs goes to the models (docs/daemon.md, "Pairing"):
        once the outputs stamped at or after it are in, the next IMU sample comes, the pipeline
        restarts, or ``HOLD_MAX_S`` has passed."""
        s, self._held = self._held, None
        if s is not None:
            self._push_paired(s)

    def _on_time_verdict(self, v: tg.Verdict[ImuSample]) -> None:
        """A sample whose time did not continue the stream: counted; each kind said once (a
        jump each time), as a log line and a ``stream`` event; a jump restarts the pipeline."""
        what = v.what
        if what == tg.HELD:
            return
        if what in tg.JUMPS:
            jump_s = (v.to_usec - v.from_usec) / 1e6
            log.warning(
                "IMU time %s: %.6f s → %.6f s (%+.3f s), confirmed by %d samples: "
                "the pipeline restarts",
                TIME_WORDS[what],
                v.from_usec / 1e6,
                v.to_usec / 1e6,
                jump_s,
                len(v.samples),
            )
            self.pipeline.reset()  # the held sample went in before the verdict (_on_imu)
            if self.motor_feed is not None:
                self.motor_feed.reset()
            self._alert_open = False
            detail = {"status": "clock", "reason": what, "jump_s": round(jump_s, 6)}
            self.emit(Event("stream", v.to_usec, detail=detail))
            return
        if what in self._time_said:
            return
        self._time_said.add(what)
        log.warning(
            "IMU samples %s (first at %.6f s): dropped and counted, the stream goes on",
            TIME_WORDS[what],
            self.last_time_usec / 1e6,
        )
        detail = {"status": "clock", "reason": what}
        self.emit(Event("stream", self.last_time_usec, detail=detail))

    def restore(self, now: float) -> bool:
        """After a restart: take up the vehicle, its IMU source and whether it flies from the
        state file (fresh, same link), so monitoring starts with the first samples instead of
        after the source probe, the rate check and the landed-state wait."""
        if self.state_file is None or self.link is None:
            return False
        learnt = self.state_file.load(self.link.url, self.wall_clock())
        if learnt is None:
            return False
        cfg = self.cfg
        if isinstance(cfg.system_id, int) and cfg.system_id != learnt.system_id:
            return False
        v = vmod.Vehicle(
            learnt.system_id,
            learnt.component_id,
            learnt.mav_type,
            learnt.autopilot,
            learnt.armed,
            learnt.landed_state,
            now,
            now - 60.0,  # picked long ago: no wait for a landed state
        )
        self.tracker.vehicle = v
        if not isinstance(cfg.own_system_id, int):
            self.outputs.mav.srcSystem = v.system_id
            self.tracker.own_ids = (v.system_id, cfg.own_component_id)
        self.selector.start(now)
        source = learnt.source if cfg.imu_source in ("auto", learnt.source) else None
        if source is not None:
            self.selector.source = source
            self._choose(source)
            self.stream.check_s = min(self.stream.check_s, RESTORED_CHECK_S)
        self._restored_at = now
        log.warning(
            "restart: vehicle %d (%s, %s, %s at %.0f Hz) taken up from %s, written %.1f s ago",
            v.system_id,
            "armed" if v.armed else "disarmed",
            f"landed state {v.landed_state}",
            source or "IMU source to be chosen",
            learnt.rate_hz,
            self.state_file.path,
            self.wall_clock() - learnt.wall_time,
        )
        self._update_flying(now)
        return True

    def _forget_restored(self) -> None:
        """The restored vehicle said nothing since the restart: start as if afresh."""
        v = self.tracker.vehicle
        log.warning(
            "vehicle %s not heard from since the restart: forgetting it",
            v.system_id if v else "?",
        )
        self._restored_at = None
        self.tracker.vehicle = None
        self.selector = ImuSelector(self.cfg.imu_source, self.cfg.source_probe_s)
        self._imu_id = None
        self._update_flying(self._now)

    def _save_state(self, now: float) -> None:
        v = self.tracker.vehicle
        if self.state_file is None or self.link is None or v is None:
            return
        learnt = Learnt(
            self.link.url,
            v.system_id,
            v.component_id,
            v.mav_type,
            v.autopilot,
            v.armed,
            v.landed_state,
            self.selector.source,
            self.stream.last_rate,
            self.wall_clock(),
        )
        self.state_file.save(learnt, now)

    def _on_heartbeat(self, msg: Any, now: float) -> None:
        v = self.tracker.vehicle
        if (
            self._restored_at is not None
            and v is not None
            and (msg.get_srcSystem(), msg.get_srcComponent()) == (v.system_id, v.component_id)
        ):
            self._restored_at = None  # heard from: the restored vehicle is confirmed
        if self.tracker.on_heartbeat(msg, now):
            v = self.tracker.vehicle
            assert v is not None
            if not isinstance(self.cfg.own_system_id, int):
                self.outputs.mav.srcSystem = v.system_id
                self.tracker.own_ids = (v.system_id, self.cfg.own_component_id)
            self.selector.start(now)
            if self.selector.source is not None:
                self._choose(self.selector.source)
        self._update_flying(now)

    def _update_flying(self, now: float) -> None:
        v = self.tracker.vehicle
        flying = v is not None and v.flying(now)
        if flying != self._flying:
            self._flying = flying
            if flying:
                log.info("vehicle armed and airborne: the pipeline starts afresh, alerts are on")
                self._release_held()
                self.pipeline.reset()
                self._alert_open = False
            elif self.cfg.alert_only_airborne:
                log.info("vehicle on the ground or disarmed: alerts are held")

    def _unchecked_seq(self, system_id: int, component_id: int, seq: int) -> None:
        """A frame the scanner skipped (an id the daemon does not use): its number still moves
        the vehicle's sequence lanes."""
        if self.signer is not None and self.signer.require:
            return  # not checked, so not believed: with signing, sequences do not matter
        v = self.tracker.vehicle
        if v is not None and system_id == v.system_id and component_id == v.component_id:
            self._settle_held(self.lanes.frame(seq))

    def _settle_held(self, lane: str) -> None:
        """Frames held while it was not known whose they were: the vehicle's when its lane
        switched (used now, in order), another sender's when the vehicle's lane went on."""
        if not self._held_frames or lane not in (sl.MAIN, sl.SWITCHED):
            return
        held, self._held_frames = self._held_frames, []
        if lane == sl.MAIN:
            self.counts["frames_other_sender"] += len(held)
            return
        for hf, t in held:
            self._dispatch(hf, t)

    def _on_lane(self, lane: str, f: Frame, now: float) -> bool:
        """A frame of the vehicle's ids that is not the next of its sequence: True to use it
        now. Frames held while it is not known whose they are go through first on a switch."""
        if lane == sl.HOLD:
            self._held_frames.append((f, now))
            return False
        if lane == sl.SWITCHED:
            log.info(
                "vehicle %d's MAVLink sequence went on from another number (a restart, a "
                "change in what it sends): following it",
                self.tracker.vehicle.system_id if self.tracker.vehicle else 0,
            )
            return True
        if lane in (sl.DUPLICATE, sl.LATE):
            key = "frame_duplicates" if lane == sl.DUPLICATE else "frames_late"
            self.counts[key] += 1
            if lane not in self._order_said:
                self._order_said.add(lane)
                what = "received twice" if lane == sl.DUPLICATE else "out of order"
                log.warning("vehicle frames %s: dropped and counted (%s)", what, key)
                detail = {"status": "order", "reason": f"frames {what}"}
                self.emit(Event("stream", self.last_time_usec, detail=detail))
            return False
        if lane == sl.AMBIGUOUS:
            self.counts["frames_ambiguous"] += 1
            return False
        self.counts["frames_other_sender"] += 1
        if self.lanes.conflict and not self._conflict_said:
            self._conflict_said = True
            v = self.tracker.vehicle
            who = f"system {v.system_id} component {v.component_id}" if v else "?"
            log.error(
                "two senders claim %s (their MAVLink sequences interleave): the frames of the "
                "one that came later are ignored; require signing to shut it out",
                who,
            )
            detail = {"status": "conflict", "reason": f"two senders claim {who}"}
            self.emit(Event("stream", self.last_time_usec, detail=detail))
        return False

    def _on_refusal_text(self, msg: Any) -> None:
        """The vehicle's STATUSTEXT right after it refused a rate: its reason, logged once (e.g.
        ArduPilot's "Requested rate too fast. Increase SCHED_LOOP_RATE")."""
        v = self.tracker.vehicle
        if v is None or msg.get_srcSystem() != v.system_id:
            return
        self._refused_until = 0.0
        text = str(msg.text).rstrip("\x00").strip()
        self.refusal_reason = text
        log.warning(
            "vehicle %d says: %r; taking the IMU rate it gives (monitoring if at least %.0f Hz)",
            v.system_id,
            text,
            self.min_rate_hz,
        )

    def _on_command_ack(self, msg: Any, now: float) -> None:
        v = self.tracker.vehicle
        if v is None or msg.get_srcSystem() != v.system_id or self._pending_ack is None:
            return
        if msg.command != MAV_CMD_SET_MESSAGE_INTERVAL:
            return
        name = self._pending_ack[1]
        self._pending_ack = None
        if msg.result == MAV_RESULT_ACCEPTED:
            log.info("vehicle %d accepted the %s rate request", v.system_id, name)
        else:
            log.warning(
                "vehicle %d refused SET_MESSAGE_INTERVAL for %s at %g Hz (MAV_RESULT %d); "
                "trying REQUEST_DATA_STREAM",
                v.system_id,
                name,
                self.pipeline.rate_hz,
                msg.result,
            )
            self.counts["rate_refused"] += 1
            self._refused_until = now + REFUSAL_TEXT_S
            self._request_data_stream()

    @property
    def suspect_fields(self) -> list[str]:
        """The fields the models do not read that looked wrong (e.g. "HIGHRES_IMU magnetic
        field")."""
        return list(self._imu_decoder.suspect_notes)

    def _note_suspect(self) -> None:
        """Fields the models do not read that look wrong: counted, each kind said once."""
        dec = self._imu_decoder
        for name, n in dec.suspect.items():
            self.counts["imu_suspect"] += n
            if name not in self._suspect_said:
                self._suspect_said.add(name)
                log.warning(
                    "%s (not read by the models: samples kept; further ones counted as "
                    "imu_suspect)",
                    dec.suspect_notes[name],
                )
        dec.suspect.clear()

    def _fall_back(self, now: float) -> None:
        """The chosen IMU message keeps being rejected: watch the next one the vehicle sends,
        said once (log, STATUSTEXT, a ``stream`` event)."""
        old = self.selector.source
        new = self.selector.fall_back()
        reason = self.selector.reject_note
        if new is None:
            if not self.selector.exhausted_said:
                self.selector.exhausted_said = True
                log.error(
                    "%s keeps being rejected (%s) and the vehicle sends no other IMU message: "
                    "NOT monitoring",
                    old,
                    reason,
                )
            return
        log.error("%s keeps being rejected (%s): monitoring %s instead", old, reason, new)
        self._choose(new)
        detail = {"status": "source_changed", "source": new, "from": old, "reason": reason}
        self.emit(Event("stream", self.last_time_usec, detail=detail))

    def _first_bad_note(self, kind: str, detail: str) -> None:
        if kind not in self._first_bad:
            self._first_bad.add(kind)
            log.warning("bad input (%s, first of its kind): %s", kind, detail)

    # --- decisions ---------------------------------------------------------------------------
    @property
    def alerts_enabled(self) -> bool:
        """Pipeline events are forwarded: the stream is fast enough, and the vehicle flies
        (unless ``alert_only_airborne`` is off)."""
        return self._withhold_reason(self._now) is None

    def _withhold_reason(self, now: float) -> str | None:
        """Why an event cannot be forwarded now (None: it can). Reasons in :data:`WAIT_FOR`
        may pass: such an event waits and is decided again."""
        st = self.stream.status
        if st != vmod.OK and not (st == vmod.CHECKING and self.stream.provisional_ok(now)):
            return TOO_SLOW_REASON if st == vmod.TOO_SLOW else CHECKING_REASON
        if self.cfg.alert_only_airborne and not self._flying:
            return NOT_AIRBORNE_REASON
        return None

    def _on_pipeline_events(self, events: list[Event]) -> None:
        if self._waiting:
            self._release_waiting(self._now)
        for ev in events:
            if self._waiting:  # keep the order: after the ones already waiting
                self._wait(ev, self._waiting[-1][1])
                continue
            self._decide(ev, self._now)

    def _decide(self, ev: Event, now: float, since: float | None = None) -> bool:
        """Forward ``ev``, let it wait, or write it withheld. False when it waits."""
        if ev.event == "clear" and not self._alert_open:
            # it ends an event that was withheld (or none): withheld as that one was
            self._withhold(ev, self._last_withheld or NOT_FORWARDED_REASON)
            return True
        reason = None if ev.event == "clear" else self._withhold_reason(now)
        if reason is None:
            if since is not None:
                ev = dataclasses.replace(
                    ev, detail={**ev.detail, "delayed_s": round(now - since, 3)}
                )
            self._alert_open = ev.event != "clear"
            self._last_withheld = ""
            self.emit(ev)
            return True
        if reason in WAIT_FOR and (since is None or now - since < WAIT_FOR[reason]):
            if since is None:
                self._wait(ev, reason, now)
            return False
        self._withhold(ev, reason)
        return True

    def _wait(self, ev: Event, reason: str, now: float | None = None) -> None:
        if len(self._waiting) >= MAX_WAITING:
            old, why, _ = self._waiting.popleft()
            self._withhold(old, why)
        self._waiting.append((ev, reason, self._now if now is None else now))
        self.counts["events_waited"] += 1
        log.info("event waits (%s): %s", reason, ev.to_json())

    def _release_waiting(self, now: float) -> None:
        """Decide again the events that wait, oldest first; stop at the first that still must."""
        while self._waiting:
            ev, _, since = self._waiting[0]
            if not self._decide(ev, now, since):
                return
            self._waiting.popleft()

    def _withhold(self, ev: Event, reason: str) -> None:
        """Not sent to the vehicle or the ground: written to the alert log (and ``replay
        --json``) with why, counted per reason."""
        self._last_withheld = reason
        ev = dataclasses.replace(ev, detail={**ev.detail, "withheld": reason})
        if ev.wall_time is None:
            ev = dataclasses.replace(ev, wall_time=self.wall_clock())
        self.counts["events_held"] += 1
        self.withheld[reason] += 1
        if self.alert_log is not None:
            self.alert_log.write(ev)
        log.info("withheld (%s): %s", reason, ev.to_json())
        if self.event_sink is not None:
            self.event_sink(ev)

    def emit(self, ev: Event) -> Event:
        """Forward one event: STATUSTEXT and FDID_FAULT on every link first (the alert log's
        fsync takes milliseconds, tens on an SD card), then the alert log, then the log."""
        if ev.wall_time is None:
            ev = dataclasses.replace(ev, wall_time=self.wall_clock())
        v = self.tracker.vehicle
        self.outputs.event(ev, v.system_id if v else 0, self.stream.last_rate or None)
        if self.alert_log is not None:
            self.alert_log.write(ev)
        severity, text = statustext(ev)
        if ev.event in ("anomaly", "fault"):
            self._alert_text = text
        log.warning("%s (severity %d) %s", text, severity, ev.to_json())
        self.events.append(ev)
        self.counts["events"] += 1
        if self.event_sink is not None:
            self.event_sink(ev)
        return ev

    def _stream_event(self, status: str) -> None:
        src = self.selector.source
        detail: dict[str, Any] = {
            "status": status,
            "source": src,
            "rate_hz": round(self.stream.last_rate, 2),
            "required_hz": round(self.min_rate_hz, 2),
            "model_rate_hz": self.pipeline.rate_hz,
        }
        if self.refusal_reason and status == "too_slow":
            detail["vehicle_says"] = self.refusal_reason
        self.emit(Event("stream", self.last_time_usec, detail=detail))

    def _choose(self, name: str) -> None:
        self._imu_id = IMU_MSG_IDS[name]
        # from now on the scanner need not CRC-check (or return) frames of other ids
        used = (HEARTBEAT, COMMAND_ACK, EXTENDED_SYS_STATE, STATUSTEXT, self._imu_id)
        if self.motor_feed is not None:
            used += tuple(OUTPUT_IDS)
        self.scanner.used_ids = frozenset(used)
        v = self.tracker.vehicle
        log.info(
            "IMU source: %s from vehicle %s (seen: %s)",
            name,
            v.system_id if v else "?",
            ", ".join(f"{k} {n}" for k, n in self.selector.seen.items()) or "none yet",
        )

    def _request_rate(self, name: str, now: float) -> None:
        v = self.tracker.vehicle
        if v is None or self.link is None or not self.cfg.request_rate:
            return
        if now < self._next_request:
            log.debug("rate request for %s skipped: one was sent less than %g s ago", name,
                      REQUEST_EVERY_S)  # fmt: skip
            return
        self._next_request = now + REQUEST_EVERY_S
        interval_us = 1e6 / self.pipeline.rate_hz
        buf = self.outputs.command_long(
            (v.system_id, v.component_id),
            MAV_CMD_SET_MESSAGE_INTERVAL,
            IMU_MSG_IDS[name],
            interval_us,
        )
        self.link.write(buf)
        self.counts["rate_requests"] += 1
        self._pending_ack = (now + ACK_TIMEOUT_S, name)
        log.info(
            "asking vehicle %d for %s at %g Hz (MAV_CMD_SET_MESSAGE_INTERVAL)",
            v.system_id,
            name,
            self.pipeline.rate_hz,
        )

    def _request_data_stream(self) -> None:
        v = self.tracker.vehicle
        if v is None or self.link is None:
            return
        buf = self.outputs.request_data_stream(
            (v.system_id, v.component_id),
            MAV_DATA_STREAM_RAW_SENSORS,
            round(self.pipeline.rate_hz),
        )
        self.link.write(buf)
        self.counts["rate_requests"] += 1

    # --- timers ------------------------------------------------------------------------------
    def tick(self, now: float) -> None:
        """Heartbeat, source choice, rate checks, counters, state; cheap when nothing is due."""
        if self._held is not None and now - self._held_at >= HOLD_MAX_S:
            self._release_held()  # its outputs did not come, nor did another IMU sample
        if now < self._next_tick:
            return
        self._next_tick = now + TICK_S
        if self.cfg.heartbeat_hz > 0 and now >= self._next_heartbeat and self.link is not None:
            self._next_heartbeat = now + 1.0 / self.cfg.heartbeat_hz
            self.outputs.heartbeat(self._system_status())
        if self._restored_at is not None and now - self._restored_at > RESTORE_CONFIRM_S:
            self._forget_restored()
        if self.tracker.vehicle is not None:
            self._update_flying(now)
            self._save_state(now)
            action = self.selector.poll(now)
            if action is not None:
                what, name = action
                if what == "choose":
                    self._choose(name)
                else:
                    log.info("no IMU message from the vehicle yet: requesting %s", name)
                    self._request_rate(name, now)
        if self._imu_id is not None:
            for action in self.stream.poll(now):
                self._on_stream_action(action, now)
            self._poll_outputs(now)
        if self._waiting:
            self._release_waiting(now)
        if self._pending_ack is not None and now >= self._pending_ack[0]:
            log.info("no COMMAND_ACK for the rate request: trying REQUEST_DATA_STREAM")
            self._pending_ack = None
            self._request_data_stream()
        if self.signer is not None:
            self.signer.tick(sg.timestamp_now(self.wall_clock()))
        self._log_bad(now)
        self._update_state(now)
        self.notifier.watchdog(now)

    def _poll_outputs(self, now: float) -> None:
        """Ask for the motor outputs at the model's rate while they are missing or slow (after
        the IMU's own request is answered: a COMMAND_ACK does not say which message it is for)."""
        feed = self.motor_feed
        v = self.tracker.vehicle
        if feed is None or v is None or self.link is None or not self.cfg.motor_outputs_request:
            return
        if feed.rate_hz >= feed.request_min_hz:
            feed.satisfied()
            return
        if self._pending_ack is not None or self.counts["imu"] == 0 or not feed.should_request(now):
            return
        msg_id = (
            ACTUATOR_OUTPUT_STATUS if feed.source == "ACTUATOR_OUTPUT_STATUS" else SERVO_OUTPUT_RAW
        )
        target = (v.system_id, v.component_id)
        interval_us = 1e6 / feed.want_hz
        self.link.write(
            self.outputs.command_long(target, MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us)
        )
        rate = round(feed.want_hz)
        self.link.write(self.outputs.request_data_stream(target, MAV_DATA_STREAM_RC_CHANNELS, rate))
        self.counts["output_requests"] += 1
        log.info(
            "motor outputs at %.1f Hz; asking vehicle %d for %s at %g Hz",
            feed.rate_hz,
            v.system_id,
            OUTPUT_IDS[msg_id],
            feed.want_hz,
        )

    def _on_stream_action(self, action: str, now: float) -> None:
        src, rate = self.selector.source, self.stream.last_rate
        if action == "request":
            log.info(
                "%s arrives at %.1f Hz; the model needs %g Hz (at least %.0f Hz)",
                src,
                rate,
                self.pipeline.rate_hz,
                self.min_rate_hz,
            )
            if src is not None:
                self._request_rate(src, now)
        elif action == "ok":
            log.info("monitoring %s at %.0f Hz", src, rate)
        elif action == "too_slow":
            log.error(
                "%s stays at %.1f Hz, below the %.0f Hz the model needs: NOT monitoring",
                src,
                rate,
                self.min_rate_hz,
            )
            self._stream_event("too_slow")
        elif action == "lost":
            log.error("%s stream lost: NOT monitoring", src)
            self._stream_event("lost")
        elif action == "resumed":
            log.warning("%s at %.0f Hz again: monitoring", src, rate)
            self._stream_event("resumed")

    def bad_counts(self) -> dict[str, int]:
        """The bad-input counters (framer and message level) and MAVLink 1 frames, since the
        start."""
        st = self.scanner.stats
        out = {k: getattr(st, k) for k in ("bad_crc", "unknown_id", "bad_header", "truncated")}
        out["junk_bytes"] = st.junk_bytes
        for k in BAD_COUNTERS[5:]:
            out[k] = self.counts[k]
        for k in (sg.UNSIGNED, sg.BAD_SIGNATURE, sg.REPLAYED, sg.STALE):
            out[k] = self.counts[k]
        out["frames_other_sender"] = self.counts["frames_other_sender"]
        out["frame_duplicates"] = self.counts["frame_duplicates"]
        out["frames_late"] = self.counts["frames_late"]
        g = self.time_guard.counts
        out["imu_time_duplicate"] = g[tg.DUPLICATE]
        out["imu_time_late"] = g[tg.LATE]
        out["imu_time_outliers"] = g[tg.OUTLIERS]
        out["mavlink1"] = st.mavlink1
        return out

    def _log_bad(self, now: float) -> None:
        if now < self._next_bad_log:
            return
        counts = self.bad_counts()
        mavlink1 = counts.pop("mavlink1")
        if mavlink1 and "mavlink1" not in self._first_bad:
            self._first_bad.add("mavlink1")
            log.info(
                "MAVLink 1 frames on the link: %s (counted)",
                "decoded" if self.accept_mavlink1 else "dropped (accept_mavlink1: false)",
            )
        logged = self._bad_logged
        diff = {k: v - logged.get(k, 0) for k, v in counts.items() if v != logged.get(k, 0)}
        if diff:
            self._next_bad_log = now + self.cfg.stats_log_s
            self._bad_logged = counts
            log.warning(
                "bad input ignored since the last report: %s",
                ", ".join(f"{k} +{v}" for k, v in diff.items()),
            )

    def _system_status(self) -> int:
        if self.state == State.ALERT:
            return MAV_STATE_CRITICAL
        if self.state == State.MONITORING:
            return MAV_STATE_ACTIVE
        return MAV_STATE_STANDBY

    def _update_state(self, now: float) -> None:
        """The state, and ``STATUS=`` for systemd: at once when the state or the words change,
        at most every ``STATUS_REFRESH_S`` when only the measured rate does (it changes with
        every tick, and each STATUS= is a datagram to systemd)."""
        v = self.tracker.vehicle
        src, rate = self.selector.source, self.stream.last_rate
        figure = ""  # the measured rate; RATE in ``text`` stands for it
        if self.link is not None and not self.link.is_open:
            state, text = State.WAITING_LINK, f"waiting for link {self.link.url}"
        elif v is None:
            state = State.WAITING_VEHICLE
            text = "waiting for a vehicle heartbeat" + (
                f" from system {self.tracker.wanted}" if self.tracker.wanted else ""
            )
        elif self._imu_id is None or self.stream.status in (vmod.NONE, vmod.CHECKING):
            state, text = State.WAITING_IMU, f"waiting for IMU from vehicle {v.system_id}"
        elif self.stream.status == vmod.REQUESTED:
            state, figure = State.WAITING_IMU, f"{rate:.1f}"
            text = f"waiting for IMU: {src} at RATE Hz, requested {self.pipeline.rate_hz:g} Hz"
        elif self.stream.status == vmod.TOO_SLOW:
            state, figure = State.TOO_SLOW, f"{rate:.1f}"
            text = f"stream too slow: {src} at RATE Hz, need {self.min_rate_hz:.0f} Hz"
        elif self._alert_open:
            state, text = State.ALERT, f"alert: {self._alert_text}"
        else:
            state, figure = State.MONITORING, f"{rate:.0f}"
            where = "flying" if self._flying else "on the ground"
            held = " (alerts held)" if self.cfg.alert_only_airborne and not self._flying else ""
            text = f"monitoring {src} at RATE Hz, vehicle {v.system_id} {where}{held}"
        if state != self.state:
            log.info("state: %s", state.value)
            self.state = state
        if text != self._status_words or now >= self._next_status:
            self._status_words = text
            self._next_status = now + STATUS_REFRESH_S
            self.notifier.status(text.replace("RATE", figure, 1) if figure else text)

    # --- the live loop -----------------------------------------------------------------------
    def run(self, flags: RunFlags, clock: Callable[[], float] = time.monotonic) -> int:
        """Serve until ``flags.stop``; then close everything in order. Returns the exit code."""
        links = ([self.link] if self.link else []) + self.alert_links
        self.restore(clock())
        try:
            while not flags.stop:
                if flags.reopen_log:
                    flags.reopen_log = False
                    if self.alert_log is not None:
                        self.alert_log.reopen()
                now = clock()
                for lk in links:
                    if lk.poll(now) and lk is self.link and not self._ready:
                        self._ready = True
                        self.scanner.reset()
                        self._update_state(now)
                        self.notifier.ready(f"link {lk.url} open, models loaded")
                self._wait_and_read(links, clock)
                self.tick(clock())
        finally:
            self.close()
        return 0

    def _wait_and_read(self, links: list[Link], clock: Callable[[], float]) -> None:
        fds: dict[int, Link] = {}
        for lk in links:
            fd = lk.fileno()
            if fd is not None:
                fds[fd] = lk
        # TICK_S, not up to the next tick: while data flows the timers run on its wake-ups
        # (late by a gap between datagrams at most), and a timer wake-up between two bursts of
        # IMU costs a context switch
        timeout = HOLD_MAX_S if self._held is not None else TICK_S
        pacer = self.pacer if self._held is None else None
        if pacer is not None and fds:
            pause = pacer.sleep_s(clock())
            if pause > 0:  # until the next window's data should be here (fdid.daemon.pacer)
                time.sleep(pause)
        waited_from = clock()
        if fds:
            if self._poller is None:
                self._poller = Poller()
            self._poller.watch({fd: lk.transport for fd, lk in fds.items()})
            try:
                readable = self._poller.wait(timeout)
            except OSError as e:  # a descriptor closed under us: reopen next turn
                log.debug("poll: %s", e)
                readable = []
        else:
            time.sleep(timeout)
            readable = []
        now = clock()
        chunks_read = 0
        for fd in readable:
            lk = fds.get(fd)
            if lk is None:
                continue
            chunks = lk.read(now)
            if lk is not self.link:
                self.counts["alert_link_bytes"] += sum(len(c) for c in chunks)
                continue
            chunks_read += len(chunks)
            datagram = lk.datagram
            stats = self.scanner.stats
            for i, chunk in enumerate(chunks):
                frames = stats.frames
                try:
                    self.handle_bytes(chunk, now, datagram)
                    if datagram and stats.frames > frames:  # a CRC-checked frame
                        lk.valid_from(i)  # only a sender of a valid frame is replied to
                except Exception:  # a bug must not take the watch down; it is logged
                    self.counts["internal_errors"] += 1
                    if now >= self._next_error_log:
                        self._next_error_log = now + self.cfg.stats_log_s
                        log.exception("internal error while handling input (continuing)")
            if not lk.is_open:
                self.scanner.reset()
        if self.pacer is not None and chunks_read:
            p = self.pipeline
            self.pacer.done(now, now - waited_from, p.window_usec, p.window_period_s, chunks_read)

    def close(self) -> None:
        """Flush and close: alert log, links, notifier; log a summary."""
        self.state = State.STOPPED
        self.notifier.stopping()
        if self.alert_log is not None:
            self.alert_log.close()
        for lk in ([self.link] if self.link else []) + self.alert_links:
            lk.close()
        self.notifier.close()
        if self._poller is not None:
            self._poller.close()
        ps = getattr(self.pipeline, "stats", {})

        def both(key: str) -> int:  # the IMU path's and the outputs path's (fdid.twopath)
            return int(ps.get(key, 0)) + int(ps.get(f"outputs_{key}", 0))

        log.info(
            "stopped: %d IMU samples, %d events, %d frames (and %d of unused ids, not CRC-checked)"
            "; %d windows, %d classified (%d calm by the gate); bad input %s",
            self.counts["imu"],
            self.counts["events"],
            self.scanner.stats.frames,
            self.scanner.stats.unchecked,
            both("windows"),
            both("classified"),
            both("calm"),
            {k: v for k, v in self.bad_counts().items() if v} or "none",
        )
        if self.pacer is not None and self.pacer.counts["windows"]:
            pc = self.pacer.counts  # fdid.daemon.pacer: how the live loop woke
            log.info(
                "reads paced to the windows: %d windows, %d slept towards, %d woke too early, "
                "%d waited for (probes)",
                pc["windows"], pc["slept"], pc["missed"], pc["probes"],
            )  # fmt: skip
