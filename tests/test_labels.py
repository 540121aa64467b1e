"""``firmware-sim fly --record``: the .tlog and its JSON label (the flight's truth), and that the
truth never leaks into the MAVLink stream."""

import json
import re

import jsbsim
import pytest

import firmware_sim
from firmware_sim.cli import main
from firmware_sim.mavlink_out import TLOG_EPOCH_USEC

IMU_TYPES = ("RAW_IMU", "SCALED_IMU", "HIGHRES_IMU", "SCALED_IMU2")
ALLOWED_TYPES = {
    "HEARTBEAT",
    "SYS_STATUS",
    "EXTENDED_SYS_STATE",
    "ATTITUDE",
    "LOCAL_POSITION_NED",
    "SERVO_OUTPUT_RAW",  # the autopilot's motor outputs: commands, never the fault's truth
    *IMU_TYPES,
}


@pytest.fixture(scope="module")
def fly_cli(tmp_path_factory):
    """``fly_cli(name, *args)``: run ``firmware-sim fly ... --record DIR/name.tlog`` in-process once
    per module; returns (tlog path, label dict, stdout)."""
    import signal

    folder = tmp_path_factory.mktemp("cli_flights")
    cache = {}

    def fly(name, *args):
        if name not in cache:
            tlog = folder / "tmp" / f"{name}.tlog"  # a folder that does not exist yet
            saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
            try:
                rc = main(["fly", *args, "--record", str(tlog)])
            finally:
                for s, h in saved.items():
                    signal.signal(s, h)
            assert rc == 0
            label_path = tlog.with_suffix(".json")
            assert tlog.is_file() and label_path.is_file()
            cache[name] = (tlog, json.loads(label_path.read_text()))
        return cache[name]

    return fly


@pytest.fixture(scope="module")
def prop_loss(fly_cli):
    return fly_cli("x", "--fault", "1+3", "--at", "4", "--duration", "10", "--seed", "3")


def test_prop_loss_label(prop_loss):
    tlog, label = prop_loss
    assert tlog.name == "x.tlog"
    fault = label["fault"]
    assert fault["kind"] == "prop_loss"
    assert fault["motors"] == [1, 3]
    assert fault["label"] == "M1+3"
    assert fault["thrust_factor"] == 0.0
    assert fault["onset_s"] == 4.0
    step_usec = 1e6 / label["physics_hz"]
    assert abs(fault["onset_time_usec"] - (label["boot_time_usec"] + 4_000_000)) <= step_usec
    assert isinstance(fault["onset_time_usec"], int)
    assert label["format"] == "fdid-flight-label/1"
    assert label["seed"] == 3
    assert label["imu_hz"] == 200.0
    assert label["physics_hz"] == 400.0
    assert label["mission"] == "hover"
    assert label["duration_s"] == 10.0
    assert label["wind_ms"] == 0.0
    assert label["mass_kg"] == 1.4
    assert label["environment"]["wind_speed_ms"] == 0.0
    assert label["environment"]["mass_kg"] == 1.4
    assert label["environment"]["turbulence_severity"] == 0
    assert label["system_id"] == 1
    assert label["simulator"] == {
        "firmware_sim": firmware_sim.__version__,
        "jsbsim": jsbsim.__version__,
    }
    # a propeller loss of both front motors: the flight ends within 3 s of onset (after the crash)
    assert label["stats"]["duration_s"] <= 4.0 + 3.0 + 1e-6
    assert label["impact_s"] is None or 4.0 < label["impact_s"] <= 7.0


def test_prop_loss_tlog_spans_boot_to_after_onset(prop_loss, read_tlog):
    tlog, label = prop_loss
    records = read_tlog(tlog)
    imu = [(t, m) for t, m in records if m.get_type() in IMU_TYPES]
    assert imu
    onset = label["fault"]["onset_time_usec"]
    first = imu[0][1].time_usec if imu[0][1].get_type() in ("RAW_IMU", "HIGHRES_IMU") else imu[0][0]
    assert first >= label["boot_time_usec"]
    assert imu[0][0] >= label["boot_time_usec"]
    last_highres = [m for _, m in imu if m.get_type() == "HIGHRES_IMU"][-1]
    assert last_highres.time_usec >= onset
    # the tlog's own stamps are the same vehicle clock
    for t, m in imu:
        if m.get_type() in ("RAW_IMU", "HIGHRES_IMU"):
            assert m.time_usec == t
    # the samples counted in the label are the samples recorded
    n_highres = sum(1 for _, m in imu if m.get_type() == "HIGHRES_IMU")
    assert n_highres == label["stats"]["imu_samples"]


def test_tlog_never_mentions_the_fault(prop_loss, read_tlog):
    tlog, label = prop_loss
    records = read_tlog(tlog)
    kinds = {m.get_type() for _, m in records}
    assert kinds <= ALLOWED_TYPES, kinds - ALLOWED_TYPES
    assert "STATUSTEXT" not in kinds
    raw = tlog.read_bytes()
    for needle in (b"M1+3", b"fault", b"FAULT", b"prop", b"loss", b"FDID"):
        assert needle not in raw
    # the autopilot does not change its heartbeat when the propellers go (no critical state)
    onset = label["fault"]["onset_time_usec"]
    states = {m.system_status for t, m in records if m.get_type() == "HEARTBEAT" and t > onset}
    assert states <= {3, 4}  # MAV_STATE_STANDBY, MAV_STATE_ACTIVE


def test_tlog_timestamps_are_epoch_plus_vehicle_time(prop_loss, read_tlog):
    tlog, label = prop_loss
    raw = tlog.read_bytes()
    assert int.from_bytes(raw[:8], "big") - TLOG_EPOCH_USEC >= label["boot_time_usec"]
    stamps = [t for t, _ in read_tlog(tlog)]  # the tlog stamps less the fixed epoch
    assert stamps[0] >= label["boot_time_usec"]
    assert stamps == sorted(stamps)


def test_stdout_summary(tmp_path, capsys, keep_signal_handlers):
    rc = main(
        [
            "fly",
            "--fault",
            "2",
            "--at",
            "3.5",
            "--duration",
            "6",
            "--record",
            str(tmp_path / "s.tlog"),
        ]
    )
    assert rc == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1
    assert "M2" in out and "onset 3.500 s" in out
    assert re.search(r"time_usec \d+", out)


def test_partial_label(fly_cli):
    _, label = fly_cli("p", "--partial", "2:0.5", "--at", "4", "--duration", "6", "--seed", "1")
    fault = label["fault"]
    assert fault["kind"] == "partial"
    assert fault["motors"] == [2]
    assert fault["thrust_factor"] == 0.5
    assert fault["label"] == "M2@0.50"
    assert fault["onset_s"] == 4.0
    assert fault["onset_time_usec"] == label["boot_time_usec"] + 4_000_000
    assert label["stats"]["duration_s"] == pytest.approx(6.0)


def test_no_fault_label(fly_cli):
    tlog, label = fly_cli("n", "--duration", "3", "--seed", "2", "--mission", "velocity")
    fault = label["fault"]
    assert fault["kind"] == "none"
    assert fault["motors"] == []
    assert fault["onset_s"] is None
    assert fault["onset_time_usec"] is None
    assert fault["label"] == "none"
    assert fault["thrust_factor"] == 1.0
    assert label["mission"] == "velocity"
    assert label["seed"] == 2
    assert label["stats"]["duration_s"] == pytest.approx(3.0)
    assert tlog.stat().st_size > 0


def test_random_onset_is_airborne_and_after_settling(fly_cli):
    _, label = fly_cli("r", "--fault", "4", "--duration", "12", "--seed", "5")
    fault = label["fault"]
    assert 3.0 <= fault["onset_s"] <= 12.0 - 1.0 + 0.05
    assert fault["onset_time_usec"] >= label["boot_time_usec"] + 3_000_000


def test_wind_and_mass_go_into_the_label(fly_cli):
    _, label = fly_cli("w", "--wind", "5", "--mass", "1.6", "--duration", "2", "--seed", "4")
    assert label["wind_ms"] == 5.0
    assert label["mass_kg"] == 1.6
    assert label["environment"]["turbulence_severity"] > 0  # turbulence is on when wind is given
