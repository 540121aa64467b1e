"""Configuration: defaults in code, YAML over them, flags over both; one-line errors naming the
key."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import pytest

from fdid.daemon import cli_run, config
from fdid.daemon.config import DaemonConfig
from fdid.errors import ConfigError


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "fdid.yaml"
    p.write_text(text)
    return p


def test_defaults():
    cfg = config.load(None)
    assert cfg.connect is None and cfg.system_id == "auto" and cfg.imu_source == "auto"
    assert cfg.alert_only_airborne is True and cfg.ort_threads == 1
    assert cfg.own_component_id == 191 and cfg.heartbeat_hz == 1.0
    assert cfg.min_rate(100.0) == pytest.approx(90.0)


def test_yaml_then_flags(tmp_path: Path):
    p = write(
        tmp_path,
        "connect: udpin:0.0.0.0:14550\nalerts-to: udpout:10.0.0.2:14550\n"
        "system_id: 3\nort_threads: 2\nheartbeat_hz: 2\n",
    )
    cfg = config.load(p, {"connect": "tcp:127.0.0.1:5760", "ort_threads": None})
    assert cfg.connect == "tcp:127.0.0.1:5760"  # the flag wins
    assert cfg.alerts_to == ["udpout:10.0.0.2:14550"]  # a single string is a list of one
    assert (cfg.system_id, cfg.ort_threads, cfg.heartbeat_hz) == (3, 2, 2.0)


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("imu_sorce: RAW_IMU\n", ["imu_sorce", "unknown key"]),
        ("ort_threads: two\n", ["ort_threads", "integer"]),
        ("ort_threads: 1.5\n", ["ort_threads", "integer"]),
        ("alert_only_airborne: 1\n", ["alert_only_airborne", "true or false"]),
        ("heartbeat_hz: yes\n", ["heartbeat_hz", "number"]),
        ("alerts_to: [1, 2]\n", ["alerts_to", "list of strings"]),
        ("system_id: vehicle\n", ["system_id", "auto"]),
        ("system_id: 300\n", ["system_id", "1..255"]),
        ("imu_source: IMU9\n", ["imu_source", "HIGHRES_IMU"]),
        ("ort_threads: 0\n", ["ort_threads", "at least 1"]),
        ("connect: [a\n", ["not valid YAML", "line"]),
        ("- connect\n", ["mapping"]),
    ],
)
def test_errors_are_one_line_and_name_the_key(tmp_path: Path, text: str, words: list[str]):
    p = write(tmp_path, text)
    with pytest.raises(ConfigError) as e:
        config.load(p)
    msg = str(e.value)
    assert "\n" not in msg and str(p) in msg
    for w in words:
        assert w in msg


def test_missing_file(tmp_path: Path):
    with pytest.raises(ConfigError, match="cannot read"):
        config.load(tmp_path / "nope.yaml")


def test_empty_file_is_the_defaults(tmp_path: Path):
    assert config.load(write(tmp_path, "# nothing\n")) == DaemonConfig()


def test_alert_log_path(monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setenv("STATE_DIRECTORY", "/var/lib/fdid")
    assert str(DaemonConfig().alert_log_path()) == "/var/lib/fdid/alerts.jsonl"
    monkeypatch.delenv("STATE_DIRECTORY")
    assert str(DaemonConfig().alert_log_path()) == "fdid-alerts.jsonl"
    assert DaemonConfig(alert_log=None).alert_log_path() is None
    assert str(DaemonConfig(alert_log="/tmp/a.jsonl").alert_log_path()) == "/tmp/a.jsonl"


def test_example_config_is_valid_and_documents_every_key(repo_root: Path):
    example = repo_root / "systemd" / "fdid.yaml"
    cfg = config.load(example)
    assert cfg.connect and cfg.alert_log == "/var/lib/fdid/alerts.jsonl"
    text = example.read_text()
    for f in dataclasses.fields(DaemonConfig):
        # nested under "signing:" and "motor_outputs:" in the file
        name = f.name.removeprefix("signing_").removeprefix("motor_outputs_")
        assert f"{name}:" in text, f"systemd/fdid.yaml does not document {f.name}"
    assert cfg.signing_key_file is None and cfg.signing_link_id == 1


def test_cli_flags_override(tmp_path: Path):
    p = write(tmp_path, "connect: udpin:0.0.0.0:14550\nimu_source: RAW_IMU\n")
    parser = argparse.ArgumentParser()
    cli_run.add_arguments(parser)
    args = parser.parse_args(
        ["--config", str(p), "--imu-source", "HIGHRES_IMU", "--alerts-to", "udpout:h:1",
         "--alerts-to", "udpout:h:2", "--alert-on-ground"]
    )  # fmt: skip
    cfg = cli_run.config_from_args(args)
    assert cfg.connect == "udpin:0.0.0.0:14550" and cfg.imu_source == "HIGHRES_IMU"
    assert cfg.alerts_to == ["udpout:h:1", "udpout:h:2"] and cfg.alert_only_airborne is False


@pytest.mark.parametrize(
    "url",
    ["udpin:0.0.0.0", "udpin:host:port", "http://x:80", "tcp:h:70000", "/dev/ttyS0,fast",
     "localhost:99999", "h:14550,57600"],
)  # fmt: skip
def test_bad_connection_strings(url: str):
    from fdid.daemon.link import check_url

    with pytest.raises(ConfigError):
        check_url(url)


@pytest.mark.parametrize("word", ["localhost", "nonsense", "ttyAMA0,921600", "192.168.1.2"])
def test_a_bare_word_is_refused_with_a_suggestion(word: str):
    """Taken for a serial device, these were retried for ever (issue: --connect localhost)."""
    from fdid.daemon.link import check_url

    host = word.split(",")[0]
    with pytest.raises(ConfigError, match=f"did you mean udpout:{host}:14550 or tcp:{host}:5760"):
        check_url(word)


@pytest.mark.parametrize(
    "url",
    ["udpin:0.0.0.0:14550", "udpout:127.0.0.1:14550", "tcp:h:5760", "/dev/ttyAMA0,921600",
     "localhost:14550", "COM3,57600", "/dev/serial/by-id/usb-ArduPilot_fmuv3-if00"],
)  # fmt: skip
def test_good_connection_strings(url: str):
    from fdid.daemon.link import check_url

    assert check_url(url) == url


def test_exponent_numbers_are_numbers(tmp_path: Path):
    """YAML 1.1 reads ``5e-1`` as a string; the config reads it as the number a user meant."""
    cfg = config.load(write(tmp_path, "heartbeat_hz: 5e-1\nreconnect_max_s: 1E+1\n"))
    assert (cfg.heartbeat_hz, cfg.reconnect_max_s) == (0.5, 10.0)
    with pytest.raises(ConfigError, match="heartbeat_hz"):
        config.load(write(tmp_path, "heartbeat_hz: '5e-1x'\n"))
