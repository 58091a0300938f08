"""Loose particles: the particles of a bonded body that its bonds do not hold rigidly.

A particle held by central bonds alone (bond_model = "central": springs that carry only a normal force) is fixed
to a rigid neighbourhood when it has at least 3 bonds whose directions span 3D: 3 non-coplanar bars fix a point.
With fewer, or with bonds that lie in one plane (or along one line), it is a mechanism and swings freely: at the
surface of a specimen bonded with alpha near 1 such particles drift out of the faces and spoil a bounding-box
distortion, or stick out of an end and take the end wall's first strain.

Criterion (span): the bond directions n_k (unit vectors to held neighbours) span 3D when the smallest eigenvalue
of the bond fabric sum_k n_k n_k^T [-] is at least sin^2(SPAN_ANGLE_DEG): in the weakest direction d the bonds
project at least as much as one bond tilted SPAN_ANGLE_DEG out of the plane normal to d, i.e.
sum_k (n_k . d)^2 >= sin^2(theta_min) for every unit d.

Rotational bonds (bond_model = "rotational") carry force and moment: one bond holds a particle. There, and first
for both models, only the largest connected body counts: particles with no bond, and fragments not connected to
the largest component, are loose.

The held set is found by pruning: remove the loose particles, recount their neighbours' bonds to held particles
only, and repeat until nothing changes (a particle bonded only to loose ones is loose too).

Minimal supports: a particle held by exactly 3 bonds is a minimal support. Two of them bonded to each other can
hold each other in the count above while the pair, 6 degrees of freedom on 5 bars, swings (measured on the issue's
check scenario: such particles moved 2-5 mm in a stabilisation). So a particle with exactly 3 bonds to held
particles is held only when its bonds to held particles that are not minimal supports still number 3 and span
3D; the pruning repeats with this rule too.
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

SPAN_ANGLE_DEG = 10.0          # theta_min of the span criterion [deg]
MIN_CENTRAL_BONDS = 3          # bars needed to fix a point in 3D


def largest_component(n_particles: int, pairs) -> np.ndarray:
    """Boolean mask of the particles in the largest connected component of the bond graph (size ties: lowest id)."""
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if n_particles == 0:
        return np.zeros(0, dtype=bool)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n_particles, n_particles))
    _, labels = connected_components(graph, directed=False)
    sizes = np.bincount(labels)
    mask = labels == int(np.argmax(sizes))
    if sizes.max() == 1:                      # no bonds at all: nothing is held
        mask[:] = False
    return mask


def _fabric_min_eigenvalue(n_particles: int, pairs: np.ndarray, units: np.ndarray) -> np.ndarray:
    """Per particle, the smallest eigenvalue of sum_k n_k n_k^T over its bonds (pairs, with unit vectors units)."""
    outer = units[:, :, None] * units[:, None, :]
    fabric = np.zeros((n_particles, 3, 3))
    np.add.at(fabric, pairs[:, 0], outer)
    np.add.at(fabric, pairs[:, 1], outer)
    return np.linalg.eigvalsh(fabric)[:, 0]


def held_particles(positions, pairs, bond_model: str = "central") -> np.ndarray:
    """Boolean mask (N,): True where the bonds hold the particle rigidly to the body (see the module docstring).

    positions: (N, 3) m, the state the bonds were made in; pairs: (M, 2) 0-based indices of the bonded pairs.
    """
    x = np.asarray(positions, dtype=float).reshape(-1, 3)
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    n = len(x)
    held = largest_component(n, pairs)
    if bond_model == "rotational" or not held.any():
        return held
    d = x[pairs[:, 1]] - x[pairs[:, 0]]
    length = np.linalg.norm(d, axis=1)
    units = d / np.where(length > 0, length, 1.0)[:, None]
    floor = np.sin(np.radians(SPAN_ANGLE_DEG)) ** 2
    while True:
        live = held[pairs[:, 0]] & held[pairs[:, 1]]
        count = np.bincount(pairs[live].ravel(), minlength=n)
        span = _fabric_min_eigenvalue(n, pairs[live], units[live])
        loose = held & ((count < MIN_CENTRAL_BONDS) | (span < floor))
        minimal = held & ~loose & (count == MIN_CENTRAL_BONDS)
        if minimal.any():
            # a minimal support may not lean on another one: recount its bonds to held, non-minimal particles
            firm = held & ~minimal
            own = live & ((minimal[pairs[:, 0]] & firm[pairs[:, 1]]) | (minimal[pairs[:, 1]] & firm[pairs[:, 0]]))
            count_firm = np.bincount(pairs[own].ravel(), minlength=n)
            span_firm = _fabric_min_eigenvalue(n, pairs[own], units[own])
            loose |= minimal & ((count_firm < MIN_CENTRAL_BONDS) | (span_firm < floor))
        if not loose.any():
            return held
        held &= ~loose


def loose_report(positions, radii, pairs, bond_model: str = "central", box=None) -> dict:
    """What fragmentation.json says of the loose particles: how many, their ids (1-based) and where they are
    (on which face of the body's bounding box, within one largest diameter of it, or inside)."""
    x = np.asarray(positions, dtype=float).reshape(-1, 3)
    r = np.asarray(radii, dtype=float)
    held = held_particles(x, pairs, bond_model)
    loose = np.flatnonzero(~held)
    report = {"n_loose": int(len(loose)), "n_held": int(held.sum()), "criterion":
              ("largest bonded component" if bond_model == "rotational" else
               f"largest bonded component, >= {MIN_CENTRAL_BONDS} bonds to held particles spanning 3D "
               f"(fabric eigenvalue >= sin^2 {SPAN_ANGLE_DEG:g} deg), a 3-bond particle on non-minimal neighbours"),
              "ids": [int(i) + 1 for i in loose[:1000]]}
    if held.any() and len(loose):
        lo = (x[held] - r[held, None]).min(axis=0)
        hi = (x[held] + r[held, None]).max(axis=0)
        band = 2.0 * float(r.max())
        where = {}
        for i in loose:
            faces = [f"{a}{side}" for k, a in enumerate("xyz")
                     for side, near in (("lo", x[i, k] - lo[k] < band), ("hi", hi[k] - x[i, k] < band)) if near]
            for f in faces or ["interior"]:
                where[f] = where.get(f, 0) + 1
        report["where"] = dict(sorted(where.items()))
    return report


def protruding(positions, radii, candidates, body_lo, body_hi, axes: str) -> np.ndarray:
    """Of the `candidates` (0-based indices, the loose particles), those whose surface reaches beyond the held
    body's extent [body_lo, body_hi] (m) along one of `axes` ("z", "xyz"): where a loading stage's walls start, a
    wall would cut through them. LIGGGHTS 3.8's mesh walls act on every particle whatever the fix's group (measured:
    a loose particle 1.5 mm inside the start plane was shot off at 470 m/s in 20 steps, 31 J in a body that held
    4e-4 J), so the loading stages leave them out (runner.stages). Returns the sorted indices."""
    x, r = np.asarray(positions, float), np.asarray(radii, float)
    idx = np.asarray(sorted(int(i) for i in candidates), dtype=np.int64)
    if not idx.size:
        return idx
    cols = ["xyz".index(a) for a in axes]
    lo, hi = np.asarray(body_lo, float)[cols], np.asarray(body_hi, float)[cols]
    out = ((x[idx][:, cols] - r[idx, None]) < lo) | ((x[idx][:, cols] + r[idx, None]) > hi)
    return idx[out.any(axis=1)]
