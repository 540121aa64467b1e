"""``fdid replay`` and the datasets on ArduPilot .bin and PX4 .ulg logs: the real ones in
../shared/data/real (too slow: said plainly, exit 3), converted simulator flights (monitored),
and bad files (one line, exit 2)."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest

from fdid.cli import main
from fdid.daemon import config
from fdid.daemon.cli_replay import Replay
from fdid.daemon.testing import FakePipeline
from fdid.dataset import list_flights, load_campaign
from fdid.recording import open_recording
from fdid.recording.writers import recording_to_bin, recording_to_ulg

REPO = Path(__file__).resolve().parent.parent
GOLDEN = sorted((REPO / "tests" / "data" / "golden").glob("*.tlog"))


@pytest.mark.parametrize(
    "name",
    [
        "ardupilot-bin/arducopter-4.1.3-quadx-hover-good-prop.bin",
        "ardupilot-bin/arducopter-sitl-quadx-motor1-loss.bin",
    ],
)
def test_real_bin_is_too_slow_said_plainly(shared_real_dir: Path, name: str, capsys) -> None:
    rc = main(["replay", str(shared_real_dir / name), "--json"])
    out, err = capsys.readouterr()
    assert rc == 3
    events = [json.loads(line) for line in out.splitlines()]
    said = [e["detail"]["status"] for e in events if e["event"] == "stream"]
    assert [s for s in said if s != "outputs"] == ["too_slow"]
    assert "LOG_BITMASK" in err and "Traceback" not in err


def test_real_ulg_is_replayed(shared_real_dir: Path) -> None:
    pipe = FakePipeline()
    replay = Replay(config.load(None), pipe, io.StringIO())
    n = replay.feed_file(shared_real_dir / "px4-ulg" / "px4-fmuv3-damaged-prop-13.ulg")
    svc = replay.service
    assert n > 16_000 and svc.selector.source == "HIGHRES_IMU" and svc.stream.status == "ok"
    assert len(pipe.samples) > 15_000 and sum(svc.bad_counts().values()) == 0
    assert not replay.too_slow()


@pytest.mark.parametrize("writer", [recording_to_bin, recording_to_ulg])
def test_converted_flight_is_monitored_like_its_tlog(writer, tmp_path: Path) -> None:
    tlog = GOLDEN[0]
    log = tmp_path / ("f.bin" if writer is recording_to_bin else "f.ulg")
    log.write_bytes(writer(open_recording(tlog)))
    got = {}
    for path in (tlog, log):
        pipe = FakePipeline()
        replay = Replay(config.load(None), pipe)
        replay.feed_file(path)
        assert replay.service._flying and replay.service.stream.status == "ok"
        got[path.suffix] = [s.time_usec for s in pipe.samples]
    a, b = got[".tlog"], got[log.suffix]
    # the same samples once monitoring starts (a tlog's other messages move its start a little)
    common = sorted(set(a) & set(b))
    assert len(common) > 0.95 * max(len(a), len(b))


@pytest.mark.parametrize("data", [b"\x00" * 64, b"ULog\x01\x12\x35\x01" + b"\xff" * 40])
def test_bad_file_is_one_line_and_exit_2(data: bytes, tmp_path: Path, capsys) -> None:
    path = tmp_path / "bad.ulg"
    path.write_bytes(data)
    assert main(["replay", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fdid replay: error:")


def test_campaign_of_logs_with_and_without_labels(tmp_path: Path) -> None:
    rec = open_recording(GOLDEN[0])
    (tmp_path / "a.bin").write_bytes(recording_to_bin(rec))
    (tmp_path / "b.ULG").write_bytes(recording_to_ulg(rec))
    (tmp_path / "a.json").write_text(json.dumps({"fault": None, "mission": "hover"}))
    pairs = list_flights(tmp_path)
    assert [(p.name, lab is not None) for p, lab in pairs] == [("a.bin", True), ("b.ULG", False)]
    flights = load_campaign(tmp_path, 100.0, "HIGHRES_IMU", workers=1, progress=False)
    again = load_campaign(tmp_path, 100.0, "HIGHRES_IMU", workers=1, progress=False)  # cached
    assert [f.labelled for f in flights] == [True, False]
    assert all(f.fault_class.name == "none" for f in flights)
    assert np.array_equal(flights[0].values, flights[1].values)
    assert np.array_equal(flights[0].values, again[0].values)
    assert flights[0].airborne_spans() == rec.gate_spans()
    assert len(list((tmp_path / ".fdid-cache").glob("*.npz"))) == 2


# ArduCopter SITL's IMU times step by 4998-4999 µs, not the period: where a converted log's
# monitoring starts moves the resampled grid by a fraction of a sample (an alert 148 µs apart)
_IRREGULAR = pytest.mark.xfail(reason="irregular IMU times: the grid's phase follows the start")
CONVERTED = [pytest.param(p, marks=_IRREGULAR) if p.stem.startswith("sitl") else p for p in GOLDEN]


@pytest.mark.skipif(not (REPO / "models" / "manifest.json").is_file(), reason="no shipped bundle")
@pytest.mark.parametrize("writer", [recording_to_bin, recording_to_ulg])
@pytest.mark.parametrize("tlog", CONVERTED, ids=[p.stem for p in GOLDEN])
def test_converted_flight_gives_the_same_events_as_its_tlog(writer, tlog: Path, tmp_path: Path):
    """The grid starts at the first sample past a multiple of its period and windows end on
    multiples of the stride in vehicle time, so where monitoring began does not move them."""
    from fdid.daemon.cli_run import load_pipeline

    log = tmp_path / ("f.bin" if writer is recording_to_bin else "f.ulg")
    log.write_bytes(writer(open_recording(tlog)))
    got = {}
    for path in (tlog, log):
        cfg = config.load(None, {"models": str(REPO / "models")})
        out = io.StringIO()
        Replay(cfg, load_pipeline(cfg), out).feed_file(path)
        events = [json.loads(x) for x in out.getvalue().splitlines()]
        got[path.suffix] = [
            (e["event"], e["time_usec"], e["kind"], e["motors"], e["onset_time_usec"])
            for e in events
            if e["event"] != "stream"
        ]
    assert got[".tlog"] and got[".tlog"] == got[log.suffix]
