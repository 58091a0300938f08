"""The jiang packing: polydisperse, strictly contact-free, with layered density targets after the under-compaction
method (UCM) of Jiang, Konrad & Leroueil (2003), "An efficient technique for generating homogeneous specimens for
DEM studies", Computers and Geotechnics 30(7), 579-597, used by Maknickas et al. (2008, Section 3). See
``jiang_packing`` for the algorithm and ``layer_targets`` for the meaning of the under-compaction profile. The size
laws are generator/sizes.py, the overlap relaxation generator/relaxation.py. Lengths in metres.
"""
from __future__ import annotations

import math
import time

import numpy as np
from scipy.spatial import cKDTree

from demspec.generator import physics
from demspec.generator.measures import layer_densities, min_relative_gap, pairs_within_contact
from demspec.generator.packing_types import (DEFAULT_SEED, PROFILES, SIZE_BASES, SIZE_LAWS, Packing, PackingError,
                                             checked_box, size_report)
from demspec.generator.relaxation import RelaxationStalled, relax_overlaps
from demspec.generator.sizes import draw_radii, size_std_for_count


__all__ = ["jiang_packing", "layer_targets", "KEPLER_DENSITY"]


# Largest density accepted before trying: pi/sqrt(18), Kepler's bound for equal spheres (Hales 2005). Contact-free
# random packings stall far below it (see jiang_packing); above it the attempt is refused at once.
KEPLER_DENSITY = math.pi / math.sqrt(18.0)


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


def _contact_free_subset(p, r, gap):
    """Greedy: drop the smaller sphere of every pair closer than the gap rule (pairs in order of overlap, largest
    first) until none is left; returns the kept mask. Used only to report what was reachable."""
    keep = np.ones(len(r), bool)
    tree = cKDTree(p)
    i, j, d = pairs_within_contact(tree, p, r, margin=gap)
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
    i, j, d = pairs_within_contact(tree, p, r, margin=gap)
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
    both are honoured: the law's spread is solved for (``sizes.size_std_for_count``) and the N radii are drawn stratified,
    so the density is met to ~1e-4. ``size_basis`` = "number" | "mass" says whether the law is by number or by mass
    (``sizes.number_density_of_radius``).

    1. Sizes: one seeded stream (numpy default_rng(seed)) of radii from the size law (``sizes.draw_radii``: truncated
       normal, mean (r_min + r_max)/2, sd size_std or (r_max - r_min)/6). For a target density the stream is cut
       where its cumulative volume is closest to D_target V_box; for n_particles it has N radii.
    2. Layers: the box is cut into n_layers equal slabs along z; layer i gets the target D_i of ``layer_targets``
       (Ladd's linear under-compaction rule or uniform, normalised to average D_target). The stream is split in
       order: layer i takes the radii whose cumulative volume reaches sum_{k <= i} D_k V_layer (closest cut).
    3. Initial centres: within its slab each layer's spheres get stratified random centres (one per cell of a
       near-cubic grid of at least as many cells), inside the walls by r (1 + gap). They overlap.
    4. Relaxation (``relaxation.relax_overlaps``): FIRE minimisation of the soft overlap energy of all spheres together, pushing to a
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
    b = checked_box(box)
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
        radii = draw_radii(rng, n_req, size_law, radius_min, radius_max, sigma, size_basis, stratified=True)
        d_target = physics.packing_density(radii, box_volume)
        honoured = "n_particles+target_density"
    elif n_req > 0:
        radii = draw_radii(rng, n_req, size_law, radius_min, radius_max, sigma, size_basis)
        d_target = physics.packing_density(radii, box_volume)
        honoured = "n_particles"
    else:
        d_target = d_req
        v_mean = float(np.mean(physics.sphere_volume(draw_radii(np.random.default_rng(seed), 4096, size_law, radius_min,
                                                          radius_max, sigma, size_basis))))
        chunk = max(1024, int(1.05 * d_req * box_volume / v_mean) + 64)
        parts, total = [], 0.0
        while total < d_req * box_volume:
            x = draw_radii(rng, chunk, size_law, radius_min, radius_max, sigma, size_basis)
            parts.append(x)
            total += float(physics.sphere_volume(x).sum())
        radii = np.concatenate(parts)
        cum = np.cumsum(physics.sphere_volume(radii))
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
    cum = np.cumsum(physics.sphere_volume(radii))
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
        pos, iterations, builds = relax_overlaps(pos, radii, b, gap, push, max_iter=max_iter, stall_window=400)
    except RelaxationStalled as exc:
        p_fail, iterations, builds, bad = exc.args
        keep = _contact_free_subset(p_fail, radii, gap)
        dropped = physics.packing_density(radii[keep], b[0] * b[1] * b[2])
        lam = _shrink_factor(p_fail, radii, gap)
        shrunk = lam ** 3 * d_target
        best = (f"{shrunk:.4f} with every radius scaled by {lam:.4f}" if shrunk >= dropped else
                f"{dropped:.4f} by dropping {n - int(keep.sum())} of {n} spheres")
        key = f"packing.target_density = {d_req:g}" if honoured == "target_density" else \
            f"packing.n_particles = {n_req} (density {d_target:.4f})"
        raise PackingError(f"{key}: not reachable contact-free (gap {gap:g} r_min) in this box: after {iterations} "
                           f"relaxation sweeps {bad} pairs are still closer than the gap; the best contact-free "
                           f"density reached is {best}") from None

    rel_gap = min_relative_gap(pos, radii)
    wall = np.min(np.concatenate([pos - radii[:, None], b[None, :] - pos - radii[:, None]], axis=1) / radii[:, None])
    if rel_gap < gap or wall < gap:  # the relaxation stops only when it holds; this guards the guarantee
        raise PackingError(f"packing.gap = {gap:g}: internal check failed (min pair gap {rel_gap:g}, "
                           f"wall gap {wall:g} radii)")
    reached = layer_densities(pos, radii, b, n_layers)
    counts = [int(bounds[i + 1] - bounds[i]) for i in range(n_layers)]
    layers = [{"layer": i + 1, "z_min": float(edges[i]), "z_max": float(edges[i + 1]),
               "undercompaction": u_i[i], "target_density": d_i[i], "density": reached[i], "n_particles": counts[i]}
              for i in range(n_layers)]
    density = physics.packing_density(radii, b[0] * b[1] * b[2])
    info = {
        "kind": "jiang",
        "algorithm": "layered size stream + stratified centres + FIRE overlap relaxation (Jiang et al. 2003 layers)",
        "n_particles": n,
        "packing_density": density,
        "target_density": float(d_target),
        "honoured": honoured.split("+"),
        "requested": {"n_particles": n_req, "target_density": d_req},
        **size_report(radii),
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
