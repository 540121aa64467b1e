"""The JSBSim side of the vehicle: our copy of the bundled F450 airframe, stepped at a fixed
rate, with the rotor forces written in as external reactions and the true state read back in
SI units."""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

from firmware_sim.errors import SimulationError

FT_M = 0.3048
LBS_N = 4.4482216152605
LBSFT_NM = LBS_N * FT_M
SLUG_KG = 14.593902937
KG_LBS = 1.0 / 0.45359237
EARTH_RADIUS_M = 6378137.0
AIRCRAFT_DIR = Path(__file__).resolve().parent / "aircraft"
HOME_LAT_DEG = 44.725801  # the bundled initGrnd.xml's field
HOME_LON_DEG = -93.075866
FIXED_MASS_KG = 0.98  # Mass.xml: the empty weight without the payload point mass


@dataclass(slots=True)
class TrueState:
    """True vehicle state, SI, NED position relative to home, body FRD axes."""

    time_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_ms: tuple[float, float, float]
    euler_rad: tuple[float, float, float]
    rate_body_rads: tuple[float, float, float]
    specific_force_body_mss: tuple[float, float, float]
    air_body_ms: tuple[float, float, float]
    height_agl_m: float
    on_ground: bool


class _Quiet:
    """Silence JSBSim's start-up chatter, which it writes straight to the C-level stdout/stderr."""

    def __enter__(self) -> None:
        self._saved = (os.dup(1), os.dup(2))
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        os.close(devnull)

    def __exit__(self, *exc: object) -> None:
        os.dup2(self._saved[0], 1)
        os.dup2(self._saved[1], 2)
        os.close(self._saved[0])
        os.close(self._saved[1])


F450_REST_HEIGHT_M = 0.152  # the bundled gear reaches 0.1524 m below the CG


@dataclass(frozen=True)
class AirframeSpec:
    """Which JSBSim aircraft to load: our F450 (``inertia_kgm2`` None) or one written for a
    designed vehicle (``airframe_xml.write_aircraft``)."""

    fixed_mass_kg: float = FIXED_MASS_KG
    rest_height_m: float = F450_REST_HEIGHT_M
    vehicle: object | None = None  # a designed firmware_sim.vehicle.Vehicle
    inertia_kgm2: tuple[float, float, float] | None = None


def _load(fdm, model: str) -> bool:
    import jsbsim

    root = Path(jsbsim.get_default_root_dir())
    fdm.set_debug_level(0)
    fdm.set_aircraft_path("aircraft")
    fdm.set_engine_path(str(root / "engine"))
    fdm.set_systems_path(str(root / "systems"))
    return bool(fdm.load_model(model))


class Airframe:
    """JSBSim rigid body, gear and aerodynamics of our F450 or of a designed vehicle, stepped at
    ``rate_hz``."""

    _FORCES = ("rotor_fx", "rotor_fy", "rotor_fz")
    _MOMENTS = ("rotor_mx", "rotor_my", "rotor_mz")

    def __init__(
        self,
        rate_hz: float,
        mass_kg: float = 1.4,
        seed: int = 0,
        spec: AirframeSpec | None = None,
    ) -> None:
        import jsbsim

        spec = spec or AirframeSpec()
        self.spec = spec
        self.rate_hz = rate_hz
        self.dt = 1.0 / rate_hz
        with _Quiet():
            if spec.vehicle is None:
                fdm = jsbsim.FGFDMExec(str(AIRCRAFT_DIR.parent), None)
                ok = _load(fdm, "F450")
            else:
                from firmware_sim.airframe_xml import write_aircraft

                # JSBSim reads the files while loading only: a temporary folder will do
                with tempfile.TemporaryDirectory(prefix="firmware-sim-") as tmp:
                    assert spec.inertia_kgm2 is not None
                    write_aircraft(spec.vehicle, spec.inertia_kgm2, Path(tmp), "vehicle")  # type: ignore[arg-type]
                    fdm = jsbsim.FGFDMExec(tmp, None)
                    ok = _load(fdm, "vehicle")
            if not ok:
                raise SimulationError("JSBSim could not load firmware_sim's airframe")
        fdm.set_dt(self.dt)
        self.fdm = fdm
        self.jsbsim_version = jsbsim.__version__
        pm = fdm.get_property_manager()

        def node(name: str):  # an existing property only: a typo must not create a new one
            if not pm.hasNode(name):
                raise SimulationError(f"JSBSim property {name!r} does not exist")
            return pm.get_node(name)

        self._force_nodes = [node(f"external_reactions/{n}/magnitude") for n in self._FORCES]
        self._moment_nodes = [
            node(f"external_reactions/{n}/magnitude-lbsft") for n in self._MOMENTS
        ]
        names = (
            "simulation/sim-time-sec",
            "position/lat-geod-rad",
            "position/long-gc-rad",
            "position/h-agl-ft",
            "velocities/v-north-fps",
            "velocities/v-east-fps",
            "velocities/v-down-fps",
            "attitude/phi-rad",
            "attitude/theta-rad",
            "attitude/psi-rad",
            "velocities/pi-rad_sec",
            "velocities/qi-rad_sec",
            "velocities/ri-rad_sec",
            "accelerations/a-pilot-x-ft_sec2",
            "accelerations/a-pilot-y-ft_sec2",
            "accelerations/a-pilot-z-ft_sec2",
            "velocities/u-aero-fps",
            "velocities/v-aero-fps",
            "velocities/w-aero-fps",
        )
        self._get = [node(n).get_double_value for n in names]
        self._wow = [node(f"forces/fb{a}-gear-lbs").get_double_value for a in "xyz"]  # any contact
        self._wind = [
            node(f"atmosphere/wind-{a}-fps").set_double_value for a in ("north", "east", "down")
        ]
        self._lat0 = math.radians(HOME_LAT_DEG)
        self._lon0 = math.radians(HOME_LON_DEG)
        self._coslat0 = math.cos(self._lat0)
        self.mass_kg = mass_kg
        fdm["inertia/pointmass-weight-lbs[0]"] = (mass_kg - spec.fixed_mass_kg) * KG_LBS
        for name in ("simulation/randomseed", "atmosphere/randomseed"):  # turbulence draws
            node(name).set_double_value(float(seed % 2**31))

    def initialise(self, height_m: float, yaw_rad: float, vel_ned_ms=(0.0, 0.0, 0.0)) -> None:
        """Place the vehicle at home, ``height_m`` above flat ground (0 = resting on its gear)."""
        fdm = self.fdm
        fdm["ic/lat-geod-deg"] = HOME_LAT_DEG
        fdm["ic/long-gc-deg"] = HOME_LON_DEG
        fdm["ic/terrain-elevation-ft"] = 0.0
        fdm["ic/h-agl-ft"] = max(height_m, self.spec.rest_height_m) / FT_M
        fdm["ic/psi-true-deg"] = math.degrees(yaw_rad)
        fdm["ic/phi-deg"] = 0.0
        fdm["ic/theta-deg"] = 0.0
        fdm["ic/vn-fps"] = vel_ned_ms[0] / FT_M
        fdm["ic/ve-fps"] = vel_ned_ms[1] / FT_M
        fdm["ic/vd-fps"] = vel_ned_ms[2] / FT_M
        for rate in ("p", "q", "r"):
            fdm[f"ic/{rate}-rad_sec"] = 0.0
        with _Quiet():
            if not fdm.run_ic():
                raise SimulationError("JSBSim rejected the initial conditions")
        self.set_rotor_loads((0.0, 0.0, 0.0, 0.0, 0.0, 0.0))

    def set_rotor_loads(self, loads: tuple[float, float, float, float, float, float]) -> None:
        """Net rotor force (N) and moment (N·m) about the CG, body axes, for the next step."""
        fn, mn = self._force_nodes, self._moment_nodes
        fn[0].set_double_value(loads[0] / LBS_N)
        fn[1].set_double_value(loads[1] / LBS_N)
        fn[2].set_double_value(loads[2] / LBS_N)
        mn[0].set_double_value(loads[3] / LBSFT_NM)
        mn[1].set_double_value(loads[4] / LBSFT_NM)
        mn[2].set_double_value(loads[5] / LBSFT_NM)

    def set_wind_ned(self, wind_ned_ms: tuple[float, float, float]) -> None:
        """Steady wind plus gusts, NED, the direction the air moves *to*."""
        for setter, v in zip(self._wind, wind_ned_ms, strict=True):
            setter(v / FT_M)

    def set_turbulence(self, w20_ms: float) -> None:
        """JSBSim's MIL-spec Dryden turbulence at low altitude, of intensity ``w20_ms`` (the
        handbook's "wind speed at 20 ft"; 0 turns it off). It scales with airspeed."""
        fdm = self.fdm
        fdm["atmosphere/turb-type"] = 3 if w20_ms > 0 else 0
        fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = w20_ms / FT_M
        fdm["atmosphere/turbulence/milspec/severity"] = 3

    def step(self) -> None:
        """Advance JSBSim by one ``dt``."""
        if not self.fdm.run():
            raise SimulationError("JSBSim stopped running")

    def state(self) -> TrueState:
        """Read the true state back, in SI."""
        g = self._get
        lat, lon = g[1](), g[2]()
        north = (lat - self._lat0) * EARTH_RADIUS_M
        east = (lon - self._lon0) * EARTH_RADIUS_M * self._coslat0
        h = g[3]() * FT_M
        wow = self._wow
        return TrueState(
            time_s=g[0](),
            pos_ned_m=(north, east, -h),
            vel_ned_ms=(g[4]() * FT_M, g[5]() * FT_M, g[6]() * FT_M),
            euler_rad=(g[7](), g[8](), g[9]()),
            rate_body_rads=(g[10](), g[11](), g[12]()),
            specific_force_body_mss=(g[13]() * FT_M, g[14]() * FT_M, g[15]() * FT_M),
            air_body_ms=(g[16]() * FT_M, g[17]() * FT_M, g[18]() * FT_M),
            height_agl_m=h,
            on_ground=wow[0]() != 0.0 or wow[1]() != 0.0 or wow[2]() != 0.0,
        )
