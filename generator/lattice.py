"""The lattice packing: one sphere at the centre of each occupied cell of an nx x ny x nz grid that fills the box
(Maknickas et al. 2008, Section 3, Fig. 2a: "particles are embedded into the centres of cells ... part of the cells
remain empty"); packing.fill_order chooses which cells are occupied.
"""
from __future__ import annotations

import numpy as np

from demspec.generator import physics
from demspec.generator.measures import min_gap
from demspec.generator.packing_types import DEFAULT_SEED, FILL_ORDERS, Packing, PackingError, checked_box, \
    size_report


__all__ = ["lattice_packing"]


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
    b = checked_box(box)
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
            "packing_density": physics.packing_density(radii, b[0] * b[1] * b[2]), **size_report(radii),
            "min_gap": min_gap(pos, radii) if n > 1 else None,
            "honoured": ["n_particles"]}
    if fill_order == "random":
        info["seed"] = int(seed)
    return Packing(pos, radii, info)
