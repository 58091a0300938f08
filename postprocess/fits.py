"""Analytical curves of Maknickas, Kacianauskas & Kutas (2008), Section 4.1, and their least-squares fits.

Each formula is one small function; the fit functions return plain dicts (JSON-ready).
Units: D (packing density) and Z (coordination number) are dimensionless; p in Pa unless stated.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import least_squares

#: Table 2 of the paper (constants of Eq. 16 and quality factor f of Eqs. 17-18). The paper does not
#: state the pressure unit of p_c (the axis of Fig. 6); SF I/II are the Sridhar & Fleck experiments.
PAPER_TABLE2 = {
    "SF I": {"D_c": 0.71552, "p_c": 436.6441, "f": 0.847513},
    "SF II": {"D_c": 0.722977, "p_c": 351.7507, "f": 0.889686},
    "DEM poly": {"D_c": 0.604162, "p_c": 3237.276, "f": 0.797388},
    "DEM mono": {"D_c": 0.598595, "p_c": 4299.227, "f": 0.822893},
}

#: Eq. (15) constants the paper used ("best fit asymptotic constant values"), Section 4.1.
PAPER_EQ15 = {
    "mono": {"Z_0": 6.8, "C": 30.0, "D_i": 0.60},
    "poly": {"Z_0": 5.6, "C": 35.0, "D_i": 0.61},
}


def coordination_arzt(D, Z_0: float, C: float, D_i: float):
    """Eq. (15), Arzt (1982) / Fleck (1995): Z = Z_0 + C ((D / D_i)^(1/3) - 1).

    D : packing (relative) density, 1; D_i : initial relative density, 1; Z_0 : coordination number at
    D_i, 1; C : constant, 1. Valid for isostatic compaction of the contacting (solid) phase, D >= D_i.
    Note: only Z_0 - C and C D_i^(-1/3) are identifiable from (D, Z) data; D_i must be fixed.
    """
    D = np.asarray(D, dtype=float)
    return Z_0 + C * (np.cbrt(D / D_i) - 1.0)  # Eq. (15)


def pressure_power_law(D, p_c: float, D_c: float):
    """Eq. (16), the paper's power law after Sridhar & Fleck (2000): p = p_c (D - D_c)^(5/4).

    D : packing density, 1; D_c : critical density, 1; p_c : constant in the unit of p (Pa here).
    Valid for D > D_c; returns 0 for D <= D_c (no pressure below the critical density).
    """
    D = np.asarray(D, dtype=float)
    return p_c * np.clip(D - D_c, 0.0, None) ** 1.25  # Eq. (16)


def quality_delta(p, p_a, unit: float = 1.0) -> float:
    """Eq. (18) exactly as printed: delta^2 = sum_i ((p_i - p_ai)^2 / p_ai) / n.

    p : data ("experimental curve"), p_a : approximation at the same points, both in the same unit;
    ``unit`` divides both first (e.g. 1e6 to evaluate it with p in MPa).
    NOT dimensionless: delta^2 has the unit of p, so delta (and f) change with the pressure unit
    (delta^2 scales as 1/unit). Points with p_ai <= 0 (Eq. 16 below D_c) are left out (division by zero);
    n counts the points used. Returns delta (>= 0), nan if no point has p_ai > 0.
    """
    p = np.asarray(p, dtype=float) / unit
    p_a = np.asarray(p_a, dtype=float) / unit
    use = p_a > 0
    n = int(use.sum())
    if n == 0:
        return math.nan
    delta2 = np.sum((p[use] - p_a[use]) ** 2 / p_a[use]) / n  # Eq. (18)
    return float(math.sqrt(delta2))


def quality_factor(p, p_a, unit: float = 1.0) -> float:
    """Eq. (17): f = 1 / (1 + delta), delta from Eq. (18) (see :func:`quality_delta`; unit-dependent).

    f = 1 for exact agreement, tends to 0 as the misfit grows.
    """
    delta = quality_delta(p, p_a, unit)
    return 1.0 / (1.0 + delta)  # Eq. (17)


def fit_coordination(D, Z, D_i: float) -> dict:
    """Least-squares fit of Eq. (15) for Z_0 and C with D_i fixed (linear in Z_0, C: exact solve).

    Returns {Z_0, C, D_i, f, n, rmse}; f is Eq. (17)-(18) applied to Z (dimensionless here).
    """
    D = np.asarray(D, dtype=float)
    Z = np.asarray(Z, dtype=float)
    ok = np.isfinite(D) & np.isfinite(Z)
    D, Z = D[ok], Z[ok]
    if len(D) < 2 or np.ptp(D) == 0:
        raise ValueError("Eq. (15) fit needs at least two distinct densities")
    A = np.column_stack([np.ones_like(D), np.cbrt(D / D_i) - 1.0])
    (Z_0, C), *_ = np.linalg.lstsq(A, Z, rcond=None)
    Z_a = coordination_arzt(D, Z_0, C, D_i)
    return {"Z_0": float(Z_0), "C": float(C), "D_i": float(D_i), "f": quality_factor(Z, Z_a), "n": int(len(D)),
            "rmse": float(np.sqrt(np.mean((Z - Z_a) ** 2)))}


def fit_pressure(D, p) -> dict:
    """Least-squares fit of Eq. (16) for p_c and D_c (points with p > 0 only).

    Start: p^(4/5) is linear in D (slope p_c^(4/5), root D_c), which is exact for exact data; then
    scipy.optimize.least_squares on the residuals p - p_c (D - D_c)^(5/4) with D_c < min(D).
    Returns {p_c (unit of p), D_c, f (Eq. 17-18, p in the unit given), f_kPa, f_MPa, n, rmse}.
    """
    D = np.asarray(D, dtype=float)
    p = np.asarray(p, dtype=float)
    ok = np.isfinite(D) & np.isfinite(p) & (p > 0)
    D, p = D[ok], p[ok]
    if len(D) < 3 or np.ptp(D) == 0:
        raise ValueError("Eq. (16) fit needs at least three points with p > 0 at distinct densities")
    s, b = np.polyfit(D, p ** 0.8, 1)
    if s > 0:
        D_c0, p_c0 = -b / s, s ** 1.25
    else:
        D_c0, p_c0 = D.min() - 0.01, p.max() / 0.01 ** 1.25
    D_hi = D.min() - 1e-12
    D_c0 = min(D_c0, D_hi - 1e-9)
    scale = p.max()

    def resid(q):
        return (pressure_power_law(D, q[0] * scale, q[1]) - p) / scale

    res = least_squares(resid, x0=[p_c0 / scale, D_c0], bounds=([0.0, -np.inf], [np.inf, D_hi]),
                        x_scale=[max(p_c0 / scale, 1e-12), 0.01], xtol=1e-14, ftol=1e-14, gtol=1e-14)
    p_c, D_c = float(res.x[0] * scale), float(res.x[1])
    p_a = pressure_power_law(D, p_c, D_c)
    return {"p_c": p_c, "D_c": D_c, "f": quality_factor(p, p_a), "f_kPa": quality_factor(p, p_a, 1e3),
            "f_MPa": quality_factor(p, p_a, 1e6), "n": int(len(D)),
            "rmse": float(np.sqrt(np.mean((p - p_a) ** 2)))}


def table2_rows(material: str, fit: dict | None, include_paper: bool = True) -> list[dict]:
    """Rows in the layout of the paper's Table 2 (Material, D_c, p_c, f): the paper's four, then ours."""
    rows = []
    if include_paper:
        rows += [{"Material": k + " (paper)", "D_c": v["D_c"], "p_c": v["p_c"], "f": v["f"]}
                 for k, v in PAPER_TABLE2.items()]
    if fit:
        rows.append({"Material": material, "D_c": fit["D_c"], "p_c": fit["p_c"], "f": fit["f"]})
    return rows
