"""Tests for generator/bonds.py (fragmentation, Section 4.2, Eqs. 5, 9, 19, 20)."""

import csv
import itertools

import numpy as np
import pytest

from demspec.generator import bonds as B

E, NU = 13e9, 0.2
R = 1.9e-3


def cubic_lattice(n, spacing):
    g = np.arange(n) * spacing
    return np.array(list(itertools.product(g, g, g)), dtype=float)


def interior_mask(positions, n, spacing, margin=1):
    idx = np.rint(positions / spacing).astype(int)
    return np.all((idx >= margin) & (idx <= n - 1 - margin), axis=1)


def brute_force_pairs(x, r, alpha):
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=2)
    lim = alpha * (r[:, None] + r[None, :])
    i, j = np.nonzero(np.triu(d < lim, k=1))
    return np.column_stack([i, j]), d[i, j]


@pytest.mark.parametrize("alpha,expected", [(1.05, 6), (1.3, 6), (1.5, 18), (1.7, 18)])
def test_simple_cubic_bonds_per_interior_particle(alpha, expected):
    # touching spheres: spacing 2R; face neighbours at 2R, edge diagonals 2R*sqrt2 = 2.83R,
    # body diagonals 2R*sqrt3 = 3.46R. alpha*2R: 1.05 -> 2.1R (6), 1.3 -> 2.6R (6),
    # 1.5 -> 3R > 2.83R (6 + 12), 1.7 -> 3.4R, still below the body diagonal (18)
    n = 6
    x = cubic_lattice(n, 2 * R)
    r = np.full(len(x), R)
    pairs, dist = B.find_bond_pairs(x, r, alpha)
    per = np.bincount(pairs.ravel(), minlength=len(x))
    inner = interior_mask(x, n, 2 * R, margin=1)
    assert np.all(per[inner] == expected)
    assert per.min() >= 3  # corners
    assert dist.max() < alpha * 2 * R


def test_simple_cubic_body_diagonals_with_alpha_1_8():
    n = 5
    x = cubic_lattice(n, 2 * R)
    r = np.full(len(x), R)
    pairs, _ = B.find_bond_pairs(x, r, 1.8)  # 3.6R > 3.46R, < 4R
    per = np.bincount(pairs.ravel(), minlength=len(x))
    assert np.all(per[interior_mask(x, n, 2 * R)] == 26)


def test_simple_cubic_exact_counts_total():
    n = 4
    x = cubic_lattice(n, 2 * R)
    r = np.full(len(x), R)
    pairs, _ = B.find_bond_pairs(x, r, 1.05)
    assert len(pairs) == 3 * n * n * (n - 1)  # nearest-neighbour bonds of an n^3 cube
    pairs, _ = B.find_bond_pairs(x, r, 1.5)
    assert len(pairs) == 3 * n * n * (n - 1) + 6 * n * (n - 1) ** 2  # + face diagonals (2 per square, 3n(n-1)^2 squares)


def test_touching_pair_not_bonded_at_alpha_1():
    x = np.array([[0.0, 0, 0], [2 * R, 0, 0]])
    pairs, _ = B.find_bond_pairs(x, np.full(2, R), 1.0)
    assert len(pairs) == 0  # strict inequality: h_ij > 0 (Eq. 6)
    pairs, _ = B.find_bond_pairs(x * 0.999, np.full(2, R), 1.0)
    assert pairs.tolist() == [[0, 1]]


@pytest.mark.parametrize("alpha", [1.0, 1.1, 1.4, 1.6])
def test_polydisperse_matches_brute_force(alpha):
    rng = np.random.default_rng(20080)
    n = 300
    r = rng.uniform(0.459e-3, 1.9625e-3, n)  # size ratio 4.3
    x = rng.uniform(0, 0.025, (n, 3))
    pairs, dist = B.find_bond_pairs(x, r, alpha)
    ref_pairs, ref_dist = brute_force_pairs(x, r, alpha)
    assert len(pairs) > 50
    np.testing.assert_array_equal(pairs, ref_pairs)  # brute force is lexicographic by construction
    np.testing.assert_allclose(dist, ref_dist, rtol=1e-14)
    assert np.all(pairs[:, 0] < pairs[:, 1])
    assert pairs.dtype.kind == "i"


def test_radius_relative_cutoff_excludes_small_pairs_within_global_cutoff():
    # two small spheres 3 mm apart: within alpha * 2 * R_max but outside alpha (R_i + R_j)
    x = np.array([[0.0, 0, 0], [3e-3, 0, 0], [0, 0.05, 0]])
    r = np.array([0.5e-3, 0.5e-3, 2e-3])
    pairs, _ = B.find_bond_pairs(x, r, 1.4)
    assert len(pairs) == 0


def test_rest_length_conventions():
    x = np.array([[0.0, 0, 0], [1.3 * 2 * R, 0, 0], [0, 1.9 * R, 0]])
    r = np.full(3, R)
    cur = B.build_bonds(x, r, 1.4, E, NU, rest_length="current")
    con = B.build_bonds(x, r, 1.4, E, NU, rest_length="contact")
    assert cur.pairs.tolist() == [[0, 1], [0, 2]]
    np.testing.assert_allclose(cur.distance, [2.6 * R, 1.9 * R])
    np.testing.assert_allclose(cur.rest_length, cur.distance)  # stress-free
    np.testing.assert_allclose(con.rest_length, [2 * R, 2 * R])  # Eq. (19): R_i + R_j
    np.testing.assert_allclose(con.distance, cur.distance)
    np.testing.assert_allclose(con.stiffness, cur.stiffness)
    rep = B.bond_report(con, x, r, n_contacts_before=1)
    assert rep["initial_bond_strain"]["max"] == pytest.approx(0.3)
    assert rep["initial_bond_strain"]["min"] == pytest.approx(-0.05)
    assert rep["n_bonds_overlapping_at_bonding"] == 1
    with pytest.raises(ValueError):
        B.build_bonds(x, r, 1.4, E, NU, rest_length="literal")


def test_stiffness_eq9_by_hand_and_harmonic_K():
    ri, rj = 1.0e-3, 3.0e-3
    x = np.array([[0.0, 0, 0], [4.2e-3, 0, 0]])
    b = B.build_bonds(x, np.array([ri, rj]), 1.1, E, NU)
    reduced = 1.0e-3 * 3.0e-3 / 4.0e-3  # 0.75 mm
    k_by_hand = 2.0 / 3.0 * 13e9 / (1 - 0.04) * 0.75e-3  # = 6.7708333e6 N/m
    assert k_by_hand == pytest.approx(6.770833333e6)
    assert b.stiffness[0] == pytest.approx(k_by_hand, rel=1e-12)
    assert b.harmonic_K[0] == pytest.approx(k_by_hand / 2, rel=1e-12)
    assert B.normal_stiffness(E, NU, R / 2) == pytest.approx(2 / 3 * E / 0.96 * R / 2)


def test_coordination_number_and_report():
    n = 5
    x = cubic_lattice(n, 2 * R)
    r = np.full(len(x), R)
    b = B.build_bonds(x, r, 1.05, E, NU)
    assert B.coordination_number(len(x), b.pairs) == pytest.approx(2 * 300 / 125)
    x2 = np.vstack([x, [[1.0, 1.0, 1.0]]])  # one far-away isolated particle
    r2 = np.append(r, R)
    b2 = B.build_bonds(x2, r2, 1.05, E, NU)
    rep = B.bond_report(b2, x2, r2, n_contacts_before=250)
    assert rep["n_bonds"] == 300
    assert rep["z_before"] == pytest.approx(500 / 126)
    assert rep["z_after"] == pytest.approx(600 / 126)
    assert rep["bonds_per_particle"] == {"mean": pytest.approx(600 / 126), "min": 0, "max": 6}
    assert rep["n_isolated"] == 1
    assert rep["longest_bond_m"] == pytest.approx(2 * R)
    assert rep["longest_rest_length_m"] == pytest.approx(2 * R)


def test_write_bonds_csv(tmp_path):
    x = np.array([[0.0, 0, 0], [2.2 * R, 0, 0], [0, 2.1 * R, 0]])
    b = B.build_bonds(x, np.full(3, R), 1.2, E, NU)
    p = tmp_path / "bonds.csv"
    B.write_bonds_csv(b, p)
    rows = list(csv.DictReader(p.open()))
    assert list(rows[0]) == ["i_id", "j_id", "distance_m", "rest_length_m", "stiffness_N_per_m", "harmonic_K_N_per_m"]
    assert [(r["i_id"], r["j_id"]) for r in rows] == [("1", "2"), ("1", "3")]
    assert float(rows[0]["distance_m"]) == b.distance[0]  # lossless
    assert float(rows[1]["harmonic_K_N_per_m"]) == pytest.approx(b.stiffness[1] / 2, rel=1e-15)
    empty = B.build_bonds(x * 10, np.full(3, R), 1.2, E, NU)
    B.write_bonds_csv(empty, tmp_path / "empty.csv")
    assert (tmp_path / "empty.csv").read_text().strip() == "i_id,j_id,distance_m,rest_length_m,stiffness_N_per_m,harmonic_K_N_per_m"


def test_input_validation():
    x = np.zeros((2, 3))
    with pytest.raises(ValueError):
        B.find_bond_pairs(x, np.full(2, R), 0.9)
    with pytest.raises(ValueError):
        B.find_bond_pairs(x, np.full(3, R), 1.1)
    with pytest.raises(ValueError):
        B.find_bond_pairs(np.zeros((2, 2)), np.full(2, R), 1.1)
    pairs, dist = B.find_bond_pairs(np.zeros((1, 3)), np.full(1, R), 1.4)
    assert pairs.shape == (0, 2) and dist.shape == (0,)
