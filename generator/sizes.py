"""Size laws of a polydisperse packing and the basis they are read on (by number or by mass of particles):
inverse-transform draws of radii, the number density and mean particle volume of a law, and the spread that makes N
particles fill a target density. Radii in metres.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.special import ndtr, ndtri

from demspec.generator import physics
from demspec.generator.packing_types import PackingError


__all__ = ["draw_radii", "number_density_of_radius", "mean_sphere_volume", "size_std_for_count"]


def draw_radii(rng, n, size_law, radius_min, radius_max, size_std, size_basis="number", stratified=False):
    """n radii from the size law, by inverse-transform sampling (one uniform deviate per radius):
    - normal: mean mu = (r_min + r_max) / 2, sd sigma = size_std or (r_max - r_min) / 6 (so that +-3 sigma spans the
      range), truncated to [r_min, r_max]: r = mu + sigma Phi^-1(Phi(a) + u (Phi(b) - Phi(a))),
      a = (r_min - mu)/sigma, b = (r_max - mu)/sigma (truncated normal, e.g. Johnson, Kotz & Balakrishnan,
      Continuous Univariate Distributions 1, 1994, Sec. 13.10.1; Maknickas et al. 2008, Section 3: "normal law");
    - uniform: r = r_min + u (r_max - r_min).
    size_basis = "number" reads the law as the distribution of the number of particles (the default); "mass" reads
    it as the distribution of their mass, as sieve and grading curves are (``number_density_of_radius``).
    stratified = True draws one deviate in each of n equal strata of [0, 1) (in random order), so the sample's
    total volume is N times the law's mean volume to ~1e-4: used when N and the density are honoured together."""
    if stratified:
        u = (rng.permutation(n) + rng.random(n)) / n
    else:
        u = rng.random(n)
    if radius_max == radius_min:
        return np.full(n, float(radius_min))
    if size_basis == "mass":
        grid, cdf = _number_cdf(size_law, size_basis, radius_min, radius_max, size_std)
        return np.clip(np.interp(u, cdf, grid), radius_min, radius_max)
    if size_law == "uniform":
        r = radius_min + u * (radius_max - radius_min)
    else:
        mu = 0.5 * (radius_min + radius_max)
        sigma = size_std if size_std > 0 else (radius_max - radius_min) / 6.0
        pa, pb = ndtr((radius_min - mu) / sigma), ndtr((radius_max - mu) / sigma)
        r = mu + sigma * ndtri(pa + u * (pb - pa))
    return np.clip(r, radius_min, radius_max)


_SIZE_GRID = 4097  # points of the radius grid on which a mass-basis law is turned into a number density


def number_density_of_radius(r, size_law, size_basis, radius_min, radius_max, size_std) -> np.ndarray:
    """Un-normalised number density f(r) [1/m] of particle radii on [r_min, r_max].

    The law g(r) (truncated normal with mean (r_min + r_max)/2 and sd size_std or (r_max - r_min)/6, or uniform) is
    the number density itself for size_basis = "number". For "mass" g is the density of MASS over radius, as in a
    grading (sieve) curve; a particle of radius r has mass rho 4/3 pi r^3, so the number density is
    f(r) = g(r) / r^3 (up to a constant). Valid for 0 < r_min <= r <= r_max."""
    r = np.asarray(r, dtype=float)
    if size_law == "uniform":
        g = np.ones_like(r)
    else:
        mu = 0.5 * (radius_min + radius_max)
        sigma = size_std if size_std > 0 else (radius_max - radius_min) / 6.0
        g = np.exp(-0.5 * ((r - mu) / sigma) ** 2)
    return g / r ** 3 if size_basis == "mass" else g


def _number_cdf(size_law, size_basis, radius_min, radius_max, size_std):
    """Radius grid and the number CDF on it (trapezoidal, scipy), for inverse-transform sampling."""
    from scipy.integrate import cumulative_trapezoid

    grid = np.linspace(radius_min, radius_max, _SIZE_GRID)
    cdf = cumulative_trapezoid(number_density_of_radius(grid, size_law, size_basis, radius_min, radius_max,
                                                        size_std), grid, initial=0.0)
    return grid, cdf / cdf[-1]


def mean_sphere_volume(size_law, size_basis, radius_min, radius_max, size_std) -> float:
    """Mean particle volume E[4/3 pi r^3] [m^3] under the number density ``number_density_of_radius``."""
    from scipy.integrate import trapezoid

    if radius_max == radius_min:
        return float(physics.sphere_volume(radius_min))
    grid = np.linspace(radius_min, radius_max, _SIZE_GRID)
    f = number_density_of_radius(grid, size_law, size_basis, radius_min, radius_max, size_std)
    # the integrand f(r) 4/3 pi r^3 is written out, not f * physics.sphere_volume(r): the product's rounding sets the
    # solved spread (size_std_for_count) and so every packing that honours N and the density together
    return float(trapezoid(f * 4.0 / 3.0 * math.pi * grid ** 3, grid) / trapezoid(f, grid))


def size_std_for_count(n_particles, target_density, box_volume, size_law, size_basis, radius_min,
                       radius_max) -> float:
    """The spread sigma [m] of the truncated normal law for which N particles fill target_density of the box:
    N E_sigma[4/3 pi r^3] = D_0 V_box, solved with scipy.optimize.brentq on sigma in [1e-3, 1e2] (r_max - r_min).
    E_sigma[v] is monotonic in sigma for a law centred mid-range; the ends of that interval bound what any spread
    can give, and a target outside raises PackingError naming the N range that the density allows."""
    from scipy.optimize import brentq

    if size_law != "normal":
        raise PackingError(f"packing.size_law = {size_law!r}: N and target_density together need the normal law, "
                           "whose spread is solved for")
    v_goal = target_density * box_volume / n_particles
    span = radius_max - radius_min
    lo, hi = 1e-3 * span, 1e2 * span

    def residual(sigma):
        return mean_sphere_volume(size_law, size_basis, radius_min, radius_max, sigma) / v_goal - 1.0

    r_lo, r_hi = residual(lo), residual(hi)
    if r_lo * r_hi > 0:
        n_a = target_density * box_volume / mean_sphere_volume(size_law, size_basis, radius_min, radius_max, lo)
        n_b = target_density * box_volume / mean_sphere_volume(size_law, size_basis, radius_min, radius_max, hi)
        raise PackingError(f"packing.n_particles = {n_particles}: with packing.target_density = {target_density:g} "
                           f"and the {size_basis}-basis normal law on [{radius_min:g}, {radius_max:g}] m no spread "
                           f"fits; N must lie between {min(n_a, n_b):.0f} and {max(n_a, n_b):.0f}")
    return float(brentq(residual, lo, hi, xtol=1e-12 * span, rtol=1e-12))
