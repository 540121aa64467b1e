"""``fdid run``: watch a live MAVLink link and alert on propeller faults (see docs/daemon.md)."""

from __future__ import annotations

import argparse
import logging
import signal
from pathlib import Path
from typing import Any

from fdid.daemon import config as config_mod
from fdid.daemon.config import DaemonConfig
from fdid.errors import BundleError, ConfigError

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--connect",
        metavar="URL",
        help="autopilot link: udpin:0.0.0.0:14550, "
        "udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, /dev/ttyAMA0,921600",
    )
    p.add_argument("--config", metavar="FILE", help="YAML configuration (flags override it)")
    p.add_argument(
        "--models",
        metavar="DIR",
        help="models folder: an IMU-only bundle, and in DIR/outputs/ one that also reads the motor "
        "outputs, used while the vehicle streams them (default: the shipped models/)",
    )
    p.add_argument(
        "--alert-log",
        metavar="PATH",
        help="JSON Lines alert log (default: "
        "$STATE_DIRECTORY/alerts.jsonl under systemd, else ./fdid-alerts.jsonl)",
    )
    p.add_argument(
        "--state-file",
        metavar="PATH",
        help="what was learnt about the vehicle, so a restart monitors at once (default: "
        "$STATE_DIRECTORY/state.json under systemd, else none)",
    )
    p.add_argument(
        "--alerts-to",
        metavar="URL",
        action="append",
        help="also send every alert here (repeatable), e.g. udpout:GCS:14550",
    )
    p.add_argument(
        "--system-id",
        type=int,
        metavar="N",
        help="the vehicle to watch (default: the first autopilot heartbeat)",
    )
    p.add_argument(
        "--imu-source",
        metavar="MSG",
        help="auto, HIGHRES_IMU, RAW_IMU, SCALED_IMU, SCALED_IMU2 or SCALED_IMU3 (default auto)",
    )
    p.add_argument("--ort-threads", type=int, metavar="N", help="ONNX Runtime threads (default 1)")
    p.add_argument(
        "--alert-on-ground",
        action="store_true",
        help="alert also while disarmed or landed (default: only armed and airborne)",
    )


def config_from_args(args: argparse.Namespace) -> DaemonConfig:
    """Defaults, then ``--config``, then the flags given."""
    overrides: dict[str, Any] = {
        "connect": args.connect,
        "models": args.models,
        "alert_log": args.alert_log,
        "state_file": getattr(args, "state_file", None),
        "alerts_to": args.alerts_to,
        "system_id": args.system_id,
        "imu_source": args.imu_source,
        "ort_threads": args.ort_threads,
        "alert_only_airborne": False if getattr(args, "alert_on_ground", False) else None,
    }
    return config_mod.load(args.config, overrides)


def default_models_dir() -> Path:
    """The bundle shipped beside the package: ``<repository>/models``."""
    import fdid

    return Path(fdid.__file__).resolve().parent.parent / "models"


def models_dir(cfg: DaemonConfig) -> Path:
    path = Path(cfg.models) if cfg.models else default_models_dir()
    if not path.is_dir():
        raise BundleError(
            f"model bundle {path}: no such folder (give --models DIR or 'models:' in the config)"
        )
    return path


def load_pipeline(cfg: DaemonConfig) -> Any:
    """The models folder's pipeline (with an outputs bundle beside the IMU-only one: both paths,
    :mod:`fdid.twopath`); a missing or corrupt bundle is a BundleError."""
    from fdid.bundles import load_models

    models = load_models(
        models_dir(cfg), cfg.ort_threads, batch=1, use_outputs=cfg.motor_outputs_use
    )  # a window at a time
    if not cfg.model_gate:
        models.without_gate()  # every window through the models, as bundles without a gate
    return models.pipeline()


def serve(cfg: DaemonConfig, pipeline: Any) -> int:
    """Run the daemon on ``pipeline`` until SIGTERM or SIGINT; SIGHUP reopens the alert log."""
    from fdid.daemon.alertlog import AlertLog
    from fdid.daemon.link import Link, check_url
    from fdid.daemon.notify import Notifier
    from fdid.daemon.service import RunFlags, Service
    from fdid.daemon.statefile import StateFile

    if not cfg.connect:
        raise ConfigError("connect: give --connect URL or 'connect:' in the config")
    for url in [cfg.connect, *cfg.alerts_to]:
        check_url(url)
    path = cfg.alert_log_path()
    alert_log = AlertLog(path) if path is not None else None
    state_path = cfg.state_file_path()
    state = StateFile(state_path, cfg.state_max_age_s) if state_path is not None else None

    def link(url: str) -> Link:
        return Link(
            url, None, cfg.reconnect_min_s, cfg.reconnect_max_s, cfg.udp_rcvbuf_bytes, cfg.max_peers
        )

    service = Service(
        cfg,
        pipeline,
        link(cfg.connect),
        [link(u) for u in cfg.alerts_to],
        alert_log,
        Notifier(),
        state_file=state,
    )
    flags = RunFlags()

    def on_stop(signum: int, frame: object) -> None:
        flags.stop = True

    def on_hup(signum: int, frame: object) -> None:
        flags.reopen_log = True

    saved = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)}
    signal.signal(signal.SIGTERM, on_stop)
    signal.signal(signal.SIGINT, on_stop)
    signal.signal(signal.SIGHUP, on_hup)
    log.info(
        "fdid run: link %s, alerts also to %s, alert log %s, model rate %g Hz",
        cfg.connect,
        ", ".join(cfg.alerts_to) or "nowhere else",
        path or "off",
        pipeline.rate_hz,
    )
    try:
        return service.run(flags)
    finally:
        for s, h in saved.items():
            signal.signal(s, h)


def run(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    if not cfg.connect:
        raise ConfigError("connect: give --connect URL or 'connect:' in the config")
    if cfg.log_lines_per_s > 0:
        from fdid.daemon.lograte import install

        install(cfg.log_lines_per_s)
    return serve(cfg, load_pipeline(cfg))
