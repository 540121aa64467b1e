"""Where a recorded flight's normal part ends: at a fault's onset or at a crash, whichever is
first; the normal hours and windows follow."""

from __future__ import annotations

import numpy as np

from fdid.dataset import WARMUP_S, FlightData
from fdid.learn.config import DataConfig
from fdid.learn.data import normal_windows


def _flight(fault: dict, contact_s: float | None) -> FlightData:
    t = (np.arange(0, 20.0, 0.01) * 1e6).astype(np.int64) + 5_000_000
    label = {
        "fault": fault,
        "boot_time_usec": 5_000_000,
        "stats": {"ground_contact_s": contact_s},
    }
    return FlightData("f", "c", label, t, np.zeros((len(t), 9)), np.zeros(len(t), np.int64))


def test_a_crash_ends_normal_flight() -> None:
    f = _flight({"kind": "none", "motors": []}, 12.0)
    assert f.normal_end_usec == 17_000_000
    assert abs(f.normal_duration_s() - (12.0 - WARMUP_S)) < 0.02
    x, _ = normal_windows([f], DataConfig(), 1)
    full, _ = normal_windows([_flight({"kind": "none", "motors": []}, None)], DataConfig(), 1)
    assert 0 < len(x) < len(full)
    assert len(full) - len(x) == 800  # 8 s at 100 Hz after the crash


def test_the_earlier_of_onset_and_crash() -> None:
    onset = {"kind": "prop_loss", "motors": [1], "onset_time_usec": 10_000_000}
    assert _flight(onset, 12.0).normal_end_usec == 10_000_000
    assert _flight(onset, 3.0).normal_end_usec == 8_000_000
    assert _flight({"kind": "none", "motors": []}, None).normal_end_usec is None
