"""A scenario's numbers known before its packing is built: the smallest and mean radius, the particle count, the
solid volume, the time step and the length of each stage. Exact where the scenario fixes them (lattice, file,
explicit dt), estimates otherwise (a jiang packing by target density). SI units.

A file packing's radii are read here, by the one checked CSV reader (generator/packing_csv.py), once per file
version (the file cache: path, size and modification time), for scenario validation and these estimates alike.
The reader and the size laws are imported where they are used: both import scipy (~1 s), which validating a
lattice scenario, or `demspec --help`, does not need. Neither imports this module.
"""
from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np

from demspec.generator import physics


__all__ = ["file_packing_radii", "smallest_radius", "mean_radius", "jiang_mean_volume", "estimated_particle_count",
           "estimated_solid_volume", "stage_time_step", "compaction_duration_upper_bound", "estimated_stage_durations"]


def file_packing_radii(path) -> np.ndarray:
    """Radii [m] of a file packing, read by the one checked CSV reader (packing_csv.read_packing_csv);
    read once per file version (path, size, modification time)."""
    path = Path(path)
    try:
        st = path.stat()
        version = (st.st_size, st.st_mtime_ns)
    except OSError:
        version = None
    return _file_packing_radii(str(path), version)


@functools.lru_cache(maxsize=8)
def _file_packing_radii(path: str, version) -> np.ndarray:
    from demspec.generator.packing_csv import read_packing_csv   # here, not at the top: see the module docstring

    radii = read_packing_csv(path).radii
    radii.setflags(write=False)
    return radii


def radius_range(s: dict) -> tuple[float, float]:
    """Smallest and largest radius [m] known before the packing is built."""
    p = s["packing"]
    if p["kind"] == "lattice":
        return p["radius"], p["radius"]
    if p["kind"] == "jiang":
        return p["radius_min"], p["radius_max"]
    radii = file_packing_radii(p["path"])
    return float(radii.min()), float(radii.max())


def smallest_radius(s: dict) -> float:
    """Smallest particle radius [m]: the lattice radius, the jiang law's radius_min, or the smallest CSV radius."""
    p = s["packing"]
    if p["kind"] == "lattice":
        return p["radius"]
    if p["kind"] == "jiang":
        return p["radius_min"]
    return float(np.min(file_packing_radii(p["path"])))


def mean_radius(s: dict) -> float:
    """Mean particle radius [m] known before the packing is built: the lattice radius, the centre of the jiang
    size law (the truncated normal law is symmetric about it), or the mean of the CSV radii."""
    p = s["packing"]
    if p["kind"] == "lattice":
        return p["radius"]
    if p["kind"] == "jiang":
        return 0.5 * (p["radius_min"] + p["radius_max"])
    return float(np.mean(file_packing_radii(p["path"])))


def jiang_mean_volume(p: dict) -> float:
    """E[4/3 pi R^3] [m^3] of a jiang [packing] table's size law (sizes.mean_sphere_volume)."""
    from demspec.generator.sizes import mean_sphere_volume   # here, not at the top: see the module docstring

    return mean_sphere_volume(p["size_law"], p["size_basis"], p["radius_min"], p["radius_max"], p["size_std"])


def estimated_particle_count(s: dict) -> int:
    """N [1] known before the packing is built: exact for lattice and file packings and for jiang with
    n_particles; for jiang with target_density, target x box volume / E[particle volume] (jiang_mean_volume)."""
    p, box = s["packing"], s["box"]
    if p["kind"] == "lattice" or (p["kind"] == "jiang" and p["n_particles"] > 0):
        return int(p["n_particles"])
    if p["kind"] == "jiang":
        return int(math.ceil(p["target_density"] * box["x"] * box["y"] * box["z"] / jiang_mean_volume(p)))
    return int(len(file_packing_radii(p["path"])))


def estimated_solid_volume(s: dict) -> float:
    """Solid volume [m^3] known before the packing is built (exact for lattice, target for jiang)."""
    p, box = s["packing"], s["box"]
    if p["kind"] == "lattice":
        return float(p["n_particles"] * physics.sphere_volume(p["radius"]))
    if p["kind"] == "jiang" and p["target_density"] > 0:
        return p["target_density"] * box["x"] * box["y"] * box["z"]
    if p["kind"] == "jiang":
        mean_r = 0.5 * (p["radius_min"] + p["radius_max"])
        return float(p["n_particles"] * physics.sphere_volume(mean_r))
    return float(np.sum(physics.sphere_volume(file_packing_radii(p["path"]))))


def compaction_duration_upper_bound(s: dict) -> float:
    """physics.compaction_duration before the packing is built (the density rule from estimated_solid_volume), or 0
    when it cannot be known (walls that never reach the density, an unreadable packing file)."""
    try:
        return physics.compaction_duration(s, estimated_solid_volume(s) if s["compaction"]["stop"] == "density"
                                           else None)
    except ValueError:
        return 0.0


def stage_time_step(s: dict, radius_min: float | None = None) -> float:
    """The scenario's dt [s]: explicit timestep.dt (or the speed preset's), else Eq. (14) for the smallest particle:
    radius_min [m] when the packing is built, else the scenario's own (smallest_radius)."""
    if s["timestep"]["dt"] > 0:
        return s["timestep"]["dt"]
    m = s["material"]
    return physics.time_step(m["density"], m["youngs_modulus"], m["poisson_ratio"],
                             radius_min if radius_min is not None else smallest_radius(s), s["timestep"]["beta"])


def estimated_stage_durations(s: dict) -> dict[str, float]:
    """Length [s] of each engine stage known before the packing is built (for the limits checked at validation).

    Compaction by its stop rule (compaction_duration, the density rule from estimated_solid_volume); stabilisation
    fragmentation.stabilisation_time; compression from the longest body the compaction can leave, box.z - 2 v_z t
    (an upper bound of estimated_specimen_length), and the start gap of the smallest particle."""
    from demspec.generator.shapes import loading_length

    t_comp = compaction_duration_upper_bound(s)
    length = s["box"]["z"] - 2.0 * s["compaction"]["wall_velocity"][2] * t_comp
    length = loading_length(s, length, radius_range(s)[1])   # a carved shape's own length (generator.shapes)
    if s["test"]["kind"] == "direct_tension":               # the loading stage: tension (demspec.pipeline)
        loading = {"tension": physics.tension_duration(s, max(length, 0.0))}
    elif s["test"]["kind"] == "confined_compression":      # the consolidation's cap and the loading
        from demspec.generator.servo import consolidation_cap_time, loading_time_factor
        loading = {"confined": consolidation_cap_time(s, (s["box"]["x"], s["box"]["y"], max(length, 0.0)))
                   + loading_time_factor(s) * physics.compression_duration(
                       s, max(length, 0.0), physics.compression_wall_gap(smallest_radius(s)))}
    else:                                                   # compression, or the Brazilian test's end walls
        stage = "brazilian" if s["test"]["kind"] == "brazilian" else "compression"
        loading = {stage: physics.compression_duration(s, max(length, 0.0),
                                                       physics.compression_wall_gap(smallest_radius(s)))}
    return {"compaction": t_comp,
            "stabilisation": s["fragmentation"]["stabilisation_time"],
            **loading}
