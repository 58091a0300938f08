"""Lattice bars for the breakage checks: simple-cubic touching spheres written as a file packing, and the scenario
that bonds their nearest neighbours (alpha 1.05: the diagonals at 2.83 R stay unbonded) and pulls the bar apart
(test.kind = "direct_tension") with breakable bpm/rotational bonds.

Atom ids FALL with z (the CSV is written top-down): LAMMPS's bond frame is singular when the bond vector
x(lower id) - x(higher id) points exactly along -z in the second particle's frame (the bending and twisting
torques vanish), which a lattice would hit.
"""
from __future__ import annotations

from pathlib import Path

import tomli_w

R = 1e-3                 # m, sphere radius
SPACING = 2 * R          # m, touching neighbours


def write_bar(path: Path, nx: int, ny: int, nz: int, radius: float = R, spacing_xy: float = SPACING,
              margin: float = 4 * R, spacing_z: float = SPACING) -> dict:
    """x,y,z,radius CSV of an nx x ny x nz lattice (ids fall with z); the box {x, y, z} around it."""
    rows = ["x,y,z,radius"]
    for k in reversed(range(nz)):
        for j in range(ny):
            for i in range(nx):
                rows.append(f"{margin + i * spacing_xy!r},{margin + j * spacing_xy!r},{margin + k * spacing_z!r},{radius!r}")
    Path(path).write_text("\n".join(rows) + "\n")
    return {"x": 2 * margin + (nx - 1) * spacing_xy, "y": 2 * margin + (ny - 1) * spacing_xy,
            "z": 2 * margin + (nz - 1) * spacing_z}


def bar_scenario(folder: Path, name: str = "bar", nx: int = 3, ny: int = 3, nz: int = 12, breakage: str = "strength",
                 tensile: float = 2e6, shear: float = 4e6, radius_ratio: float = 0.5, velocity: float = 0.01,
                 final_strain: float = 0.002, stop: str = "post_peak", spacing_xy: float = SPACING,
                 engine: str = "lammps", bond_model: str = "rotational", thermo_interval: int = 1,
                 damping: float = 1e5, spacing_z: float = SPACING, alpha: float = 1.05) -> Path:
    """A scenario TOML (and its lattice CSV) in `folder`: the bar bonded, released for a few steps, then pulled."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    box = write_bar(folder / f"{name}.csv", nx, ny, nz, spacing_xy=spacing_xy, spacing_z=spacing_z)
    doc = {
        "name": name, "seed": 10007,
        "box": box,
        "packing": {"kind": "file", "path": f"{name}.csv"},
        "timestep": {"beta": 20.0},
        # the bond dashpots (gamma m_ij, Eq. 7-8) at ~5 % of critical damping, as the LAMMPS prototype's bar: the
        # grips start at full speed, and an undamped bar rings (its peak then depends on the phase of the ringing)
        "material": {"damping_normal": damping, "damping_tangential": damping},
        # the walls stay far away: the compaction only hands the lattice on (a few steps)
        "compaction": {"wall_velocity": [1e-6, 1e-6, 1e-6], "stop": "time", "time": 2e-6},
        "fragmentation": {"overlap_factor_alpha": alpha, "bond_model": bond_model, "bond_damping": "none",
                          "stabilisation_time": 2e-6, "trajectory_particles": 0, "breakage": breakage,
                          "bond_tensile_strength": tensile, "bond_shear_strength": shear,
                          "bond_radius_ratio": radius_ratio},
        "test": {"kind": "direct_tension"},
        "compression": {"wall_velocity": velocity, "final_strain": final_strain, "stop": stop,
                        "strain_per_dump": 1e-4},
        "output": {"thermo_interval": thermo_interval, "dump_interval": 100000},
        "engine": {"name": engine, "ranks": 1},
    }
    if breakage == "none":
        for key in ("bond_tensile_strength", "bond_shear_strength", "bond_radius_ratio"):
            doc["fragmentation"].pop(key)
        doc["compression"]["stop"] = "strain"
    path = folder / f"{name}.toml"
    path.write_text(tomli_w.dumps(doc))
    return path



def write_hex_slab(path: Path, n: int, layers: int, radius: float = R, margin: float = 4 * R) -> dict:
    """x,y,z,radius CSV of touching spheres: `layers` triangular layers in the x-z plane (rows along x, 2 R apart;
    rows sqrt(3) R apart along z, every other one shifted by R), stacked along y 2 R apart; n rows of n spheres.
    Ids fall with z (the CSV is written top-down). No bond of it lies along z (the lattice directions are 0, 60 and
    120 degrees from x, and y): a disc cut from it has no straight column under the load. Returns the box."""
    rows = ["x,y,z,radius"]
    dz = 3 ** 0.5 * radius
    for k in reversed(range(n)):
        for j in range(layers):
            for i in range(n):
                x = margin + (2 * i + (k % 2)) * radius
                rows.append(f"{x!r},{margin + 2 * j * radius!r},{margin + k * dz!r},{radius!r}")
    Path(path).write_text("\n".join(rows) + "\n")
    return {"x": 2 * margin + (2 * n - 1) * radius, "y": 2 * margin + 2 * (layers - 1) * radius,
            "z": 2 * margin + (n - 1) * dz}


def disc_scenario(folder: Path, name: str = "disc", n: int = 13, layers: int = 3, diameter: float = 20 * R,
                  thickness: float = 5 * R, velocity: float = 0.01, final_strain: float = 0.005, **kwargs) -> Path:
    """A Brazilian disc carved from a triangular lattice slab (write_hex_slab: `layers` layers of n x n touching
    spheres in the x-z plane, the disc's axis y): bar_scenario's bonded lattice with [specimen] shape = "disc" and
    test.kind = "brazilian"."""
    import tomllib

    path = bar_scenario(folder, name=name, velocity=velocity, final_strain=final_strain, **kwargs)
    doc = tomllib.loads(path.read_text())
    doc["box"] = write_hex_slab(Path(folder) / f"{name}.csv", n, layers)
    doc["specimen"] = {"shape": "disc", "diameter": diameter, "thickness": thickness}
    doc["test"] = {"kind": "brazilian"}
    path.write_text(tomli_w.dumps(doc))
    return path
