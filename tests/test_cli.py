"""``firmware-sim``'s command line: bad arguments exit 2 with one line on stderr; help works."""

import subprocess
import sys
from pathlib import Path

import pytest

from firmware_sim.cli import main

SCRIPT = Path(sys.executable).parent / "firmware-sim"


def _script() -> list[str]:
    return [str(SCRIPT)] if SCRIPT.exists() else [sys.executable, "-m", "firmware_sim.cli"]


def _run_main(argv, capsys):
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse errors and --help
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def _assert_one_line_error(rc, out, err):
    assert rc == 2
    lines = err.splitlines()
    assert len(lines) == 1, f"expected one line on stderr, got {err!r}"
    assert lines[0].startswith("firmware-sim"), lines[0]
    assert "error" in lines[0]
    assert "Traceback" not in err
    assert out == ""


BAD = {
    "unknown mission": ["fly", "--mission", "loop"],
    "motor 5": ["fly", "--fault", "5"],
    "motor 0": ["fly", "--fault", "0"],
    "motor twice": ["fly", "--fault", "1+1"],
    "motor set x": ["fly", "--fault", "x"],
    "partial factor 2": ["fly", "--partial", "2:2"],
    "partial of two motors": ["fly", "--partial", "1+2:0.5"],
    "partial without factor": ["fly", "--partial", "2"],
    "fault and partial": ["fly", "--fault", "1", "--partial", "2:0.5"],
    "imu 5 Hz": ["fly", "--imu-hz", "5"],
    "imu 2000 Hz": ["fly", "--imu-hz", "2000"],
    "imu 0 Hz": ["fly", "--imu-hz", "0"],
    "onset after the end": ["fly", "--at", "100", "--duration", "10", "--fault", "1"],
    "negative onset": ["fly", "--at", "-1", "--duration", "10", "--fault", "1"],
    "onset without a fault": ["fly", "--at", "3"],
    "record not a tlog": ["fly", "--record", "out.bin", "--duration", "1"],
    "negative wind": ["fly", "--wind", "-1"],
    "wind 25": ["fly", "--wind", "25"],
    "duration abc": ["fly", "--duration", "abc"],
    "duration 0": ["fly", "--duration", "0"],
    "duration too short": ["fly", "--duration", "0.1"],
    "mass 3 kg": ["fly", "--mass", "3"],
    "mass abc": ["fly", "--mass", "abc"],
    "turbulence bogus": ["fly", "--turbulence", "hurricane"],
    "system id 0": ["fly", "--system-id", "0"],
    "unknown connection": ["fly", "--connect", "bogus:1", "--duration", "1"],
    "no airborne time for a random onset": ["fly", "--fault", "1", "--duration", "3"],
    "unknown subcommand": ["bogus"],
    "no subcommand": [],
    "unknown option": ["fly", "--frobnicate"],
}


@pytest.mark.parametrize("argv", list(BAD.values()), ids=list(BAD))
def test_bad_arguments_exit_2_in_one_line(argv, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, out, err = _run_main(argv, capsys)
    _assert_one_line_error(rc, out, err)
    assert list(tmp_path.iterdir()) == []  # nothing written


@pytest.mark.parametrize(
    "argv",
    [
        ["fly", "--fault", "5"],  # ConfigError, turned into a message by main
        ["fly", "--duration", "abc"],  # argparse, in the subcommand's parser
        ["bogus"],  # argparse, in the top parser
        ["fly", "--at", "100", "--duration", "10", "--fault", "1"],
    ],
    ids=["config error", "argparse type", "subcommand", "onset"],
)
def test_console_script_exits_2_in_one_line(argv, tmp_path):
    res = subprocess.run(
        [*_script(), *argv], capture_output=True, text=True, timeout=60, cwd=tmp_path
    )
    _assert_one_line_error(res.returncode, res.stdout, res.stderr)


def test_top_level_help(capsys):
    rc, out, err = _run_main(["--help"], capsys)
    assert rc == 0
    assert "fly" in out and "campaign" in out and "demo" in out
    assert err == ""


def test_fly_help_mentions_the_fault_options(capsys):
    rc, out, err = _run_main(["fly", "--help"], capsys)
    assert rc == 0
    for option in ("--fault", "--partial", "--at", "--record", "--connect", "--imu-hz"):
        assert option in out
    assert err == ""


def test_console_script_help():
    res = subprocess.run([*_script(), "fly", "--help"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0
    assert "--fault" in res.stdout


def test_a_good_flight_exits_0(tmp_path, capsys, keep_signal_handlers):
    rc, out, err = _run_main(
        ["fly", "--duration", "1", "--record", str(tmp_path / "ok.tlog")], capsys
    )
    assert rc == 0
    assert out.splitlines()[-1].startswith("flew hover for 1.00 s")
    assert err == ""
    assert (tmp_path / "ok.tlog").stat().st_size > 0
    assert (tmp_path / "ok.json").is_file()


def test_console_script_prints_only_its_summary(tmp_path):
    res = subprocess.run(
        [*_script(), "fly", "--duration", "1"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=tmp_path,
    )
    assert res.returncode == 0
    assert res.stderr == ""
    assert res.stdout.count("\n") == 1 and res.stdout.startswith("flew hover for 1.00 s")


@pytest.mark.xfail(
    strict=True,
    reason="JSBSim's start-up banner ('JSBSim Flight Dynamics Model v1.3.3 ...', 'JSBSim startup "
    "beginning ...'), printed at the first FGFDMExec of a process, goes through Python's "
    "sys.stdout, so airframe._Quiet (which silences only file descriptors 1 and 2) does not stop "
    "it when sys.stdout is redirected in Python (capsys, contextlib.redirect_stdout, an embedding "
    "program)",
)
def test_main_prints_only_its_summary_to_a_redirected_stdout(tmp_path):
    """In a fresh process (the banner comes once per process): main() under redirect_stdout."""
    code = (
        "import contextlib, io, sys\n"
        "from firmware_sim.cli import main\n"
        "buf = io.StringIO()\n"
        "with contextlib.redirect_stdout(buf):\n"
        "    rc = main(['fly', '--duration', '1'])\n"
        "sys.stderr.write(repr(buf.getvalue()))\n"
        "sys.exit(rc)\n"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=tmp_path
    )
    assert res.returncode == 0
    out = eval(res.stderr)  # the repr written above
    assert out.count("\n") == 1 and out.startswith("flew hover"), repr(out)


def test_negative_seed_is_a_one_line_error(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    try:
        rc, out, err = _run_main(["fly", "--seed", "-1", "--duration", "1"], capsys)
    except ValueError:
        pytest.fail("ValueError escaped main()")
    _assert_one_line_error(rc, out, err)


def test_unwritable_record_path_is_a_one_line_error(capsys, tmp_path):
    (tmp_path / "afile").write_text("")
    try:
        rc, out, err = _run_main(
            ["fly", "--duration", "1", "--record", str(tmp_path / "afile" / "x.tlog")], capsys
        )
    except OSError:
        pytest.fail("OSError escaped main()")
    _assert_one_line_error(rc, out, err)
