"""Engine data files (LAMMPS/LIGGGHTS `read_data` format), atoms and optional bonds. SI units.

The atom type of a particle is its size class (generator.physics.size_classes); the last type is the walls'.
Floats are written with 17 significant digits, so a file read back reproduces the state exactly.

    write_granular_data   LIGGGHTS/LAMMPS `atom_style granular`/`sphere`, no bonds (compaction)
    write_bonded_data     LIGGGHTS `hybrid granular molecular` + harmonic bonds (bonded stages)
    write_bpm_data        LAMMPS `bpm/sphere` + bpm/spring bonds, or bpm/rotational bonds (fragmentation.bond_model)
    rotational_bond_coefficients   the 12 bpm/rotational coefficients of each bond from Eq. (7)-(10)
    write_specimen_data   the bonded file for the scenario's engine
"""
from __future__ import annotations

from pathlib import Path

import numpy as np


def _g(v) -> str:
    return f"{float(v):.17g}"


def _header(title: str, counts: list[str], box_lo, box_hi) -> list[str]:
    lines = [f"# {title}", ""] + counts + [""]
    lines += [f"{_g(lo)} {_g(hi)} {axis}lo {axis}hi" for axis, lo, hi in zip("xyz", box_lo, box_hi)]
    return lines


def _ids(ids, n: int) -> list[int]:
    """The atom id of each row: 1..n, or the given ids (rows left out keep the others' ids: atom_modify map array)."""
    return list(range(1, n + 1)) if ids is None else [int(i) for i in ids]


def _velocity_lines(velocities, ids=None) -> list[str]:
    """Velocities section: `id vx vy vz omegax omegay omegaz`."""
    if velocities is None:
        return []
    velocities = np.asarray(velocities, float)
    return ["", "Velocities", ""] + [f"{a} " + " ".join(_g(c) for c in v[:6])
                                     for a, v in zip(_ids(ids, len(velocities)), velocities)]


def _bond_lines(pairs, bond_types, ids=None) -> list[str]:
    if not len(pairs):
        return []
    atom = _ids(ids, int(np.max(pairs)) + 1)
    return ["", "Bonds", ""] + [f"{b + 1} {int(t)} {atom[i]} {atom[j]}"
                                for b, ((i, j), t) in enumerate(zip(pairs, bond_types))]


def write_granular_data(path: Path, positions, radii, types, density: float, box_lo, box_hi, n_types: int,
                        title: str = "demspec packing", velocities=None) -> None:
    """`atom_style granular` data file: Atoms lines `id type diameter density x y z` (LIGGGHTS order)."""
    positions, radii = np.asarray(positions, float), np.asarray(radii, float)
    lines = _header(title, [f"{len(radii)} atoms", f"{n_types} atom types"], box_lo, box_hi)
    lines += ["", "Atoms", ""]
    lines += [f"{i + 1} {int(t)} {_g(2 * r)} {_g(density)} {_g(x[0])} {_g(x[1])} {_g(x[2])}"
              for i, (x, r, t) in enumerate(zip(positions, radii, types))]
    lines += _velocity_lines(velocities)
    Path(path).write_text("\n".join(lines) + "\n")


def write_bonded_data(path: Path, positions, radii, types, density: float, box_lo, box_hi, n_types: int,
                      pairs, harmonic_k, rest_length, velocities=None, molecule: int = 1,
                      title: str = "demspec bonded specimen", ids=None) -> None:
    """`atom_style hybrid granular molecular` data file with one bond type per bond (bond_style harmonic).

    Atoms lines: `id type x y z diameter density molecule` (the hybrid style's order, checked in LIGGGHTS 3.8.0).
    Bond Coeffs: `type K r0` with K = k_n/2 (harmonic energy K (r - r0)^2). All particles share one molecule id, so
    `neigh_modify exclude molecule all` can switch off the contacts inside the body.
    """
    positions, radii = np.asarray(positions, float), np.asarray(radii, float)
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    m = len(pairs)
    lines = _header(title, [f"{len(radii)} atoms", f"{m} bonds", f"{n_types} atom types", f"{max(m, 1)} bond types"],
                    box_lo, box_hi)
    lines += ["", "Atoms", ""]
    lines += [f"{a} {int(t)} {_g(x[0])} {_g(x[1])} {_g(x[2])} {_g(2 * r)} {_g(density)} {molecule}"
              for a, x, r, t in zip(_ids(ids, len(radii)), positions, radii, types)]
    lines += _velocity_lines(velocities, ids)
    lines += ["", "Bond Coeffs", ""]
    lines += [f"{b + 1} {_g(k)} {_g(r0)}" for b, (k, r0) in enumerate(zip(harmonic_k, rest_length))] or ["1 0 1"]
    lines += _bond_lines(pairs, np.arange(1, m + 1), ids)
    Path(path).write_text("\n".join(lines) + "\n")


ROTATIONAL_COEFFICIENTS = ("k_r", "k_s", "k_t", "k_b", "f_rc", "f_sc", "tau_tc", "tau_bc",
                           "gamma_n", "gamma_s", "gamma_r", "gamma_t")   # LAMMPS bond_coeff order (bond_bpm_rotational.cpp)
UNBREAKABLE = 1e30   # N, N m: critical forces/torques of bpm/rotational; only with `break no` (breakage = "none")
STRENGTH_KEYS = ("bond_tensile_strength", "bond_shear_strength", "bond_radius_ratio")   # in `material` with breakage


def rotational_bond_coefficients(radius_i, radius_j, material: dict) -> np.ndarray:
    """(M, 12) bpm/rotational coefficients (ROTATIONAL_COEFFICIENTS order, SI) of bonds between radii R_i, R_j.

    The bond is the paper's contact law made bilateral (Section 4.2): its normal and tangential springs and
    dashpots are those of Eq. (7)-(8) for the pair, and the contact patch of Eq. (8)'s linearisation gives the
    bending and twisting stiffness of a point contact:
      k_r  = k_n = 2/3 E/(1 - nu^2) R_ij                       Eq. (9)   [N/m]   (F_r = k_r (r - r0))
      k_s  = k_t sqrt(h_ref), h_ref = ratio R_ij               Eq. (8) linearised, Eq. (10) [N/m]
             or k_s = k_n / kappa when `material` holds bond_stiffness_ratio kappa (PFC's kratio)
             (LAMMPS: F_s = k_s r gamma, the shear displacement r gamma of the bond; a rotation theta of one
             particle shears it by r theta / 2, the contact point's displacement for R_i = R_j)
      k_b  = k_n a^2 / 4,  k_t = k_s a^2 / 2,  a = sqrt(R_ij h_ref)   [N m/rad]: a disc of radius a with the
             springs k_n, k_s spread over its area (I/A = a^2/4 for bending, J/A = a^2/2 for twisting)
      gamma_n = gamma_n^paper m_ij, gamma_s = gamma_t^paper m_ij     Eq. (7)-(8) [N s/m], m_ij = m_i m_j/(m_i + m_j)
      gamma_r = gamma_n m_ij a^2 / (2 (R_i + R_j)), gamma_t = gamma_t^paper m_ij a^2   [N s]: the same damping
             ratio in bending and twisting as in the normal and tangential modes (LAMMPS's rolling torque is
             gamma_r r dw / 2 and its twisting torque gamma_t dw / 2)
      f_rc = f_sc = tau_tc = tau_bc = UNBREAKABLE (the paper's bonds do not break), or, when `material` holds
      STRENGTH_KEYS (fragmentation.breakage = "strength"), the limits of bonds.bond_strength_limits:
      f_rc = sigma_t A, f_sc = tau_s A, tau_tc = tau_s J / r_b, tau_bc = sigma_t I / r_b, r_b = lambda min(R_i, R_j).
      E is the bonds' E_b (runner.stages.bond_material: fragmentation.bond_youngs_modulus, else material's).
      The bond radius r_b sets only the strength: the stiffness stays that of the contact patch a (the specimen's
      E and nu do not depend on the strength keys; docs/lammps.md).
    """
    from demspec.generator import physics

    ri, rj = np.asarray(radius_i, float), np.asarray(radius_j, float)
    E, nu, ratio = material["youngs_modulus"], material["poisson_ratio"], material["tangential_overlap_ratio"]
    r_ij = physics.reduced_radius(ri, rj)
    k_n = physics.normal_stiffness(E, nu, r_ij)                          # Eq. (9)
    k_s = (k_n / material["bond_stiffness_ratio"] if material.get("bond_stiffness_ratio")
           else physics.tangential_spring(E, nu, r_ij, ratio))           # Eq. (8) at h_ref, Eq. (10)
    a_sq = r_ij * (ratio * r_ij)                                         # a^2 = R_ij h_ref, Eq. (8)
    m_i, m_j = (physics.particle_mass(material["density"], r) for r in (ri, rj))
    m_ij = m_i * m_j / (m_i + m_j)
    g_n, g_t = material["damping_normal"] * m_ij, material["damping_tangential"] * m_ij   # Eq. (7)-(8)
    if all(k in material for k in STRENGTH_KEYS):
        from demspec.generator.bonds import bond_strength_limits

        lim = bond_strength_limits(ri, rj, *(material[k] for k in STRENGTH_KEYS))
        limits = [lim["f_rc"], lim["f_sc"], lim["tau_tc"], lim["tau_bc"]]
    else:
        limits = [np.full_like(r_ij, UNBREAKABLE)] * 4
    return np.column_stack([k_n, k_s, k_s * a_sq / 2.0, k_n * a_sq / 4.0, *limits,
                            g_n, g_t, g_n * a_sq / (2.0 * (ri + rj)), g_t * a_sq])


def write_bpm_data(path: Path, positions, radii, types, density: float, box_lo, box_hi, n_types: int,
                   pairs, stiffness, velocities=None, molecule: int = 1, critical_strain: float = 1.0,
                   title: str = "demspec bonded specimen (LAMMPS BPM)", bond_model: str = "central",
                   material: dict | None = None, ids=None) -> None:
    """LAMMPS `atom_style bpm/sphere` data file with `bond_style bpm/spring` bonds (the LAMMPS backend).

    Atoms lines: `id molecule type diameter density x y z` (LAMMPS's bpm/sphere order: the molecule id comes
    BEFORE the type, as in every molecular atom style; checked with write_data and a dump of `type mol mass` in
    LAMMPS 2025.7.22. Written the other way round, every particle became type 1 and its size class became its
    molecule id: one viscous rate and one contact table for all classes, contacts between classes not excluded;
    docs/lammps.md). One bond type per distinct
    stiffness; Bond Coeffs: `type k critical_strain gamma` with k = k_n (energy k/2 (r - r0)^2, the same as the
    LIGGGHTS harmonic K (r - r0)^2 with K = k_n/2) and gamma = 0 (no bond dashpot: the viscous stand-in damps, as in
    the LIGGGHTS decks). There is no rest length: BPM stores the distance at the first force computation (the decks
    make that the bonding state). critical_strain only matters with `break yes` (the decks use `break no`).
    All particles share one molecule id (`neigh_modify exclude molecule/intra all` switches off contacts inside
    the body).
    A BPM bond_style can only be defined once the box exists, i.e. after read_data, so the decks read this file
    with `nocoeff` and `include` the same coefficients from `<path>.coeff` (bond_coeff lines, written here too).
    bond_model = "rotational" (fragmentation.bond_model): `bond_style bpm/rotational` coefficients instead, one bond
    type per distinct row of rotational_bond_coefficients (needs `material`: the scenario's [material]).
    """
    positions, radii = np.asarray(positions, float), np.asarray(radii, float)
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    stiffness = np.asarray(stiffness, float).reshape(-1)
    m = len(pairs)
    if bond_model == "rotational":
        style = "bpm/rotational"
        rows = rotational_bond_coefficients(radii[pairs[:, 0]], radii[pairs[:, 1]], material) if m else np.ones((1, 12))
    else:
        style = "bpm/spring"
        rows = np.column_stack([stiffness, np.full(m, critical_strain), np.zeros(m)]) if m else np.array([[0.0, 1.0, 0.0]])
    values, bond_type = np.unique(rows, axis=0, return_inverse=True)
    bond_type = np.asarray(bond_type, int).reshape(-1)[:m]
    lines = _header(title, [f"{len(radii)} atoms", f"{m} bonds", f"{n_types} atom types", f"{len(values)} bond types"],
                    box_lo, box_hi)
    lines += ["", "Atoms # bpm/sphere", ""]
    lines += [f"{a} {molecule} {int(t)} {_g(2 * r)} {_g(density)} {_g(x[0])} {_g(x[1])} {_g(x[2])}"
              for a, x, r, t in zip(_ids(ids, len(radii)), positions, radii, types)]
    lines += _velocity_lines(velocities, ids)
    coefficient_lines = [f"{t + 1} " + " ".join(_g(c) for c in row) for t, row in enumerate(values)]
    lines += ["", f"Bond Coeffs # {style}", ""] + coefficient_lines
    lines += _bond_lines(pairs, bond_type + 1, ids)
    Path(path).write_text("\n".join(lines) + "\n")
    names = " ".join(ROTATIONAL_COEFFICIENTS) if style == "bpm/rotational" else "k critical_strain gamma"
    coeffs = [f"# bond_style {style} coefficients of {Path(path).name}: type {names}"]
    coeffs += [f"bond_coeff {line}" for line in coefficient_lines]
    Path(f"{path}.coeff").write_text("\n".join(coeffs) + "\n")


def write_specimen_data(engine: str, path: Path, positions, radii, types, density: float, box_lo, box_hi,
                        n_types: int, pairs, stiffness, rest_length, velocities=None, title: str = "",
                        bond_model: str = "central", material: dict | None = None, ids=None) -> None:
    """The bonded specimen's data file for `engine`: LIGGGHTS harmonic bonds (K = k_n/2, r0 per bond) or LAMMPS
    BPM springs (k = k_n; BPM takes r0 from the state of its first force computation, which the decks arrange),
    or with bond_model = "rotational" (LAMMPS only) bpm/rotational bonds from `material`. ids: the atom id of each
    row (default 1..n; `pairs` index the rows)."""
    if engine == "lammps":
        write_bpm_data(path, positions, radii, types, density, box_lo, box_hi, n_types, pairs, stiffness,
                       velocities=velocities, title=title, bond_model=bond_model, material=material, ids=ids)
    else:
        write_bonded_data(path, positions, radii, types, density, box_lo, box_hi, n_types, pairs,
                          np.asarray(stiffness, float) / 2.0, rest_length, velocities=velocities, title=title,
                          ids=ids)
