"""Shared pytest fixtures for the fdid and firmware_sim test suites."""

import signal
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository root (the folder holding pyproject.toml)."""
    return Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def shared_real_dir(repo_root: Path) -> Path:
    """``../shared/data/real``: real logs, read in place; skips the test where it is absent."""
    path = Path(repo_root).parent / "shared" / "data" / "real"
    if not path.is_dir():
        pytest.skip("../shared/data/real not present (real logs are read in place, never copied)")
    return path


# --- simulator fixtures (firmware_sim) --------------------------------------------------------


TLOG_HEADER = struct.Struct(">Q")


@dataclass
class SimRun:
    """One finished flight: its config, the Flight object, the label, every IMU-rate sample of
    the truth and the two IMUs (with the four rotor thrusts and healths at that instant) and,
    where asked, the recorded .tlog."""

    config: Any
    flight: Any
    label: dict
    # (t_usec, TrueState, imu0 ImuSample, imu1 ImuSample, thrust_n tuple, health tuple)
    samples: list[tuple] = field(default_factory=list)
    tlog: Path | None = None
    streamer: Any = None  # the Streamer the flight ran into (its counts, intervals)

    @property
    def onset_usec(self) -> int | None:
        return self.label["fault"]["onset_time_usec"]

    def window(self, start_s: float, end_s: float) -> list[tuple]:
        """Samples with start_s <= t - onset < end_s (onset: the label's onset_time_usec)."""
        on = self.onset_usec
        assert on is not None, "this flight has no fault"
        lo, hi = on + round(start_s * 1e6), on + round(end_s * 1e6)
        return [s for s in self.samples if lo <= s[0] < hi]


def _fly(config: Any, tlog: Path | None = None) -> SimRun:
    from firmware_sim.flight import Flight
    from firmware_sim.mavlink_out import Streamer, TlogWriter

    flight = Flight(config)
    streamer = Streamer(config.imu_hz, flight.physics_hz, system_id=config.system_id)
    writer = None
    if tlog is not None:
        writer = TlogWriter(tlog)
        streamer.sinks.append(writer)
    run = SimRun(config, flight, {}, [], tlog)
    rotors = flight.rotors

    def hook(t_usec, state, s0, s1):
        run.samples.append((t_usec, state, s0, s1, tuple(rotors.thrust_n), tuple(rotors.health)))

    try:
        run.label = flight.run(streamer, on_sample=hook)
    finally:
        if writer is not None:
            writer.close()
    run.streamer = streamer
    return run


@pytest.fixture(scope="session")
def sim(tmp_path_factory) -> Callable[..., SimRun]:
    """``sim(config, tlog=False)``: fly ``config`` once per session (cached by config; FlightConfig
    is frozen and hashable), optionally recording a .tlog into a session temp folder. Callers must
    not mutate what they get back."""
    cache: dict[tuple, SimRun] = {}
    folder = tmp_path_factory.mktemp("flights")

    def fly(config: Any, tlog: bool = False) -> SimRun:
        key = (config, tlog)
        if key not in cache:
            path = folder / f"flight{len(cache)}.tlog" if tlog else None
            cache[key] = _fly(config, path)
        return cache[key]

    return fly


@pytest.fixture(scope="session")
def ideal_imu():
    """An IMU with no bias, noise or vibration: only quantisation and range limits remain."""
    from firmware_sim.imu import ImuSpec

    return ImuSpec(
        accel_bias_mss=0.0,
        gyro_bias_rads=0.0,
        mag_bias_gauss=0.0,
        accel_noise_mss=0.0,
        gyro_noise_rads=0.0,
        mag_noise_gauss=0.0,
        vib_accel_mss=0.0,
        vib_gyro_rads=0.0,
    )


def split_tlog(data: bytes) -> list[tuple[int, bytes]]:
    """A .tlog's records as (tlog timestamp µs, one raw MAVLink frame); asserts the framing is exact
    (no stray bytes anywhere)."""
    out = []
    i, n = 0, len(data)
    while i < n:
        assert i + 8 <= n, f"truncated tlog timestamp at byte {i}"
        (ts,) = TLOG_HEADER.unpack_from(data, i)
        j = i + 8
        magic = data[j]
        if magic == 0xFD:  # MAVLink 2: 10-byte header, payload, CRC, optional 13-byte signature
            length = 12 + data[j + 1] + (13 if data[j + 2] & 0x01 else 0)
        elif magic == 0xFE:  # MAVLink 1
            length = 8 + data[j + 1]
        else:
            raise AssertionError(f"byte {j}: 0x{magic:02x} is not a MAVLink start byte")
        assert j + length <= n, f"truncated frame at byte {j}"
        out.append((ts, data[j : j + length]))
        i = j + length
    return out


@pytest.fixture(scope="session")
def read_tlog() -> Callable[[Path], list[tuple[int, Any]]]:
    """``read_tlog(path)``: [(vehicle time_usec, decoded message)] of every record in a tlog
    written by ``TlogWriter``, each frame parsed on its own by pymavlink (a CRC error fails)."""
    from fdid import mav
    from firmware_sim.mavlink_out import TLOG_EPOCH_USEC

    def read(path: Path) -> list[tuple[int, Any]]:
        common = mav.common()
        parser = common.MAVLink(None)
        parser.robust_parsing = False
        out = []
        for ts, frame in split_tlog(Path(path).read_bytes()):
            msgs = parser.parse_buffer(frame)
            assert msgs is not None and len(msgs) == 1, f"frame {frame.hex()} did not parse"
            out.append((ts - TLOG_EPOCH_USEC, msgs[0]))
        assert parser.total_receive_errors == 0
        return out

    return read


@pytest.fixture
def keep_signal_handlers():
    """``firmware_sim.cli.main`` installs SIGINT/SIGTERM handlers for a flight: put them back."""
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    for s, h in saved.items():
        signal.signal(s, h)


# --- learning fixtures (fdid train/export on a tiny campaign) ---------------------------------

TINY_RECIPE = """\
seed: 3
threads: 1
data: {val_fraction: 0.3, max_normal_windows: 3000, detector_stride: 4, classify_stride: 2}
autoenc: {lstm_units: 8, conv: {filters: [16, 16, 16]}}
dclnn: {lstm_units: 16, dense: 32, conv: {filters: [16, 16, 16]}}
optim_autoenc: {epochs: 2, batch: 256}
optim_dclnn: {epochs: 2, batch: 256}
hard_negatives: {count: 40, epochs: 1}
namer: {min_windows: 20, optim: {epochs: 1, batch: 256}}
decision: {detector_every: 2}
"""


@pytest.fixture(scope="session")
def tiny_campaign(tmp_path_factory) -> Path:
    """20 short recorded flights (every category once or so), made once per test session."""
    pytest.importorskip("jsbsim")
    from firmware_sim.campaign import CampaignSpec, run_campaign

    out = tmp_path_factory.mktemp("tiny_campaign")
    run_campaign(
        CampaignSpec(flights=20, seed=4242, duration_s=10.0), out, workers=2, progress=False
    )
    return out


@pytest.fixture(scope="session")
def tiny_checkpoint(tiny_campaign: Path, tmp_path_factory) -> Path:
    """``fdid train`` with a tiny recipe on the tiny campaign."""
    pytest.importorskip("torch")
    from fdid.cli import main

    d = tmp_path_factory.mktemp("tiny_train")
    recipe = d / "recipe.yaml"
    recipe.write_text(TINY_RECIPE)
    ckpt = d / "checkpoint"
    rc = main(
        [
            "train",
            "--data",
            str(tiny_campaign),
            "--out",
            str(ckpt),
            "--config",
            str(recipe),
            "--workers",
            "2",
        ]
    )
    assert rc == 0
    return ckpt


@pytest.fixture(scope="session")
def tiny_bundle(tiny_checkpoint: Path, tmp_path_factory) -> Path:
    """``fdid export`` of the tiny checkpoint: a real (if untrained) ONNX bundle."""
    from fdid.cli import main

    out = tmp_path_factory.mktemp("tiny_bundle") / "bundle"
    assert main(["export", "--checkpoint", str(tiny_checkpoint), "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="session")
def tiny_outputs_bundle(tiny_campaign: Path, tmp_path_factory) -> Path:
    """``fdid train`` + ``export`` of the tiny recipe with the motor outputs as channels."""
    pytest.importorskip("torch")
    d = tmp_path_factory.mktemp("tiny_outputs")
    recipe = TINY_RECIPE.replace("data: {", "data: {channels: [accel, gyro, outputs], ")
    return train_and_export(tiny_campaign, recipe, d)


def train_and_export(campaign: Path, recipe: str, d: Path) -> Path:
    """``fdid train`` with ``recipe`` (written to ``d/recipe.yaml``) on ``campaign``, then
    ``fdid export``: the bundle, ``d/bundle``."""
    from fdid.cli import main

    (d / "recipe.yaml").write_text(recipe)
    ckpt, out = d / "checkpoint", d / "bundle"
    args = [
        "train",
        "--data",
        str(campaign),
        "--out",
        str(ckpt),
        "--config",
        str(d / "recipe.yaml"),
    ]
    assert main([*args, "--workers", "2"]) == 0
    assert main(["export", "--checkpoint", str(ckpt), "--out", str(out)]) == 0
    return out
