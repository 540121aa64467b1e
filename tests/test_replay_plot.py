"""``fdid replay --plot``: the figure of a golden flight and of the same flight as a dataflash
``.bin`` (written by fdid.recording.writers), checked by reading back what was drawn (the
artists' gids, titles, labels and data), not pixels; ``--from/--to``; matplotlib missing."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from fdid.cli import main
from fdid.evaluation import replay_plot

GOLDEN = Path(__file__).parent / "data" / "golden"
TLOG = GOLDEN / "prop_loss_m13.tlog"


@pytest.fixture
def drawn(monkeypatch):
    """Runs ``fdid replay ... --plot`` and returns (exit status, the Figure it drew)."""
    figs = []
    real_draw = replay_plot.draw

    def keep(*a, **k):
        figs.append(real_draw(*a, **k))
        return figs[-1]

    monkeypatch.setattr(replay_plot, "draw", keep)

    def run(*argv: str):
        rc = main(["replay", *argv])
        return rc, (figs[-1] if figs else None)

    return run


def _expected() -> dict:
    return json.loads((GOLDEN / "prop_loss_m13.expected.json").read_text())


def _by_gid(fig, key: str) -> list:
    """The artists whose gid is ``key`` (every gid that starts with it, where it ends in ':')."""

    def hit(gid: str) -> bool:
        return gid.startswith(key) if key.endswith(":") else gid == key

    return [
        a for ax in fig.axes for a in (*ax.lines, *ax.patches, *ax.texts) if hit(a.get_gid() or "")
    ]


def _axis(fig, title_part: str):
    (ax,) = [ax for ax in fig.axes if title_part in ax.get_title(loc="left")]
    return ax


def _check_flight(fig, events: list[dict]) -> None:
    """What every figure of the golden flight must show."""
    titles = [ax.get_title(loc="left") for ax in fig.axes]
    for part in ("Events", "Accelerometer", "Gyroscope", "Detector", "Classifier"):
        assert any(part in t for t in titles), (part, titles)
    assert _axis(fig, "Accelerometer").get_ylabel() == "accel (m/s²)"
    assert _axis(fig, "Gyroscope").get_ylabel() == "gyro (rad/s)"
    assert fig.axes[-1].get_xlabel() == "vehicle time (s since boot)"
    assert {a.get_gid() for a in _axis(fig, "Accelerometer").lines} >= {
        "imu:accel_x",
        "imu:accel_y",
        "imu:accel_z",
    }
    # hovering: specific force z about -9.8 m/s² before the onset
    z = _by_gid(fig, "imu:accel_z")[0].get_ydata()
    assert -11.5 < float(np.median(z[:100])) < -8.0
    threshold = next(e for e in events if e["event"] == "fault")["threshold"]
    (det,) = _by_gid(fig, "threshold:detector")
    assert det.get_ydata()[0] == pytest.approx(threshold, abs=1e-3)
    assert _by_gid(fig, "threshold:fault") and _by_gid(fig, "score") and _by_gid(fig, "evidence")
    score_x = _by_gid(fig, "score")[0].get_xdata()
    assert len(score_x) > 50
    # the fault event at the replay's own time, on every axis, with its STATUSTEXT
    fault_t = [e["time_usec"] / 1e6 for e in events if e["event"] == "fault"]
    marks = _by_gid(fig, "event:fault")
    assert len(marks) == len(fig.axes) * len(fault_t)
    assert {round(m.get_xdata()[0], 6) for m in marks} == {round(t, 6) for t in fault_t}
    texts = [t.get_text() for t in _by_gid(fig, "event_text:fault")]
    assert any("PROP LOSS M1+3" in t for t in texts), texts
    # the label's onset, and the armed/airborne spans shaded on every axis
    onset = _expected()["truth"]["onset_time_usec"] / 1e6
    assert {round(m.get_xdata()[0], 6) for m in _by_gid(fig, "onset")} == {round(onset, 6)}
    assert len(_by_gid(fig, "span:airborne")) >= len(fig.axes)


def test_plot_of_golden_tlog(drawn, tmp_path, capsys):
    out = tmp_path / "flight.png"
    rc, fig = drawn(str(TLOG), "--json", "--plot", str(out))
    assert rc == 0
    assert out.is_file() and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    events = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [e["event"] for e in events if e["event"] != "stream"] == ["fault"]
    _check_flight(fig, events)
    assert "prop_loss_m13.tlog" in fig.get_suptitle() and "MAVLink tlog" in fig.get_suptitle()


def test_plot_of_bin_written_from_it(drawn, tmp_path, capsys):
    from fdid.recording import open_recording
    from fdid.recording.writers import recording_to_bin

    log = tmp_path / "prop_loss_m13.bin"
    log.write_bytes(recording_to_bin(open_recording(TLOG)))
    shutil.copy(GOLDEN / "prop_loss_m13.json", tmp_path / "prop_loss_m13.json")  # its label
    out = tmp_path / "bin.png"
    rc, fig = drawn(str(log), "--json", "--plot", str(out))
    assert rc == 0 and out.is_file()
    events = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [e["event"] for e in events if e["event"] != "stream"] == ["fault"]
    _check_flight(fig, events)
    assert "ArduPilot dataflash" in fig.get_suptitle()


def test_from_to_zoom(drawn, tmp_path):
    out = tmp_path / "zoom.png"
    rc, fig = drawn(str(TLOG), "--plot", str(out), "--from", "108.2", "--to", "108.9")
    assert rc == 0 and out.is_file()
    assert fig.axes[-1].get_xlim() == pytest.approx((108.2, 108.9))
    for gid in ("imu:accel_x", "imu:gyro_p", "score", "evidence"):
        x = _by_gid(fig, gid)[0].get_xdata()
        assert len(x) > 0 and min(x) >= 108.2 and max(x) <= 108.9, gid
    assert _by_gid(fig, "event:fault") and _by_gid(fig, "onset")
    # before the onset: no event, no onset drawn
    rc, fig = drawn(str(TLOG), "--plot", str(out), "--from", "106", "--to", "107.5")
    assert rc == 0
    assert not _by_gid(fig, "event:") and not _by_gid(fig, "onset")
    assert any(t.get_text() == "no events here" for t in fig.axes[0].texts)


@pytest.mark.parametrize(
    "extra, says",
    [
        (["--from", "109", "--to", "108"], "must be before"),
        (["--from", "500", "--to", "600"], "no IMU samples between"),
    ],
)
def test_bad_window_is_one_line(tmp_path, capsys, extra, says):
    rc = main(["replay", str(TLOG), "--plot", str(tmp_path / "x.png"), *extra])
    err = capsys.readouterr().err
    assert rc == 2 and says in err and "Traceback" not in err


def test_from_without_plot(capsys):
    assert main(["replay", str(TLOG), "--from", "108"]) == 2
    assert "give --plot" in capsys.readouterr().err


def test_missing_matplotlib(monkeypatch, tmp_path, capsys):
    for name in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib → ImportError
    out = tmp_path / "none.png"
    rc = main(["replay", str(TLOG), "--plot", str(out)])
    captured = capsys.readouterr()
    err_lines = [line for line in captured.err.splitlines() if line.startswith("fdid")]
    assert rc == 2
    assert len(err_lines) == 1 and "pip install matplotlib" in err_lines[0]
    assert "Traceback" not in captured.err and not out.exists()
    assert captured.out == ""  # refused before the replay ran
