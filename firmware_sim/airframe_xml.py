"""A JSBSim aircraft folder for a designed vehicle, written beside our F450's files.

JSBSim reads mass, inertia and gear only from the aircraft's XML (``inertia/ixx-slugs_ft2`` and
``inertia/mass-slugs`` are read-only properties; only point masses can be moved at run time, and
contact points not at all), so each designed vehicle gets its own ``Mass.xml``, ``Gear.xml`` and
``Metrics.xml``, written into a temporary folder that JSBSim loads and that is removed at once.
``Aero.xml`` and ``Rotors.xml`` are our F450's (the body drag coefficient on a reference area
scaled with the frame; the rotors are Python external reactions). See ``aircraft/F450/NOTES.md``.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from firmware_sim.vehicle import Vehicle

F450_DIR = Path(__file__).resolve().parent / "aircraft" / "F450"
FIXED_SHARE = 0.7  # of the nominal mass in the empty weight; the rest is the payload point mass
F450_ARM_M = 0.2335
F450_AREA_M2 = 0.016129
F450_SPRING_N_PER_M = 3000.0
F450_DAMPING_NS_PER_M = 100.0


def fixed_mass_kg(v: Vehicle) -> float:
    """Empty weight of the aircraft file; ``Airframe`` sets the payload to the flight's mass."""
    return FIXED_SHARE * v.mass_kg


def _contact(name: str, kind: str, x: float, y: float, z: float, k: float, c: float) -> str:
    rolling = "\n    <rolling_friction>0.02</rolling_friction>" if kind == "BOGEY" else ""
    return f"""  <contact name="{name}" type="{kind}">
    <location unit="M"><x>{x:.5f}</x><y>{y:.5f}</y><z>{z:.5f}</z></location>
    <static_friction>0.8</static_friction>
    <dynamic_friction>0.5</dynamic_friction>{rolling}
    <spring_coeff unit="N/M">{k:.2f}</spring_coeff>
    <damping_coeff unit="N/M/SEC">{c:.3f}</damping_coeff>
  </contact>
"""


def gear_xml(v: Vehicle) -> str:
    """The F450's three legs and five structure contacts, scaled to the frame; springs and
    dampers scaled with the mass (the same sag and damping ratio). Structural axes: x aft,
    y right, z up."""
    s = v.arm_m / F450_ARM_M
    k = F450_SPRING_N_PER_M * v.mass_kg / 1.4
    c = F450_DAMPING_NS_PER_M * v.mass_kg / 1.4
    leg, foot = -v.leg_m, 0.1016 * s
    tip = v.arm_m / 2**0.5
    top = max(0.08 * s, 0.6 * v.body_height_m + 0.02)
    contacts = [
        ("Front_Center", "BOGEY", -foot, 0.0, leg),
        ("Aft_Left", "BOGEY", foot, -foot, leg),
        ("Aft_Right", "BOGEY", foot, foot, leg),
        ("arm_FR", "STRUCTURE", -tip, tip, 0.03 * s),
        ("arm_AL", "STRUCTURE", tip, -tip, 0.03 * s),
        ("arm_FL", "STRUCTURE", -tip, -tip, 0.03 * s),
        ("arm_AR", "STRUCTURE", tip, tip, 0.03 * s),
        ("top", "STRUCTURE", 0.0, 0.0, top),
    ]
    body = "".join(_contact(n, t, x, y, z, k, c) for n, t, x, y, z in contacts)
    return f'<?xml version="1.0" ?>\n<ground_reactions>\n{body}</ground_reactions>\n'


def mass_xml(v: Vehicle, inertia_kgm2: tuple[float, float, float]) -> str:
    """Empty weight and the layout's inertia at the CG, and the payload point mass at the CG."""
    ixx, iyy, izz = inertia_kgm2
    fixed = fixed_mass_kg(v)
    return f"""<?xml version="1.0" ?>
<mass_balance>
  <emptywt unit="KG">{fixed:.6f}</emptywt>
  <location name="CG" unit="M"><x>0.0</x><y>0.0</y><z>0.0</z></location>
  <ixx unit="KG*M2">{ixx:.8f}</ixx>
  <iyy unit="KG*M2">{iyy:.8f}</iyy>
  <izz unit="KG*M2">{izz:.8f}</izz>
  <ixy unit="KG*M2">0.0</ixy>
  <ixz unit="KG*M2">0.0</ixz>
  <iyz unit="KG*M2">0.0</iyz>
  <pointmass name="payload">
    <weight unit="KG">{v.mass_kg - fixed:.6f}</weight>
    <location unit="M"><x>0.0</x><y>0.0</y><z>0.0</z></location>
  </pointmass>
</mass_balance>
"""


def metrics_xml(v: Vehicle) -> str:
    """The F450's reference area and lengths, scaled with the frame (Aero.xml's CD0 is on it)."""
    s = v.arm_m / F450_ARM_M
    text = (F450_DIR / "Metrics.xml").read_text()
    text = text.replace(f"{F450_AREA_M2:g}", f"{F450_AREA_M2 * s * s:.6f}")
    return text.replace("0.127", f"{0.127 * s:.5f}")


def write_aircraft(
    v: Vehicle, inertia_kgm2: tuple[float, float, float], root: Path, model: str
) -> None:
    """Write ``root/aircraft/MODEL/`` for ``v``."""
    folder = root / "aircraft" / model
    folder.mkdir(parents=True, exist_ok=True)
    top = (F450_DIR / "F450.xml").read_text().replace('name="F450"', f'name="{model}"')
    (folder / f"{model}.xml").write_text(top)
    (folder / "Mass.xml").write_text(mass_xml(v, inertia_kgm2))
    (folder / "Gear.xml").write_text(gear_xml(v))
    (folder / "Metrics.xml").write_text(metrics_xml(v))
    for name in ("Aero.xml", "Rotors.xml"):
        shutil.copyfile(F450_DIR / name, folder / name)
