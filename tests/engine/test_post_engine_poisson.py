"""Poisson ratio (nu_macro) of a bonded FCC block compressed in the real LIGGGHTS, against the static solution.

A block of 10 x 10 x 20 conventional FCC cells of touching spheres (9041 spheres, one sphere on every lattice site
of the closed block), bonded to its 12 nearest neighbours only (alpha = 1.05 < sqrt(2)), contacts excluded inside
the body, is a network of identical central springs. Its linear static response to a uniaxial shortening between
frictionless end walls (friction_wall = 0 in decks/tiny.toml) is solved here with scipy (free lateral faces, end
layers sliding freely): the displacement of the particles of the lateral faces gives nu = 0.3403 with the
post-processor's 10 %-trimmed mean (0.3393 with a plain mean; the bulk value of the infinite lattice is 1/3, the
faces' missing bonds add the rest). Measured in LIGGGHTS (2026-12-14, this machine): 0.3413 (plain mean 0.3398),
bounding box 0.362. The engine run must give the same
within 0.01 of 0.340 (the issue's target), and the robust measure must beat the bounding-box one, which follows
the extreme particles (edges and corners) and reads ~0.36.

Speed: the compression runs ~6000 steps (wall speed 0.1 m/s, strain 0.002) with a particle dump every 500 steps,
so that ~10 frames fall inside the E window; ~20-40 s on this machine.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spl
from scipy.spatial import cKDTree

from conftest import DECKS, demspec
from demspec.postprocess.metrics import layer_displacement
from demspec.postprocess.pipeline import post

R = 0.0019
CELLS = (10, 10, 20)
NU_TARGET = 0.340   # the value for this block (static solution 0.3398 there; 0.3403 from static_fcc_nu)


def fcc_sites(cells, a):
    """Sites of an FCC block of cells[0] x cells[1] x cells[2] conventional cells (edge a), faces included."""
    g = np.stack(np.meshgrid(*[np.arange(2 * n + 1) for n in cells], indexing="ij"), -1).reshape(-1, 3)
    return g[g.sum(axis=1) % 2 == 0] * (a / 2.0)


def static_fcc_nu(cells) -> float:
    """nu of the FCC nearest-neighbour spring block (unit springs, a = 1) shortened by 1e-3 between frictionless
    end planes: linear statics K u = f with the end layers' z displacements prescribed, their x, y free (three
    rigid-body modes pinned), lateral faces free. nu = -(lateral strain of the face layers)/(axial strain), the
    layers' displacements averaged by metrics.layer_displacement (10 %-trimmed mean)."""
    x = fcc_sites(cells, 1.0)
    n = len(x)
    pairs = cKDTree(x).query_pairs(1.001 / math.sqrt(2), output_type="ndarray")
    e = x[pairs[:, 1]] - x[pairs[:, 0]]
    e /= np.linalg.norm(e, axis=1)[:, None]
    i, j = pairs[:, 0], pairs[:, 1]
    rows, cols, vals = [], [], []
    for a in range(3):
        for b in range(3):
            k = e[:, a] * e[:, b]          # central spring: K_ab = k e_a e_b
            rows += [3 * i + a, 3 * j + a, 3 * i + a, 3 * j + a]
            cols += [3 * i + b, 3 * j + b, 3 * j + b, 3 * i + b]
            vals += [k, k, -k, -k]
    K = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(3 * n, 3 * n))
    z = x[:, 2]
    H = z.max()
    bottom, top = np.flatnonzero(z == 0), np.flatnonzero(z == H)
    strain = 1e-3
    u = np.zeros(3 * n)
    fixed = np.zeros(3 * n, bool)
    fixed[3 * bottom + 2] = fixed[3 * top + 2] = True
    u[3 * top + 2] = -strain * H
    centre = np.array(cells[:2]) / 2.0
    b0 = bottom[np.argmin(np.linalg.norm(x[bottom, :2] - centre, axis=1))]
    b1 = bottom[np.argmin(np.linalg.norm(x[bottom, :2] - centre - [0.0, 1.0], axis=1))]
    fixed[[3 * b0, 3 * b0 + 1, 3 * b1]] = True    # no rigid translation in x, y, no rotation about z
    free = ~fixed
    u[free] = spl.spsolve(K[free][:, free].tocsc(), -K[free][:, fixed] @ u[fixed])
    U = u.reshape(-1, 3)
    lateral = []
    for ax in (0, 1):      # the face layers' displacements, averaged as the post-processor does
        lo, hi = x[:, ax] == 0, x[:, ax] == cells[ax]
        u_hi, u_lo = layer_displacement(U[hi, ax], 0.5)[0], layer_displacement(U[lo, ax], 0.5)[0]
        lateral.append((u_hi - u_lo) / cells[ax])
    return float(np.mean(lateral) / strain)


def test_static_solution_of_the_fcc_block():
    """The reference: finite-size nu of the 10 x 10 x 20 block near the issue's 0.340, above the bulk 1/3."""
    nu = static_fcc_nu(CELLS)
    assert nu == pytest.approx(NU_TARGET, abs=0.002), nu
    assert nu > 1 / 3


@pytest.mark.slow
def test_nu_macro_of_a_bonded_fcc_block(tmp_path, liggghts):
    a = 2 * math.sqrt(2) * R * (1 + 1e-9)   # nearest neighbours touching to round-off
    gap = 0.0005
    x = fcc_sites(CELLS, a) + gap + R
    box = [2 * gap + 2 * R + n * a for n in CELLS]
    with open(tmp_path / "fcc.csv", "w") as f:
        f.write("x,y,z,radius\n")
        for p in x.tolist():
            f.write(f"{p[0]!r},{p[1]!r},{p[2]!r},{R!r}\n")
    overrides = [
        "packing.kind='file'", f"packing.path='{tmp_path / 'fcc.csv'}'",
        f"box.x={box[0]!r}", f"box.y={box[1]!r}", f"box.z={box[2]!r}",
        "compaction.wall_velocity=[0.001, 0.001, 0.001]", "compaction.time=1e-5",   # no contact: a no-op stage
        "fragmentation.overlap_factor_alpha=1.05", "fragmentation.stabilisation_time=2e-6",
        "compression.wall_velocity=0.1", "compression.final_strain=0.002",
        "output.thermo_interval=100", "output.dump_interval=500",
    ]
    args = ["run", DECKS / "tiny.toml", "-o", tmp_path / "run", "--no-progress", "--no-post"]
    for o in overrides:
        args += ["--set", o]
    demspec(*args, check=True, timeout=900)
    s = post(tmp_path / "run", vtk=False, report=False)
    assert s["errors"] == []
    assert s["E_macro_Pa"] is not None and s["E_r2"] > 0.995
    assert s["nu_frames"] >= 6, s["nu_frames"]
    assert s["nu_macro"] == pytest.approx(NU_TARGET, abs=0.01), s["nu_macro"]
    assert s["nu_r2"] > 0.999
    # the layers are the faces' atomic layers: 21 x 41 / 2 sites on a 10 x 20-cell face, 21 x 21 / 2 on an end
    assert s["nu_layers"]["n_xmin"] == (21 * 41 + 1) // 2 and s["nu_layers"]["n_zmax"] == (21 * 21 + 1) // 2
    # the bounding box (extreme particles) reads a larger value; the layers are the closer to the static solution
    nu_static = static_fcc_nu(CELLS)
    assert abs(s["nu_macro"] - nu_static) < abs(s["nu_bounding_box"] - nu_static)
    assert "outer particle layers" in s["nu_method"]
