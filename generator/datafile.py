"""Engine data files (LAMMPS/LIGGGHTS `read_data` format), atoms and optional bonds. SI units.

The atom type of a particle is its size class (generator.physics.size_classes); the last type is the walls'.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np


def write_granular_data(path: Path, positions, radii, types, density: float, box_lo, box_hi, n_types: int,
                        title: str = "demspec packing", velocities=None) -> None:
    """`atom_style granular` data file: Atoms lines `id type diameter density x y z` (LIGGGHTS order)."""
    positions = np.asarray(positions, float)
    radii = np.asarray(radii, float)
    n = len(radii)
    lines = [f"# {title}", "", f"{n} atoms", f"{n_types} atom types", ""]
    for axis, lo, hi in zip("xyz", box_lo, box_hi):
        lines.append(f"{lo:.17g} {hi:.17g} {axis}lo {axis}hi")
    lines += ["", "Atoms", ""]
    for i in range(n):
        x, y, z = positions[i]
        lines.append(f"{i + 1} {int(types[i])} {2 * radii[i]:.17g} {density:.17g} {x:.17g} {y:.17g} {z:.17g}")
    if velocities is not None:
        lines += ["", "Velocities", ""]
        for i, v in enumerate(np.asarray(velocities, float)):
            lines.append(f"{i + 1} {v[0]:.17g} {v[1]:.17g} {v[2]:.17g} {v[3]:.17g} {v[4]:.17g} {v[5]:.17g}")
    Path(path).write_text("\n".join(lines) + "\n")


def write_bonded_data(path: Path, positions, radii, types, density: float, box_lo, box_hi, n_types: int,
                      pairs, harmonic_k, rest_length, velocities=None, molecule: int = 1,
                      title: str = "demspec bonded specimen") -> None:
    """`atom_style hybrid granular molecular` data file with one bond type per bond (bond_style harmonic).

    Atoms lines: `id type x y z diameter density molecule` (the hybrid style's order, checked in LIGGGHTS 3.8.0).
    Bond Coeffs: `type K r0` with K = k_n/2 (harmonic energy K (r - r0)^2). All particles share one molecule id, so
    `neigh_modify exclude molecule all` can switch off the contacts inside the body.
    Velocities lines: `id vx vy vz omegax omegay omegaz`.
    """
    positions = np.asarray(positions, float)
    radii = np.asarray(radii, float)
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    n, m = len(radii), len(pairs)
    lines = [f"# {title}", "", f"{n} atoms", f"{m} bonds", f"{n_types} atom types", f"{max(m, 1)} bond types", ""]
    for axis, lo, hi in zip("xyz", box_lo, box_hi):
        lines.append(f"{lo:.17g} {hi:.17g} {axis}lo {axis}hi")
    lines += ["", "Atoms", ""]
    for i in range(n):
        x, y, z = positions[i]
        lines.append(f"{i + 1} {int(types[i])} {x:.17g} {y:.17g} {z:.17g} {2 * radii[i]:.17g} {density:.17g} {molecule}")
    if velocities is not None:
        lines += ["", "Velocities", ""]
        for i, v in enumerate(np.asarray(velocities, float)):
            lines.append(f"{i + 1} {v[0]:.17g} {v[1]:.17g} {v[2]:.17g} {v[3]:.17g} {v[4]:.17g} {v[5]:.17g}")
    lines += ["", "Bond Coeffs", ""]
    if m == 0:
        lines.append("1 0 1")
    for b in range(m):
        lines.append(f"{b + 1} {harmonic_k[b]:.17g} {rest_length[b]:.17g}")
    if m:
        lines += ["", "Bonds", ""]
        for b in range(m):
            lines.append(f"{b + 1} {b + 1} {pairs[b, 0] + 1} {pairs[b, 1] + 1}")
    Path(path).write_text("\n".join(lines) + "\n")


def write_bpm_data(path: Path, positions, radii, types, density: float, box_lo, box_hi, n_types: int,
                   pairs, stiffness, velocities=None, molecule: int = 1, critical_strain: float = 1.0,
                   title: str = "demspec bonded specimen (LAMMPS BPM)") -> None:
    """LAMMPS `atom_style bpm/sphere` data file with `bond_style bpm/spring` bonds (the LAMMPS backend).

    Atoms lines: `id type molecule diameter density x y z` (bpm/sphere order). One bond type per distinct
    stiffness; Bond Coeffs: `type k critical_strain gamma` with k = k_n (energy k/2 (r - r0)^2, the same as the
    LIGGGHTS harmonic K (r - r0)^2 with K = k_n/2) and gamma = 0 (no bond dashpot: the viscous stand-in damps, as in
    the LIGGGHTS decks). There is no rest length: BPM stores the distance at the first force computation (the decks
    make that the bonding state). critical_strain only matters with `break yes` (the decks use `break no`).
    All particles share one molecule id (`neigh_modify exclude molecule/intra all` switches off contacts inside
    the body). Velocities lines: `id vx vy vz omegax omegay omegaz`.
    A BPM bond_style can only be defined once the box exists, i.e. after read_data, so the decks read this file
    with `nocoeff` and `include` the same coefficients from `<path>.coeff` (bond_coeff lines, written here too).
    """
    positions = np.asarray(positions, float)
    radii = np.asarray(radii, float)
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    stiffness = np.asarray(stiffness, float).reshape(-1)
    n, m = len(radii), len(pairs)
    values, bond_type = np.unique(stiffness, return_inverse=True) if m else (np.array([0.0]), np.array([], int))
    lines = [f"# {title}", "", f"{n} atoms", f"{m} bonds", f"{n_types} atom types", f"{len(values)} bond types", ""]
    for axis, lo, hi in zip("xyz", box_lo, box_hi):
        lines.append(f"{lo:.17g} {hi:.17g} {axis}lo {axis}hi")
    lines += ["", "Atoms # bpm/sphere", ""]
    for i in range(n):
        x, y, z = positions[i]
        lines.append(f"{i + 1} {int(types[i])} {molecule} {2 * radii[i]:.17g} {density:.17g} {x:.17g} {y:.17g} {z:.17g}")
    if velocities is not None:
        lines += ["", "Velocities", ""]
        for i, v in enumerate(np.asarray(velocities, float)):
            lines.append(f"{i + 1} {v[0]:.17g} {v[1]:.17g} {v[2]:.17g} {v[3]:.17g} {v[4]:.17g} {v[5]:.17g}")
    lines += ["", "Bond Coeffs # bpm/spring", ""]
    for t, k in enumerate(values):
        lines.append(f"{t + 1} {k:.17g} {critical_strain:.17g} 0")
    if m:
        lines += ["", "Bonds", ""]
        for b in range(m):
            lines.append(f"{b + 1} {int(bond_type[b]) + 1} {pairs[b, 0] + 1} {pairs[b, 1] + 1}")
    Path(path).write_text("\n".join(lines) + "\n")
    coeffs = [f"# bond_style bpm/spring coefficients of {Path(path).name}: type k critical_strain gamma"]
    coeffs += [f"bond_coeff {t + 1} {k:.17g} {critical_strain:.17g} 0" for t, k in enumerate(values)]
    Path(f"{path}.coeff").write_text("\n".join(coeffs) + "\n")
