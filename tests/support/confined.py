"""A small elastic specimen for the confined-compression checks: a 5 x 5 x 8 simple-cubic lattice of touching
spheres (R = 1 mm) bonded to its nearest neighbours and its face diagonals (alpha 1.5: 2 R and 2.83 R bonded, the
body diagonals at 3.46 R not), unbreakable, contacts excluded: a linear elastic spring network with shear
stiffness and a Poisson ratio (nearest neighbours alone would give nu = 0 and no shear stiffness)."""
from __future__ import annotations

from pathlib import Path

import tomli_w

from tests.support.lattice import write_bar


def confined_scenario(folder: Path, name: str = "cube", engine: str = "liggghts", kind: str = "confined_compression",
                      sigma3: float = 5e6, velocity: float = 0.05, final_strain: float = 0.004,
                      nx: int = 5, ny: int = 5, nz: int = 8) -> Path:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    box = write_bar(folder / f"{name}.csv", nx, ny, nz)
    doc = {
        "name": name, "seed": 10007,
        "box": box,
        "packing": {"kind": "file", "path": f"{name}.csv"},
        "timestep": {"beta": 20.0},
        # the walls stay far away: the compaction only hands the lattice on (a few steps)
        "compaction": {"wall_velocity": [1e-6, 1e-6, 1e-6], "stop": "time", "time": 2e-6},
        "fragmentation": {"overlap_factor_alpha": 1.5, "bond_damping": "viscous", "bond_damping_rate": 2000.0,
                          "stabilisation_time": 2e-6, "trajectory_particles": 0},
        "test": {"kind": kind, "confining_stress": sigma3},
        "compression": {"wall_velocity": velocity, "final_strain": final_strain, "strain_per_dump": 2e-4},
        "output": {"thermo_interval": 20, "dump_interval": 100000},
        "engine": {"name": engine, "ranks": 1},
    }
    if kind != "confined_compression":
        doc["test"].pop("confining_stress")
    path = folder / f"{name}.toml"
    path.write_text(tomli_w.dumps(doc))
    return path
