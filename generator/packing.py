"""Initial packings of the specimen: lattice, layered contact-free (after Jiang et al. 2003) and file import.

All lengths in metres. The box spans [0, Lx] x [0, Ly] x [0, Lz]; z is the long axis.

Builders
--------
- ``lattice_packing``: one sphere at the centre of each occupied cell of an nx x ny x nz grid
  (Maknickas et al. 2008, Section 3, Fig. 2a: "particles are embedded into the centres of cells").
- ``jiang_packing``: polydisperse, strictly contact-free, layered density targets after the under-compaction
  method (UCM) of Jiang, Konrad & Leroueil (2003), "An efficient technique for generating homogeneous
  specimens for DEM studies", Computers and Geotechnics 30(7), 579-597, used by Maknickas et al. (2008, Section 3).
  See ``jiang_packing`` for the algorithm and the meaning of the under-compaction profile.
- ``file_packing``: a CSV ``x,y,z,radius`` (optionally ``id``), checked for overlaps and for spheres outside the box.

Every builder returns a ``Packing`` whose ``info`` is a JSON-serialisable report; ``write_packing_csv`` writes
``id,x,y,z,radius`` with ids 1..N and shortest round-trip (repr) floats, so equal packings give equal bytes.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree
from scipy.special import ndtr, ndtri

from demspec.generator import limits, physics

__all__ = ["Packing", "PackingError", "build_packing", "lattice_packing", "jiang_packing", "file_packing",
           "write_packing_csv", "read_packing_csv", "read_packing_rows", "packing_density", "min_gap", "layer_densities"]

DEFAULT_SEED = 10007
FILL_ORDERS = ("bottom-up", "random", "centred")
SIZE_LAWS = ("normal", "uniform")
PROFILES = ("linear", "uniform")
# Largest density accepted before trying: pi/sqrt(18), Kepler's bound for equal spheres (Hales 2005). Contact-free
# random packings stall far below it (see jiang_packing); above it the attempt is refused at once.
KEPLER_DENSITY = math.pi / math.sqrt(18.0)


class PackingError(ValueError):
    """A packing the builder cannot make; the message names the scenario key, the value and what is allowed."""


@dataclass
class Packing:
    positions: np.ndarray  # (N, 3) float64, m
    radii: np.ndarray  # (N,) float64, m
    info: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------------------------------------------
# measures

def sphere_volumes(radii) -> np.ndarray:
    """Volumes 4/3 pi r^3 [m^3]."""
    r = np.asarray(radii, dtype=float)
    return (4.0 / 3.0) * math.pi * r ** 3


def packing_density(positions, radii, box) -> float:
    """Solid fraction = sum of sphere volumes (4/3 pi r^3) / box volume (Lx Ly Lz). Positions are not used:
    the caller guarantees that the spheres lie inside the box (every builder here checks it)."""
    lx, ly, lz = (float(b) for b in box)
    return float(sphere_volumes(radii).sum() / (lx * ly * lz))


def _pairs_within_contact(tree: cKDTree, positions, radii, margin=0.0):
    """Index pairs (i < j) whose centre distance is below r_i + r_j + margin * min(r_i, r_j) (margin >= 0),
    from a cKDTree query at the largest possible cut-off, then filtered pair by pair. Also returns distances."""
    r = np.asarray(radii, dtype=float)
    if len(r) < 2:
        return np.empty(0, np.intp), np.empty(0, np.intp), np.empty(0)
    cut = 2.0 * r.max() * (1.0 + max(margin, 0.0))
    pr = tree.query_pairs(cut, output_type="ndarray")
    if len(pr) == 0:
        return np.empty(0, np.intp), np.empty(0, np.intp), np.empty(0)
    i, j = pr[:, 0], pr[:, 1]
    dv = positions[j] - positions[i]
    d = np.sqrt((dv * dv).sum(axis=1))
    keep = d < r[i] + r[j] + margin * np.minimum(r[i], r[j])
    return i[keep], j[keep], d[keep]


def min_gap(positions, radii) -> float:
    """Smallest surface-surface gap d_ij - (r_i + r_j) [m] over all pairs (negative = overlap), found with a
    scipy.spatial.cKDTree: the query radius grows until it holds at least one pair (never all pairs at once).
    Returns inf for fewer than two spheres."""
    p = np.asarray(positions, dtype=float)
    r = np.asarray(radii, dtype=float)
    n = len(r)
    if n < 2:
        return math.inf
    tree = cKDTree(p)
    # Nearest neighbour of every sphere bounds the answer: gap_min <= min_i (d_i,nn - r_i - r_nn).
    d_nn, k_nn = tree.query(p, k=2)
    upper = float(np.min(d_nn[:, 1] - r - r[k_nn[:, 1]]))
    # Every pair with gap <= upper has centre distance <= 2 r_max + upper.
    cut = max(2.0 * r.max() + upper, 0.0)
    pr = tree.query_pairs(cut, output_type="ndarray")
    if len(pr) == 0:
        return upper
    dv = p[pr[:, 1]] - p[pr[:, 0]]
    gaps = np.sqrt((dv * dv).sum(axis=1)) - r[pr[:, 0]] - r[pr[:, 1]]
    return float(min(gaps.min(), upper))


# First try of _min_relative_gap: every pair with a relative gap below this is within 2 r_max (1 + it)
FIRST_GAP_PROBE = 0.05


def _min_relative_gap(positions, radii) -> float:
    """min over pairs of (d_ij - r_i - r_j) / min(r_i, r_j), the quantity the jiang gap rule bounds. First over the
    pairs within 2 r_max (1 + FIRST_GAP_PROBE), block by block (exact when the minimum is below the probe, as it is
    for jiang packings); otherwise bounded by each sphere's nearest neighbour and searched within that bound."""
    p = np.asarray(positions, dtype=float)
    r = np.asarray(radii, dtype=float)
    if len(r) < 2:
        return math.inf
    tree = cKDTree(p)
    pr = tree.query_pairs(2.0 * float(r.max()) * (1.0 + FIRST_GAP_PROBE), output_type="ndarray")
    i, j = np.ascontiguousarray(pr[:, 0]), np.ascontiguousarray(pr[:, 1])
    del pr
    P = np.ascontiguousarray(p.T)
    best = math.inf
    for a in _blocks(len(i)):
        ii, jj = i[a:a + PAIR_BLOCK], j[a:a + PAIR_BLOCK]
        ri, rj = r.take(ii), r.take(jj)
        rel = (np.sqrt(_pair_dist2(P, ii, jj)) - ri - rj) / np.minimum(ri, rj)
        best = min(best, float(rel.min()))
    if best < FIRST_GAP_PROBE:
        return best
    d_nn, k_nn = tree.query(p, k=2)
    rel_nn = (d_nn[:, 1] - r - r[k_nn[:, 1]]) / np.minimum(r, r[k_nn[:, 1]])
    upper = float(rel_nn.min())
    i, j, d = _pairs_within_contact(tree, p, r, margin=max(upper, 0.0))
    if len(i) == 0:
        return upper
    return float(min(((d - r[i] - r[j]) / np.minimum(r[i], r[j])).min(), upper))


def layer_densities(positions, radii, box, n_layers: int) -> list[float]:
    """Solid fraction of each of n_layers equal slabs along z, with the exact sphere-slab intersection volume:
    the part of a sphere (centre z0, radius r) between planes a < b is V = [pi (r^2 t - t^3 / 3)] from
    t = max(a, z0 - r) - z0 to t = min(b, z0 + r) - z0 (integral of the disc area pi (r^2 - t^2); any calculus
    text, e.g. the spherical-cap volume pi h^2 (3r - h) / 3 as a special case)."""
    p = np.asarray(positions, dtype=float)
    r = np.asarray(radii, dtype=float)
    lx, ly, lz = (float(b) for b in box)
    edges = np.linspace(0.0, lz, n_layers + 1)
    order = np.argsort(p[:, 2], kind="stable") if len(p) else np.empty(0, np.intp)
    zs, rs = (p[order, 2], r[order]) if len(p) else (np.empty(0), np.empty(0))
    r_max = float(r.max()) if len(r) else 0.0
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        s0, s1 = np.searchsorted(zs, [a - r_max, b + r_max])  # the others contribute exactly 0
        z0, rc = zs[s0:s1], rs[s0:s1]
        lo = np.clip(a - z0, -rc, rc)
        hi = np.clip(b - z0, -rc, rc)
        vol = math.pi * ((rc * rc * hi - hi ** 3 / 3.0) - (rc * rc * lo - lo ** 3 / 3.0))
        out.append(float(vol.sum() / (lx * ly * (b - a))))
    return out


def _size_report(radii) -> dict:
    r = np.asarray(radii, dtype=float)
    if len(r) == 0:
        return {"radius_min": 0.0, "radius_max": 0.0, "radius_mean": 0.0, "radius_std": 0.0, "size_ratio": 0.0}
    return {"radius_min": float(r.min()), "radius_max": float(r.max()), "radius_mean": float(r.mean()),
            "radius_std": float(r.std()), "size_ratio": float(r.max() / r.min())}


def _box(box) -> np.ndarray:
    b = np.asarray([float(x) for x in box], dtype=float)
    if b.shape != (3,) or not np.all(np.isfinite(b)) or np.any(b <= 0):
        raise PackingError(f"box = {list(box)}: three positive lengths [m] are required")
    return b


def _fmt(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


# ----------------------------------------------------------------------------------------------------------------
# lattice

def lattice_packing(cells, n_particles, radius, box, fill_order: str = "bottom-up",
                    seed: int = DEFAULT_SEED) -> Packing:
    """Exactly n_particles equal spheres of ``radius`` at the centres of cells of an nx x ny x nz grid that fills
    the box (cell size Lx/nx x Ly/ny x Lz/nz; centre of cell (ix, iy, iz) at ((ix + 1/2) Lx/nx, ...)), after
    Maknickas et al. (2008), Section 3: "particles are embedded into the centres of cells ... part of the cells
    remain empty".

    fill_order chooses WHICH cells are occupied:
    - ``bottom-up``: cells in the order x fastest, then y, then z (linear index ix + nx (iy + ny iz)); the first
      n_particles are occupied, so full layers from z = 0 upward and the top cells stay empty;
    - ``random``: a seeded uniform choice of n_particles cells without replacement (numpy default_rng(seed));
    - ``centred``: cells sorted by the distance of their centre to the box centre (ties by the bottom-up index),
      the closest n_particles occupied: a compact blob in the middle of the box.
    Particle ids always run over the occupied cells in bottom-up order (x fastest), whatever the fill order.

    Errors: n_particles > nx ny nz; radius > half the smallest cell side (spheres would overlap);
    radius <= 0 or non-positive cell counts.
    """
    b = _box(box)
    try:
        nc = np.asarray([int(c) for c in cells], dtype=np.int64)
    except (TypeError, ValueError):
        raise PackingError(f"packing.cells = {cells!r}: three positive integers [nx, ny, nz] are required") from None
    if nc.shape != (3,) or np.any(nc <= 0):
        raise PackingError(f"packing.cells = {list(cells)}: three positive integers [nx, ny, nz] are required")
    n_cells = int(nc.prod())
    n = int(n_particles)
    if n < 0:
        raise PackingError(f"packing.n_particles = {n}: must be >= 0")
    if n > n_cells:
        raise PackingError(f"packing.n_particles = {n}: more than the {n_cells} lattice cells "
                           f"({nc[0]} x {nc[1]} x {nc[2]})")
    radius = float(radius)
    cell = b / nc
    if not radius > 0:
        raise PackingError(f"packing.radius = {radius:g}: must be > 0 m")
    if radius > 0.5 * cell.min():
        raise PackingError(f"packing.radius = {radius:g}: larger than half the smallest cell side "
                           f"({0.5 * cell.min():g} m of a {cell[0]:g} x {cell[1]:g} x {cell[2]:g} m cell); "
                           f"neighbours would overlap")
    if fill_order not in FILL_ORDERS:
        raise PackingError(f"packing.fill_order = {fill_order!r}: allowed are {', '.join(FILL_ORDERS)}")

    if fill_order == "bottom-up":
        chosen = np.arange(n, dtype=np.int64)
    elif fill_order == "random":
        rng = np.random.default_rng(seed)
        chosen = np.sort(rng.choice(n_cells, size=n, replace=False)).astype(np.int64)
    else:  # centred
        idx = np.arange(n_cells, dtype=np.int64)
        ix, iy, iz = idx % nc[0], (idx // nc[0]) % nc[1], idx // (nc[0] * nc[1])
        # squared distance to the centre in units of half cells: exact integers, so ties are exact
        d2 = [(2 * ii + 1 - nn) ** 2 * float(c) ** 2 for ii, nn, c in ((ix, nc[0], cell[0]),
                                                                        (iy, nc[1], cell[1]),
                                                                        (iz, nc[2], cell[2]))]
        dist2 = d2[0] + d2[1] + d2[2]
        chosen = np.sort(np.argsort(dist2, kind="stable")[:n]).astype(np.int64)
    ix, iy, iz = chosen % nc[0], (chosen // nc[0]) % nc[1], chosen // (nc[0] * nc[1])
    pos = np.empty((n, 3))
    pos[:, 0] = (ix + 0.5) * b[0] / nc[0]
    pos[:, 1] = (iy + 0.5) * b[1] / nc[1]
    pos[:, 2] = (iz + 0.5) * b[2] / nc[2]
    radii = np.full(n, radius)
    info = {"kind": "lattice", "n_particles": n, "cells": [int(c) for c in nc], "n_cells": n_cells,
            "cell_size": [float(c) for c in cell], "fill_order": fill_order,
            "packing_density": packing_density(pos, radii, b), **_size_report(radii),
            "min_gap": min_gap(pos, radii) if n > 1 else None,
            "honoured": ["n_particles"]}
    if fill_order == "random":
        info["seed"] = int(seed)
    return Packing(pos, radii, info)


# ----------------------------------------------------------------------------------------------------------------
# jiang: sizes

SIZE_BASES = ("number", "mass")


def _draw_radii(rng, n, size_law, radius_min, radius_max, size_std, size_basis="number", stratified=False):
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
        return float(sphere_volumes([radius_min])[0])
    grid = np.linspace(radius_min, radius_max, _SIZE_GRID)
    f = number_density_of_radius(grid, size_law, size_basis, radius_min, radius_max, size_std)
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


def layer_targets(n_layers, target_density, u_first, u_last, profile) -> tuple[list[float], list[float]]:
    """Per-layer under-compaction U_i and target solid fraction D_i (layer 1 at the bottom, z = 0).

    - ``linear``: Ladd's rule as used by Jiang et al. (2003, Eq. 2): U_i = U_1 - (U_1 - U_n)(i - 1)/(n - 1);
    - ``uniform``: U_i = U_1 for every layer.
    D_i = D_target (1 - U_i) / (1 - U_mean), U_mean = (1/n) sum U_i.

    Meaning here: in Jiang's UCM a layer is compacted to D_target (1 - U_i) and the compaction of the layers put on
    top of it brings it up to the target later; the placement below has no compaction, so U_i is kept as the
    relative density profile of the layers as laid down, normalised so that the layers (of equal volume) average
    exactly to D_target: the overall target is met and layer i is (1 - U_i)/(1 - U_mean) of it. With the defaults
    U_1 = 0.02, U_n = 0 the bottom layer is 1 % below and the top layer 1 % above the target; U_1 = U_n gives a
    uniform specimen (the normalisation then cancels U entirely)."""
    n = int(n_layers)
    if profile == "uniform" or n == 1:
        u = [float(u_first)] * n
    else:
        u = [u_first - (u_first - u_last) * (i - 1) / (n - 1) for i in range(1, n + 1)]
    u_mean = sum(u) / n
    d = [target_density * (1.0 - ui) / (1.0 - u_mean) for ui in u]
    return [float(x) for x in u], [float(x) for x in d]


# ----------------------------------------------------------------------------------------------------------------
# jiang: placement

def _stratified_positions(rng, n, lo_box, hi_box, z0, z1):
    """n centres uniformly at random in distinct cells of a near-cubic grid of at least n cells filling
    [0, Lx] x [0, Ly] x [z0, z1] (stratified sampling: one point per chosen cell, no Poisson clusters), returned in
    cell order (x fastest, then y, then z), which keeps neighbours close in memory."""
    size = np.array([hi_box[0] - lo_box[0], hi_box[1] - lo_box[1], z1 - z0], dtype=float)
    if n == 0:
        return np.empty((0, 3))
    a = (size.prod() / n) ** (1.0 / 3.0)
    nc = np.maximum(np.floor(size / a), 1).astype(np.int64)
    while int(nc.prod()) < n:
        k = int(np.argmax(size / nc))  # refine the axis with the coarsest cells
        nc[k] += 1
    chosen = np.sort(rng.choice(int(nc.prod()), size=n, replace=False))  # sorted: spatial order, x fastest
    ci = np.stack([chosen % nc[0], (chosen // nc[0]) % nc[1], chosen // (nc[0] * nc[1])], axis=1)
    cell = size / nc
    pos = (ci + rng.random((n, 3))) * cell
    pos[:, 0] += lo_box[0]
    pos[:, 1] += lo_box[1]
    pos[:, 2] += z0
    return pos


class _Unreachable(Exception):
    pass


# Verlet lists of _relax, in units of the mean radius: the outer list (from a cKDTree) has a skin of 2, the inner
# list (filtered from the outer one, used by every force evaluation) a skin of 0.5. Measured at 1e5 and 1e6
# spheres (bench/bench_packing.py, docs/speed.md section 5).
OUTER_SKIN = 2.0
INNER_SKIN = 0.5
# Spheres that moved more than (outer - inner skin) / 2 since the outer list was built get their pairs from a
# cKDTree ball query instead; past this fraction of all spheres the outer list is rebuilt.
MAX_MOVER_FRACTION = 0.01
# Pairs per block in the passes over the pair lists: block temporaries stay in the cache and are reused by the
# allocator instead of being faulted in afresh (a 1e6-sphere list holds ~1.4e7 pairs).
PAIR_BLOCK = 1 << 16


def _blocks(n_pairs):
    return range(0, n_pairs, PAIR_BLOCK)


def _pair_dist2(P, i, j):
    """Squared centre distances |x_j - x_i|^2 of the index pairs (i, j); P is (3, N)."""
    dx = P[0].take(j) - P[0].take(i)
    d2 = dx * dx
    dx = P[1].take(j) - P[1].take(i)
    d2 += dx * dx
    dx = P[2].take(j) - P[2].take(i)
    d2 += dx * dx
    return d2


def _pairs_below(P, i, j, cut2, exclude=None):
    """The pairs (i, j) with d_ij^2 < cut2, block by block, optionally without the pairs that have an end in the
    boolean mask ``exclude``. cut2 is an array (one value per pair) or a function of the block's (i, j) that
    returns it. P and cut2 may be float32 (half the memory traffic) when cut2 carries a margin above float32
    round-off: the result is then a superset, which is all a Verlet list needs."""
    keep_i, keep_j = [np.empty(0, np.intp)], [np.empty(0, np.intp)]
    for a in _blocks(len(i)):
        ii, jj = i[a:a + PAIR_BLOCK], j[a:a + PAIR_BLOCK]
        c2 = cut2(ii, jj) if callable(cut2) else cut2[a:a + PAIR_BLOCK]
        keep = _pair_dist2(P, ii, jj) < c2
        if exclude is not None:
            keep &= ~(exclude.take(ii) | exclude.take(jj))
        k = np.flatnonzero(keep)
        keep_i.append(ii.take(k))
        keep_j.append(jj.take(k))
    return np.concatenate(keep_i), np.concatenate(keep_j)


def _reach2(r, i, j, rel, skin):
    """(r_i + r_j + rel min(r_i, r_j) + skin)^2 per pair [m^2]."""
    ri, rj = r.take(i), r.take(j)
    return (ri + rj + rel * np.minimum(ri, rj) + skin) ** 2


class _PairLists:
    """Two-level Verlet lists for the overlap relaxation (skins S = OUTER_SKIN, s = INNER_SKIN mean radii).

    The outer list holds every pair with d_ij < c_ij + S at its build (c_ij = r_i + r_j + push min(r_i, r_j)),
    found with a cKDTree ``query_pairs`` at 2 r_max (1 + push) + S and filtered pair by pair. The inner list, the
    one the forces use, holds every pair with d_ij < c_ij + s at its own build, and is complete as long as no
    centre has moved more than s/2 since then (so no pair outside it can come closer than c_ij): the caller
    rebuilds it (``refresh``) when one has. It is filtered from the outer list, which holds all such pairs of
    spheres that moved at most (S - s)/2 since the outer build (d_ij shrank by at most S - s). The pairs of the
    spheres that moved further ("movers") come from a ball query of the outer build's tree around each mover
    (radius r_a (1 + push) + r_max + s + (S - s)/2 reaches every non-mover partner, however far a moved) and from a
    tree of the movers themselves; with more than MAX_MOVER_FRACTION movers the outer list is rebuilt instead."""

    def __init__(self, P, r, gap, push):
        self.P, self.r, self.gap, self.push = P, r, gap, push
        mean = float(r.mean())
        self.S, self.s = OUTER_SKIN * mean, INNER_SKIN * mean
        self.r_max = float(r.max())
        self.max_movers = max(16, int(MAX_MOVER_FRACTION * len(r)))
        # list filters run in float32: centres in [0, L] round by <= 6e-8 L, so a margin of 1e-5 L (10 um for a
        # 1 m box, against skins of a millimetre) keeps every pair the float64 criterion would keep
        self.margin = 1e-5 * float(np.abs(P).max())
        self.builds = 0
        self._outer()

    def _outer(self):
        P, r = self.P, self.r
        self.builds += 1
        self.tree = cKDTree(P.T)
        pr = self.tree.query_pairs(2.0 * self.r_max * (1.0 + self.push) + self.S, output_type="ndarray")
        self.P32 = P.astype(np.float32)
        i, j = _pairs_below(self.P32, pr[:, 0], pr[:, 1], lambda ii, jj: self._cut2(ii, jj, self.S))
        del pr
        self.oi, self.oj = i, j
        self.o_cut2 = np.empty(len(i), np.float32)
        for a in _blocks(len(i)):
            self.o_cut2[a:a + PAIR_BLOCK] = self._cut2(i[a:a + PAIR_BLOCK], j[a:a + PAIR_BLOCK], self.s)
        self.o_ref = P.copy()
        self._inner(None)

    def _cut2(self, i, j, skin):
        """(c_ij + skin + margin)^2 as float32, the list criterion of _pairs_below on float32 centres."""
        return _reach2(self.r, i, j, self.push, skin + self.margin).astype(np.float32)

    def refresh(self):
        """Rebuild the inner list at the current centres (the outer one too when too many spheres moved)."""
        d = self.P - self.o_ref
        mover = (d * d).sum(axis=0) > (0.5 * (self.S - self.s)) ** 2
        n_movers = int(np.count_nonzero(mover))
        if n_movers > self.max_movers:
            self._outer()
        else:
            self._inner(mover if n_movers else None)

    def _mover_pairs(self, mover):
        """Every pair with an end in ``mover`` and d_ij < c_ij + s now, each once."""
        P, r, push, s = self.P, self.r, self.push, self.s
        m = np.flatnonzero(mover)
        pm = P[:, m].T
        balls = self.tree.query_ball_point(pm, r[m] * (1.0 + push) + self.r_max + s + 0.5 * (self.S - s),
                                           return_sorted=False)
        counts = np.fromiter((len(x) for x in balls), np.intp, len(m))
        b = np.fromiter((k for x in balls for k in x), np.intp, int(counts.sum()))
        a = np.repeat(m, counts)
        other = ~mover[b]  # mover-mover pairs come from the movers' own tree
        mm = cKDTree(pm).query_pairs(2.0 * self.r_max * (1.0 + push) + s, output_type="ndarray")
        i = np.concatenate([a[other], m[mm[:, 0]]])
        j = np.concatenate([b[other], m[mm[:, 1]]])
        return _pairs_below(self.P32, i, j, lambda ii, jj: self._cut2(ii, jj, s))

    def _inner(self, mover):
        P, r = self.P, self.r
        self.P32[...] = P
        i, j = _pairs_below(self.P32, self.oi, self.oj, self.o_cut2, exclude=mover)
        if mover is not None:
            mi, mj = self._mover_pairs(mover)
            i, j = np.concatenate([i, mi]), np.concatenate([j, mj])
        self.i, self.j = i, j
        self.s_push, self.s_push2, self.s_req2 = np.empty(len(i)), np.empty(len(i)), np.empty(len(i))
        for a in _blocks(len(i)):
            ri, rj = r.take(i[a:a + PAIR_BLOCK]), r.take(j[a:a + PAIR_BLOCK])
            rs, rmn = ri + rj, np.minimum(ri, rj)
            s_push = rs + self.push * rmn
            self.s_push[a:a + PAIR_BLOCK] = s_push
            self.s_push2[a:a + PAIR_BLOCK] = s_push * s_push
            self.s_req2[a:a + PAIR_BLOCK] = (rs + self.gap * rmn) ** 2
        self.ref = P.copy()

    def forces(self, F):
        """F (3, N) = sum over pairs of (s_ij - d_ij) (x_i - x_j) / d_ij for d_ij < s_ij = c_ij (the gradient of
        -E); returns the number of pairs closer than the gap rule r_i + r_j + gap min(r_i, r_j)."""
        P, I, J = self.P, self.i, self.j
        n = P.shape[1]
        bad = 0
        ks, fs = [np.empty(0, np.intp)], [[np.empty(0)] for _ in range(3)]
        for a in _blocks(len(I)):
            ii, jj = I[a:a + PAIR_BLOCK], J[a:a + PAIR_BLOCK]
            dd = [P[ax].take(jj) - P[ax].take(ii) for ax in range(3)]
            d2 = dd[0] * dd[0] + dd[1] * dd[1] + dd[2] * dd[2]
            k = np.flatnonzero(d2 < self.s_push2[a:a + PAIR_BLOCK])
            d2k = d2.take(k)
            ka = k + a
            bad += int(np.count_nonzero(d2k < self.s_req2.take(ka)))
            d = np.sqrt(d2k)
            c = (self.s_push.take(ka) - d) / np.maximum(d, 1e-300)
            ks.append(ka)
            for ax in range(3):
                fs[ax].append(c * dd[ax].take(k))
        k = np.concatenate(ks)
        io, jo = I.take(k), J.take(k)
        for ax in range(3):
            f = np.concatenate(fs[ax])
            np.subtract(np.bincount(jo, weights=f, minlength=n), np.bincount(io, weights=f, minlength=n),
                        out=F[ax])
        return bad


def _relax(pos, radii, box, gap, push, max_iter, stall_window):
    """Remove every overlap: minimise E = 1/2 sum_pairs max(0, s_ij - d_ij)^2 with s_ij = r_i + r_j +
    push * min(r_i, r_j) (a soft-sphere overlap energy, as in the jamming protocol of O'Hern, Silbert, Liu &
    Nagel 2003, Phys. Rev. E 68, 011306) by FIRE (Bitzek, Koskinen, Gaehler, Moseler & Gumbsch 2006, Phys. Rev.
    Lett. 97, 170201: N_min 5, f_inc 1.1, f_dec 0.5, alpha_start 0.1, f_alpha 0.99; unit masses, unit
    stiffness, dt_max 0.5), walls by projection (centres clipped to [r (1 + gap), L - r (1 + gap)]).
    Stops as soon as every pair has d_ij >= r_i + r_j + gap min(r_i, r_j) (push > gap leaves slack so it does).
    Neighbours: ``_PairLists`` (two-level Verlet lists); the inner list is rebuilt when a centre has moved more
    than its skin / 2. Arrays are (3, N) so each coordinate is contiguous, updated in place (no temporaries of
    N or pair size per sweep). Returns ((N, 3) positions, iterations, outer list builds); raises _Unreachable on
    a stall or at max_iter."""
    n = len(radii)
    lo = np.broadcast_to(radii * (1.0 + gap) * (1.0 + 1e-12), (3, n))
    hi = box[:, None] - lo
    P = np.ascontiguousarray(np.clip(pos.T, lo, hi))
    if n < 2:
        return P.T.copy(), 0, 0
    lists = _PairLists(P, radii, gap, push)
    F = np.empty_like(P)
    bad = lists.forces(F)
    v = np.zeros_like(P)
    buf = np.empty_like(P)
    below, above = np.empty(P.shape, bool), np.empty(P.shape, bool)
    disp2 = np.empty(n)
    limit2 = (0.5 * lists.s) ** 2

    def moved_too_far():
        np.subtract(P, lists.ref, out=buf)
        np.multiply(buf, buf, out=buf)
        np.add(buf[0], buf[1], out=disp2)
        np.add(disp2, buf[2], out=disp2)
        return float(disp2.max()) > limit2

    def near_walls():
        """Spheres whose centre at the inner list's build was within s/2 of a wall bound."""
        if lists.ref is not near_walls.ref:
            near_walls.ref = lists.ref
            w = np.flatnonzero(((lists.ref - lo < 0.5 * lists.s) | (hi - lists.ref < 0.5 * lists.s)).any(axis=0))
            near_walls.cache = (w, lo[:, w], hi[:, w])
        return near_walls.cache
    near_walls.ref = None

    dt, dt_max, alpha, n_pos = 0.1, 0.5, 0.1, 0
    it = 0
    history = []  # violating pairs at the start of each stall window
    while bad > 0:
        if it >= max_iter:
            raise _Unreachable(P.T.copy(), it, lists.builds, bad)
        if it % stall_window == 0:
            history.append(bad)
            if len(history) >= 3 and history[-1] > 0.9 * history[-3]:
                raise _Unreachable(P.T.copy(), it, lists.builds, bad)
        it += 1
        power = float(np.einsum("ij,ij->", F, v))  # einsum, not BLAS dot: no BLAS threads spinning under load
        if power > 0:
            vn = math.sqrt(float(np.einsum("ij,ij->", v, v)))
            fn = math.sqrt(float(np.einsum("ij,ij->", F, F)))
            mix = alpha * vn / max(fn, 1e-300)
            v *= (1.0 - alpha)
            n_pos += 1
            if n_pos > 5:
                dt = min(dt * 1.1, dt_max)
                alpha *= 0.99
            np.multiply(F, mix + dt, out=buf)  # v = (1 - alpha) v + alpha |v| F/|F|, then v += dt F
        else:
            v[:] = 0.0
            dt *= 0.5
            alpha = 0.1
            n_pos = 0
            np.multiply(F, dt, out=buf)
        v += buf
        np.multiply(v, dt, out=buf)
        P += buf
        if moved_too_far():  # a centre may be anywhere: clip them all, then rebuild the inner list
            np.less(P, lo, out=below)
            np.greater(P, hi, out=above)
            np.logical_or(below, above, out=below)
            if below.any():
                np.clip(P, lo, hi, out=P)
                v[below] = 0.0
            if moved_too_far():
                lists.refresh()
        else:  # every centre within s/2 of its place at the list build: only spheres near a wall can cross it
            w, w_lo, w_hi = near_walls()
            pw = P[:, w]
            out = (pw < w_lo) | (pw > w_hi)
            if out.any():
                P[:, w] = np.clip(pw, w_lo, w_hi)
                vw = v[:, w]
                vw[out] = 0.0
                v[:, w] = vw
        bad = lists.forces(F)
    return P.T.copy(), it, lists.builds


def _contact_free_subset(p, r, gap):
    """Greedy: drop the smaller sphere of every pair closer than the gap rule (pairs in order of overlap, largest
    first) until none is left; returns the kept mask. Used only to report what was reachable."""
    keep = np.ones(len(r), bool)
    tree = cKDTree(p)
    i, j, d = _pairs_within_contact(tree, p, r, margin=gap)
    viol = d < r[i] + r[j] + gap * np.minimum(r[i], r[j])
    i, j, d = i[viol], j[viol], d[viol]
    order = np.argsort(d - r[i] - r[j], kind="stable")
    for a, b in zip(i[order].tolist(), j[order].tolist()):
        if keep[a] and keep[b]:
            keep[b if r[b] <= r[a] else a] = False
    return keep


def _shrink_factor(p, r, gap):
    """Largest lambda <= 1 such that the spheres with radii lambda r are gap-separated where they are
    (lambda = min over violating pairs of d_ij / (r_i + r_j + gap min(r_i, r_j))); wall gaps only grow."""
    tree = cKDTree(p)
    i, j, d = _pairs_within_contact(tree, p, r, margin=gap)
    if len(i) == 0:
        return 1.0
    return float(min(1.0, (d / (r[i] + r[j] + gap * np.minimum(r[i], r[j]))).min()))


def jiang_packing(box, radius_min, radius_max, n_particles=0, target_density=0.0, size_law="normal",
                  size_std=0.0, n_layers=8, undercompaction_first=0.02, undercompaction_last=0.0,
                  undercompaction_profile="linear", gap=0.001, seed=DEFAULT_SEED, *, size_basis="number",
                  max_iter=6000) -> Packing:
    """Strictly contact-free polydisperse packing with layered density targets after Jiang, Konrad & Leroueil
    (2003), the method Maknickas et al. (2008, Section 3) name for their polydisperse specimen ("the algorithm runs
    iteratively and, after some trial and error cycles, a relatively dense contact less particle composition is
    obtained. The number of particles or the particle volume may be controlled").

    ``n_particles`` (> 0: exactly N spheres, the density follows) or ``target_density`` (> 0: solid volume
    D_target Lx Ly Lz, N follows) is honoured; ``info["honoured"]`` says which. Given both (normal law, size_std = 0),
    both are honoured: the law's spread is solved for (``size_std_for_count``) and the N radii are drawn stratified,
    so the density is met to ~1e-4. ``size_basis`` = "number" | "mass" says whether the law is by number or by mass
    (``number_density_of_radius``).

    1. Sizes: one seeded stream (numpy default_rng(seed)) of radii from the size law (``_draw_radii``: truncated
       normal, mean (r_min + r_max)/2, sd size_std or (r_max - r_min)/6). For a target density the stream is cut
       where its cumulative volume is closest to D_target V_box; for n_particles it has N radii.
    2. Layers: the box is cut into n_layers equal slabs along z; layer i gets the target D_i of ``layer_targets``
       (Ladd's linear under-compaction rule or uniform, normalised to average D_target). The stream is split in
       order: layer i takes the radii whose cumulative volume reaches sum_{k <= i} D_k V_layer (closest cut).
    3. Initial centres: within its slab each layer's spheres get stratified random centres (one per cell of a
       near-cubic grid of at least as many cells), inside the walls by r (1 + gap). They overlap.
    4. Relaxation (``_relax``): FIRE minimisation of the soft overlap energy of all spheres together, pushing to a
       gap of (gap + 0.02) min(r_i, r_j) and stopping as soon as every pair is gap-separated. This is the
       geometric counterpart of Jiang's layer-by-layer compaction cycles: spheres move only locally (a fraction
       of a diameter), so each layer keeps its solid volume; ``info["layers"]`` reports what each layer reached
       (exact sphere-slab intersection volumes, ``layer_densities``).
    Contact-free means: every pair d_ij >= r_i + r_j + gap min(r_i, r_j), every sphere at least gap r_i from each
    wall; verified with a cKDTree after the relaxation. Same inputs and seed give the same bytes.

    Reach (measured, poly law r 0.918-3.925 mm, box 0.04 x 0.04 x 0.16 m, gap 0.001): 0.52 in ~0.2 s, still
    converging at 0.58; LIGGGHTS fix insert/pack saturates at ~0.40 and random sequential addition near 0.38.
    A target that stalls raises PackingError naming the density of the largest contact-free subset found.
    """
    t_start = time.perf_counter()
    b = _box(box)
    radius_min, radius_max = float(radius_min), float(radius_max)
    n_req, d_req = int(n_particles), float(target_density)
    gap = float(gap)
    if not radius_min > 0:
        raise PackingError(f"packing.radius_min = {radius_min:g}: must be > 0 m")
    if radius_max < radius_min:
        raise PackingError(f"packing.radius_max = {radius_max:g}: smaller than radius_min = {radius_min:g} m")
    if size_law not in SIZE_LAWS:
        raise PackingError(f"packing.size_law = {size_law!r}: allowed are {', '.join(SIZE_LAWS)}")
    if undercompaction_profile not in PROFILES:
        raise PackingError(f"packing.undercompaction_profile = {undercompaction_profile!r}: "
                           f"allowed are {', '.join(PROFILES)}")
    if not (gap >= 0 and math.isfinite(gap)):
        raise PackingError(f"packing.gap = {gap:g}: must be >= 0 (a fraction of the smaller radius)")
    if int(n_layers) < 1:
        raise PackingError(f"packing.n_layers = {n_layers}: must be >= 1")
    n_layers = int(n_layers)
    for key, val in (("undercompaction_first", undercompaction_first), ("undercompaction_last", undercompaction_last)):
        if not 0.0 <= float(val) < 1.0:
            raise PackingError(f"packing.{key} = {val}: must be in [0, 1)")
    if (n_req <= 0 and d_req <= 0) or n_req < 0 or d_req < 0:
        raise PackingError(f"packing.n_particles = {n_req}, packing.target_density = {d_req:g}: one of them "
                           f"must be > 0")
    if size_basis not in SIZE_BASES:
        raise PackingError(f"packing.size_basis = {size_basis!r}: allowed are {', '.join(SIZE_BASES)}")
    if n_req > 0 and d_req > 0 and float(size_std) > 0:
        raise PackingError(f"packing.size_std = {size_std:g}: with both n_particles and target_density given the "
                           f"spread is solved for; set size_std = 0 or give only one of the two")
    if d_req >= 1.0:
        raise PackingError(f"packing.target_density = {d_req:g}: a solid fraction must be < 1")
    diameter = 2.0 * radius_max * (1.0 + gap)
    if diameter >= b.min():
        raise PackingError(f"packing.radius_max = {radius_max:g}: a sphere of diameter {2 * radius_max:g} m with "
                           f"its wall gaps does not fit the smallest box side {b.min():g} m")
    box_volume = float(b.prod())
    layer_volume = box_volume / n_layers

    # 1. sizes
    rng = np.random.default_rng(seed)
    sigma = float(size_std)
    if n_req > 0 and d_req > 0:
        sigma = size_std_for_count(n_req, d_req, box_volume, size_law, size_basis, radius_min, radius_max)
        radii = _draw_radii(rng, n_req, size_law, radius_min, radius_max, sigma, size_basis, stratified=True)
        d_target = float(sphere_volumes(radii).sum() / box_volume)
        honoured = "n_particles+target_density"
    elif n_req > 0:
        radii = _draw_radii(rng, n_req, size_law, radius_min, radius_max, sigma, size_basis)
        d_target = float(sphere_volumes(radii).sum() / box_volume)
        honoured = "n_particles"
    else:
        d_target = d_req
        v_mean = float(np.mean(sphere_volumes(_draw_radii(np.random.default_rng(seed), 4096, size_law, radius_min,
                                                          radius_max, sigma, size_basis))))
        chunk = max(1024, int(1.05 * d_req * box_volume / v_mean) + 64)
        parts, total = [], 0.0
        while total < d_req * box_volume:
            x = _draw_radii(rng, chunk, size_law, radius_min, radius_max, sigma, size_basis)
            parts.append(x)
            total += float(sphere_volumes(x).sum())
        radii = np.concatenate(parts)
        cum = np.cumsum(sphere_volumes(radii))
        k = int(np.searchsorted(cum, d_req * box_volume))  # cum[k] >= target
        n_take = k + 1 if k == 0 or cum[k] - d_req * box_volume < d_req * box_volume - cum[k - 1] else k
        radii = radii[:n_take]
        honoured = "target_density"
    n = len(radii)
    if d_target > KEPLER_DENSITY:
        raise PackingError(f"packing.n_particles = {n_req}: these {n} spheres would fill {d_target:.3f} of the box, "
                           f"above {KEPLER_DENSITY:.4f} (densest packing of equal spheres); no contact-free random "
                           f"packing holds them. Lower n_particles or enlarge the box")

    # 2. layers
    u_i, d_i = layer_targets(n_layers, d_target, float(undercompaction_first), float(undercompaction_last),
                             undercompaction_profile)
    cum = np.cumsum(sphere_volumes(radii))
    bounds = [0]
    for i in range(1, n_layers):
        goal = sum(d_i[:i]) * layer_volume * (cum[-1] / (d_target * box_volume))  # scaled to the drawn volume
        k = int(np.searchsorted(cum, goal))
        if 0 < k < n and goal - cum[k - 1] < cum[k] - goal:
            k = k - 1
        bounds.append(max(bounds[-1], min(k + 1, n)))
    bounds.append(n)

    # 3. stratified initial centres, layer by layer
    edges = np.linspace(0.0, b[2], n_layers + 1)
    pos = np.empty((n, 3))
    for li in range(n_layers):
        s, e = bounds[li], bounds[li + 1]
        pos[s:e] = _stratified_positions(rng, e - s, (0.0, 0.0), (b[0], b[1]), edges[li], edges[li + 1])

    # 4. relaxation
    push = gap + 0.02
    try:
        pos, iterations, builds = _relax(pos, radii, b, gap, push, max_iter=max_iter, stall_window=400)
    except _Unreachable as exc:
        p_fail, iterations, builds, bad = exc.args
        keep = _contact_free_subset(p_fail, radii, gap)
        dropped = packing_density(p_fail[keep], radii[keep], b)
        lam = _shrink_factor(p_fail, radii, gap)
        shrunk = lam ** 3 * d_target
        best = (f"{shrunk:.4f} with every radius scaled by {lam:.4f}" if shrunk >= dropped else
                f"{dropped:.4f} by dropping {n - int(keep.sum())} of {n} spheres")
        key = f"packing.target_density = {d_req:g}" if honoured == "target_density" else \
            f"packing.n_particles = {n_req} (density {d_target:.4f})"
        raise PackingError(f"{key}: not reachable contact-free (gap {gap:g} r_min) in this box: after {iterations} "
                           f"relaxation sweeps {bad} pairs are still closer than the gap; the best contact-free "
                           f"density reached is {best}") from None

    rel_gap = _min_relative_gap(pos, radii)
    wall = np.min(np.concatenate([pos - radii[:, None], b[None, :] - pos - radii[:, None]], axis=1) / radii[:, None])
    if rel_gap < gap or wall < gap:  # the relaxation stops only when it holds; this guards the guarantee
        raise PackingError(f"packing.gap = {gap:g}: internal check failed (min pair gap {rel_gap:g}, "
                           f"wall gap {wall:g} radii)")
    reached = layer_densities(pos, radii, b, n_layers)
    counts = [int(bounds[i + 1] - bounds[i]) for i in range(n_layers)]
    layers = [{"layer": i + 1, "z_min": float(edges[i]), "z_max": float(edges[i + 1]),
               "undercompaction": u_i[i], "target_density": d_i[i], "density": reached[i], "n_particles": counts[i]}
              for i in range(n_layers)]
    density = packing_density(pos, radii, b)
    info = {
        "kind": "jiang",
        "algorithm": "layered size stream + stratified centres + FIRE overlap relaxation (Jiang et al. 2003 layers)",
        "n_particles": n,
        "packing_density": density,
        "target_density": float(d_target),
        "honoured": honoured.split("+"),
        "requested": {"n_particles": n_req, "target_density": d_req},
        **_size_report(radii),
        "size_law": size_law,
        "size_basis": size_basis,
        "size_std_law": sigma if sigma > 0 else (radius_max - radius_min) / 6.0,
        "size_std_solved": bool(n_req > 0 and d_req > 0),
        "gap": gap,
        "min_gap_relative": float(rel_gap),
        "min_wall_gap_relative": float(wall),
        "n_layers": n_layers,
        "undercompaction_profile": undercompaction_profile,
        "layer_targets": d_i,
        "layer_densities": reached,
        "layer_density_spread": float(max(reached) - min(reached)),
        "layers": layers,
        "attempts": int(iterations),
        "neighbour_list_builds": int(builds),
        "seed": int(seed),
        "seconds": round(time.perf_counter() - t_start, 3),
    }
    return Packing(pos, radii, info)


# ----------------------------------------------------------------------------------------------------------------
# file

CSV_COLUMNS = ("x", "y", "z", "radius")


def _csv_text(path: Path, where: str) -> str:
    """The text of a packing CSV: a regular, readable, bounded, non-binary, UTF-8 file (a BOM is dropped)."""
    if path.is_dir():
        raise PackingError(f"{where}: is a directory, not a CSV file")
    if not path.exists():
        raise PackingError(f"{where}: no such file")
    if not path.is_file():
        raise PackingError(f"{where}: not a regular file (a CSV file x,y,z,radius is expected)")
    limit = limits.MAX_PARTICLES * limits.MAX_CSV_LINE_BYTES
    try:
        size = path.stat().st_size
        if size > limit:
            raise PackingError(f"{where}: {size} bytes, more than {limit} bytes ({limits.MAX_PARTICLES} particles "
                               f"of {limits.MAX_CSV_LINE_BYTES} bytes, the particle limit of generator/limits.py)")
        data = path.read_bytes()
    except OSError as exc:
        raise PackingError(f"{where}: cannot be read ({exc.strerror})") from None
    if b"\0" in data:
        line = data[:data.index(b"\0")].count(b"\n") + 1
        raise PackingError(f"{where}: line {line}: a NUL byte: a binary file, not a CSV text file")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise PackingError(f"{where}: line {line}: byte 0x{data[exc.start]:02x} is not UTF-8 text "
                           f"(save the CSV as UTF-8)") from None


def _csv_header(header: str, lineno: int, where: str) -> list[str]:
    """Column names of the header line (any letter case): x, y, z, radius required, id optional, others ignored."""
    fields = [h.strip() for h in header.split(",")]
    if len(fields) == 1:
        for sep, word in ((";", "semicolons"), ("\t", "tabs"), ("|", "bars"), (" ", "spaces")):
            if sep in header.strip():
                raise PackingError(f"{where}: line {lineno}: header {header.strip()!r} is one column: columns must "
                                   f"be separated by commas, not {word}")
    names = [f.lower() for f in fields]
    twice = sorted({n for n in names if n and names.count(n) > 1})
    if twice:
        raise PackingError(f"{where}: line {lineno}: column {', '.join(twice)} appears twice in the header "
                           f"{header.strip()!r}")
    missing = [c for c in CSV_COLUMNS if c not in names]
    if missing:
        raise PackingError(f"{where}: line {lineno}: header {header.strip()!r} lacks {', '.join(missing)} "
                           f"(needs x,y,z,radius in any order and letter case, optionally id)")
    return names


def _csv_numbers(rows, names: list[str], header: str, where: str) -> np.ndarray:
    """The x, y, z, radius (and id) columns of the data rows [(line number, text)] as floats; a short or long row,
    a field that is not a number or a non-finite value is refused naming its line and column."""
    ncol = len(names)
    for lineno, line in rows:
        if line.count(",") != ncol - 1:
            raise PackingError(f"{where}: line {lineno}: {line.count(',') + 1} fields, the header "
                               f"{header.strip()!r} has {ncol}")
    use = [names.index(c) for c in CSV_COLUMNS] + ([names.index("id")] if "id" in names else [])
    try:
        data = np.loadtxt([line for _, line in rows], delimiter=",", usecols=use, ndmin=2, dtype=float,
                          comments=None)
    except ValueError:
        for lineno, line in rows:   # find the first field that is not a number, for the message
            parts = line.split(",")
            for col in use:
                try:
                    float(parts[col])
                except ValueError:
                    raise PackingError(f"{where}: line {lineno}, column {names[col]}: {parts[col].strip()!r} is not "
                                       f"a number") from None
        raise PackingError(f"{where}: not a numeric CSV") from None
    finite = np.isfinite(data)
    if not finite.all():
        k, c = (int(a[0]) for a in np.nonzero(~finite))
        text = rows[k][1].split(",")[use[c]].strip()
        raise PackingError(f"{where}: line {rows[k][0]}, column {names[use[c]]}: {text!r} is not a finite number")
    return data


def _read_csv(path):
    """Read a packing CSV: the one checked reader of x,y,z,radius files (file packings, the run directory's
    packing.csv, the physics estimates). A header line names at least x, y, z, radius (any order, any letter
    case; an ``id`` column is optional, other columns are ignored), separated by commas; blank lines are
    skipped. Every problem is one PackingError naming the file and the line (1 = the first line of the file).
    Rows are returned sorted by id when ids are present (unique integers), in file order otherwise.
    Returns (Packing with info kind "file", path, n_particles, radius statistics; ids; line numbers)."""
    path = Path(path)
    where = f"packing.path = {str(path)!r}"
    numbered = [(i, line) for i, line in enumerate(_csv_text(path, where).splitlines(), start=1) if line.strip()]
    if not numbered:
        raise PackingError(f"{where}: empty file: a header line x,y,z,radius (optionally id) is required")
    (header_no, header), rows = numbered[0], numbered[1:]
    names = _csv_header(header, header_no, where)
    if not rows:
        raise PackingError(f"{where}: no particles: only the header line (line {header_no})")
    if len(rows) > limits.MAX_PARTICLES:
        raise PackingError(f"{where}: {len(rows)} particles, more than the limit {limits.MAX_PARTICLES} "
                           f"(generator/limits.py)")
    data = _csv_numbers(rows, names, header, where)
    lines = np.array([lineno for lineno, _ in rows], dtype=np.int64)
    pos, radii = np.ascontiguousarray(data[:, :3]), np.ascontiguousarray(data[:, 3])
    if "id" in names:
        ids = data[:, 4]
        fractional = np.nonzero(ids != np.round(ids))[0]
        if len(fractional):
            k = int(fractional[0])
            raise PackingError(f"{where}: line {lines[k]}, column id: {ids[k]!r} is not an integer")
        order = np.argsort(ids, kind="stable")
        ids, pos, radii, lines = ids[order].astype(np.int64), pos[order], radii[order], lines[order]
        same = np.nonzero(ids[1:] == ids[:-1])[0]
        if len(same):
            k = int(same[0])
            raise PackingError(f"{where}: lines {min(lines[k], lines[k + 1])} and {max(lines[k], lines[k + 1])}: "
                               f"id {ids[k]} appears twice (ids must be unique)")
    else:
        ids = np.arange(1, len(radii) + 1, dtype=np.int64)
    bad = np.nonzero(radii <= 0)[0]
    if len(bad):
        k = int(bad[0])
        raise PackingError(f"{where}: line {lines[k]}: particle id {int(ids[k])} has radius {radii[k]:g} m "
                           f"(must be > 0)")
    info = {"kind": "file", "path": str(path), "n_particles": int(len(radii)), **_size_report(radii)}
    return Packing(pos, radii, info), ids, lines


def read_packing_csv(path) -> Packing:
    """Read a packing CSV (see ``_read_csv``): x, y, z, radius columns found by name, optional id."""
    return _read_csv(path)[0]


def read_packing_rows(path) -> tuple[Packing, np.ndarray]:
    """``read_packing_csv`` and the particle ids (the file's id column, else 1..N in file order), sorted by id."""
    packing, ids, _ = _read_csv(path)
    return packing, ids


def file_packing(path, box) -> Packing:
    """A packing read from CSV (``read_packing_csv``) and checked: every sphere inside the box and no two spheres
    overlapping, both up to the one touching tolerance (physics.TOUCH_TOLERANCE, relative): a sphere may touch a
    wall (x >= r (1 - tol), same for y, z and the upper walls) and two spheres may touch
    (d_ij >= (r_i + r_j)(1 - tol)), so an exactly touching lattice built with floating point is accepted.
    Errors name the particle ids (file ids, else 1-based row numbers) and their lines."""
    b = _box(box)
    pk, ids, lines = _read_csv(path)
    p, r = pk.positions, pk.radii
    tol = physics.TOUCH_TOLERANCE
    low = p - r[:, None] * (1.0 - tol)
    high = p + r[:, None] * (1.0 - tol) - b[None, :]
    out = np.nonzero((low < 0).any(axis=1) | (high > 0).any(axis=1))[0]
    if len(out):
        k = int(out[0])
        raise PackingError(f"packing.path = {str(path)!r}: line {lines[k]}: particle id {int(ids[k])} at "
                           f"({p[k, 0]:g}, {p[k, 1]:g}, {p[k, 2]:g}) m with radius {r[k]:g} m reaches outside the "
                           f"box [0, {b[0]:g}] x [0, {b[1]:g}] x [0, {b[2]:g}] m ({len(out)} such particles)")
    tree = cKDTree(p)
    i, j, d = _pairs_within_contact(tree, p, r, margin=0.0)
    overlapping = d < (r[i] + r[j]) * (1.0 - tol)
    i, j, d = i[overlapping], j[overlapping], d[overlapping]
    if len(i):
        ov = r[i] + r[j] - d
        k = int(np.argmax(ov))
        raise PackingError(f"packing.path = {str(path)!r}: lines {lines[i[k]]} and {lines[j[k]]}: particles id "
                           f"{int(ids[i[k]])} and id {int(ids[j[k]])} overlap by {ov[k]:g} m (distance {d[k]:g} m < "
                           f"(r_i + r_j)(1 - {tol:g}), r_i + r_j = {r[i[k]] + r[j[k]]:g} m); {len(i)} overlapping "
                           f"pairs in all")
    pk.info.update({"packing_density": packing_density(p, r, b), "min_gap": min_gap(p, r),
                    "honoured": ["path"], "ids_in_file": bool(not np.array_equal(ids, np.arange(1, len(r) + 1)))})
    return pk


def write_packing_csv(packing: Packing, path) -> None:
    """Write ``id,x,y,z,radius`` (header, then one row per sphere, ids 1..N in array order), SI units, floats as
    Python repr (shortest string that reads back to the same double), '\\n' line ends: deterministic bytes."""
    p = np.asarray(packing.positions, dtype=float).tolist()
    r = np.asarray(packing.radii, dtype=float).tolist()
    lines = ["id,x,y,z,radius\n"]
    lines.extend(f"{k},{x!r},{y!r},{z!r},{rr!r}\n" for k, ((x, y, z), rr) in enumerate(zip(p, r), start=1))
    Path(path).write_text("".join(lines))


# ----------------------------------------------------------------------------------------------------------------
# dispatch

def build_packing(packing: dict, box, seed: int, base_dir: Path | None = None) -> Packing:
    """Build the packing described by a scenario's [packing] table (keys as in decks/*.toml).
    kind = "lattice" -> lattice_packing(cells, n_particles, radius, fill_order), "jiang" -> jiang_packing(...),
    "file" -> file_packing(path relative to base_dir, or to the working directory when base_dir is None)."""
    kind = packing.get("kind")
    if kind == "lattice":
        return lattice_packing(packing["cells"], packing["n_particles"], packing["radius"], box,
                               fill_order=packing.get("fill_order", "bottom-up"), seed=seed)
    if kind == "jiang":
        keys = ("radius_min", "radius_max", "n_particles", "target_density", "size_law", "size_std", "n_layers",
                "undercompaction_first", "undercompaction_last", "undercompaction_profile", "gap", "size_basis")
        kwargs = {k: packing[k] for k in keys if k in packing}
        return jiang_packing(box, seed=seed, **kwargs)
    if kind == "file":
        if "path" not in packing:
            raise PackingError("packing.path: missing; kind = \"file\" needs a CSV path (x,y,z,radius[,id])")
        path = Path(packing["path"])
        if not path.is_absolute() and base_dir is not None:
            path = Path(base_dir) / path
        return file_packing(path, box)
    raise PackingError(f"packing.kind = {kind!r}: allowed are lattice, jiang, file")
