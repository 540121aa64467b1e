"""The daemon's configuration: defaults in code, a YAML file over them, command-line flags over
both. An unknown key or a value of the wrong type is a one-line :class:`ConfigError` naming it."""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fdid.errors import ConfigError
from fdid.imu import IMU_SOURCES

MAV_COMP_ID_ONBOARD_COMPUTER = 191
AUTO = "auto"


@dataclass
class DaemonConfig:
    """Every setting of ``fdid run`` (``fdid replay`` uses some); see systemd/fdid.yaml."""

    connect: str | None = None  # pymavlink connection string of the autopilot link
    models: str | None = None  # model bundle folder; None: the shipped models/
    alert_log: str | None = AUTO  # JSON Lines file; auto: $STATE_DIRECTORY or cwd; None: off
    # what was learnt about the vehicle, for a fast restart; auto: $STATE_DIRECTORY/state.json
    # under systemd, else off; None: off
    state_file: str | None = AUTO
    state_max_age_s: float = 60.0  # an older state file is not used
    alerts_to: list[str] = field(default_factory=list)  # more endpoints that get every alert
    system_id: int | str = AUTO  # the vehicle to watch; auto: the first autopilot heartbeat
    imu_source: str = AUTO  # auto or one of fdid.imu.IMU_SOURCES
    alert_only_airborne: bool = True  # hold alerts unless armed and airborne
    ort_threads: int = 1  # ONNX Runtime intra-op threads
    model_gate: bool = True  # skip the models on windows the bundle's gate finds calm
    own_system_id: int | str = AUTO  # our MAVLink system id; auto: the vehicle's (1 before)
    own_component_id: int = MAV_COMP_ID_ONBOARD_COMPUTER
    heartbeat_hz: float = 1.0  # our own HEARTBEAT; 0: none
    statustext: bool = True  # send STATUSTEXT for events
    fdid_fault_tunnel: bool = True  # ... and FDID_FAULT again in a TUNNEL, which autopilots route
    fdid_fault: bool = True  # send FDID_FAULT for events
    request_rate: bool = True  # ask for the model's IMU rate with SET_MESSAGE_INTERVAL
    min_imu_rate_hz: float | str = AUTO  # slower is "too slow"; auto: 0.9 × the model's rate
    rate_window_s: float = 2.0  # the received IMU rate is measured over this window
    rate_grace_s: float = 3.0  # how long a rate request may take before "too slow" is said
    imu_timeout_s: float = 1.0  # no IMU sample for this long: the stream is lost
    source_probe_s: float = 1.0  # auto source: how long to watch what the vehicle sends
    accept_mavlink1: bool = True  # decode MAVLink 1 frames (counted); false: drop them
    reconnect_min_s: float = 0.5  # first back-off after a lost link
    reconnect_max_s: float = 30.0  # longest back-off
    udp_rcvbuf_bytes: int = 4 * 1024 * 1024  # socket receive buffer (absorbs bursts and floods)
    pace_reads: bool = True  # sleep between the models' windows, read what came meanwhile
    max_peers: int = 8  # udpin: senders of a valid frame replied to (the least recent dropped)
    # MAVLink 2 signing (YAML: a ``signing:`` mapping with key_file, require, link_id)
    signing_key_file: str | None = None  # 32 bytes or 64 hex digits, readable by its owner only
    signing_require: bool = False  # drop unsigned and badly signed frames
    signing_link_id: int = 1  # the link id of what we sign
    # the vehicle's motor outputs (YAML: a ``motor_outputs:`` mapping with use, channels,
    # pwm_min_us, pwm_max_us, stale_s, request): the outputs bundle decides while they come in
    motor_outputs_use: bool = True  # false: the IMU-only bundle always, outputs ignored
    motor_outputs_channels: list[int] = field(default_factory=lambda: [1, 2, 3, 4])  # motors 1-4
    motor_outputs_pwm_min_us: float = 1000.0  # the ESCs' range (MOT_PWM_MIN / PWM_MAIN_MINn)
    motor_outputs_pwm_max_us: float = 2000.0
    motor_outputs_stale_s: float = 0.1  # outputs older than this at an IMU sample: missing
    motor_outputs_request: bool = True  # ask for SERVO_OUTPUT_RAW at the model's IMU rate
    stats_log_s: float = 10.0  # bad-input counters are logged at most this often
    log_lines_per_s: float = 20.0  # the daemon's log lines a second, beyond a burst; 0: no bound

    def validate(self) -> DaemonConfig:
        """Check values across keys; returns self."""
        _check_id("system_id", self.system_id)
        _check_id("own_system_id", self.own_system_id)
        _check_id("own_component_id", self.own_component_id)
        if self.imu_source != AUTO and self.imu_source not in IMU_SOURCES:
            raise ConfigError(
                f"imu_source: {self.imu_source!r} is not one of auto, {', '.join(IMU_SOURCES)}"
            )
        if self.signing_require and not self.signing_key_file:
            raise ConfigError("signing.require: needs signing.key_file")
        if not 0 <= self.signing_link_id <= 255:
            raise ConfigError(f"signing.link_id: {self.signing_link_id} is not in 0..255")
        if self.max_peers < 1:
            raise ConfigError(f"max_peers: {self.max_peers} must be at least 1")
        if self.ort_threads < 1:
            raise ConfigError(f"ort_threads: {self.ort_threads} must be at least 1")
        if isinstance(self.min_imu_rate_hz, str):
            if self.min_imu_rate_hz != AUTO:
                raise ConfigError(f"min_imu_rate_hz: {self.min_imu_rate_hz!r} is not auto or Hz")
        elif self.min_imu_rate_hz < 0:
            raise ConfigError("min_imu_rate_hz: must not be negative")
        for key in (
            "heartbeat_hz",
            "rate_grace_s",
            "reconnect_min_s",
            "stats_log_s",
            "log_lines_per_s",
        ):
            if getattr(self, key) < 0:
                raise ConfigError(f"{key}: must not be negative")
        for key in (
            "rate_window_s",
            "imu_timeout_s",
            "source_probe_s",
            "reconnect_max_s",
            "state_max_age_s",
        ):
            if getattr(self, key) <= 0:
                raise ConfigError(f"{key}: must be positive")
        if not self.motor_outputs_pwm_max_us > self.motor_outputs_pwm_min_us:
            raise ConfigError("motor_outputs.pwm_max_us: must be above pwm_min_us")
        ch = self.motor_outputs_channels
        if len(ch) != 4 or len(set(ch)) != 4 or not all(1 <= c <= 32 for c in ch):
            raise ConfigError(
                f"motor_outputs.channels: {ch!r} must name four different outputs 1..32, "
                "the outputs of motors 1, 2, 3, 4"
            )
        if not 0 < self.motor_outputs_stale_s <= 1.0:
            raise ConfigError("motor_outputs.stale_s: must be in (0, 1] s")
        if self.reconnect_max_s < self.reconnect_min_s:
            raise ConfigError("reconnect_max_s: must not be below reconnect_min_s")
        return self

    def min_rate(self, model_rate_hz: float) -> float:
        """The slowest acceptable IMU rate for a model running at ``model_rate_hz``."""
        if isinstance(self.min_imu_rate_hz, str):
            return 0.9 * model_rate_hz
        return float(self.min_imu_rate_hz)

    def state_file_path(self) -> Path | None:
        """Where the state file goes: ``auto`` is ``$STATE_DIRECTORY/state.json`` under systemd,
        else none; None: none."""
        if not self.state_file:
            return None
        if self.state_file == AUTO:
            state = os.environ.get("STATE_DIRECTORY", "").split(":")[0]
            return Path(state) / "state.json" if state else None
        return Path(self.state_file)

    def alert_log_path(self) -> Path | None:
        """Where the alert log goes: ``auto`` is ``$STATE_DIRECTORY/alerts.jsonl`` under systemd
        (``StateDirectory=``), else ``./fdid-alerts.jsonl``; None or "" turns it off."""
        if not self.alert_log:
            return None
        if self.alert_log == AUTO:
            state = os.environ.get("STATE_DIRECTORY", "").split(":")[0]
            return Path(state) / "alerts.jsonl" if state else Path("fdid-alerts.jsonl")
        return Path(self.alert_log)


def _check_id(key: str, value: int | str) -> None:
    if isinstance(value, str):
        if value != AUTO:
            raise ConfigError(f"{key}: {value!r} is not auto or an id 1..255")
    elif not 1 <= value <= 255:
        raise ConfigError(f"{key}: {value} is not in 1..255")


# what each key accepts, for the one-line errors (bool is kept apart from int on purpose)
_KINDS: dict[str, tuple[str, ...]] = {
    "connect": ("str", "none"),
    "models": ("str", "none"),
    "alert_log": ("str", "none"),
    "state_file": ("str", "none"),
    "state_max_age_s": ("float",),
    "alerts_to": ("list[str]",),
    "system_id": ("int", "auto"),
    "imu_source": ("str",),
    "alert_only_airborne": ("bool",),
    "ort_threads": ("int",),
    "model_gate": ("bool",),
    "own_system_id": ("int", "auto"),
    "own_component_id": ("int",),
    "heartbeat_hz": ("float",),
    "statustext": ("bool",),
    "fdid_fault": ("bool",),
    "fdid_fault_tunnel": ("bool",),
    "request_rate": ("bool",),
    "min_imu_rate_hz": ("float", "auto"),
    "rate_window_s": ("float",),
    "rate_grace_s": ("float",),
    "imu_timeout_s": ("float",),
    "source_probe_s": ("float",),
    "accept_mavlink1": ("bool",),
    "reconnect_min_s": ("float",),
    "reconnect_max_s": ("float",),
    "udp_rcvbuf_bytes": ("int",),
    "pace_reads": ("bool",),
    "max_peers": ("int",),
    "signing_key_file": ("str", "none"),
    "signing_require": ("bool",),
    "signing_link_id": ("int",),
    "motor_outputs_use": ("bool",),
    "motor_outputs_channels": ("list[int]",),
    "motor_outputs_pwm_min_us": ("float",),
    "motor_outputs_pwm_max_us": ("float",),
    "motor_outputs_stale_s": ("float",),
    "motor_outputs_request": ("bool",),
    "stats_log_s": ("float",),
    "log_lines_per_s": ("float",),
}
_WORDS = {
    "str": "a string",
    "none": "null",
    "list[str]": "a list of strings",
    "list[int]": "a list of integers",
    "int": "an integer",
    "auto": "auto",
    "bool": "true or false",
    "float": "a number",
}


def _coerce(key: str, value: Any) -> Any:
    """``value`` as ``key`` takes it, or a ConfigError naming the key and what it expects."""
    for kind in _KINDS[key]:
        if kind == "none" and value is None:
            return None
        if kind == "auto" and value == AUTO:
            return AUTO
        if kind == "str" and isinstance(value, str):
            return value
        if kind == "bool" and isinstance(value, bool):
            return value
        if kind == "int" and isinstance(value, int) and not isinstance(value, bool):
            return value
        if kind == "float" and isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        ints = isinstance(value, list) and all(
            isinstance(v, int) and not isinstance(v, bool) for v in value
        )
        if kind == "list[int]" and ints:
            return list(value)
        if kind == "list[str]":
            if isinstance(value, str):
                return [value]
            if isinstance(value, list) and all(isinstance(v, str) for v in value):
                return list(value)
    expected = " or ".join(_WORDS[k] for k in _KINDS[key])
    raise ConfigError(f"{key}: expected {expected}, got {value!r}")


def from_mapping(data: dict[str, Any], base: DaemonConfig | None = None) -> DaemonConfig:
    """``base`` (default: the defaults) with the keys of ``data`` set; dashes may stand for
    underscores. Does not validate across keys (see :meth:`DaemonConfig.validate`)."""
    values = dataclasses.asdict(base or DaemonConfig())
    for raw_key, value in _flatten(data).items():
        key = str(raw_key).replace("-", "_")
        if key not in _KINDS:
            raise ConfigError(f"{raw_key}: unknown key (known: {', '.join(_KINDS)})")
        values[key] = _coerce(key, value)
    return DaemonConfig(**values)


_GROUPS = {
    "signing": "key_file, require, link_id",
    "motor_outputs": "use, channels, pwm_min_us, pwm_max_us, stale_s, request",
}


def _flatten(data: dict[str, Any]) -> dict[str, Any]:
    """``signing: {key_file: F, require: true}`` → ``signing_key_file``, ``signing_require``;
    ``motor_outputs: {use: true, ...}`` likewise."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        if str(key) in _GROUPS:
            if not isinstance(value, dict):
                raise ConfigError(f"{key}: expected a mapping ({_GROUPS[str(key)]}), got {value!r}")
            for sub, v in value.items():
                out[f"{key}_{str(sub).replace('-', '_')}"] = v
        else:
            out[key] = value
    return out


def load_file(path: str | Path) -> DaemonConfig:
    """The defaults with a YAML file's keys set over them."""
    import yaml

    from fdid.yamlconf import load_yaml

    p = Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise ConfigError(f"config {p}: cannot read ({e.strerror})") from None
    try:
        data = load_yaml(text)
    except yaml.YAMLError as e:
        where = getattr(e, "problem_mark", None)
        line = f" line {where.line + 1}" if where is not None else ""
        raise ConfigError(f"config {p}:{line}: not valid YAML") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"config {p}: expected a mapping of keys to values")
    try:
        return from_mapping(data)
    except ConfigError as e:
        raise ConfigError(f"config {p}: {e}") from None


def load(path: str | Path | None, overrides: dict[str, Any] | None = None) -> DaemonConfig:
    """Defaults, then the file (if any), then the ``overrides`` that are not None; validated."""
    cfg = load_file(path) if path is not None else DaemonConfig()
    given = {k: v for k, v in (overrides or {}).items() if v is not None}
    cfg = from_mapping(given, cfg)
    try:
        return cfg.validate()
    except ConfigError as e:
        if path is None:
            raise
        raise ConfigError(f"config {path} (or its flag): {e}") from None
