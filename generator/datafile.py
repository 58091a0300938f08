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
