"""The multi-target calibration solver: pure numerics, no engine, no files (demspec.calibrate_multi drives it).

Problem: N keys x_k in [lo_k, hi_k], M <= N targets t_j of metrics y_j(x) that carry seed noise (each evaluation
point returns the mean of K seeds and its standard error s_j). Find x with |y_j(x) - t_j| <= tol |t_j| for every j,
or the least-squares compromise.

Scaled variables (so that one step size suits every key and one tolerance every metric):
    u_k = (g(x_k) - g(lo_k)) / (g(hi_k) - g(lo_k)),   g = ln for a key whose interval spans a factor >= 3 (moduli,
          strengths), the identity otherwise                                                        u in [0, 1]^N
    z_j = ln y_j  (a metric whose target and observed values are all > 0)   or   z_j = y_j / |t_j|
    r_j = (z_j - z_j(t)) / tol      (|r_j| <= 1: within the tolerance; ln(y/t) ~ (y - t)/t)
    objective  Phi(u) = sum_j r_j(u)^2  (least squares)

Method (budget-aware: every point is a specimen run of about a minute):
1. a space-filling design of 2N + 1 points (scipy.stats.qmc.LatinHypercube, fixed seed): the first response
   surface sees the whole box, so its slopes come from steps much larger than the seed noise (a second design of
   2N + 1 when fewer than N + 1 of the first give their metrics; none at all: NoMetrics);
2. each iteration fits a response surface per metric by weighted least squares around the best point c (weights
   w_i = 1 / (1 + (|u_i - c| / max(Delta, FIT_WINDOW))^2)): linear in u, quadratic once there are twice as many
   points as quadratic coefficients;
3. the trust-region step: the surface's least-squares solution inside the box |u - c|_inf <= Delta (intersected
   with [0, 1]^N) by scipy.optimize.least_squares (trf, bounds); with M < N a regularisation 1e-4 |u - c|^2 picks,
   among the solutions, the one nearest c. Delta doubles when the step's actual reduction of Phi is >= 3/4 of the
   predicted and the step reached the trust-region boundary, and halves when it is < 1/4 (never below DELTA_MIN
   nor below the noise step: the u-change that moves a metric by NOISE_STEPS standard errors, on linear slopes);
4. the points of one iteration are evaluated together (in parallel): the step, plus batch - 1 points around it at
   a distance h >= the noise step (the u-change that moves a metric by 3 standard errors), which keep the slopes
   measured over steps larger than the seed noise;
5. stop when an evaluated point meets every target within tol (converged); when the budget of points is spent;
   when the surface's minimum is above the tolerance and the step no longer moves (a compromise: a key at its bound
   means a target is unreachable inside the bounds, none at a bound means the targets conflict).

6. the answer: the solution of the surface fitted to every evaluation, evaluated (one point of the budget is kept
   for it); if it measures worse than the best evaluated point, the best point is the answer.

The answer is an evaluated point: its metrics are measured, not predicted. At the answer the sensitivities
J_jk = dy_j/dx_k, fitted linearly (in the scaled variables) to every evaluation weighted by 1 / (1 + (d / 0.5)^2),
so that the slopes come from steps much larger than the seed noise, give the uncertainty of the keys from the seed scatter of the metrics,
    Cov(x) = J^+ Cov(y) J^+T,  Cov(y) = diag(s_j^2),  J^+ the Moore-Penrose pseudo-inverse          (Eq. U)
(the standard uncertainty u(x_k) = sqrt(Cov_kk); for M < N the minimum-norm propagation), and the elasticities
    e_jk = d ln y_j / d ln x_k = J_jk x_k / y_j                                                     (Eq. S)
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

DELTA_MIN = 0.05        # smallest trust radius in scaled keys [-]
LOG_SPAN = 3.0          # a key whose interval spans hi/lo >= this is scaled in ln [-]
NOISE_STEPS = 3.0       # the exploration step moves a metric by at least this many standard errors [-]
FIT_WINDOW = 0.25       # the response surface weighs points within about this distance (scaled) of the best [-]
REPEAT = 1e-3           # a proposal closer than this (scaled, inf-norm) to an evaluated point repeats it [-]


@dataclass
class Point:
    """One evaluation point: key values x, the mean metrics y and their standard errors s (nan: one seed)."""
    x: np.ndarray
    y: np.ndarray
    s: np.ndarray
    phase: str                      # "design" | "step" | "explore"
    index: int = 0


@dataclass
class Outcome:
    points: list
    answer: int                     # index into points
    converged: bool
    reason: str
    at_bound: list                  # [(key index, "lower" | "upper")] of keys at a bound the solution pushes on
    jacobian: np.ndarray            # dy/dx at the answer, M x N [metric unit / key unit]
    elasticity: np.ndarray          # Eq. S, M x N [-]
    uncertainty: np.ndarray | None  # Eq. U: u(x_k), N [key unit]; None without a seed scatter
    covariance: np.ndarray | None
    residual: list = field(default_factory=list)   # max_j |r_j| of each point, in evaluation order


class Problem:
    """Scaling and residuals of one calibration (bounds, targets, tol)."""

    def __init__(self, lower, upper, targets, tol: float):
        self.lo, self.hi = np.asarray(lower, float), np.asarray(upper, float)
        self.t = np.asarray(targets, float)
        self.tol = float(tol)
        self.n, self.m = len(self.lo), len(self.t)
        self.log_key = (self.lo > 0) & (self.hi / np.where(self.lo > 0, self.lo, 1) >= LOG_SPAN)
        self.log_metric = self.t > 0

    # keys <-> scaled keys
    def _g(self, x):
        x = np.asarray(x, float)
        return np.where(self.log_key, np.log(np.where(self.log_key, x, 1.0)), x)

    def to_u(self, x) -> np.ndarray:
        return (self._g(x) - self._g(self.lo)) / (self._g(self.hi) - self._g(self.lo))

    def to_x(self, u) -> np.ndarray:
        g = self._g(self.lo) + np.clip(u, 0, 1) * (self._g(self.hi) - self._g(self.lo))
        return np.where(self.log_key, np.exp(g), g)

    def dudx(self, x) -> np.ndarray:
        span = self._g(self.hi) - self._g(self.lo)
        return np.where(self.log_key, 1.0 / (np.asarray(x, float) * span), 1.0 / span)

    # metrics <-> scaled metrics
    def logs(self, ys) -> np.ndarray:
        """Which metrics are scaled in ln: target > 0 and every observed value > 0."""
        ys = np.atleast_2d(ys)
        return self.log_metric & np.all(ys > 0, axis=0)

    def to_z(self, y, logs) -> np.ndarray:
        y = np.asarray(y, float)
        return np.where(logs, np.log(np.where(logs, np.abs(y) + (y == 0), 1.0)), y / np.abs(self.t))

    def z_target(self, logs) -> np.ndarray:
        return self.to_z(self.t, logs)

    def residual(self, y) -> np.ndarray:
        """r_j = relative error / tol (the tolerance test is |y - t| <= tol |t|, i.e. |r| <= 1)."""
        return (np.asarray(y, float) - self.t) / (self.tol * np.abs(self.t))

    def phi(self, y) -> float:
        """Sum of squared scaled residuals; inf for a point without metrics (a failed evaluation)."""
        value = float(np.sum(self.residual(y) ** 2))
        return value if math.isfinite(value) else math.inf

    def within(self, y) -> bool:
        return bool(np.all(np.abs(self.residual(y)) <= 1 + 1e-12))


# ---- response surface ----------------------------------------------------------------------------------------------

def _basis(du: np.ndarray, quadratic: bool) -> np.ndarray:
    du = np.atleast_2d(du)
    cols = [np.ones(len(du))] + [du[:, k] for k in range(du.shape[1])]
    if quadratic:
        n = du.shape[1]
        cols += [du[:, a] * du[:, b] for a in range(n) for b in range(a, n)]
    return np.column_stack(cols)


def _dbasis(du: np.ndarray, quadratic: bool) -> np.ndarray:
    """d basis / d u at one point du (len N): (n_basis, N)."""
    n = len(du)
    rows = [np.zeros(n)] + [np.eye(n)[k] for k in range(n)]
    if quadratic:
        for a in range(n):
            for b in range(a, n):
                g = np.zeros(n)
                g[a] += du[b]
                g[b] += du[a]
                rows.append(g)
    return np.array(rows)


class Surface:
    """z_j(u) ~ basis(u - c) . beta_j, fitted by weighted least squares around c."""

    def __init__(self, problem: Problem, points: list, centre: np.ndarray, delta: float, quadratic: bool = True):
        self.p, self.c = problem, np.asarray(centre, float)
        points = [pt for pt in points if np.all(np.isfinite(pt.y))]         # failed evaluations have no metrics
        ys = np.array([pt.y for pt in points])
        self.logs = problem.logs(ys)
        u = np.array([problem.to_u(pt.x) for pt in points])
        z = np.array([problem.to_z(pt.y, self.logs) for pt in points])
        n_quad = 1 + problem.n + problem.n * (problem.n + 1) // 2
        self.quadratic = quadratic and len(points) >= 2 * n_quad
        d = np.max(np.abs(u - self.c), axis=1)
        w = 1.0 / (1.0 + (d / max(delta, 1e-9)) ** 2)
        A = _basis(u - self.c, self.quadratic) * np.sqrt(w)[:, None]
        self.beta, *_ = np.linalg.lstsq(A, z * np.sqrt(w)[:, None], rcond=None)

    def z(self, u) -> np.ndarray:
        return (_basis(np.asarray(u, float) - self.c, self.quadratic) @ self.beta)[0]

    def dzdu(self, u) -> np.ndarray:
        """M x N."""
        return (_dbasis(np.asarray(u, float) - self.c, self.quadratic).T @ self.beta).T

    def y(self, u) -> np.ndarray:
        z = self.z(u)
        return np.where(self.logs, np.exp(z), z * np.abs(self.p.t))

    def residual(self, u) -> np.ndarray:
        return (self.z(u) - self.p.z_target(self.logs)) / self.p.tol

    def jacobian(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """dy/dx at x (y: the metrics there), M x N, by the chain rule through the scalings."""
        u = self.p.to_u(x)
        dydz = np.where(self.logs, np.asarray(y, float), np.abs(self.p.t))
        return dydz[:, None] * self.dzdu(u) * self.p.dudx(x)[None, :]


def _step(surface: Surface, centre: np.ndarray, delta: float) -> np.ndarray:
    """The surface's least-squares solution in the trust region (step 3 of the module docstring)."""
    from scipy.optimize import least_squares

    lo, hi = np.maximum(0.0, centre - delta), np.minimum(1.0, centre + delta)
    reg = 1e-2 if surface.p.m < surface.p.n else 0.0

    def fun(u):
        r = surface.residual(u)
        return np.concatenate([r, reg * (u - centre)]) if reg else r

    start = np.clip(centre, lo + 1e-12, hi - 1e-12) if np.all(hi > lo) else centre
    return least_squares(fun, start, bounds=(lo, hi), method="trf", x_scale=1.0).x


def _noise_step(surface: Surface, point: Point) -> np.ndarray:
    """Per key: the scaled step that moves the metric it moves most by NOISE_STEPS standard errors."""
    s = np.where(np.isfinite(point.s), point.s, 0.0)
    sz = np.where(surface.logs, s / np.maximum(np.abs(point.y), 1e-300), s / np.abs(surface.p.t))
    slopes = np.max(np.abs(surface.dzdu(surface.p.to_u(point.x))), axis=0)
    return np.where(slopes > 0, NOISE_STEPS * np.max(sz) / np.maximum(slopes, 1e-300), 0.0)


def design(n_keys: int, n_points: int, seed: int) -> np.ndarray:
    """A Latin hypercube of n_points in [0, 1]^N (scipy.stats.qmc, optimised for space filling, fixed seed)."""
    from scipy.stats import qmc

    if n_keys == 1:
        return ((np.arange(n_points) + 0.5) / n_points)[:, None]
    return qmc.LatinHypercube(d=n_keys, seed=seed, optimization="random-cd").random(n_points)


# ---- the loop ------------------------------------------------------------------------------------------------------

class NoMetrics(RuntimeError):
    """Too few evaluations gave their metrics to fit a response surface."""


Evaluate = Callable[[list, str], list]       # ([x arrays], phase) -> [(y mean, y standard error)]


def solve(problem: Problem, evaluate: Evaluate, budget: int, batch: int = 1, seed: int = 12345,
          log: Callable[[str], None] = lambda _: None) -> Outcome:
    """Steps 1-6 of the module docstring; `evaluate` is called with a list of key vectors (one batch, run in
    parallel by the caller) and returns their means and standard errors."""
    points: list[Point] = []
    rng = np.random.default_rng(seed)

    def run(us: list, phase: str, room: int) -> list[Point]:
        xs = [problem.to_x(u) for u in us][: max(0, room - len(points))]
        if not xs:
            return []
        out = []
        for x, (y, s) in zip(xs, evaluate(xs, phase)):
            out.append(Point(np.asarray(x, float), np.asarray(y, float), np.asarray(s, float), phase, len(points)))
            points.append(out[-1])
        return out

    search = max(1, budget - 1)             # one point is kept for the answer (step 6)
    run(list(design(problem.n, min(search, 2 * problem.n + 1), seed)), "design", search)
    good = sum(math.isfinite(problem.phi(p.y)) for p in points)
    if 0 < good < problem.n + 1 and len(points) < search:      # failed design points: a second design, once
        run(list(design(problem.n, 2 * problem.n + 1, seed + 1)), "design", search)
    if sum(math.isfinite(problem.phi(p.y)) for p in points) < min(len(points), problem.n + 1):
        raise NoMetrics(f"{sum(math.isfinite(problem.phi(p.y)) for p in points)} of the {len(points)} design "
                        f"points gave their metrics: a response surface in {problem.n} key(s) needs {problem.n + 1}")
    delta, stalled, reason = 0.5, 0, ""
    while True:
        best = min(points, key=lambda p: problem.phi(p.y))
        if problem.within(best.y):
            reason = "every target within the tolerance"
            break
        if len(points) >= search:
            reason = f"the budget of {budget} evaluation points is spent"
            break
        c = problem.to_u(best.x)
        surface = Surface(problem, points, c, max(delta, FIT_WINDOW))
        delta = max(delta, float(np.max(_noise_step(Surface(problem, points, c, 0.5, quadratic=False), best))))
        u_new = _step(surface, c, delta)
        predicted = float(np.sum(surface.residual(u_new) ** 2))
        on_edge = bool(np.any((np.abs(u_new - c) >= delta - 1e-6) & (u_new > 1e-6) & (u_new < 1 - 1e-6)))
        gap = min(np.max(np.abs(problem.to_u(p.x) - u_new)) for p in points)
        if gap < REPEAT:                      # the surface points back at an evaluated point
            stalled += 1
            if predicted > problem.m or stalled >= 2:
                reason = "the response surface's least-squares minimum is at an evaluated point"
                break
            h = np.maximum(_noise_step(surface, best), 2 * DELTA_MIN)
            u_new = np.clip(c + h * rng.choice([-1.0, 1.0], size=problem.n), 0, 1)
        us = [u_new]
        if batch > 1:
            h = np.maximum(_noise_step(surface, best), max(delta / 2, DELTA_MIN))
            for _ in range(batch - 1):
                direction = rng.normal(size=problem.n)
                direction /= np.max(np.abs(direction))
                us.append(np.clip(u_new + h * direction, 0, 1))
        before = problem.phi(best.y)
        new = run(us, "step", search)
        if not new:
            continue
        actual = problem.phi(new[0].y)
        rho = (before - actual) / max(before - predicted, 1e-12)
        if rho >= 0.75 and on_edge:
            delta = min(1.0, 2 * delta)
        elif rho < 0.25:
            delta = max(DELTA_MIN, delta / 2)
        moved = np.max(np.abs(problem.to_u(new[0].x) - c))
        if predicted > problem.m and moved < 2 * DELTA_MIN and actual >= before * 0.95:
            stalled += 1
            if stalled >= 2:
                reason = "the step no longer improves the residual"
                break
        else:
            stalled = 0
        log(f"solver: {len(points)} points, best max|r| = {np.max(np.abs(problem.residual(best.y))):.3g}, "
            f"trust radius {delta:.3g}")
    # step 6: the answer is the solution of the surface fitted to every evaluation, evaluated
    best = min(points, key=lambda p: problem.phi(p.y))
    c = problem.to_u(best.x)
    u_ans = _step(Surface(problem, points, c, max(delta, FIT_WINDOW)), c, max(delta, FIT_WINDOW))
    near = min(points, key=lambda p: np.max(np.abs(problem.to_u(p.x) - u_ans)))
    if np.max(np.abs(problem.to_u(near.x) - u_ans)) < REPEAT:
        answer = near
    else:
        new = run([u_ans], "answer", budget)
        answer = new[0] if new else best
    if not problem.within(answer.y) and problem.phi(best.y) < problem.phi(answer.y):
        answer = best                        # the fitted solution measured worse than the best evaluation
    return finish(problem, points, answer, reason)


def pooled_scatter(problem: Problem, points: list, logs: np.ndarray) -> np.ndarray:
    """The seed scatter of the scaled metrics pooled over every evaluation point (the variance of a mean of K
    seeds, n (K - 1) degrees of freedom): s_z^2 = mean_i s_z,i^2, s_z = s / y (ln-scaled) or s / |t|."""
    s = np.array([p.s for p in points])
    y = np.array([p.y for p in points])
    sz = np.where(logs, s / np.maximum(np.abs(y), 1e-300), s / np.abs(problem.t))
    good = np.all(np.isfinite(sz), axis=1)
    return np.sqrt(np.mean(sz[good] ** 2, axis=0)) if good.any() else np.full(problem.m, np.nan)


def finish(problem: Problem, points: list, answer: Point, reason: str) -> Outcome:
    """The answer's sensitivities (Eq. S), uncertainty (Eq. U, with the pooled seed scatter) and the keys at a
    bound that a compromise pushes on."""
    converged = problem.within(answer.y)
    u = problem.to_u(answer.x)
    surface = Surface(problem, points, u, 0.5, quadratic=False)       # slopes over steps >> the seed noise
    J = surface.jacobian(answer.x, answer.y)
    elasticity = J * answer.x[None, :] / answer.y[:, None]
    cov = unc = None
    sz = pooled_scatter(problem, points, surface.logs)
    if np.all(np.isfinite(sz)):
        s = sz * np.where(surface.logs, np.abs(answer.y), np.abs(problem.t))    # back to metric units
        # Eq. U, computed on the elasticities (rows / y, columns x x: one scale for every key and metric, so that
        # the pseudo-inverse's cut-off sees no unit): J^+ = D_x E^+ D_y^-1, E = D_y^-1 J D_x
        dx, dy = np.abs(answer.x), np.abs(answer.y)
        pinv = dx[:, None] * np.linalg.pinv(J * dx[None, :] / dy[:, None]) / dy[None, :]
        cov = pinv @ np.diag(s ** 2) @ pinv.T
        unc = np.sqrt(np.clip(np.diag(cov), 0, None))
    at_bound = []
    if not converged:
        # d Phi / d u_k at the answer (from the surface): a key at its bound whose descent direction leaves the box
        r = problem.residual(answer.y)
        grad = 2 * (surface.dzdu(u) / problem.tol).T @ r
        for k in range(problem.n):
            if u[k] <= 0.02 and grad[k] > 0:
                at_bound.append((k, "lower"))
            elif u[k] >= 0.98 and grad[k] < 0:
                at_bound.append((k, "upper"))
        if not at_bound and reason.startswith("every target"):
            reason = "the fitted answer misses a target"
    else:
        reason = "every target within the tolerance"
    residual = [float(np.max(np.abs(problem.residual(p.y)))) for p in points]
    return Outcome(points, answer.index, converged, reason, at_bound, J, elasticity, unc, cov, residual)


def standard_error(values) -> tuple[float, float]:
    """(mean, standard error of the mean) of K seed values: s / sqrt(K), s the sample standard deviation (nan for
    K = 1)."""
    v = np.asarray(values, float)
    if len(v) < 2:
        return float(v.mean()), math.nan
    return float(v.mean()), float(v.std(ddof=1) / math.sqrt(len(v)))


def standard_error_rows(values) -> tuple[np.ndarray, np.ndarray]:
    """Per column of a (K seeds x M metrics) array: (means, standard errors of the mean, nan for K = 1)."""
    v = np.atleast_2d(np.asarray(values, float))
    if len(v) < 2:
        return v.mean(axis=0), np.full(v.shape[1], np.nan)
    return v.mean(axis=0), v.std(axis=0, ddof=1) / math.sqrt(len(v))
