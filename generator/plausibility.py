"""Plausibility bounds: values that a unit slip gives, and targets that physics rules out.

A scenario is in SI units. A value typed in another unit (20 for a 20 mm box side, 13 for 13 GPa, 2.3 for
2.3 g/cm^3, 10 for 10 mm/s, 237 for 237 ms, 30 for a friction angle of 30 degrees) is a valid number that gives a
run no one wants: a box of 20 m, dt = 3.3 ms, 1e7 compression steps. `check_units`, `check_packing` and
`check_time_step` refuse such values with one ScenarioError line naming the key, the value, the unit and the likely
slip, before anything is written. They are the scenario's plausibility check, off with the top-level key
``plausibility = "off"`` (or ``--set plausibility=off``) for the rare real case (a 20 m silo, a foam of E = 1e5 Pa).

`check_reachable` is not a plausibility bound and is never switched off: a compaction target density above what
spheres can fill (PACKING_LIMIT_*) cannot be reached by any scenario.

`blame(...)` chooses the key an error names: the key the user set (--set, a sweep's --vary) when the derived quantity
depends on it, else the key that bounds the quantity. Imports generator/estimates.py and generator/physics.py only.
"""
from __future__ import annotations

import math

from demspec.errors import ScenarioError
from demspec.generator import estimates, physics

PLAUSIBILITY_CHOICES = ("check", "off")
OFF_HINT = 'plausibility = "off" (or --set plausibility=off) if it is meant'

# --- the bounds (SI) -------------------------------------------------------------------------------------------------
BOX_MAX_M = 10.0                  # a box side above 10 m: mm or cm typed as m (20 for 20 mm)
BOX_MIN_RADII = 4.0               # a box side below 4 mean radii (two particles across): no specimen. Not 10:
                                  # tiny is 10.5 radii across and small test specimens 8; a radius in mm is 1000x
                                  # (a radius above the box side, refused at once)
YOUNGS_MIN_PA = 1e6               # softer than rubber (~1e6-1e7 Pa): GPa or MPa typed as Pa (13 for 13 GPa)
YOUNGS_MAX_PA = 2e12              # stiffer than diamond (~1.2e12 Pa): e.g. 13e9 typed with an extra e3
DENSITY_MIN = 100.0               # kg/m^3, lighter than cork (~240): g/cm^3 typed as kg/m^3 (2.3 for 2300)
DENSITY_MAX = 25_000.0            # kg/m^3, denser than osmium (22 590): g/m^3 or an extra factor 1e3
WALL_SPEED_MAX = 5.0              # m/s: a compaction or compression wall faster than this is mm/s typed as m/s
STAGE_TIME_MAX_S = 10.0           # s: a stage of DEM time longer than this is ms typed as s (237 for 0.237 s)
FRICTION_MAX = 2.0                # a friction coefficient above 2: an angle in degrees (30 for tan 30 deg = 0.58)
GRAVITY_MAX = 100.0               # m/s^2: |g| above ~10 g is mm/s^2 typed as m/s^2 (9810 for 9.81)
D0_MIN = 0.05                     # an initial packing density below 0.05: a box or radius in the wrong unit
DT_MAX_S = 1e-3                   # s: a DEM step of mm particles is ~1e-7 s; above 1 ms a stiffness or mass slipped
DT_MIN_EQ14_FRACTION = 1e-4       # an explicit dt below 1e-4 of Eq. (14)'s: us typed as ns, or s as us
PRESSURE_MIN_E = 1e-8             # a compaction target pressure below 1e-8 E (130 Pa at 13 GPa; overlaps ~1e-8 of
                                  # the radii, met at the first touch): kPa or MPa typed as Pa
PRESSURE_MAX_E = 0.1              # a target pressure above E/10 needs strains (overlaps) of > 10 %: not DEM

# Densest packings of spheres (physics, not plausibility: never switched off). Equal spheres: pi/sqrt(18) = 0.7405
# (Kepler; Hales 2005). Unequal spheres can fill more, the small ones in the large ones' voids; the bound used is
# the two-size Furnas limit 1 - (1 - 0.7405)^2 = 0.933 (large spheres at 0.7405, their voids filled by small spheres
# at 0.7405, the limit of an infinite size ratio): no finite size ratio packs denser than that in the Furnas model,
# and a compaction by walls of a random packing (random close packing ~0.64 for equal spheres) stops far below it.
PACKING_LIMIT_MONO = math.pi / math.sqrt(18.0)
PACKING_LIMIT_POLY = 1.0 - (1.0 - PACKING_LIMIT_MONO) ** 2


def blame(set_keys, default_key: str, default_value, s: dict, sections) -> tuple[str, object]:
    """(key, value) an error about a derived quantity names: the last key the user set (set_keys: the dotted keys
    of --set/--vary, in order) in one of `sections` (what the quantity depends on), else default_key."""
    for key in reversed(tuple(set_keys or ())):
        section, _, name = key.rpartition(".")
        if section in sections and name in s.get(section, {}):
            return key, s[section][name]
    return default_key, default_value


def _on(s: dict) -> bool:
    return s.get("plausibility", "check") != "off"


def _refuse(key: str, value, text: str) -> None:
    raise ScenarioError(key, value, f"{text}; {OFF_HINT}")


def check_units(s: dict) -> None:
    """Single keys in a unit other than SI (run before the derived checks, so that the slip is named, not what it
    implies)."""
    if not _on(s):
        return
    box, m, p = s["box"], s["material"], s["packing"]
    for axis in "xyz":
        if box[axis] > BOX_MAX_M:
            _refuse(f"box.{axis}", box[axis], f"{box[axis]:g} m is above {BOX_MAX_M:g} m: box sides are in metres "
                    f"(likely mm meant: {box[axis]:g} mm = {box[axis] / 1000:g} m)")
    E = m["youngs_modulus"]
    if E < YOUNGS_MIN_PA:
        _refuse("material.youngs_modulus", E, f"{E:g} Pa is below {YOUNGS_MIN_PA:g} Pa (softer than rubber): E is "
                f"in Pa (likely GPa meant: {E:g} GPa = {E * 1e9:g} Pa)")
    if E > YOUNGS_MAX_PA:
        _refuse("material.youngs_modulus", E, f"{E:g} Pa is above {YOUNGS_MAX_PA:g} Pa (stiffer than diamond): E is "
                "in Pa (likely a factor 1e3 too many)")
    E_b = s["fragmentation"]["bond_youngs_modulus"]
    if E_b and not YOUNGS_MIN_PA <= E_b <= YOUNGS_MAX_PA:
        _refuse("fragmentation.bond_youngs_modulus", E_b,
                f"{E_b:g} Pa is outside [{YOUNGS_MIN_PA:g}, {YOUNGS_MAX_PA:g}] Pa: the bond modulus is in Pa "
                + (f"(likely GPa meant: {E_b:g} GPa = {E_b * 1e9:g} Pa)" if E_b < YOUNGS_MIN_PA
                   else "(likely a factor 1e3 too many)"))
    rho = m["density"]
    if rho < DENSITY_MIN:
        _refuse("material.density", rho, f"{rho:g} kg/m^3 is below {DENSITY_MIN:g} kg/m^3: density is in kg/m^3 "
                f"(likely g/cm^3 meant: {rho:g} g/cm^3 = {rho * 1000:g} kg/m^3)")
    if rho > DENSITY_MAX:
        _refuse("material.density", rho, f"{rho:g} kg/m^3 is above {DENSITY_MAX:g} kg/m^3 (denser than osmium): "
                "density is in kg/m^3 (likely a factor 1e3 too many)")
    for key in ("friction", "friction_wall"):
        if m[key] > FRICTION_MAX:
            _refuse(f"material.{key}", m[key], f"a friction coefficient of {m[key]:g} is above {FRICTION_MAX:g} "
                    f"(likely an angle in degrees meant: tan({m[key]:g} deg) = "
                    f"{math.tan(math.radians(m[key])) if m[key] < 90 else float('inf'):.3g})")
    v = s["compaction"]["wall_velocity"]
    if max(v) > WALL_SPEED_MAX:
        _refuse("compaction.wall_velocity", v, f"{max(v):g} m/s is above {WALL_SPEED_MAX:g} m/s: speeds are in m/s "
                f"(likely mm/s meant: {max(v):g} mm/s = {max(v) / 1000:g} m/s)")
    vc = s["compression"]["wall_velocity"]
    if vc > WALL_SPEED_MAX:
        _refuse("compression.wall_velocity", vc, f"{vc:g} m/s is above {WALL_SPEED_MAX:g} m/s: speeds are in m/s "
                f"(likely mm/s meant: {vc:g} mm/s = {vc / 1000:g} m/s)")
    for key in ("compaction.time", "compaction.max_time", "fragmentation.stabilisation_time"):
        section, name = key.split(".")
        t = s[section][name]
        if t > STAGE_TIME_MAX_S:
            _refuse(key, t, f"{t:g} s of DEM time is above {STAGE_TIME_MAX_S:g} s: times are in s "
                    f"(likely ms meant: {t:g} ms = {t / 1000:g} s)")
    g = math.sqrt(sum(c * c for c in s["gravity"]["acceleration"]))
    if g > GRAVITY_MAX:
        _refuse("gravity.acceleration", s["gravity"]["acceleration"], f"|g| = {g:g} m/s^2 is above {GRAVITY_MAX:g} "
                f"m/s^2: accelerations are in m/s^2 (likely mm/s^2 meant: 9810 mm/s^2 = 9.81 m/s^2)")
    c = s["compaction"]
    p_min = PRESSURE_MIN_E * E
    if c["stop"] == "pressure" and 0 < c["target_pressure"] < p_min:
        _refuse("compaction.target_pressure", c["target_pressure"], f"{c['target_pressure']:g} Pa is below "
                f"{PRESSURE_MIN_E:g} E = {p_min:.3g} Pa (met at the first touch): pressures are in Pa (likely MPa "
                f"meant: {c['target_pressure']:g} MPa = {c['target_pressure'] * 1e6:g} Pa)")
    if c["unload"] == "pressure" and c["unload_pressure"] > PRESSURE_MAX_E * E:
        _refuse("compaction.unload_pressure", c["unload_pressure"], f"above E/10 = {PRESSURE_MAX_E * E:g} Pa: pressures "
                f"are in Pa (likely Pa and kPa mixed up)")
    if p["kind"] in ("lattice", "jiang"):       # a particle larger than the box: a radius in mm (1.9 for 1.9 mm)
        key = "packing.radius" if p["kind"] == "lattice" else "packing.radius_max"
        r = p[key.split(".")[1]]
        side = min(box.values())
        if r >= side:
            _refuse(key, r, f"a radius of {r:g} m is larger than the smallest box side ({side:g} m): radii are in "
                    f"metres (likely mm meant: {r:g} mm = {r / 1000:g} m)")


def _check_box_in_radii(s: dict, set_keys) -> None:
    """A box side below BOX_MIN_RADII mean radii (after the exact geometric checks: a lattice's cells, a jiang
    particle that cannot fit): a radius or a box side in another unit."""
    box = s["box"]
    r_mean = estimates.mean_radius(s)
    for axis in "xyz":
        if box[axis] < BOX_MIN_RADII * r_mean:
            p = s["packing"]
            default = {"lattice": ("packing.radius", p["radius"]),
                       "jiang": ("packing.radius_max", p["radius_max"])}.get(p["kind"], (f"box.{axis}", box[axis]))
            key, value = blame(set_keys, *default, s, ("box", "packing"))
            _refuse(key, value, f"box.{axis} = {box[axis]:g} m holds fewer than {BOX_MIN_RADII:g} mean radii "
                    f"({r_mean:g} m): radii and box sides are in metres (likely a radius in mm, or a box side in "
                    "the wrong unit)")


def check_reachable(s: dict) -> None:
    """Targets physics rules out (always checked): a compaction target density above the densest packing of the
    scenario's spheres (PACKING_LIMIT_MONO for equal radii, PACKING_LIMIT_POLY otherwise), a target pressure above
    E/10 (with plausibility on)."""
    c = s["compaction"]
    if c["stop"] == "density":
        r_min, r_max = estimates.radius_range(s)
        mono = r_max <= r_min * (1 + 1e-9)
        limit = PACKING_LIMIT_MONO if mono else PACKING_LIMIT_POLY
        if c["target_density"] > limit:
            what = (f"the densest packing of equal spheres, pi/sqrt(18) = {limit:.4f}" if mono else
                    f"what spheres of any sizes can fill, {limit:.3f} (two-size Furnas limit, docs/scenario.md)")
            raise ScenarioError("compaction.target_density", c["target_density"],
                                f"no compaction reaches it: above {what}; random close packing of equal spheres "
                                "is ~0.64")
        box = s["box"]
        d0 = estimates.estimated_solid_volume(s) / (box["x"] * box["y"] * box["z"])
        if c["target_density"] <= d0:
            raise ScenarioError("compaction.target_density", c["target_density"],
                                f"is already met at the start (the initial packing density D0 = {d0:.4g}): the "
                                "compaction would stop before it starts; must be > D0")
    if _on(s) and c["stop"] == "pressure" and c["target_pressure"] > PRESSURE_MAX_E * s["material"]["youngs_modulus"]:
        _refuse("compaction.target_pressure", c["target_pressure"],
                f"above E/10 = {PRESSURE_MAX_E * s['material']['youngs_modulus']:g} Pa: the overlaps would exceed "
                "10 % of the radii (likely Pa and kPa mixed up)")




def check_packing(s: dict, set_keys=()) -> None:
    """The initial packing density D0 (solid volume / box volume, known before the packing is built) below D0_MIN:
    a box side or a radius in another unit (a box side 10x too long gives D0 / 10). Generated packings only
    (lattice, jiang): a file packing is checked by its reader (inside the box, no overlaps), and a few particles of
    a file in a box are a real case."""
    if not _on(s) or s["packing"]["kind"] == "file":
        return
    _check_box_in_radii(s, set_keys)
    box = s["box"]
    volume = box["x"] * box["y"] * box["z"]
    if s["packing"]["kind"] == "jiang" and s["packing"]["target_density"] > 0:
        d0 = s["packing"]["target_density"]
    else:
        d0 = estimates.estimated_solid_volume(s) / volume
    if d0 < D0_MIN:
        key, value = blame(set_keys, "box", [box["x"], box["y"], box["z"]], s, ("box", "packing"))
        _refuse(key, value, f"gives an initial packing density D0 = {d0:.3g} (solid volume / box volume of "
                f"{box['x']:g} x {box['y']:g} x {box['z']:g} m), below {D0_MIN:g}: likely a unit slip in a box "
                "side or a radius (both in metres)")


def check_time_step(s: dict, set_keys=()) -> None:
    """dt (Eq. 14, explicit, or a speed preset's) that comes out absurd: above DT_MAX_S, or an explicit dt below
    DT_MIN_EQ14_FRACTION of Eq. (14)'s."""
    if not _on(s):
        return
    dt = estimates.stage_time_step(s)
    m = s["material"]
    given = s.get("speed_resolution", {}).get("given", {})
    if dt > DT_MAX_S:
        default = ("timestep.dt", s["timestep"]["dt"]) if s["timestep"]["dt"] > 0 and "timestep.dt" not in given \
            else ("material.youngs_modulus", m["youngs_modulus"])
        key, value = blame(set_keys, *default, s, ("material", "packing", "timestep"))
        _refuse(key, value, f"gives dt = {dt:.3g} s, above {DT_MAX_S:g} s (a DEM step of mm particles is ~1e-7 s): "
                "likely a unit slip in E (Pa), the density (kg/m^3), a radius (m) or timestep.dt (s)")
    if s["timestep"]["dt"] > 0 and "timestep.dt" not in given:
        dt14 = physics.time_step(m["density"], m["youngs_modulus"], m["poisson_ratio"], estimates.smallest_radius(s),
                                 s["timestep"]["beta"])
        if s["timestep"]["dt"] < DT_MIN_EQ14_FRACTION * dt14:
            _refuse("timestep.dt", s["timestep"]["dt"], f"is below {DT_MIN_EQ14_FRACTION:g} of Eq. (14)'s "
                    f"{dt14:.3g} s: dt is in s (likely us meant: the paper's 0.295 us = 0.295e-6 s)")
