"""The multi-target solver (demspec.solver) without an engine: a known smooth function with additive seed noise
stands in for the specimen. Two keys (a modulus-like key over a factor 8, scaled in ln, and a ratio-like key) and
two metrics that both depend on both keys. The noise is 1 % of each metric per seed (K = 3 seeds), the tolerance
1 %: the calibration must recover the parameters within the stated (k = 2) uncertainty of Eq. U in at least 9 of 10
noise draws, within the budget, and name the key at its bound for a target outside the box."""
from __future__ import annotations

import numpy as np
import pytest

from demspec import solver

LOWER, UPPER = [5e9, 0.05], [40e9, 0.45]
X_TRUE = np.array([18e9, 0.25])
NOISE, K, TOL, BUDGET = 0.01, 3, 0.01, 16


def specimen(x) -> np.ndarray:
    """E-like and nu-like metrics of two keys, coupled and non-linear."""
    e, nu = x
    return np.array([0.3 * e * (1 - 0.5 * nu ** 2), 0.1 + 0.4 * nu + 0.01 * np.log(e / 1e10)])


def noisy(draw: int):
    """The evaluation: K seeds of additive noise (fixed seeds per draw and call), mean and standard error."""
    calls = [0]

    def evaluate(xs, phase):
        out = []
        for x in xs:
            calls[0] += 1
            rng = np.random.default_rng([draw, calls[0]])
            ys = np.array([specimen(x) + NOISE * specimen(X_TRUE) * rng.normal(size=2) for _ in range(K)])
            out.append(solver.standard_error_rows(ys))
        return out

    return evaluate


def test_recovers_the_parameters_within_the_stated_uncertainty_in_9_of_10_draws():
    hits = 0
    for draw in range(10):
        problem = solver.Problem(LOWER, UPPER, specimen(X_TRUE), TOL)
        out = solver.solve(problem, noisy(draw), budget=BUDGET, seed=draw + 1)
        x = out.points[out.answer].x
        assert out.converged and len(out.points) <= BUDGET, (draw, out.reason)
        assert out.uncertainty is not None and np.all(out.uncertainty > 0)
        hits += bool(np.all(np.abs(x - X_TRUE) <= 2 * out.uncertainty))
        # the elasticities: the first metric ~ proportional to the first key, the second moved mostly by the second
        assert out.elasticity[0, 0] == pytest.approx(1.0, abs=0.15)
        assert abs(out.elasticity[1, 1]) > 3 * abs(out.elasticity[1, 0])
    assert hits >= 9


def test_a_target_outside_the_box_is_a_compromise_with_the_key_at_its_bound():
    problem = solver.Problem(LOWER, UPPER, specimen([60e9, 0.25]), TOL)      # E beyond the upper bound
    out = solver.solve(problem, noisy(0), budget=BUDGET, seed=1)
    assert not out.converged
    assert (0, "upper") in out.at_bound, (out.reason, out.at_bound)
    assert out.points[out.answer].x[0] == pytest.approx(UPPER[0], rel=0.05)


def test_one_key_one_target_and_fewer_targets_than_keys():
    one = solver.Problem([5e9], [40e9], [0.3 * 18e9], TOL)
    out = solver.solve(one, lambda xs, _: [(np.array([0.3 * x[0]]), np.array([np.nan])) for x in xs], budget=10)
    assert out.converged and out.uncertainty is None          # one seed: no scatter to propagate
    assert out.points[out.answer].x[0] == pytest.approx(18e9, rel=TOL)
    under = solver.Problem(LOWER, UPPER, specimen(X_TRUE)[:1], TOL)          # M = 1 < N = 2
    out = solver.solve(under, lambda xs, _: [(specimen(x)[:1], np.array([np.nan])) for x in xs], budget=12)
    assert out.converged and out.jacobian.shape == (1, 2)


def test_failed_evaluations_count_in_the_budget_but_not_in_the_fit():
    """A point without metrics (an engine failure, a strength that never peaks) is skipped, the search goes on."""
    calls = []

    def evaluate(xs, _):
        calls.extend(xs)
        return [((specimen(x) if x[1] < 0.3 else np.full(2, np.nan)), np.full(2, np.nan)) for x in xs]

    problem = solver.Problem(LOWER, UPPER, specimen(X_TRUE), TOL)
    out = solver.solve(problem, evaluate, budget=BUDGET, seed=3)
    assert any(x[1] >= 0.3 for x in calls)                      # the design did hit the failing region
    assert out.converged and np.allclose(out.points[out.answer].x, X_TRUE, rtol=0.05)


def test_a_batch_of_points_per_iteration():
    """jobs > seeds: the step and batch - 1 points around it are evaluated together (one call)."""
    batches = []

    def evaluate(xs, phase):
        batches.append((phase, len(xs)))
        return noisy(1)(xs, phase)

    out = solver.solve(solver.Problem(LOWER, UPPER, specimen(X_TRUE), TOL), evaluate, budget=BUDGET, batch=2)
    assert batches[0] == ("design", 5) and ("step", 2) in batches and len(out.points) <= BUDGET


def test_two_targets_that_conflict_give_the_least_squares_compromise_inside_the_box():
    """Both metrics are the same function of the keys, their targets differ by 40 %: no point meets both; the
    answer balances them (least squares) and no key is at a bound."""
    def same(x):
        v = 1.0 + x[0] / 40e9 + x[1]
        return np.array([v, v])

    problem = solver.Problem(LOWER, UPPER, [1.2, 1.6], TOL)
    out = solver.solve(problem, lambda xs, _: [(same(x), np.full(2, np.nan)) for x in xs], budget=BUDGET)
    assert not out.converged and out.at_bound == [], (out.reason, out.at_bound)
    y = out.points[out.answer].y
    assert y[0] == pytest.approx(np.sqrt(1.2 * 1.6), rel=0.03)    # ln(y / 1.2) = -ln(y / 1.6): the least squares


def test_a_design_that_mostly_fails_gets_a_second_one():
    """Metrics only at the low end of the second key (ln-scaled: u < 0.27): most of the first design fails, a second
    design follows."""
    phases = []

    def evaluate(xs, phase):
        phases.extend([phase] * len(xs))
        return [((specimen(x) if x[1] < 0.09 else np.full(2, np.nan)), np.full(2, np.nan)) for x in xs]

    problem = solver.Problem(LOWER, UPPER, specimen([18e9, 0.07]), TOL)
    solver.solve(problem, evaluate, budget=BUDGET, seed=5)
    assert phases[:10].count("design") == 10
