"""Measures of a packing that every builder reports or checks: pairs closer than contact, the smallest gap
(absolute and relative to the smaller radius), and the solid fraction of each layer along z. The solid fraction of
the whole box is physics.packing_density.

Pairs come from a scipy.spatial.cKDTree; passes over pair lists run in blocks of PAIR_BLOCK pairs.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree


__all__ = ["pairs_within_contact", "min_gap", "min_relative_gap", "layer_densities", "pair_blocks", "pair_dist2",
           "PAIR_BLOCK"]


# Pairs per block in the passes over the pair lists: block temporaries stay in the cache and are reused by the
# allocator instead of being faulted in afresh (a 1e6-sphere list holds ~1.4e7 pairs).
PAIR_BLOCK = 1 << 16


def pair_blocks(n_pairs):
    """Start indices of the blocks of PAIR_BLOCK pairs."""
    return range(0, n_pairs, PAIR_BLOCK)


def pair_dist2(P, i, j):
    """Squared centre distances |x_j - x_i|^2 of the index pairs (i, j); P is (3, N)."""
    dx = P[0].take(j) - P[0].take(i)
    d2 = dx * dx
    dx = P[1].take(j) - P[1].take(i)
    d2 += dx * dx
    dx = P[2].take(j) - P[2].take(i)
    d2 += dx * dx
    return d2


def pairs_within_contact(tree: cKDTree, positions, radii, margin=0.0):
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


# First try of min_relative_gap: every pair with a relative gap below this is within 2 r_max (1 + it)
FIRST_GAP_PROBE = 0.05


def min_relative_gap(positions, radii) -> float:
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
    for a in pair_blocks(len(i)):
        ii, jj = i[a:a + PAIR_BLOCK], j[a:a + PAIR_BLOCK]
        ri, rj = r.take(ii), r.take(jj)
        rel = (np.sqrt(pair_dist2(P, ii, jj)) - ri - rj) / np.minimum(ri, rj)
        best = min(best, float(rel.min()))
    if best < FIRST_GAP_PROBE:
        return best
    d_nn, k_nn = tree.query(p, k=2)
    rel_nn = (d_nn[:, 1] - r - r[k_nn[:, 1]]) / np.minimum(r, r[k_nn[:, 1]])
    upper = float(rel_nn.min())
    i, j, d = pairs_within_contact(tree, p, r, margin=max(upper, 0.0))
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
