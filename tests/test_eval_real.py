"""``fdid eval`` over the real logs in ``../shared/data/real`` (skipped where absent): the report
states the false alarms per flight-hour of the real flights, which flights had no label (taken as
normal), the damaged-propeller flights apart (no propeller loss: neither false alarms nor
misses), and the logs skipped because their IMU is too slow for the bundle, with why; nothing
is written into the shared folder (its cache goes elsewhere)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fdid.cli import main
from fdid.dataset import FlightData, _cache_dir

SLOW = {  # the real logs whose IMU is too slow for the bundle (README of data/real)
    "arducopter-3.5.7-pixhawk-flight-a.tlog",
    "arducopter-3.5.7-pixhawk-flight-b.tlog",
    "arducopter-4.1.3-quadx-hover-good-prop.bin",
    "arducopter-4.1.3-quadx-hover-20mm-cut-prop.bin",
    "arducopter-sitl-quadx-motor1-loss.bin",
}
NOMINAL = {"quadcarbono_M1_Hnominal_corto", "quadcarbono_1000_M1_Hnominal_1000g"}
DAMAGED = {
    "quadcarbono_M1_Hasymm164",
    "quadcarbono_1000_M1_Hasymm164_1000g",
    "garage_manual_M2_H12",
}
UNLABELLED = {"px4-sample", "px4-fmuv3-damaged-prop-13"}


@pytest.fixture(scope="module")
def real_report(shared_real_dir: Path, repo_root: Path, tmp_path_factory) -> tuple[dict, str]:
    """``fdid eval --data ../shared/data/real`` with the shipped bundle, once."""
    tmp = tmp_path_factory.mktemp("eval_real")
    mp = pytest.MonkeyPatch()
    mp.setenv("FDID_CACHE_DIR", str(tmp / "cache"))  # not the user's cache, not the shared folder
    try:
        rc = main(
            [
                "eval",
                "--data",
                str(shared_real_dir),
                "--models",
                str(repo_root / "models"),
                "--report",
                str(tmp / "report"),
                "--workers",
                "2",
            ]
        )
    finally:
        mp.undo()
    assert rc == 0
    assert not list(shared_real_dir.rglob(".fdid-cache")), "a cache was written into shared/"
    doc = json.loads((tmp / "report" / "report.json").read_text())
    return doc, (tmp / "report" / "report.md").read_text()


def test_slow_logs_skipped_with_reason(real_report):
    doc, md = real_report
    skipped = {s["file"]: s for s in doc["meta"]["skipped"]}
    assert set(skipped) == SLOW
    for s in skipped.values():
        assert s["imu_rate_hz"] < 90 and "below the 90 Hz the model needs" in s["reason"]
    assert "LOG_BITMASK" in skipped["arducopter-4.1.3-quadx-hover-good-prop.bin"]["what_to_set"]
    assert "Skipped (IMU too slow, or no motor outputs for a bundle that reads them): 5" in md
    assert all(f"`{name}`" in md for name in SLOW)


def test_false_alarms_per_flight_hour_of_real_flights(real_report):
    doc, md = real_report
    lab = doc["summary"]["labels"]
    normal, unl = lab["labelled_normal"], lab["unlabelled"]
    assert set(normal["flights"]) == NOMINAL and set(unl["flights"]) == UNLABELLED
    assert normal["normal_flight_hours"] > 0.05  # about 4 minutes airborne
    fa_h = normal["false_alarms_per_flight_hour"]
    assert fa_h == pytest.approx(normal["false_alarms"] / normal["normal_flight_hours"], rel=2e-3)
    assert f"**{_fmt(fa_h)} per flight-hour**" in md
    assert "No label beside the recording, taken as normal flights" in md
    d = doc["summary"]["detection"]
    assert d["false_alarms"] == normal["false_alarms"] + unl["false_alarms"]
    assert doc["summary"]["flights"] == len(NOMINAL | DAMAGED | UNLABELLED)


def test_damaged_propellers_are_no_propeller_losses(real_report):
    doc, md = real_report
    s = doc["summary"]
    pf = s["labels"]["persistent_fault"]
    assert set(pf["flights"]) == DAMAGED and pf["airborne_hours"] > 0.05
    assert s["detection"]["prop_loss_flights"] == 0  # not taken as propeller losses
    rows = {r["flight"]: r for r in s["labels"]["per_flight"]}
    for name in DAMAGED:
        assert rows[name]["false_alarms"] == 0 and rows[name]["normal_flight_hours"] == 0
        assert rows[name]["persistent_fault"].startswith("propeller_damage M")
    assert "With a persistent fault the whole flight" in md


def test_whole_flight_damage_is_never_normal():
    t = np.arange(0, 5_000_000, 10_000, dtype=np.int64) + 7_000_000
    label = {
        "fault": {"kind": "none", "motors": []},
        "persistent_fault": {"kind": "propeller_damage", "motors": [1], "whole_flight": True},
    }
    f = FlightData("f", "c", label, t, np.zeros((len(t), 9)), np.zeros(len(t), np.int64))
    assert f.normal_end_usec == t[0] and f.normal_duration_s() == 0.0
    assert f.fault_class.kind == "none" and f.persistent_fault["motors"] == [1]
    until = {**label, "normal_until_usec": 9_000_000}
    g = FlightData("g", "c", until, t, np.zeros((len(t), 9)), np.zeros(len(t), np.int64))
    assert g.normal_end_usec == 9_000_000


def test_read_only_folder_is_cached_elsewhere(tmp_path, monkeypatch):
    ro = tmp_path / "ro"
    ro.mkdir()
    monkeypatch.delenv("FDID_CACHE_DIR", raising=False)
    assert _cache_dir(ro) == ro / ".fdid-cache"
    ro.chmod(0o555)
    try:
        monkeypatch.setenv("HOME", str(tmp_path / "home"))
        assert _cache_dir(ro).is_relative_to(tmp_path / "home" / ".cache" / "fdid")
        monkeypatch.setenv("FDID_CACHE_DIR", str(tmp_path / "c"))
        assert _cache_dir(ro).parent == tmp_path / "c"
    finally:
        ro.chmod(0o755)


def _fmt(v: float) -> str:
    return f"{v:.4g}"
