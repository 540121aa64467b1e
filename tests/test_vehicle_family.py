"""The simulator's family of vehicles (issue 17, part 1): the preset table, seeded random members
within the family's ranges, physics derived from the layout (inertia, thrust-to-weight, motor time
constant), labels that hold every drawn parameter, the IMU's logger model (rate, jitter, drops) as
the label says, and every preset and random member hovering and flying missions.

The CI subset (presets and four random members, short flights) runs in well under a minute; the
twenty-member sweep is marked slow."""

import itertools
import math
from dataclasses import fields, replace
from pathlib import Path

import pytest

from firmware_sim.environment import Environment
from firmware_sim.flight import Flight, FlightConfig
from firmware_sim.mavlink_out import Streamer, TlogWriter
from firmware_sim.missions import MISSIONS
from firmware_sim.rotors import Rotors
from firmware_sim.vehicle import PRESETS, Vehicle, draw_vehicle, resolve_vehicle

GRAVITY_MSS = 9.80665
DESIGNED = [name for name, v in PRESETS.items() if not v.bundled]


def _fly(vehicle, mission="hover", duration_s=8.0, seed=1, calm=True, tlog: Path | None = None):
    config = FlightConfig(
        mission=mission,
        duration_s=duration_s,
        seed=seed,
        vehicle=vehicle,
        imu_hz=None,
        environment=Environment() if calm else None,
        wind_ms=None,
    )
    flight = Flight(config)
    streamer = Streamer(flight.imu_hz, flight.physics_hz, outputs="servo")
    writer = TlogWriter(tlog) if tlog else None
    if writer:
        streamer.sinks.append(writer)
    try:
        label = flight.run(streamer)
    finally:
        if writer:
            writer.close()
    return flight, label


# --- the table and the draws -------------------------------------------------------------------


def test_presets_are_one_table_with_the_named_vehicles():
    assert set(PRESETS) >= {"f450", "racer250", "camera14", "heavy18"}
    assert PRESETS["f450"].bundled and PRESETS["f450"].mass_kg == 1.4
    racer, camera, heavy = PRESETS["racer250"], PRESETS["camera14"], PRESETS["heavy18"]
    assert racer.mass_kg == 0.6 and abs(2 * racer.arm_m - 0.25) < 0.01  # 250 mm motor to motor
    assert camera.mass_kg == 2.0 and camera.prop_in == 14.0
    assert heavy.mass_kg == 4.5 and heavy.prop_in == 18.0
    for v in PRESETS.values():
        v.validate()
        assert resolve_vehicle(v.name) is v


def test_same_seed_same_vehicle_and_members_differ():
    assert draw_vehicle(7) == draw_vehicle(7)
    assert draw_vehicle(7) != draw_vehicle(8)
    assert resolve_vehicle("random", 3) == resolve_vehicle("random", 3)
    assert resolve_vehicle("random", 3) != resolve_vehicle("random", 4)
    v = resolve_vehicle("random", 3)
    assert resolve_vehicle(v.name) == v  # "random:N" names the member again
    a = Flight(FlightConfig(duration_s=1.0, seed=11, vehicle="random", imu_hz=None))
    b = Flight(FlightConfig(duration_s=1.0, seed=11, vehicle="random", imu_hz=None))
    assert a.vehicle == b.vehicle and a.environment == b.environment


def test_family_draws_cover_the_ranges_and_their_physics_match_the_draw():
    draws = [draw_vehicle(k) for k in range(150)]
    masses = [v.mass_kg for v in draws]
    assert 0.5 <= min(masses) < 0.8 and 3.5 < max(masses) <= 5.0
    for v in draws:
        assert 0.1 <= v.arm_m <= 0.45 and 5.0 <= v.prop_in <= 18.0
        assert 0.02 <= v.motor_tau_s <= 0.12 and 1.6 <= v.thrust_to_weight <= 4.0
        assert 20.0 <= v.gyro_filter_hz <= 80.0 and 100.0 <= v.imu_hz <= 1000.0
        assert v.arm_m * math.sqrt(2.0) >= 1.02 * v.prop_m  # propellers clear each other
    assert len({v.imu_hz for v in draws}) >= 6
    for v in [*draws[:6], *(PRESETS[n] for n in DESIGNED)]:
        f = Flight(FlightConfig(duration_s=1.0, vehicle=v, imu_hz=None))
        tw = 4.0 * f.controller.curve.max_thrust_n / (v.mass_kg * GRAVITY_MSS)
        assert tw == pytest.approx(v.thrust_to_weight, rel=1e-6), v.name
        m = f.model  # the nominal motor (no per-motor spread) has the drawn time constant
        nominal = Rotors(m.geometry, m.rotor, None, v.mass_kg, m.hub_height_m)
        assert nominal.time_constants_s() == pytest.approx([v.motor_tau_s] * 4, rel=1e-6)


def test_inertia_comes_from_the_layout_and_reaches_jsbsim():
    from firmware_sim.airframe import SLUG_KG, Airframe, AirframeSpec
    from firmware_sim.airframe_xml import fixed_mass_kg
    from firmware_sim.design import build, layout_inertia_kgm2

    for v in [*(PRESETS[n] for n in DESIGNED), *(draw_vehicle(k) for k in range(20))]:
        ixx, iyy, izz = layout_inertia_kgm2(v)
        assert 0.85 * (ixx + iyy) <= izz <= ixx + iyy  # a flat frame, a little thickness
        assert ixx == pytest.approx(iyy, rel=0.15)
    # not scaled blindly: a longer arm moves the motors out (Izz ~ arm^2 for the motor share)
    v = PRESETS["camera14"]
    longer = replace(v, arm_m=1.5 * v.arm_m)
    assert layout_inertia_kgm2(longer)[2] > 1.8 * layout_inertia_kgm2(v)[2]
    model = build(v)
    spec = AirframeSpec(fixed_mass_kg(v), v.leg_m, v, model.inertia_kgm2)
    af = Airframe(400.0, 2.3, 0, spec)
    af.initialise(5.0, 0.0)
    slug_ft2 = SLUG_KG * 0.3048**2
    got = [af.fdm[f"inertia/i{a}{a}-slugs_ft2"] * slug_ft2 for a in "xyz"]
    assert got == pytest.approx(list(model.inertia_kgm2), rel=1e-4)
    assert af.fdm["inertia/mass-slugs"] * SLUG_KG == pytest.approx(2.3, rel=1e-4)


# --- labels and the IMU --------------------------------------------------------------------------


def test_label_holds_every_drawn_parameter():
    vehicle = draw_vehicle(4)
    _, label = _fly(vehicle.name, duration_s=1.0, calm=False)
    got = label["vehicle"]
    for f in fields(Vehicle):
        assert f.name in got, f.name
    assert Vehicle.from_dict(got) == vehicle
    derived = got["derived"]
    for key in ("inertia_kgm2", "motor_kv_rpm_per_v", "rotor_inertia_kgm2", "controller"):
        assert key in derived
    lo, hi = (vehicle.mass_kg * x for x in vehicle.payload_range)
    assert lo - 1e-3 <= label["mass_kg"] <= hi + 1e-3
    imu = label["imu"]
    assert imu["rate_hz"] == vehicle.imu_hz == label["imu_hz"]
    assert imu["jitter_us"] == vehicle.imu_jitter_us and imu["drop_rate"] == vehicle.imu_drop_rate
    assert imu["gyro_filter_hz"] == vehicle.gyro_filter_hz
    assert len(imu["units"]) == 2 and len(imu["units"][0]["scale"]) == 6
    assert label["motors"]["nominal_voltage_v"] == pytest.approx(3.8 * vehicle.cells)
    assert label["battery"]["cells"] == vehicle.cells


def test_imu_rate_jitter_and_drops_are_what_the_label_says(tmp_path):
    from pymavlink import mavutil

    vehicle = replace(
        PRESETS["camera14"], name="camera14-test", imu_hz=250.0, imu_jitter_us=120.0,
        imu_drop_rate=0.02,
    )  # fmt: skip
    tlog = tmp_path / "f.tlog"
    _, label = _fly(vehicle, duration_s=10.0, tlog=tlog)
    conn = mavutil.mavlink_connection(str(tlog))
    stamps = []
    while (m := conn.recv_match(type="HIGHRES_IMU")) is not None:
        stamps.append(m.time_usec)
    conn.close()
    period = 1e6 / 250.0
    expected = round(10.0 * 250.0)
    imu = label["imu"]
    assert len(stamps) == label["stats"]["imu_samples"] == expected - imu["dropped"]
    assert imu["dropped"] == pytest.approx(0.02 * expected, abs=4 * math.sqrt(0.02 * expected))
    # every stamp is its grid instant plus the jitter; the gaps are whole periods
    t0 = stamps[0]
    slots = [round((t - t0) / period) for t in stamps]
    resid = [t - t0 - k * period for t, k in zip(stamps, slots, strict=True)]
    mean = sum(resid) / len(resid)  # (the first stamp's own jitter)
    resid = [r - mean for r in resid]
    sd = math.sqrt(sum(r * r for r in resid) / len(resid))
    assert sd == pytest.approx(120.0, rel=0.15)
    assert max(abs(r) for r in resid) <= 0.4 * period + 1
    missing = (slots[-1] - slots[0] + 1) - len(slots)
    assert missing == pytest.approx(imu["dropped"], abs=2)  # (a drop at either end is unseen)
    assert all(b > a for a, b in itertools.pairwise(stamps))


def test_onboard_filter_is_a_butterworth():
    from firmware_sim.imu_vehicle import biquad_coefficients, lowpass_gain

    b0, b1, b2, a1, a2 = biquad_coefficients(1000.0, 50.0)
    assert (b0 + b1 + b2) / (1.0 + a1 + a2) == pytest.approx(1.0)  # unit gain at DC
    w = 2.0 * math.pi * 50.0 / 1000.0
    z1, z2 = complex(math.cos(-w), math.sin(-w)), complex(math.cos(-2 * w), math.sin(-2 * w))
    gain = abs((b0 + b1 * z1 + b2 * z2) / (1.0 + a1 * z1 + a2 * z2))
    assert gain == pytest.approx(1.0 / math.sqrt(2.0), rel=1e-3)  # -3 dB at the cut-off
    assert lowpass_gain(50.0, 50.0) == pytest.approx(1.0 / math.sqrt(2.0))
    assert biquad_coefficients(100.0, 80.0) == biquad_coefficients(100.0, 40.0)  # held < 0.4 fs
    assert biquad_coefficients(200.0, 0.0) is None


# --- they fly ------------------------------------------------------------------------------------


def _check_hover(label):
    st = label["stats"]
    assert st["max_track_err_m"] <= 0.5, label["vehicle"]["name"]
    assert st["max_tilt_deg"] <= 2.0, label["vehicle"]["name"]
    assert st["ground_contact_s"] is None


def _check_mission(label):
    st = label["stats"]
    name = f"{label['vehicle']['name']} {label['mission']}"
    assert st["ground_contact_s"] is None, name
    assert label["impact_s"] is None and st["max_tilt_deg"] < 50.0, name
    if label["mission"] == "takeoff_land":
        assert st["landed_s"] is not None, name


@pytest.mark.parametrize("name", DESIGNED)
def test_preset_hovers_and_flies_a_mission(name):
    _check_hover(_fly(name, "hover", 8.0)[1])
    mission = {"racer250": "aggressive", "camera14": "velocity", "heavy18": "waypoints"}
    _check_mission(_fly(name, mission.get(name, "velocity"), 12.0, seed=5, calm=False)[1])


@pytest.mark.parametrize("member", range(4))
def test_random_member_hovers_and_flies_a_mission(member):
    _check_hover(_fly(f"random:{member}", "hover", 8.0, seed=member)[1])
    mission = list(MISSIONS)[member % len(MISSIONS)]
    duration = 30.0 if mission == "takeoff_land" else 12.0
    _check_mission(_fly(f"random:{member}", mission, duration, seed=50 + member, calm=False)[1])


@pytest.mark.slow
@pytest.mark.parametrize("member", range(20))
def test_twenty_members_hover_and_fly_every_mission(member):
    name = f"random:{1000 + member}"
    _check_hover(_fly(name, "hover", 15.0, seed=member)[1])
    for k, mission in enumerate(MISSIONS):
        _check_mission(_fly(name, mission, 40.0, seed=100 * member + k, calm=False)[1])


# --- campaigns -----------------------------------------------------------------------------------


def test_campaign_deals_vehicles_and_keeps_the_f450_plan():
    from firmware_sim.campaign import CampaignSpec, plan

    base = plan(CampaignSpec(flights=12, seed=3))
    assert {f.vehicle for f in base} == {"f450"}
    mixed = plan(CampaignSpec(flights=12, seed=3, imu_hz=None, vehicles=("f450", "racer250")))
    assert [(f.mission, f.fault, f.seed) for f in mixed] == [
        (f.mission, f.fault, f.seed) for f in base
    ]
    assert sorted(f.vehicle for f in mixed).count("racer250") == 6
    family = plan(CampaignSpec(flights=9, seed=3, imu_hz=None, vehicles=("family:3",)))
    members = {f.vehicle for f in family}
    assert len(members) == 3 and all(m.startswith("random:") for m in members)
    each = plan(CampaignSpec(flights=5, seed=3, imu_hz=None, vehicles=("family",)))
    assert len({f.vehicle for f in each}) == 5


def test_campaign_flies_a_family(tmp_path):
    import json

    from firmware_sim.campaign import CampaignSpec, run_campaign

    spec = CampaignSpec(
        flights=2, seed=9, imu_hz=None, duration_s=8.0, kinds=("none",), vehicles=("family",)
    )
    run_campaign(spec, tmp_path, workers=1, progress=False)
    labels = [json.loads(p.read_text()) for p in sorted(tmp_path.glob("flight_*.json"))]
    assert len(labels) == 2
    for lab in labels:
        v = lab["vehicle"]
        assert v["name"].startswith("random:") and lab["imu_hz"] == v["imu_hz"]
        assert lab["stats"]["ground_contact_s"] is None
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert sum(summary["vehicles"].values()) == 2


def test_fly_cli_takes_a_vehicle(capsys):
    from firmware_sim.cli import main

    assert main(["fly", "--vehicle", "racer250", "--duration", "1"]) == 0
    assert "vehicle racer250" in capsys.readouterr().out
    assert main(["fly", "--vehicle", "no-such-quad", "--duration", "1"]) == 2
    assert main(["fly", "--vehicle", "heavy18", "--mass", "1.4", "--duration", "1"]) == 2
