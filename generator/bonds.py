"""Fragmentation: bonds between neighbouring particles (Section 4.2, Eqs. 5, 9, 19, 20).

Between compaction and stabilisation the compacted state (positions, radii) is read and every pair
with ``|x_ij| < alpha (R_i + R_j)`` (Eq. 5 with h_ij > 0, ``alpha = overlap_factor_alpha >= 1``) is bonded
by a bilateral spring whose stiffness is the contact stiffness k_n of Eq. (9) for that pair.

Rest length conventions (the paper is ambiguous, see docs/readings.md):

- ``"current"``: r0 = |x_ij| at bonding, the bond is stress-free when created (YADE CPM, PFC parallel
  bonds, LAMMPS BPM). Only the residual contact overlaps (if contacts are kept) load the body.
- ``"contact"``: r0 = R_i + R_j, the literal Eq. (19): a bond longer than R_i + R_j starts in tension,
  a bond shorter than that (an overlapping contact) starts in compression.

LIGGGHTS ``bond_style harmonic`` has energy K (r - r0)^2, force 2 K (r - r0); a spring of stiffness k_n
therefore needs K = k_n / 2 (``BondSet.harmonic_K``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from demspec.generator.physics import normal_stiffness  # Eq. (9)

REST_LENGTH_CONVENTIONS = ("current", "contact")

__all__ = [
    "BondSet",
    "REST_LENGTH_CONVENTIONS",
    "find_bond_pairs",
    "build_bonds",
    "coordination_number",
    "bond_report",
    "write_bonds_csv",
    "bond_strength_limits",
    "overlap_at_bonding",
    "stored_force_over_strength",
]


@dataclass
class BondSet:
    """Bonds of a fragmented specimen, one row per bond.

    pairs:       (M, 2) int, 0-based particle indices, i < j, rows sorted lexicographically
    distance:    (M,) m, |x_ij| at bonding
    rest_length: (M,) m, rest length r0 of the bond spring
    stiffness:   (M,) N/m, k_n of Eq. (9) for the pair (force = k_n (r - r0))
    """

    pairs: np.ndarray
    distance: np.ndarray
    rest_length: np.ndarray
    stiffness: np.ndarray

    @property
    def n_bonds(self) -> int:
        return int(self.pairs.shape[0])

    @property
    def harmonic_K(self) -> np.ndarray:
        """LIGGGHTS/LAMMPS ``bond_style harmonic`` K (energy K (r - r0)^2): K = k_n / 2, N/m."""
        return self.stiffness / 2.0


def _check_state(positions, radii) -> tuple[np.ndarray, np.ndarray]:
    x = np.asarray(positions, dtype=float)
    r = np.asarray(radii, dtype=float)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {x.shape}")
    if r.shape != (x.shape[0],):
        raise ValueError(f"radii must have shape ({x.shape[0]},), got {r.shape}")
    if x.shape[0] and (not np.all(np.isfinite(x)) or not np.all(np.isfinite(r)) or np.any(r <= 0)):
        raise ValueError("positions must be finite and radii finite and > 0")
    return x, r


def find_bond_pairs(positions, radii, overlap_factor_alpha) -> tuple[np.ndarray, np.ndarray]:
    """All pairs with |x_ij| < alpha (R_i + R_j).

    Returns ``(pairs, distance)``: pairs (M, 2) int64, 0-based, i < j, rows sorted lexicographically;
    distance (M,) the centre distances |x_ij|. The neighbour search is a cKDTree ball query with the
    largest possible cutoff alpha * 2 * R_max, then a vectorised per-pair filter on alpha (R_i + R_j).
    """
    x, r = _check_state(positions, radii)
    alpha = float(overlap_factor_alpha)
    if not np.isfinite(alpha) or alpha < 1.0:
        raise ValueError(f"overlap_factor_alpha must be >= 1, got {overlap_factor_alpha!r}")
    if x.shape[0] < 2:
        return np.empty((0, 2), dtype=np.int64), np.empty(0)
    cutoff = alpha * 2.0 * float(r.max())
    tree = cKDTree(x)
    # a hair above the cutoff so that rounding in the tree never drops a pair the exact filter keeps
    cand = tree.query_pairs(r=cutoff * (1.0 + 1e-12), output_type="ndarray").astype(np.int64, copy=False)
    if cand.size == 0:
        return np.empty((0, 2), dtype=np.int64), np.empty(0)
    cand.sort(axis=1)  # i < j
    d = np.linalg.norm(x[cand[:, 1]] - x[cand[:, 0]], axis=1)
    keep = d < alpha * (r[cand[:, 0]] + r[cand[:, 1]])
    pairs, d = cand[keep], d[keep]
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))
    return np.ascontiguousarray(pairs[order]), d[order]


def build_bonds(
    positions,
    radii,
    overlap_factor_alpha,
    youngs_modulus,
    poisson_ratio,
    rest_length: str = "current",
) -> BondSet:
    """Bond every pair closer than alpha (R_i + R_j); stiffness k_n of Eq. (9), rest length per convention.

    rest_length: ``"current"`` (r0 = |x_ij| at bonding, stress-free) or ``"contact"`` (r0 = R_i + R_j, Eq. 19).
    """
    if rest_length not in REST_LENGTH_CONVENTIONS:
        raise ValueError(f"rest_length must be one of {REST_LENGTH_CONVENTIONS}, got {rest_length!r}")
    if not (youngs_modulus > 0):
        raise ValueError(f"youngs_modulus must be > 0, got {youngs_modulus!r}")
    if not (-1.0 < poisson_ratio < 0.5):
        raise ValueError(f"poisson_ratio must be in (-1, 0.5), got {poisson_ratio!r}")
    _, r = _check_state(positions, radii)
    pairs, d = find_bond_pairs(positions, radii, overlap_factor_alpha)
    ri, rj = r[pairs[:, 0]], r[pairs[:, 1]]
    reduced = ri * rj / (ri + rj)
    k_n = normal_stiffness(youngs_modulus, poisson_ratio, reduced)  # Eq. (9)
    r0 = d.copy() if rest_length == "current" else ri + rj
    return BondSet(pairs=pairs, distance=d, rest_length=r0, stiffness=np.asarray(k_n, dtype=float))


def coordination_number(n_particles, pairs) -> float:
    """Mean coordination number Z = 2 M / N of M pairs (bonds or contacts) among N particles."""
    n = int(n_particles)
    if n <= 0:
        raise ValueError(f"n_particles must be > 0, got {n_particles!r}")
    m = int(np.asarray(pairs).reshape(-1, 2).shape[0])
    return 2.0 * m / n


def bond_report(bonds: BondSet, positions, radii, n_contacts_before, contact_scale: float = 1.0) -> dict:
    """Summary of a fragmentation for fragmentation.json.

    z_before from the engine's contact count before fragmentation (each pair once), z_after = 2 M / N
    from the bonds; bonds per particle (mean, min, max); longest bond and rest length; isolated particles
    (no bond); the initial bond strain (r - r0) / r0 range (zero for ``current``); how many bonds
    were overlapping contacts (|x_ij| < R_i + R_j) when bonded. contact_scale: the contacts' k_n over the bonds'
    (E / E_b, fragmentation.bond_youngs_modulus), for the contact force of overlap_at_bonding.
    """
    x, r = _check_state(positions, radii)
    n = x.shape[0]
    per = np.bincount(bonds.pairs.ravel(), minlength=n) if n else np.zeros(0, dtype=int)
    m = bonds.n_bonds
    if m:
        sum_r = r[bonds.pairs[:, 0]] + r[bonds.pairs[:, 1]]
        strain = (bonds.distance - bonds.rest_length) / bonds.rest_length
        ratio = bonds.distance / sum_r
    report = {
        "n_particles": int(n),
        "n_contacts_before": int(n_contacts_before),
        "z_before": coordination_number(n, np.empty((int(n_contacts_before), 2))) if n else 0.0,
        "z_after": coordination_number(n, bonds.pairs) if n else 0.0,
        "n_bonds": int(m),
        "bonds_per_particle": {
            "mean": float(per.mean()) if n else 0.0,
            "min": int(per.min()) if n else 0,
            "max": int(per.max()) if n else 0,
        },
        "n_isolated": int(np.count_nonzero(per == 0)),
        "longest_bond_m": float(bonds.distance.max()) if m else 0.0,
        "longest_rest_length_m": float(bonds.rest_length.max()) if m else 0.0,
        "max_distance_over_sum_radii": float(ratio.max()) if m else 0.0,
        "n_bonds_overlapping_at_bonding": int(np.count_nonzero(ratio < 1.0)) if m else 0,
        "overlap_at_bonding": overlap_at_bonding(bonds, r, contact_scale) if m else None,
        "initial_bond_strain": {
            "min": float(strain.min()) if m else 0.0,
            "max": float(strain.max()) if m else 0.0,
        },
        "stiffness_N_per_m": {
            "min": float(bonds.stiffness.min()) if m else 0.0,
            "max": float(bonds.stiffness.max()) if m else 0.0,
        },
    }
    return report


def overlap_at_bonding(bonds: BondSet, radii, contact_scale: float = 1.0) -> dict:
    """The compaction's overlaps that the bonds take over: delta_0 = max(0, R_i + R_j - |x_ij|) [m] of each bonded
    pair, as a fraction of R_i + R_j, and the Hooke contact force it carried, F_0 = k_n delta_0 [N] (Eq. 9's k_n,
    the bond's normal stiffness). Stress-free bonds (rest length "current", contacts excluded) forget F_0; a pair
    whose bond breaks gets its contact back at delta_0, so F_0 is what a break releases at once."""
    r = np.asarray(radii, float)
    sum_r = r[bonds.pairs[:, 0]] + r[bonds.pairs[:, 1]]
    delta = np.maximum(sum_r - bonds.distance, 0.0)
    force = contact_scale * bonds.stiffness * delta       # the contact's k_n = (E / E_b) x the bond's (Eq. 9)
    over = delta > 0
    if not over.any():
        return {"n": 0, "median_fraction": 0.0, "max_fraction": 0.0, "median_force_N": 0.0, "max_force_N": 0.0}
    frac = delta[over] / sum_r[over]
    return {"n": int(over.sum()), "median_fraction": float(np.median(frac)), "max_fraction": float(frac.max()),
            "median_force_N": float(np.median(force[over])), "max_force_N": float(force[over].max())}


def stored_force_over_strength(bonds: BondSet, radii, tensile_strength: float, shear_strength: float,
                               radius_ratio: float, contact_scale: float = 1.0) -> dict:
    """F_0 / f_rc over the overlapping bonds (F_0 of overlap_at_bonding with its contact_scale, f_rc = sigma_t A of
    bond_strength_limits): above 1, a break gives the pair more contact force than the bond could ever hold."""
    r = np.asarray(radii, float)
    ri, rj = r[bonds.pairs[:, 0]], r[bonds.pairs[:, 1]]
    delta = np.maximum(ri + rj - bonds.distance, 0.0)
    over = delta > 0
    if not over.any():
        return {"median": 0.0, "max": 0.0, "n_above_1": 0}
    f_rc = bond_strength_limits(ri[over], rj[over], tensile_strength, shear_strength, radius_ratio)["f_rc"]
    q = contact_scale * bonds.stiffness[over] * delta[over] / f_rc
    return {"median": float(np.median(q)), "max": float(q.max()), "n_above_1": int(np.count_nonzero(q > 1.0))}


def write_bonds_csv(bonds: BondSet, path) -> None:
    """bonds.csv: i_id,j_id (1-based atom ids),distance_m,rest_length_m,stiffness_N_per_m,harmonic_K_N_per_m."""
    path = Path(path)
    header = "i_id,j_id,distance_m,rest_length_m,stiffness_N_per_m,harmonic_K_N_per_m"
    ids = bonds.pairs.astype(np.int64).reshape(-1, 2) + 1
    table = np.column_stack(
        [ids.astype(float), bonds.distance, bonds.rest_length, bonds.stiffness, bonds.harmonic_K]
    ).reshape(-1, 6)
    with path.open("w", newline="\n") as fh:
        np.savetxt(fh, table, fmt=["%d", "%d", "%.17g", "%.17g", "%.17g", "%.17g"], delimiter=",",
                   header=header, comments="")


def bond_strength_limits(radius_i, radius_j, tensile_strength: float, shear_strength: float,
                         radius_ratio: float) -> dict[str, np.ndarray]:
    """The breaking limits of bpm/rotational bonds from the strengths of their cross-section (SI).

    A bond is a disc of radius r_b (PFC's radius multiplier lambda = fragmentation.bond_radius_ratio):
      r_b    = lambda min(R_i, R_j)        [m]
      A      = pi r_b^2                    [m^2]
      I      = pi r_b^4 / 4                [m^4]   second moment of area (bending)
      J      = pi r_b^4 / 2                [m^4]   polar moment (twisting)
      f_rc   = sigma_t A                   [N]     tensile force limit    (sigma_t = fragmentation.bond_tensile_strength)
      f_sc   = tau_s A                     [N]     shear force limit      (tau_s = fragmentation.bond_shear_strength)
      tau_bc = sigma_t I / r_b             [N m]   bending moment limit   (edge stress M r_b / I = sigma_t)
      tau_tc = tau_s J / r_b               [N m]   twisting moment limit  (edge stress T r_b / J = tau_s)
    LAMMPS breaks a bond when F_r/f_rc + |F_s|/f_sc + |T_b|/tau_bc + |T_t|/tau_tc >= 1 (F_r signed: tension > 0).
    Returns {"r_b", "A", "I", "J", "f_rc", "f_sc", "tau_bc", "tau_tc"}, arrays over the bonds.
    """
    r_b = float(radius_ratio) * np.minimum(np.asarray(radius_i, float), np.asarray(radius_j, float))
    area = np.pi * r_b ** 2
    second = np.pi * r_b ** 4 / 4.0
    polar = np.pi * r_b ** 4 / 2.0
    return {"r_b": r_b, "A": area, "I": second, "J": polar,
            "f_rc": tensile_strength * area, "f_sc": shear_strength * area,
            "tau_bc": tensile_strength * second / r_b, "tau_tc": shear_strength * polar / r_b}
