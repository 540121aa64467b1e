"""Flight campaigns: many recorded flights (``.tlog`` + ``.json`` label each), balanced over no
fault, the 15 propeller losses and partial losses, across missions, wind, turbulence and mass.

The plan is a pure function of the campaign seed, so the same seed gives the same flights; flights
already finished in the output folder are kept (a campaign resumes after an interruption).
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from firmware_sim import __version__
from firmware_sim.errors import ConfigError
from firmware_sim.faults import PARTIAL_FACTOR_RANGE, PROP_LOSS_CLASSES, FaultSpec
from firmware_sim.mavlink_out import OUTPUT_MODES
from firmware_sim.missions import MISSIONS
from firmware_sim.vehicle import member_for_seed, resolve_vehicle

KINDS = ("none", "prop_loss", "partial")
MANIFEST = "campaign.json"
SUMMARY = "summary.json"


@dataclass(frozen=True)
class CampaignSpec:
    """What a campaign is; stored in ``campaign.json`` and checked on resume."""

    flights: int
    seed: int
    imu_hz: float | None = 200.0  # None: each vehicle's own rate (the f450's is 200 Hz)
    duration_s: float = 40.0
    kinds: tuple[str, ...] = KINDS
    missions: tuple[str, ...] = tuple(MISSIONS)
    outputs: str = "servo"  # motor outputs recorded: none, servo or actuator
    # their rate from the start, as if the daemon had asked: None the IMU rate, 0 the autopilot's
    # own default (2 Hz, ArduPilot's RC_CHAN stream)
    output_hz: float | None = None
    # presets, "random:N", "random" (a new family member each flight) or "family:N" (N members
    # drawn for this campaign's seed), dealt across the flights
    vehicles: tuple[str, ...] = ("f450",)

    def validate(self) -> None:
        if self.flights < 1:
            raise ConfigError("a campaign needs at least one flight")
        if not self.vehicles:
            raise ConfigError("a campaign needs at least one vehicle")
        for name in self.vehicles:
            if name not in ("random", "family") and not name.startswith("family:"):
                resolve_vehicle(name)
            elif name.startswith("family:") and not name[7:].isdigit():
                raise ConfigError(f"vehicles {name!r}: expected family:N, N a count")
        bad = [k for k in self.kinds if k not in KINDS]
        if bad or not self.kinds:
            raise ConfigError(f"--kinds {','.join(self.kinds)}: choose from {', '.join(KINDS)}")
        bad = [m for m in self.missions if m not in MISSIONS]
        if bad or not self.missions:
            raise ConfigError(
                f"--missions {','.join(self.missions)}: choose from {', '.join(MISSIONS)}"
            )
        if self.duration_s < 8.0:
            raise ConfigError("campaign flights need at least 8 s (3 s settle, fault, aftermath)")
        if self.outputs not in OUTPUT_MODES:
            modes = ", ".join(OUTPUT_MODES)
            raise ConfigError(f"outputs {self.outputs!r}: expected one of {modes}")
        hz, top = self.output_hz, self.imu_hz or 1000.0
        if hz is not None and (not 0.0 <= hz <= top or (self.outputs == "none" and hz)):
            raise ConfigError(f"output rate {hz:g} Hz: expected 0..{top:g} with outputs")

    def start_output_hz(self, imu_hz: float) -> float | None:
        """The rate a flight's outputs start at (None: the autopilot's default or no outputs);
        ``imu_hz`` is the flight's IMU rate (the most it may be)."""
        if self.outputs == "none":
            return None
        return imu_hz if self.output_hz is None else (min(self.output_hz, imu_hz) or None)

    def vehicle_names(self) -> list[str]:
        """The vehicles to deal: ``family:N`` expanded to its N members (``random`` stays)."""
        names: list[str] = []
        for name in self.vehicles:
            if name.startswith("family:"):
                for j in range(int(name[7:])):
                    seq = np.random.SeedSequence([self.seed, 0xFA, j])
                    names.append(f"random:{int(seq.generate_state(1)[0])}")
            else:
                names.append("random" if name == "family" else name)
        return names

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["kinds"] = list(self.kinds)
        d["missions"] = list(self.missions)
        d["vehicles"] = list(self.vehicles)
        return d


@dataclass(frozen=True)
class PlannedFlight:
    """One flight of the plan."""

    index: int
    name: str
    mission: str
    fault: FaultSpec
    seed: int
    vehicle: str = "f450"  # a preset or random:N (what the flight flies)


def _categories(kinds: tuple[str, ...]) -> list[tuple[str, tuple[int, ...]]]:
    cats: list[tuple[str, tuple[int, ...]]] = []
    if "none" in kinds:
        cats.append(("none", ()))
    if "prop_loss" in kinds:
        cats += [("prop_loss", m) for m in PROP_LOSS_CLASSES]
    if "partial" in kinds:
        cats.append(("partial", ()))
    return cats


def plan(spec: CampaignSpec) -> list[PlannedFlight]:
    """The campaign's flights: categories and missions dealt round-robin from shuffled decks, so
    any prefix of the plan is balanced to within one flight per category."""
    spec.validate()
    rng = np.random.default_rng([spec.seed, 0xCA])
    cats = _categories(spec.kinds)
    flights: list[PlannedFlight] = []
    cat_deck: list[int] = []
    mission_deck: list[str] = []
    for i in range(spec.flights):
        if not cat_deck:
            cat_deck = list(rng.permutation(len(cats)))
        if not mission_deck:
            mission_deck = [spec.missions[j] for j in rng.permutation(len(spec.missions))]
        kind, motors = cats[int(cat_deck.pop())]
        if kind == "partial":
            motor = int(rng.integers(1, 5))
            factor = round(float(rng.uniform(*PARTIAL_FACTOR_RANGE)), 3)
            fault = FaultSpec("partial", (motor,), factor, None)
        elif kind == "prop_loss":
            fault = FaultSpec("prop_loss", motors, 0.0, None)
        else:
            fault = FaultSpec()
        seed = int(np.random.SeedSequence([spec.seed, i]).generate_state(1)[0])
        flights.append(PlannedFlight(i, f"flight_{i:05d}", mission_deck.pop(), fault, seed))
    return _deal_vehicles(spec, flights)


def _deal_vehicles(spec: CampaignSpec, flights: list[PlannedFlight]) -> list[PlannedFlight]:
    """Vehicles dealt round-robin from shuffled decks (their own generator, so the rest of the
    plan is that of a one-vehicle campaign); ``random`` gives each flight its own member."""
    names = spec.vehicle_names()
    if names == ["f450"]:
        return flights
    rng = np.random.default_rng([spec.seed, 0x7E])
    deck: list[str] = []
    out = []
    for f in flights:
        if not deck:
            deck = [names[j] for j in rng.permutation(len(names))]
        name = deck.pop()
        if name == "random":
            name = f"random:{member_for_seed(f.seed)}"
        out.append(replace(f, vehicle=name))
    return out


def fly_one(planned: PlannedFlight, spec: CampaignSpec, out: Path) -> dict[str, Any]:
    """Fly and record one planned flight; the label is written last, so its presence means done."""
    from firmware_sim.flight import Flight, FlightConfig
    from firmware_sim.mavlink_out import Streamer, TlogWriter

    config = FlightConfig(
        mission=planned.mission,
        duration_s=spec.duration_s,
        fault=planned.fault,
        seed=planned.seed,
        imu_hz=spec.imu_hz,
        vehicle=planned.vehicle,
    )
    flight = Flight(config)
    streamer = Streamer(
        flight.imu_hz,
        flight.physics_hz,
        outputs=spec.outputs,
        output_hz=spec.start_output_hz(flight.imu_hz),
    )
    tlog = out / f"{planned.name}.tlog"
    part = tlog.with_suffix(".tlog.part")
    writer = TlogWriter(part)
    streamer.sinks.append(writer)
    wall0 = time.perf_counter()
    try:
        label = flight.run(streamer)
    finally:
        writer.close()
    label["campaign"] = {"seed": spec.seed, "index": planned.index, "name": planned.name}
    label["wall_s"] = round(time.perf_counter() - wall0, 3)
    os.replace(part, tlog)
    tmp = out / f"{planned.name}.json.part"
    tmp.write_text(json.dumps(label, indent=1) + "\n")
    os.replace(tmp, out / f"{planned.name}.json")
    return label


def _is_done(out: Path, name: str) -> bool:
    return (out / f"{name}.json").exists() and (out / f"{name}.tlog").exists()


def _check_manifest(out: Path, spec: CampaignSpec) -> None:
    """Create the manifest, or check that ``out`` holds this campaign (perhaps fewer flights)."""
    path = out / MANIFEST
    wanted = {"format": "fdid-campaign/1", "spec": spec.as_dict(), "firmware_sim": __version__}
    if path.exists():
        try:
            have = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ConfigError(f"{path}: unreadable campaign manifest ({exc})") from None
        # a manifest from before vehicles were chosen flew the f450
        have_spec = {"vehicles": ["f450"], **(have.get("spec") or {})}
        same = {k: v for k, v in have_spec.items() if k != "flights"}
        if same != {k: v for k, v in wanted["spec"].items() if k != "flights"}:
            raise ConfigError(
                f"{out} holds a campaign with other settings ({have.get('spec')}); "
                "use another --out, or the same settings (more flights is fine)"
            )
        if have["spec"].get("flights", 0) >= spec.flights:
            return
        # the plan of N flights is the first N of a longer plan: growing a campaign is allowed
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(wanted, indent=2) + "\n")


def run_campaign(
    spec: CampaignSpec, out: Path, workers: int | None = None, progress: bool = True
) -> str:
    """Fly every planned flight not yet in ``out``; return a printable summary."""
    flights = plan(spec)
    _check_manifest(out, spec)
    todo = [f for f in flights if not _is_done(out, f.name)]
    workers = max(1, min(workers or os.cpu_count() or 1, max(len(todo), 1)))
    bar = _progress(len(flights), len(flights) - len(todo), progress)
    wall0 = time.perf_counter()
    sim_s = 0.0
    if todo:
        if workers == 1:
            for f in todo:
                sim_s += fly_one(f, spec, out)["stats"]["duration_s"]
                bar.update(1)
        else:
            ctx = get_context("fork")
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
                futures = [pool.submit(fly_one, f, spec, out) for f in todo]
                for fut in as_completed(futures):
                    sim_s += fut.result()["stats"]["duration_s"]
                    bar.update(1)
    bar.close()
    wall = time.perf_counter() - wall0
    summary = summarise(out, flights)
    (out / SUMMARY).write_text(json.dumps(summary, indent=2) + "\n")
    speed = (
        f", {sim_s / wall / workers:.0f}x real time per core on {workers} workers" if todo else ""
    )
    return (
        f"campaign {out}: {len(flights)} flights ({len(todo)} flown now in {wall:.1f} s{speed}); "
        f"{summary['flight_hours']:.2f} flight-hours; faults {summary['by_kind']}; "
        f"normal flights: max tilt {summary['normal']['max_tilt_deg']:.1f} deg, "
        f"max tracking error {summary['normal']['max_track_err_m']:.2f} m, "
        f"ground contacts outside landing {summary['normal']['ground_contacts']}"
    )


def summarise(out: Path, flights: list[PlannedFlight]) -> dict[str, Any]:
    """Aggregate the labels: fault balance, flight time and the normal-flight checks."""
    labels = [json.loads((out / f"{f.name}.json").read_text()) for f in flights]
    kinds = Counter(lab["fault"]["kind"] for lab in labels)
    classes = Counter(lab["fault"]["label"] for lab in labels if lab["fault"]["kind"] != "none")
    hours = sum(lab["stats"]["duration_s"] for lab in labels) / 3600.0
    normal = [lab for lab in labels if lab["fault"]["kind"] == "none"]
    by_mission: dict[str, dict[str, float]] = {}
    for lab in normal:
        m = by_mission.setdefault(
            lab["mission"], {"flights": 0, "max_tilt_deg": 0.0, "max_track_err_m": 0.0}
        )
        m["flights"] += 1
        m["max_tilt_deg"] = max(m["max_tilt_deg"], lab["stats"]["max_tilt_deg"])
        m["max_track_err_m"] = max(m["max_track_err_m"], lab["stats"]["max_track_err_m"])
    vehicles = Counter((lab.get("vehicle") or {}).get("name", "f450") for lab in labels)
    return {
        "flights": len(labels),
        "flight_hours": round(hours, 4),
        "vehicles": dict(sorted(vehicles.items())),
        "by_kind": dict(kinds),
        "by_class": dict(sorted(classes.items())),
        "normal": {
            "flights": len(normal),
            "max_tilt_deg": max((lab["stats"]["max_tilt_deg"] for lab in normal), default=0.0),
            "max_track_err_m": max(
                (lab["stats"]["max_track_err_m"] for lab in normal), default=0.0
            ),
            "ground_contacts": sum(lab["stats"]["ground_contact_s"] is not None for lab in normal),
            "by_mission": by_mission,
        },
    }


class _NoBar:
    def update(self, n: int) -> None: ...

    def close(self) -> None: ...


def _progress(total: int, done: int, enabled: bool):
    if not enabled:
        return _NoBar()
    try:
        from tqdm import tqdm
    except ImportError:  # the sim extra brings tqdm; without it, run quietly
        return _NoBar()
    return tqdm(total=total, initial=done, unit="flight", file=sys.stderr, dynamic_ncols=True)
