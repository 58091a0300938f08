"""The overlap relaxation of the jiang packing: FIRE minimisation of a soft-sphere overlap energy until every pair
is gap-separated (``relax_overlaps``), over two-level Verlet lists (``_PairLists``). Lengths in metres; arrays of
centres are (3, N) so that each coordinate is contiguous.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from demspec.generator.measures import PAIR_BLOCK, pair_blocks, pair_dist2


__all__ = ["relax_overlaps", "RelaxationStalled"]


class RelaxationStalled(Exception):
    """The relaxation stopped short of the gap rule (a stall or max_iter): args = (positions (N, 3), iterations,
    outer list builds, pairs still closer than the gap)."""


# Verlet lists of relax_overlaps, in units of the mean radius: the outer list (from a cKDTree) has a skin of 2, the
# inner list (filtered from the outer one, used by every force evaluation) a skin of 0.5. The skins set only the
# speed, not the result (each list is a superset of the pairs the forces need, so the trajectory is the same bit
# for bit): these keep the outer rebuilds rare (4 in 135 sweeps for 1e6 spheres) while the force pass stays
# short (bench/bench_packing.py measures them at 1e5 and 1e6 spheres).
OUTER_SKIN = 2.0
INNER_SKIN = 0.5
# Spheres that moved more than (outer - inner skin) / 2 since the outer list was built get their pairs from a
# cKDTree ball query instead; past this fraction of all spheres the outer list is rebuilt.
MAX_MOVER_FRACTION = 0.01


def _pairs_below(P, i, j, cut2, exclude=None):
    """The pairs (i, j) with d_ij^2 < cut2, block by block, optionally without the pairs that have an end in the
    boolean mask ``exclude``. cut2 is an array (one value per pair) or a function of the block's (i, j) that
    returns it. P and cut2 may be float32 (half the memory traffic) when cut2 carries a margin above float32
    round-off: the result is then a superset, which is all a Verlet list needs."""
    keep_i, keep_j = [np.empty(0, np.intp)], [np.empty(0, np.intp)]
    for a in pair_blocks(len(i)):
        ii, jj = i[a:a + PAIR_BLOCK], j[a:a + PAIR_BLOCK]
        c2 = cut2(ii, jj) if callable(cut2) else cut2[a:a + PAIR_BLOCK]
        keep = pair_dist2(P, ii, jj) < c2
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
        for a in pair_blocks(len(i)):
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
        for a in pair_blocks(len(i)):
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
        for a in pair_blocks(len(I)):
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


def relax_overlaps(pos, radii, box, gap, push, max_iter, stall_window):
    """Remove every overlap: minimise E = 1/2 sum_pairs max(0, s_ij - d_ij)^2 with s_ij = r_i + r_j +
    push * min(r_i, r_j) (a soft-sphere overlap energy, as in the jamming protocol of O'Hern, Silbert, Liu &
    Nagel 2003, Phys. Rev. E 68, 011306) by FIRE (Bitzek, Koskinen, Gaehler, Moseler & Gumbsch 2006, Phys. Rev.
    Lett. 97, 170201: N_min 5, f_inc 1.1, f_dec 0.5, alpha_start 0.1, f_alpha 0.99; unit masses, unit
    stiffness, dt_max 0.5), walls by projection (centres clipped to [r (1 + gap), L - r (1 + gap)]).
    Stops as soon as every pair has d_ij >= r_i + r_j + gap min(r_i, r_j) (push > gap leaves slack so it does).
    Neighbours: ``_PairLists`` (two-level Verlet lists); the inner list is rebuilt when a centre has moved more
    than its skin / 2. Arrays are (3, N) so each coordinate is contiguous, updated in place (no temporaries of
    N or pair size per sweep). Returns ((N, 3) positions, iterations, outer list builds); raises RelaxationStalled on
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
            raise RelaxationStalled(P.T.copy(), it, lists.builds, bad)
        if it % stall_window == 0:
            history.append(bad)
            if len(history) >= 3 and history[-1] > 0.9 * history[-3]:
                raise RelaxationStalled(P.T.copy(), it, lists.builds, bad)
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
