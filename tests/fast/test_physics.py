"""Formula helpers: each equation of the paper against a value worked out by hand."""
from __future__ import annotations

import math

import numpy as np
import pytest

from demspec.generator import physics


def test_eq9_normal_stiffness():
    # 2/3 * 13e9 / (1 - 0.04) * 0.95e-3 (R_ij of two 1.9 mm spheres)
    assert physics.normal_stiffness(13e9, 0.2, 0.95e-3) == pytest.approx(2 / 3 * 13e9 / 0.96 * 0.95e-3, rel=1e-12)
    assert physics.normal_stiffness(13e9, 0.2, 0.95e-3) == pytest.approx(8.5764e6, rel=1e-4)


def test_eq10_tangential_stiffness_and_linearisation():
    g = 13e9 / 2.4
    assert physics.tangential_stiffness(13e9, 0.2, 1e-3) == pytest.approx(8 / 3 * g * math.sqrt(1e-3) / 1.8, rel=1e-12)
    # k_t sqrt(h_ref) / k_n = 2 (1 - nu)/(2 - nu) sqrt(h_ref / R_ij)
    ratio = physics.tangential_spring(13e9, 0.2, 1e-3, 0.01) / physics.normal_stiffness(13e9, 0.2, 1e-3)
    assert ratio == pytest.approx(2 * 0.8 / 1.8 * 0.1, rel=1e-12)


def test_reduced_radius_and_wall_limit():
    assert physics.reduced_radius(1.0, 1.0) == pytest.approx(0.5)
    assert physics.reduced_radius(2.0, 1e30) == pytest.approx(2.0)


def test_eq14_time_step_reading_notes_value():
    # docs/readings.md: R = 1.9 mm, R_ij = R/2, m = particle mass, beta = 20 -> 0.218 us
    dt = physics.time_step(2300, 13e9, 0.2, 1.9e-3, 20)
    assert dt == pytest.approx(0.218e-6, rel=2e-3)
    # dt scales linearly with the radius (m ~ R^3, k ~ R): the paper's ratio 0.295/0.143 = 1.9/0.918
    assert physics.time_step(2300, 13e9, 0.2, 0.918e-3, 20) / dt == pytest.approx(0.918 / 1.9, rel=1e-12)


def test_critical_step_is_above_eq14():
    dt = physics.time_step(2300, 13e9, 0.2, 1e-3, 20)
    crit = physics.critical_time_step(2300, 13e9, 0.2, 1e-3)
    # pi/(2 beta) sqrt(m/k) vs sqrt(m/k) (a particle pressed on both sides): ratio = 2 beta / pi
    assert crit / dt == pytest.approx(40 / math.pi, rel=1e-12)
    # bonds and contacts in parallel (contacts = "keep") double the pair stiffness
    assert physics.critical_time_step(2300, 13e9, 0.2, 1e-3, pair_springs=2) == pytest.approx(crit / math.sqrt(2))


def test_critical_step_is_the_highest_mode_of_a_pressed_chain():
    """sqrt(m/k_n) is 2/omega_max of a chain of equal spheres between two walls (k_wall = 2 k_n, Eq. 9 with
    R_ij = R): the largest eigenvalue of the chain's stiffness matrix, computed with numpy."""
    E, nu, R, rho = 13e9, 0.2, 1.9e-3, 2300.0
    k = float(physics.normal_stiffness(E, nu, R / 2))
    k_wall = float(physics.normal_stiffness(E, nu, R))
    m = float(physics.particle_mass(rho, R))
    n = 200
    K = np.diag(np.full(n, 2 * k)) - np.diag(np.full(n - 1, k), 1) - np.diag(np.full(n - 1, k), -1)
    K[0, 0] = K[-1, -1] = k + k_wall
    omega_max = math.sqrt(np.linalg.eigvalsh(K / m).max())
    crit = physics.critical_time_step(rho, E, nu, R)
    assert 2 / omega_max == pytest.approx(crit, rel=1e-3)   # the chain's top mode -> 2 sqrt(k/m) as n grows
    assert 2 / omega_max >= crit                          # never below the bound
    # a single sphere between two walls: omega = sqrt(2 k_wall / m) = 2 sqrt(k/m): the same bound, exactly
    assert 2 / math.sqrt(2 * k_wall / m) == pytest.approx(crit, rel=1e-12)


@pytest.mark.parametrize("tolerance", [0.01, 0.05, 0.1])
def test_size_classes_bound_kn_error(tolerance):
    rng = np.random.default_rng(1)
    radii = rng.uniform(0.918e-3, 3.925e-3, 2000)
    classes = physics.classes_for_radii(radii, tolerance)
    assert classes.bound <= tolerance + 1e-12
    types = classes.assign(radii)
    rep = classes.radii[types - 1]
    i, j = rng.integers(0, len(radii), (2, 20000))
    exact = physics.normal_stiffness(13e9, 0.2, physics.reduced_radius(radii[i], radii[j]))
    approx = physics.normal_stiffness(13e9, 0.2, physics.reduced_radius(rep[i], rep[j]))
    assert np.max(np.abs(approx / exact - 1)) <= classes.bound + 1e-12
    wall = np.abs(rep / radii - 1)  # particle-wall pairs: R_ij = R_i
    assert wall.max() <= classes.bound + 1e-12
    # not more classes than needed: one fewer class would break the bound
    if classes.count > 1:
        fewer = np.geomspace(radii.min(), radii.max(), classes.count)
        assert math.sqrt(fewer[1] / fewer[0]) - 1 > tolerance


def test_mono_is_one_class():
    c = physics.size_classes(1.9e-3, 1.9e-3, 0.05)
    assert c.count == 1 and c.bound == 0.0
    assert list(c.assign([1.9e-3, 1.9e-3])) == [1, 1]


def test_time_to_density_inverts_box_volume():
    box = {"x": 0.04, "y": 0.04, "z": 0.16}
    v = [0.01, 0.01, 0.01]
    solid = 0.393 * 0.04 * 0.04 * 0.16
    t = physics.time_to_density(box, v, solid, 0.603)
    assert solid / physics.box_volume_at(box, v, t) == pytest.approx(0.603, rel=1e-9)
    assert t == pytest.approx(0.349, abs=0.003)   # the paper's T_1M at D_1M = 0.60 (mono, radius reading)


def test_steps_round_up():
    assert physics.steps(1.0, 0.3) == 4
    assert physics.steps(0.9, 0.3) == 3
