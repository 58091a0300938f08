"""E extraction on a bonded simple-cubic lattice compressed in the real LIGGGHTS: E_macro = k/d.

Touching spheres of radius R on a cubic lattice of spacing d = 2R, bonded to their 6 face neighbours only
(alpha = 1.05 < sqrt(2)), form columns of springs k = k_n(R_ij = R/2) (Eq. 9): stress/strain = k/d. The end walls
touch the end particles with a Hooke contact k_n(R_ij = R) = 2k over half a cell, i.e. the same compliance per
length as a bond, so even the wall contacts do not bias the modulus: the tolerance (2 %) only covers the dynamics
of a finite compression rate and the damping. The 6-neighbour lattice is a mechanism that buckles at ~0.4 % strain
(measured), so the test stays below 0.3 %.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from conftest import DECKS, demspec
from demspec.generator.physics import normal_stiffness
from demspec.postprocess.metrics import compression_modulus

R = 0.0019
N = (5, 5, 8)


def lattice_csv(path):
    d = 2 * R * (1 + 1e-9)     # touching to round-off (the file importer rejects overlaps)
    gap = 0.0005
    rows = [(gap + R + i * d, gap + R + j * d, gap + R + k * d) for k in range(N[2]) for j in range(N[1])
            for i in range(N[0])]
    with open(path, "w") as f:
        f.write("x,y,z,radius\n")
        for x, y, z in rows:
            f.write(f"{x!r},{y!r},{z!r},{R!r}\n")
    return [2 * gap + n * d for n in N]


def test_bonded_cubic_lattice_modulus_is_k_over_d(tmp_path, liggghts):
    box = lattice_csv(tmp_path / "lattice.csv")
    overrides = [
        "packing.kind='file'", f"packing.path='{tmp_path / 'lattice.csv'}'",
        f"box.x={box[0]!r}", f"box.y={box[1]!r}", f"box.z={box[2]!r}",
        "compaction.wall_velocity=[0.001, 0.001, 0.001]", "compaction.time=1e-5",   # no contact: a no-op stage
        "fragmentation.overlap_factor_alpha=1.05", "fragmentation.stabilisation_time=2e-6",
        "compression.wall_velocity=0.01", "compression.final_strain=0.003",
        "output.thermo_interval=200", "output.dump_interval=100000",
    ]
    args = ["run", DECKS / "tiny.toml", "-o", tmp_path / "run", "--no-progress", "--no-post"]
    for o in overrides:
        args += ["--set", o]
    demspec(*args, check=True, timeout=600)
    thermo = pd.read_csv(tmp_path / "run" / "compression" / "thermo.csv")
    result = compression_modulus(thermo)
    k = normal_stiffness(13e9, 0.2, R / 2)
    expected = k / (2 * R)
    assert result["rule_satisfied"]
    assert result["E_Pa"] == pytest.approx(expected, rel=0.02), (result["E_Pa"], expected)
    assert result["r2"] > 0.999
    # and zero force before the walls reach the body
    table = result["table"]
    assert (table.loc[table["axial_strain"] == 0, "end_wall_pressure_Pa"].abs() < 1e-9).all()
