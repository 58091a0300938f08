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
