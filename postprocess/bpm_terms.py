"""The four terms of LAMMPS's bpm/rotational breaking criterion, from particle positions and orientations.

A numpy port of BondBPMRotational::elastic_forces (LAMMPS 2025, src/BPM/bond_bpm_rotational.cpp): a bond breaks
when

    B = F_r / f_rc + |F_s| / f_sc + |T_b| / tau_bc + |T_t| / tau_tc >= 1

with F_r = k_r (|r| - |r0|) SIGNED (compression lowers B), |F_s| the elastic shear force (bond-vector deviation in
particle 2's frame plus the relative-rotation part), |T_b|, |T_t| the bending and twisting torques of the
Wang & Mora (2009) X'Y'Z' decomposition of the relative rotation. The dashpot forces are not part of B. All in SI
(N, N m). ``r = x1 - x2`` and ``r0`` (its value at the bond's reference state, where LAMMPS stores it at the first
force computation and every quaternion is (1, 0, 0, 0)) run from the particle with the HIGHER atom id (2) to the
LOWER one (1): LAMMPS orders every bond that way. Quaternions are (w, i, j, k).

Validated against LAMMPS on lattice bars (direct tension, sheared columns): under linear loading B at the last
particle frame before a break equals frame_step / break_step to 0.1 % (docs/lammps.md).
"""
from __future__ import annotations

import numpy as np


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (M, 4) quaternions."""
    a0, a1, a2, a3 = a.T
    b0, b1, b2, b3 = b.T
    return np.column_stack([a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
                            a0 * b1 + b0 * a1 + a2 * b3 - a3 * b2,
                            a0 * b2 + b0 * a2 + a3 * b1 - a1 * b3,
                            a0 * b3 + b0 * a3 + a1 * b2 - a2 * b1])


def qconj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def qrot(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """q v q* (LAMMPS MathExtra::quatrotvec) of (M, 4) quaternions and (M, 3) vectors."""
    vq = np.column_stack([np.zeros(len(v)), v])
    return qmul(qmul(q, vq), qconj(q))[:, 1:]


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def criterion_terms(x1, x2, q1, q2, r0vec, k_r, k_s, k_t, k_b):
    """(F_r [N] signed, |F_s| [N], |T_b| [N m], |T_t| [N m]) of M bonds; 1 = the lower atom id.

    x1, x2 (M, 3) positions [m]; q1, q2 (M, 4) orientations; r0vec (M, 3) = x1 - x2 at the reference state [m];
    k_r, k_s [N/m], k_t, k_b [N m/rad]: scalars or (M,) arrays (bond_coeff slots 1-4).
    """
    x1, x2, q1, q2, r0vec = (np.asarray(a, float) for a in (x1, x2, q1, q2, r0vec))
    r = x1 - x2
    r_mag = np.linalg.norm(r, axis=1)
    r0_mag = np.linalg.norm(r0vec, axis=1)
    rb = qrot(qconj(q2), r)                                   # the bond vector in particle 2's frame
    Fr = k_r * (r_mag - r0_mag)
    c = np.clip(np.einsum("ij,ij->i", r0vec, rb) / (r_mag * r0_mag), -1, 1)
    gamma = np.arccos(c)
    s = _unit(np.cross(rb, np.cross(rb, r0vec)))
    Fs = (k_s * r_mag * gamma)[:, None] * s
    # Wang & Mora (2009): the frame mq that takes z to the bond, and the relative rotation q21 in it
    n = len(r)
    mq = np.zeros((n, 4))
    mq[:, 0] = np.sqrt(2) / 2 * np.sqrt(np.clip(r_mag + rb[:, 2], 0, None) / r_mag)
    rho = np.hypot(rb[:, 0], rb[:, 1])
    ok = rho != 0
    m1 = np.zeros(n)
    m1[ok] = -np.sqrt(2) / 2 / rho[ok] * np.sqrt(np.clip(r_mag[ok] - rb[ok, 2], 0, None) / r_mag[ok])
    mq[:, 1] = m1 * rb[:, 1]
    mq[:, 2] = -m1 * rb[:, 0]
    q21 = qmul(qmul(qconj(mq), qmul(qconj(q2), q1)), mq)
    t = np.hypot(q21[:, 0], q21[:, 3])
    ratio = np.divide(q21[:, 0], t, out=np.zeros_like(t), where=t != 0)
    psi = np.where(t != 0, 2 * np.arccos(np.clip(ratio, -1, 1)), 0)          # twist angle
    psi = np.where(q21[:, 3] < 0, -psi, psi)
    psi = np.where(q21[:, 3] == 0, 0, psi)
    theta = np.arccos(np.clip(q21[:, 0] ** 2 - q21[:, 1] ** 2 - q21[:, 2] ** 2 + q21[:, 3] ** 2, -1, 1))  # bend
    mo = q21[:, 0] ** 2 + q21[:, 3] ** 2
    mi = q21[:, 1] ** 2 + q21[:, 2] ** 2
    cphi, sphi = np.zeros(n), np.zeros(n)
    a = (mi != 0) & (mo == 0)
    cphi[a] = q21[a, 2] / np.sqrt(mi[a])
    sphi[a] = -q21[a, 1] / np.sqrt(mi[a])
    b = (mi != 0) & (mo != 0)
    den = np.sqrt(mo[b] * mi[b])
    cphi[b] = (q21[b, 1] * q21[b, 3] + q21[b, 0] * q21[b, 2]) / den
    sphi[b] = (q21[b, 2] * q21[b, 3] - q21[b, 0] * q21[b, 1]) / den
    zero = np.zeros(n)
    Tbp = np.column_stack([-k_b * theta * sphi, k_b * theta * cphi, zero])
    Ttp = np.column_stack([zero, zero, k_t * psi])
    Fsp = np.column_stack([-0.5 * k_s * r_mag * theta * cphi, -0.5 * k_s * r_mag * theta * sphi, zero])
    Fs = Fs + qrot(mq, Fsp)
    return Fr, np.linalg.norm(Fs, axis=1), np.linalg.norm(qrot(mq, Tbp), axis=1), np.linalg.norm(qrot(mq, Ttp), axis=1)
