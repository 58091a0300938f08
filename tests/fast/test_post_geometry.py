"""Packing density and coordination number on known lattices (postprocess.metrics)."""
import math

import numpy as np
import pandas as pd
import pytest

from demspec.postprocess.metrics import (compaction_table, coordination_geometric, fabric_tensor,
                                         geometric_contacts, packing_density_box, solid_volume)

R = 0.0019


def simple_cubic(n, r=R):
    a = 2 * r
    g = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
    return (g + 0.5) * a, np.full(len(g), r), np.full(3, n * a)


def fcc(n, r=R):
    a = 2 * math.sqrt(2) * r  # conventional cubic cell of touching spheres
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]]) + 0.25
    g = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 1, 3)
    x = ((g + basis[None]) * a).reshape(-1, 3)
    return x, np.full(len(x), r), np.full(3, n * a)


def interior(x, box, margin):
    return np.all((x > margin) & (x < box - margin), axis=1)


# The box is the lattice's own repeat box (n cells per edge): it holds exactly N Voronoi cells, so the
# solid fraction equals the bulk value up to floating-point round-off (relative 1e-12), whatever n.
# A box that also enclosed the parts of the FCC spheres sticking out of it would lower D by O(1/n); the
# walls of a compaction play that role in practice, which is why we test the repeat box.
@pytest.mark.parametrize("n", [3, 6])
def test_packing_density_simple_cubic_and_fcc(n):
    x, r, box = simple_cubic(n)
    assert packing_density_box(r, box) == pytest.approx(math.pi / 6, rel=1e-12)
    x, r, box = fcc(n)
    assert packing_density_box(r, box) == pytest.approx(math.pi / math.sqrt(18), rel=1e-12)


def test_packing_density_from_wall_positions_in_thermo():
    """compaction_table computes D from the six wall columns exactly as packing_density_box does."""
    x, r, box = fcc(4)
    th = pd.DataFrame({"step": [0], "time_s": [0.0]})
    for k, ax in enumerate("xyz"):
        th[f"wall_{ax}lo_position_m"] = [0.0]
        th[f"wall_{ax}hi_position_m"] = [box[k]]
        th[f"wall_{ax}lo_force_N"] = [-2.0]
        th[f"wall_{ax}hi_force_N"] = [2.0]
    comp = compaction_table(th, r)
    assert comp["packing_density"].iloc[0] == pytest.approx(math.pi / math.sqrt(18), rel=1e-12)
    assert comp["side_wall_pressure_Pa"].iloc[0] == pytest.approx(2.0 / (box[0] * box[2]), rel=1e-12)


def test_coordination_simple_cubic_interior_is_6():
    x, r, box = simple_cubic(6)
    pairs, counts = geometric_contacts(x, r)
    inner = interior(x, box, 2 * R + 1e-9)
    assert inner.sum() == 4 ** 3
    assert np.all(counts[inner] == 6)
    # every particle: 3 + (number of axes on which it is not on a face) ... faces have 5, edges 4, corners 3
    assert counts.min() == 3 and counts.max() == 6
    assert len(pairs) == 3 * 6 * 6 * 5  # bonds along each axis: n^2 (n - 1)


def test_coordination_fcc_interior_is_12_and_periodic_all_12():
    x, r, box = fcc(4)
    _, counts = geometric_contacts(x, r)
    inner = interior(x, box, 2 * R * 1.01)
    assert inner.sum() > 0 and np.all(counts[inner] == 12)
    _, counts_p = geometric_contacts(x, r, periodic_box=box)
    assert np.all(counts_p == 12)
    assert coordination_geometric(x, r) < 12


def test_contact_threshold_is_overlap_ge_zero():
    """Touching (to round-off) counts, a gap of 1e-7 relative does not; tolerance 1e-9 is far below."""
    x, r, _ = simple_cubic(4)
    assert coordination_geometric(x * (1 + 1e-7), r) == 0
    assert coordination_geometric(x * (1 - 1e-7), r) == pytest.approx(2 * 3 * 16 * 3 / 64)
    # unequal radii: |x_ij| = R_i + R_j exactly
    pos = np.array([[0.0, 0, 0], [0.003, 0, 0]])
    assert len(geometric_contacts(pos, np.array([0.001, 0.002]))[0]) == 1
    assert len(geometric_contacts(pos, np.array([0.001, 0.00199]))[0]) == 0


def test_solid_volume():
    assert solid_volume([1.0, 2.0]) == pytest.approx(4 / 3 * math.pi * 9)


def test_fabric_tensor_of_known_networks():
    """F = <n n>: a cubic lattice (equal contacts along x, y, z in an n^3 cube) is isotropic, I/3; FCC too
    (cubic symmetry); a chain along z is all zz; a square sheet in the x-y plane has F_xx = F_yy = 1/2."""
    x, r, _ = simple_cubic(4)
    assert np.allclose(fabric_tensor(x, r), np.eye(3) / 3, atol=1e-12)
    x, r, _ = fcc(3)
    F = fabric_tensor(x, r)
    assert np.allclose(F, np.eye(3) / 3, atol=1e-12) and math.isclose(np.trace(F), 1.0)
    chain = np.column_stack([np.zeros(5), np.zeros(5), np.arange(5) * 2 * R])
    assert np.allclose(fabric_tensor(chain, np.full(5, R)), np.diag([0.0, 0.0, 1.0]))
    g = np.stack(np.meshgrid(np.arange(3), np.arange(3), indexing="ij"), -1).reshape(-1, 2) * 2 * R
    sheet = np.column_stack([g, np.zeros(len(g))])
    assert np.allclose(fabric_tensor(sheet, np.full(len(g), R)), np.diag([0.5, 0.5, 0.0]))
    assert np.isnan(fabric_tensor(np.array([[0.0, 0, 0], [1.0, 0, 0]]), np.full(2, R))).all()
