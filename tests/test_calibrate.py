"""``fdid calibrate``: the checks that leave flights out, the fit (normalisation, thresholds never
below the base's), the leave-one-out report, and the written bundle loaded by the daemon."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from fdid.calibration.checks import CRASH_G, G_MSS, check_flight
from fdid.calibration.report import poisson_upper_95
from fdid.dataset import FlightData

RATE_HZ = 100.0
REPO = Path(__file__).resolve().parents[1]
MODELS = REPO / "models"


def _flight(
    seconds: float = 60.0, label: dict | None = None, imu_rate: float = 200.0, spike_g: float = 0
) -> FlightData:
    n = int(seconds * RATE_HZ)
    t = 10_000_000 + np.arange(n, dtype=np.int64) * 10_000
    v = np.zeros((n, 9), np.float32)
    v[:, 2] = -G_MSS
    if spike_g:
        v[n // 2 : n // 2 + 5, 2] = -spike_g * G_MSS
    return FlightData(
        "f", "c", label or {"fault": {"kind": "none", "motors": []}}, t, v, np.zeros(n, np.int64),
        spans=((int(t[0]), None),), rate_hz=RATE_HZ, imu_rate_hz=imu_rate,
    )  # fmt: skip


def test_a_plain_normal_flight_is_used():
    c = check_flight(_flight(), RATE_HZ, needs_outputs=False)
    assert c.used and c.reasons == []
    assert c.airborne_s == pytest.approx(59.0, abs=0.1)  # the first second is the warm-up
    assert c.peak_g == pytest.approx(1.0, abs=1e-3)


@pytest.mark.parametrize(
    ("flight", "needs_outputs", "says"),
    [
        (_flight(label={"fault": {"kind": "prop_loss", "motors": [2]}}), False, "had a fault"),
        (_flight(label={"fault": {"kind": "none", "motors": []},
                        "persistent_fault": {"kind": "propeller_damage", "motors": [1]}}),
         False, "fault throughout"),
        (_flight(imu_rate=50.0), False, "too slow: its IMU runs at 50 Hz"),
        (_flight(seconds=15.0), False, "not airborne"),
        (_flight(spike_g=CRASH_G + 4), False, "looks like a crash"),
        (_flight(), True, "no motor outputs"),
    ],
)  # fmt: skip
def test_flights_that_cannot_be_fitted_on_are_left_out_saying_why(flight, needs_outputs, says):
    c = check_flight(flight, RATE_HZ, needs_outputs)
    assert not c.used
    assert any(says in r for r in c.reasons), c.reasons


def test_a_vibration_spike_is_no_crash():
    """One sample at 10 g is a knock or vibration, not a crash: the check averages over 30 ms."""
    f = _flight()
    f.values[3000, 2] = -10 * G_MSS
    assert check_flight(f, RATE_HZ, False).used


def test_poisson_bound():
    assert poisson_upper_95(0) == pytest.approx(2.996, abs=1e-3)
    assert poisson_upper_95(1) == pytest.approx(4.744, abs=1e-3)


# --- end to end, with the shipped models and real simulated flights ------------------------


@pytest.fixture(scope="module")
def vehicle_flights(tmp_path_factory) -> Path:
    """Five normal flights of 45 s of the camera14 preset (a vehicle the models never saw), and
    a fifth with a motor loss and no label (a user's log that holds a fault)."""
    pytest.importorskip("jsbsim")
    from firmware_sim.campaign import CampaignSpec, run_campaign

    if not (MODELS / "manifest.json").is_file():
        pytest.skip("no model bundle in models/ (make models)")
    root = tmp_path_factory.mktemp("vehicle")
    normal, faults = root / "normal", root / "faults"
    spec = CampaignSpec(flights=5, seed=77, duration_s=45.0, kinds=("none",),
                        vehicles=("camera14",))  # fmt: skip
    run_campaign(spec, normal, workers=2, progress=False)
    spec = CampaignSpec(flights=1, seed=78, duration_s=60.0, kinds=("prop_loss",),
                        vehicles=("camera14",))  # fmt: skip
    run_campaign(spec, faults, workers=1, progress=False)
    logs = root / "logs"
    logs.mkdir()
    for p in sorted(normal.glob("flight_*")):
        shutil.copy(p, logs / p.name)
    tlog = next(faults.glob("flight_*.tlog"))
    shutil.copy(tlog, logs / "unlabelled_loss.tlog")  # its label is not copied
    return logs


@pytest.fixture(scope="module")
def calibrated(vehicle_flights: Path, tmp_path_factory) -> tuple[Path, int]:
    from fdid.cli import main

    out = tmp_path_factory.mktemp("cal") / "bundle"
    rc = main(["calibrate", "--models", str(MODELS), "--logs", str(vehicle_flights),
               "--out", str(out)])  # fmt: skip
    return out, rc


def test_calibrate_writes_a_bundle_the_daemon_loads(calibrated):
    from fdid.bundles import load_models

    out, rc = calibrated
    assert rc == 0
    models = load_models(out)
    assert models.outputs is not None  # the flights have the outputs: both bundles calibrated
    base = json.loads((MODELS / "manifest.json").read_text())
    m = json.loads((out / "manifest.json").read_text())
    cal = m["calibration"]
    assert cal["base"]["manifest_sha256"] and cal["base"]["path"] == str(MODELS)
    assert len(cal["flights"]) == 5 and all(f["normal_s"] > 20 for f in cal["flights"])
    assert m["files"] == base["files"]  # the same networks
    assert m["detector"]["mahalanobis_mean"] != base["detector"]["mahalanobis_mean"]  # refitted
    # never more sensitive than the base bundle: each threshold at or above the base's
    assert m["detector"]["threshold"] >= base["detector"]["threshold"]
    for key in ("fault_threshold", "slow_threshold"):
        assert m["classifier"][key] >= base["classifier"][key]


def test_the_normalisation_is_the_one_the_held_out_flights_chose(calibrated, vehicle_flights):
    from fdid.bundle import load_bundle
    from fdid.dataset import load_campaign
    from fdid.windows import relative_to_window

    out, _ = calibrated
    for sub in ("", "outputs"):
        b = load_bundle(out / sub)
        cal = json.loads((out / sub / "manifest.json").read_text())["calibration"]
        tried = cal["normalisation_candidates"]
        assert set(tried) == {"vehicle", "base"}
        best = min(tried, key=lambda k: (tried[k]["false_alarms"], tried[k]["mean_peak"]))
        assert cal["normalisation"] == best
        if best == "base":
            base = load_bundle(MODELS / sub)
            np.testing.assert_array_equal(b.normaliser.mean, base.normaliser.mean)
            continue
        used = {f["name"] for f in cal["flights"]}
        flights = [f for f in load_campaign(vehicle_flights, b.rate_hz) if f.name in used]
        runs = [r for f in flights for r in f.normal_runs(b.window, b.stride, b.channels)[0]]
        x = np.concatenate(runs).astype(np.float64)
        # a bundle with the outputs relative to the window keeps them so: its spread is theirs
        x = relative_to_window(x, b.normaliser.relative).reshape(-1, len(b.channels))
        np.testing.assert_allclose(b.normaliser.mean, x.mean(axis=0), rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(b.normaliser.std, x.std(axis=0), rtol=1e-5)


def test_the_unlabelled_loss_is_found_and_left_out(calibrated):
    out, _ = calibrated
    report = json.loads((out / "report.json").read_text())
    by_name = {f["name"]: f for f in report["flights"]}
    loss = by_name["unlabelled_loss"]
    assert not loss["used"]
    assert any("crash" in r or "looks like a fault" in r for r in loss["reasons"]), loss
    assert sum(f["used"] for f in report["flights"]) == 5


def test_the_report_says_the_held_out_false_alarm_rate(calibrated):
    out, _ = calibrated
    report = json.loads((out / "report.json").read_text())
    for b in report["bundles"]:
        loo = b["leave_one_out"]
        assert loo["hours"] == pytest.approx(sum(f["hours"] for f in b["flights"]), rel=1e-2)
        assert loo["false_alarms"] == sum(f["false_alarms"] for f in b["flights"])
        assert loo["per_hour_upper_95"] >= loo["per_hour"]
        assert any("minutes of normal flight" in w for w in b["warnings"])  # 3 min < 10
        # every trigger of the bundle: the outputs bundle's trim trigger too
        want = {"detector", "fast", "slow"} | ({"trim"} if "trim" in b["thresholds"] else set())
        assert set(b["flights"][0]["peaks_over_threshold"]) == want
    text = (out / "report.txt").read_text()
    assert "leave one flight out" in text and "left out unlabelled_loss" in text


def test_replay_runs_the_calibrated_bundle(calibrated, vehicle_flights, capsys):
    from fdid.cli import main

    out, _ = calibrated
    tlog = sorted(vehicle_flights.glob("flight_*.tlog"))[0]
    capsys.readouterr()
    assert main(["replay", str(tlog), "--models", str(out)]) == 0
    said = capsys.readouterr().out
    assert f"models: {out} (fitted by fdid calibrate on 5 flights)" in said
    assert "MOTOR OUTPUTS IN USE" in said  # the calibrated outputs bundle decided


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--out", str(MODELS)], "must not be the base"),
        (["--logs", "/nonexistent/flight.tlog"], "no such file"),
    ],
)
def test_bad_arguments_are_one_clear_error(args, says, tmp_path, capsys):
    from fdid.cli import main

    argv = ["calibrate", "--models", str(MODELS), "--logs", str(tmp_path), "--out",
            str(tmp_path / "o"), *args]  # fmt: skip
    if not (MODELS / "manifest.json").is_file():
        pytest.skip("no model bundle in models/ (make models)")
    assert main(argv) == 2
    assert says in capsys.readouterr().err


def test_normalisation_asked_for_is_the_one_used(vehicle_flights, tmp_path, capsys):
    """``--normalisation base``: only the base's is tried, and the bundles keep its mean and
    spread; the report says it was asked for."""
    from fdid.bundle import load_bundle
    from fdid.cli import main

    out = tmp_path / "bundle"
    rc = main(["calibrate", "--models", str(MODELS), "--logs", str(vehicle_flights),
               "--out", str(out), "--normalisation", "base"])  # fmt: skip
    assert rc == 0
    for sub in ("", "outputs"):
        cal = json.loads((out / sub / "manifest.json").read_text())["calibration"]
        assert cal["normalisation"] == "base"
        assert set(cal["normalisation_candidates"]) == {"base"}
        b, base = load_bundle(out / sub), load_bundle(MODELS / sub)
        np.testing.assert_array_equal(b.normaliser.mean, base.normaliser.mean)
        np.testing.assert_array_equal(b.normaliser.std, base.normaliser.std)
    assert "normalisation: the base's (--normalisation base; held out" in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:  # argparse: a usage error
        main(["calibrate", "--logs", str(vehicle_flights), "--out", str(tmp_path / "x"),
              "--normalisation", "mine"])  # fmt: skip
    assert e.value.code == 2


def test_the_held_out_flights_choose_the_normalisation():
    from fdid.calibration.fit import Candidate, HeldOut, best
    from fdid.windows import Normaliser

    def cand(name, alarms, peak):
        held = [HeldOut("f", 0.1, alarms, {"detector": peak, "fast": peak / 2}, 0.0, False)]
        return Candidate(name, Normaliser(np.zeros(1), np.ones(1)), [], held)

    assert best([cand("vehicle", 2, 0.5), cand("base", 0, 0.9)]).name == "base"
    assert best([cand("vehicle", 1, 0.7), cand("base", 1, 0.8)]).name == "vehicle"


def test_a_calibrated_bundle_refuses_networks_not_its_bases(calibrated, tmp_path):
    """The base changed under it: other ONNX files than those it was calibrated with."""
    from fdid.bundle import load_bundle, sha256_file
    from fdid.errors import BundleError

    out, _ = calibrated
    copy = tmp_path / "b"
    shutil.copytree(out, copy, ignore=shutil.ignore_patterns("outputs"))
    other = MODELS / "outputs" / "classifier.onnx"  # another base's classifier
    shutil.copy(other, copy / "classifier.onnx")
    m = json.loads((copy / "manifest.json").read_text())
    m["files"]["classifier.onnx"] = sha256_file(other)  # consistent files, a changed base
    (copy / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(BundleError, match="changed base"):
        load_bundle(copy)


def test_part_of_a_flight():
    from fdid.dataset import split_slice

    f = _flight(seconds=100.0)
    first = f.sliced(None, "60%")
    rest = f.sliced("60%", None)
    assert first.name == "f@:60%" and rest.name == "f@60%:"
    assert first.duration_s == pytest.approx(60.0, abs=0.02)
    assert rest.duration_s == pytest.approx(40.0, abs=0.02)
    assert len(first.time_usec) + len(rest.time_usec) == len(f.time_usec)
    t0 = int(f.time_usec[0])
    (a, b), (c, d) = first.spans[0], rest.spans[0]
    assert a == t0 and b == c and b == pytest.approx(t0 + 60_000_000, abs=10_000)
    assert d is None  # open to the end, as the recording's span was
    assert f.sliced("10", "20.5").duration_s == pytest.approx(10.5, abs=0.02)
    assert split_slice("dir/flight.tlog@:60%") == ("dir/flight.tlog", (None, "60%"))
    assert split_slice("dir/flight.tlog@12.5:30") == ("dir/flight.tlog", ("12.5", "30"))
    assert split_slice("dir/flight.tlog") == ("dir/flight.tlog", None)
    with pytest.raises(Exception, match="empty"):
        f.sliced("70%", "60%")


def test_one_flight_is_held_out_in_parts(vehicle_flights, tmp_path):
    """Too few flights to hold out one at a time: each is cut into parts, held out in turn."""
    from fdid.cli import main

    tlog = sorted(vehicle_flights.glob("flight_*.tlog"))[0]
    out = tmp_path / "one"
    assert main(["calibrate", "--models", str(MODELS), "--logs", f"{tlog}@:90%", "--out",
                 str(out)]) == 0  # fmt: skip
    report = json.loads((out / "report.json").read_text())
    held = report["bundles"][0]["flights"]
    assert len(held) >= 2 and all(h["name"].startswith(f"{tlog.stem}@:90%@") for h in held)
    assert any("held out part by part" in w for w in report["warnings"])


# --- leave-one-flight-out on synthetic scores: fake networks, a known anomaly in one flight ---


class _Net:
    """An ONNX session look-alike: ``fn`` of the (B, window, C) windows."""

    def __init__(self, fn):
        self.fn = fn

    def run(self, _names, feeds):
        return [self.fn(feeds["x"]).astype(np.float32)]


def _fake_bundle():
    from fdid.bundle import Bundle
    from fdid.classes import DEFAULT_CLASSES
    from fdid.decision import DecisionConfig
    from fdid.scoring import Mahalanobis
    from fdid.windows import Normaliser

    k = len(DEFAULT_CLASSES)
    none = next(i for i, c in enumerate(DEFAULT_CLASSES) if c.kind == "none")

    def errors(x):  # how far the window's last 5 samples of channel 0 are from 0
        return np.stack([np.abs(x[:, -5:, 0]).mean(axis=1), np.abs(x[:, :, 1]).mean(axis=1)], 1)

    def log_probs(x):  # "no fault" unless channel 0 steps up in the last samples
        step = x[:, -5:, 0].mean(axis=1)
        lp = np.full((len(x), k), -12.0)
        lp[:, none] = -np.logaddexp(0, step * 4 - 8)
        lp[:, (none + 1) % k] = -np.logaddexp(0, 8 - step * 4)
        return lp

    return Bundle(
        Path("fake"), {"classifier": {}, "files": {}}, RATE_HZ, 25, 2, list(range(6)),
        Normaliser(np.zeros(6), np.ones(6)), Mahalanobis.from_params(np.zeros(2), np.eye(2)),
        5.0, DecisionConfig(), DEFAULT_CLASSES, _Net(errors), _Net(log_probs), 4.0, 3.0,
    )  # fmt: skip


def _noisy_flight(name: str, seed: int, anomaly_at_s: float | None = None) -> FlightData:
    rng = np.random.default_rng(seed)
    f = _flight(seconds=60.0)
    f.name = name
    f.values[:, :6] = rng.normal(0.0, 1.0, (len(f.values), 6)).astype(np.float32)
    if anomaly_at_s is not None:  # 3 s of a step no normal flight shows
        i = int(anomaly_at_s * RATE_HZ)
        f.values[i : i + 300, 0] += 6.0
    return f


def test_leave_one_out_finds_the_flight_with_the_anomaly():
    from fdid.calibration import fit as cf

    b = _fake_bundle()
    flights = [_noisy_flight(f"n{k}", k) for k in range(5)]
    flights.append(_noisy_flight("odd", 99, anomaly_at_s=30.0))
    runs = cf.score_runs(b, b.normaliser, [cf.flight_runs(b, f) for f in flights])
    held = cf.leave_one_out(b, runs, b.normaliser, 0.05, "empirical")
    by = {h.name: h for h in held}
    assert by["odd"].fault_like and by["odd"].false_alarms >= 1
    assert by["odd"].peaks["fast"] > 1.0  # over the threshold fitted on the other five
    assert not any(by[f"n{k}"].fault_like for k in range(5))
    # thresholds from the five normal flights alone: at or above the base's, and above every
    # debounced peak they show (the empirical rule at 0.05 per hour allows none in 0.08 h)
    fit = cf.fit_parts(b, b.normaliser, runs[:5], 0.05, "empirical")
    assert fit.thresholds["fault_threshold"] >= b.fault_threshold
    assert fit.thresholds["threshold"] >= b.threshold
    from fdid.evaluation.flights import classifier_evidence
    from fdid.scoring import debounced

    d = b.decision
    for r in runs[:5]:
        for idx in r.runs:
            ev = debounced(classifier_evidence(b, r.logp[idx]), d.fault_debounce_n,
                           d.fault_debounce_m)  # fmt: skip
            assert ev.max() <= fit.thresholds["fault_threshold"]


def test_real_logs_that_cannot_be_fitted_on_are_one_error_naming_each(shared_real_dir, tmp_path,
                                                                      capsys):  # fmt: skip
    """A .bin whose IMU is logged at 25 Hz and a .ulg on the ground: said, flight by flight."""
    from fdid.cli import main

    if not (MODELS / "manifest.json").is_file():
        pytest.skip("no model bundle in models/ (make models)")
    logs = [shared_real_dir / "ardupilot-bin" / "arducopter-4.1.3-quadx-hover-good-prop.bin",
            shared_real_dir / "px4-sample.ulg"]  # fmt: skip
    argv = ["calibrate", "--models", str(MODELS), "--logs", *map(str, logs), "--out",
            str(tmp_path / "o")]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "arducopter-4.1.3-quadx-hover-good-prop: too slow" in err
    assert "px4-sample: not airborne" in err
    assert "Traceback" not in err


@pytest.mark.parametrize("suffix", [".ulg", ".bin"])
def test_calibrate_from_px4_and_ardupilot_logs(vehicle_flights, tmp_path, suffix):
    """The same flights as PX4 .ulg and ArduPilot .bin logs (written from the tlogs): read by the
    daemon's own log readers, fitted on like the tlogs."""
    from fdid.cli import main
    from fdid.recording import open_recording
    from fdid.recording.writers import recording_to_bin, recording_to_ulg

    write = recording_to_ulg if suffix == ".ulg" else recording_to_bin
    logs = tmp_path / "logs"
    logs.mkdir()
    for tlog in sorted(vehicle_flights.glob("flight_*.tlog")):
        (logs / (tlog.stem + suffix)).write_bytes(write(open_recording(tlog)))
    out = tmp_path / "cal"
    assert main(["calibrate", "--models", str(MODELS), "--logs", str(logs), "--out",
                 str(out)]) == 0  # fmt: skip
    report = json.loads((out / "report.json").read_text())
    assert sum(f["used"] for f in report["flights"]) == 5
    assert [b["bundle"] for b in report["bundles"]] == ["IMU-only", "motor-outputs"]


def test_below_base_takes_the_vehicles_thresholds_but_keeps_the_classifier_sure():
    """``--below-base``: a vehicle calmer than the base's training flight gets thresholds from
    its own flights alone, even under the base's; the classifier's triggers never under
    ``MIN_EVIDENCE`` (90 % sure of a fault), however calm the flights."""
    from fdid.calibration import fit as cf

    b = _fake_bundle()
    flights = [_noisy_flight(f"n{k}", k) for k in range(5)]
    runs = cf.score_runs(b, b.normaliser, [cf.flight_runs(b, f) for f in flights])
    floored = cf.fit_parts(b, b.normaliser, runs, 0.05, "empirical")
    free = cf.fit_parts(b, b.normaliser, runs, 0.05, "empirical", below_base=True)
    # the fake's normal evidence is about -8: the base's 4.0 and 3.0 hold it, MIN_EVIDENCE too
    assert floored.thresholds["fault_threshold"] == b.fault_threshold
    assert free.thresholds["fault_threshold"] == pytest.approx(cf.MIN_EVIDENCE)
    assert free.thresholds["slow_threshold"] == pytest.approx(cf.MIN_EVIDENCE)
    assert b.fault_threshold > cf.MIN_EVIDENCE
    # the detector's: the highest debounced peak of the flights, floored or not by the base's
    det = free.thresholds["threshold_choice"]
    assert free.thresholds["threshold"] == det["empirical"]
    assert floored.thresholds["threshold"] == max(det["empirical"], b.threshold)
    # and the held-out estimate is made the same way
    held = cf.leave_one_out(b, runs, b.normaliser, 0.05, "empirical", below_base=True)
    assert len(held) == 5 and not any(h.fault_like for h in held)


@pytest.mark.slow
def test_below_base_is_said_in_the_manifest_and_the_report(vehicle_flights, tmp_path, capsys):
    from fdid.cli import main

    out = tmp_path / "bundle"
    rc = main(["calibrate", "--models", str(MODELS), "--logs", str(vehicle_flights),
               "--out", str(out), "--below-base"])  # fmt: skip
    assert rc == 0
    m = json.loads((out / "manifest.json").read_text())
    assert m["calibration"]["thresholds_below_base"] is True
    assert json.loads((out / "report.json").read_text())["thresholds_below_base"] is True
    assert "the vehicle's alone (--below-base)" in capsys.readouterr().out
    from fdid.calibration.fit import MIN_EVIDENCE

    for key in ("fault_threshold", "slow_threshold"):
        assert m["classifier"][key] >= MIN_EVIDENCE - 1e-9
    # the trim trigger's threshold stays at or above the base's: its statistic, a command held
    # off the others' for seconds, has too few independent values in the vehicle's flights
    mo = json.loads((out / "outputs" / "manifest.json").read_text())["classifier"]
    base = json.loads((MODELS / "outputs" / "manifest.json").read_text())["classifier"]
    assert base["trim_threshold"] is not None
    assert mo["trim_threshold"] >= base["trim_threshold"]


def test_held_out_rule_takes_the_stricter_rule_only_where_a_held_out_flight_went_over():
    """``--rule held-out``: thresholds a held-out flight went over (the empirical rule, fitted
    on the other flights, placed them too low for it) take the stricter rule, the others stay
    empirical."""
    from fdid.calibration import fit as cf

    def held(name: str, **peaks: float) -> cf.HeldOut:
        return cf.HeldOut(name, 0.03, 0, peaks, 0.0, False)

    over = [held("a", detector=1.07, fast=0.4), held("b", detector=0.9, fast=0.8, trim=1.2)]
    assert cf.reached(over) == {"threshold", "trim_threshold"}
    assert cf.reached([held("c", detector=1.0, slow=0.99)]) == frozenset()
    b = _fake_bundle()
    flights = [_noisy_flight(f"n{k}", k) for k in range(5)]
    runs = cf.score_runs(b, b.normaliser, [cf.flight_runs(b, f) for f in flights])
    empirical = cf.fit_parts(b, b.normaliser, runs, 0.05, "empirical", below_base=True)
    stricter = cf.fit_parts(b, b.normaliser, runs, 0.05, "stricter", below_base=True)
    mixed = cf.fit_parts(
        b, b.normaliser, runs, 0.05, "empirical", below_base=True, stricter={"threshold"}
    )
    t = mixed.thresholds
    assert t["threshold"] == stricter.thresholds["threshold"]
    assert t["threshold"] > empirical.thresholds["threshold"]  # the tail is above the peaks
    assert t["fault_threshold"] == empirical.thresholds["fault_threshold"]
    assert t["slow_threshold"] == empirical.thresholds["slow_threshold"]


def test_held_out_rule_is_said_in_the_manifest(vehicle_flights, tmp_path, capsys):
    from fdid.bundle import load_bundle
    from fdid.calibration.fit import PEAK_KEYS
    from fdid.cli import main

    out = tmp_path / "bundle"
    rc = main(["calibrate", "--models", str(MODELS), "--logs", str(vehicle_flights),
               "--out", str(out), "--normalisation", "base", "--rule", "held-out"])  # fmt: skip
    assert rc == 0
    for sub in ("", "outputs"):
        m = json.loads((out / sub / "manifest.json").read_text())
        cal = m["calibration"]
        assert m["decision"]["threshold_rule"] == cal["threshold_rule"] == "empirical"
        assert set(cal["stricter_thresholds"]) <= set(PEAK_KEYS.values())
        load_bundle(out / sub)  # the daemon loads it
    report = json.loads((out / "report.json").read_text())
    assert report["threshold_rule"] == "held-out"
    said = capsys.readouterr().out.count("--rule held-out: the stricter rule for")
    tightened = 0
    for section, sub in zip(report["bundles"], ("", "outputs"), strict=True):
        cal = json.loads((out / sub / "manifest.json").read_text())["calibration"]
        assert section["stricter_thresholds"] == cal["stricter_thresholds"]
        tightened += bool(cal["stricter_thresholds"])
    assert said == tightened  # the text says which, for each bundle tightened


def test_the_torque_trigger_is_refitted_on_the_vehicle(calibrated):
    """The base's command model is the F450's: the calibrated outputs bundle carries one fitted
    on the vehicle's own flights, its threshold the highest of each flight held out."""
    base = json.loads((MODELS / "outputs" / "manifest.json").read_text())
    if "torque" not in base:
        pytest.skip("the shipped outputs bundle has no torque trigger")
    out, rc = calibrated
    assert rc == 0
    m = json.loads((out / "outputs" / "manifest.json").read_text())
    tq = m["torque"]
    assert tq["model"]["coef"] != base["torque"]["model"]["coef"]  # refitted
    assert tq["model"]["res_tau_s"] == base["torque"]["model"]["res_tau_s"]  # base's settings
    peaks = tq["threshold_choice"]["held_out_peaks"]
    assert len(peaks) >= 2 and tq["threshold"] == pytest.approx(max(peaks.values()))
    report = json.loads((out / "report.json").read_text())
    section = next(b for b in report["bundles"] if b["bundle"] == "motor-outputs")
    assert section["torque"]["threshold"] == pytest.approx(tq["threshold"])
    assert "torque trigger: refitted on" in (out / "report.txt").read_text()


def test_too_few_flights_leave_no_torque_trigger(vehicle_flights):
    from fdid.calibration.torque import fit_vehicle
    from fdid.dataset import load_logs
    from fdid.torque import TorqueModel

    base = TorqueModel(np.zeros((16, 3)), np.ones(3), np.ones((3, 4)))
    one = load_logs(str(next(vehicle_flights.glob("flight_*.tlog"))), 100.0, workers=1,
                    progress=False)  # fmt: skip
    got = fit_vehicle(base, one)
    assert got.section is None and "at least 2 are needed" in got.reason
