"""The torque trigger through a real (tiny) bundle: ``fdid torque`` fits it on normal flight and
places its threshold on normal validation flights; a partial loss the networks do not name is
named by it, by the daemon's replay and the batch evaluation at the same window; bundles it
cannot run are refused, saying why."""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path

import pytest

from fdid.bundle import MANIFEST, load_bundle
from fdid.cli import main
from fdid.errors import BundleError

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


@pytest.fixture(scope="module")
def normal_flights(tmp_path_factory) -> Path:
    from firmware_sim.campaign import CampaignSpec, run_campaign

    d = tmp_path_factory.mktemp("torque_normal")
    run_campaign(CampaignSpec(flights=3, seed=4350, duration_s=12.0, kinds=("none",)), d,
                 workers=2, progress=False)  # fmt: skip
    return d


@pytest.fixture(scope="module")
def torque_bundle(
    tiny_campaign: Path, tiny_outputs_bundle: Path, normal_flights: Path, tmp_path_factory
) -> Path:
    out = tmp_path_factory.mktemp("torque") / "bundle"
    args = ["torque", "--models", str(tiny_outputs_bundle), "--fit-data", str(tiny_campaign)]
    assert main([*args, "--threshold-data", str(normal_flights), "--out", str(out)]) == 0
    return out


def test_fdid_torque_writes_the_trigger_and_leaves_the_rest(
    torque_bundle: Path, tiny_outputs_bundle: Path, normal_flights: Path
):
    a = json.loads((tiny_outputs_bundle / MANIFEST).read_text())
    b = json.loads((torque_bundle / MANIFEST).read_text())
    assert "torque" not in a
    tq = b["torque"]
    assert tq["threshold"] > 0 and tq["model"]["rate_hz"] == 200.0
    choice = tq["threshold_choice"]
    assert choice["flights"] == 3 and choice["highest"] > 0
    assert choice["airborne_hours"] > 20 / 3600
    assert tq["threshold"] == pytest.approx(choice["highest"])  # margin 1: the highest score
    for part in ("detector", "classifier", "decision", "files"):
        assert b[part] == a[part]  # the networks and their thresholds untouched
    bundle = load_bundle(torque_bundle)
    assert bundle.torque is not None and bundle.torque_threshold == tq["threshold"]
    assert bundle.decider().torque_threshold == tq["threshold"]


def _manifest_with(bundle: Path, dest: Path, change) -> Path:
    shutil.copytree(bundle, dest)
    m = json.loads((dest / MANIFEST).read_text())
    change(m)
    (dest / MANIFEST).write_text(json.dumps(m))
    return dest


def test_bundles_the_trigger_cannot_run_are_refused(torque_bundle: Path, tmp_path: Path):
    def no_outputs(m):
        m["input"]["inputs"] = ["imu"]

    with pytest.raises(BundleError, match="needs the motor outputs"):
        load_bundle(_manifest_with(torque_bundle, tmp_path / "a", no_outputs))

    def zero(m):
        m["torque"]["threshold"] = 0

    with pytest.raises(BundleError, match="positive threshold"):
        load_bundle(_manifest_with(torque_bundle, tmp_path / "b", zero))

    def unknown(m):
        m["torque"]["model"]["gain"] = 2.0

    with pytest.raises(BundleError, match="unknown torque model keys: gain"):
        load_bundle(_manifest_with(torque_bundle, tmp_path / "c", unknown))


def test_an_imu_only_bundle_or_another_rate_is_a_clear_error(
    tiny_bundle: Path, tiny_campaign: Path, normal_flights: Path, capsys
):
    args = ["--fit-data", str(tiny_campaign), "--threshold-data", str(normal_flights)]
    assert main(["torque", "--models", str(tiny_bundle), *args]) == 2
    assert "needs a bundle that reads the motor outputs" in capsys.readouterr().err


def test_a_recording_at_another_rate_is_refused(
    tiny_outputs_bundle: Path, normal_flights: Path, tmp_path: Path, capsys
):
    from firmware_sim.campaign import CampaignSpec, run_campaign

    slow = tmp_path / "slow"
    run_campaign(CampaignSpec(flights=1, seed=4351, duration_s=8.0, kinds=("none",), imu_hz=100),
                 slow, workers=1, progress=False)  # fmt: skip
    args = ["--fit-data", str(slow), "--threshold-data", str(normal_flights)]
    rc = main(["torque", "--models", str(tiny_outputs_bundle), *args, "--out", str(tmp_path / "x")])
    assert rc != 0
    assert "IMU rate is 100 Hz, not 200" in capsys.readouterr().err


def test_replay_and_eval_name_the_partial_loss_at_the_same_window(
    torque_bundle: Path, tiny_bundle: Path, tmp_path: Path
):
    from fdid.daemon import config
    from fdid.daemon.cli_replay import Replay
    from fdid.daemon.cli_run import load_pipeline
    from fdid.dataset import load_logs
    from fdid.evaluation.flights import evaluate_flight
    from firmware_sim.cli import main as sim_main

    tlog = tmp_path / "partial.tlog"
    args = ["fly", "--mission", "hover", "--duration", "8", "--seed", "7", "--partial", "3:0.5"]
    assert sim_main([*args, "--at", "4", "--outputs", "servo", "--record", str(tlog)]) == 0
    models = tmp_path / "models"
    shutil.copytree(tiny_bundle, models)

    def only_torque(m):  # the tiny networks are untrained: only the torque may decide
        m["classifier"]["fault_threshold"] = m["classifier"]["slow_threshold"] = 1e9
        m["detector"]["threshold"] = 1e9
        m["classifier"].pop("gate", None)
        m["decision"]["trim_trigger"] = False

    _manifest_with(torque_bundle, models / "outputs", only_torque)
    cfg = config.from_mapping({"models": str(models)})
    out = io.StringIO()
    Replay(cfg, load_pipeline(cfg), out).feed_file(tlog)
    streamed = [
        e for e in map(json.loads, out.getvalue().splitlines()) if e.get("event") == "fault"
    ]
    assert streamed, "the replay named no fault"
    first = streamed[0]
    assert first["motors"] == [3] and first["kind"] == "partial"
    assert first["detail"]["path"] == "outputs"
    b = load_bundle(models / "outputs")
    flight = load_logs(str(tlog), b.rate_hz, workers=1, progress=False)[0]
    batch = [e for e in evaluate_flight(b, flight).events if e.event == "fault"]
    assert batch and batch[0].motors == (3,) and batch[0].kind == "partial"
    onset_usec = flight.onset_usec or flight.time_usec[0] + 4e6
    assert onset_usec < batch[0].time_usec < onset_usec + 0.5e6  # within 500 ms of the onset
    assert batch[0].time_usec == first["time_usec"]  # the same window


def test_the_daemon_asks_for_the_outputs_at_the_imu_rate(
    torque_bundle: Path, tiny_bundle: Path, tmp_path: Path
):
    """The torque trigger reads every IMU sample with its own commands: the daemon asks the
    vehicle for the outputs at the model's IMU rate (200 Hz), not the networks' 100 Hz grid,
    and keeps asking while they come slower than that."""
    from fdid.daemon import config
    from fdid.daemon.cli_run import load_pipeline
    from fdid.daemon.link import FakeTransport, Link
    from fdid.daemon.service import Service

    models = tmp_path / "models"
    shutil.copytree(tiny_bundle, models)
    shutil.copytree(torque_bundle, models / "outputs")
    cfg = config.from_mapping({"models": str(models), "connect": "fake"})
    pipe = load_pipeline(cfg)
    assert pipe.torque_rate_hz == 200.0 and pipe.rate_hz == 100.0
    t = FakeTransport("fake")
    feed = Service(cfg, pipe, Link("fake", opener=lambda url: t)).motor_feed
    assert feed is not None and feed.want_hz == 200.0
    assert feed.min_rate_hz == pytest.approx(90.0)  # the networks still run from 90 Hz
    feed._recent.extend(range(0, 1_000_001, 10_000))  # outputs at 100 Hz: slower than wanted
    assert feed.should_request(0.0)
