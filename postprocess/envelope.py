"""The failure envelope of confined compressions: the Mohr-Coulomb fit of the peak axial stress against the
confining stress, with standard errors, and its figure (docs/confined.md).

Mohr-Coulomb in principal stresses (compression positive):

    sigma_1 = sigma_c + q sigma_3,   q = (1 + sin phi) / (1 - sin phi) = tan^2(45 deg + phi / 2)           (MC1)
    sin phi = (q - 1) / (q + 1),     phi = 2 atan(sqrt(q)) - 90 deg                                         (MC2)
    c = sigma_c (1 - sin phi) / (2 cos phi) = sigma_c / (2 sqrt(q))                                          (MC3)

sigma_c and q come from the ordinary least-squares line of sigma_1 on sigma_3 (every point, seeds and all), whose
covariance is Cov(sigma_c, q) = s^2 (X^T X)^-1, s^2 = RSS / (n - 2). The standard errors of phi and c follow by
first-order propagation (the delta method) through the Jacobians of (MC2) and (MC3):

    d phi / d q = 1 / ((1 + q) sqrt(q)),   d phi / d sigma_c = 0
    d c / d sigma_c = 1 / (2 sqrt(q)),     d c / d q = -sigma_c / (4 q^(3/2))
    Var(x) = J Cov J^T

Two points give the line but no errors (None); a slope q <= 0 has no friction angle.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def mohr_coulomb(sigma3, sigma1) -> dict:
    """Fit (MC1) to the points (sigma3 [Pa], sigma1 [Pa]); returns {sigma_c_Pa, q, phi_deg, cohesion_Pa, their
    *_se standard errors (None with fewer than 3 points), cov (2 x 2 of sigma_c, q), r2, n, residual_std_Pa}.
    ValueError with fewer than two distinct sigma_3 or a slope q <= 0."""
    x = np.asarray(sigma3, dtype=float)
    y = np.asarray(sigma1, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    n = len(x)
    if n < 2 or len(np.unique(x)) < 2:
        raise ValueError(f"a Mohr-Coulomb fit needs at least two distinct confining stresses ({n} point(s))")
    X = np.column_stack([np.ones(n), x])
    beta, *_ = np.linalg.lstsq(X, y, rcond=None)
    sigma_c, q = float(beta[0]), float(beta[1])
    if q <= 0:
        raise ValueError(f"the peak stress falls with the confining stress (slope q = {q:.3g} <= 0): no friction angle")
    resid = y - X @ beta
    rss = float(resid @ resid)
    tss = float(((y - y.mean()) ** 2).sum())
    cov = None
    if n > 2:
        s2 = rss / (n - 2)
        cov = s2 * np.linalg.inv(X.T @ X)
    phi = 2.0 * math.atan(math.sqrt(q)) - math.pi / 2.0                       # (MC2)
    c = sigma_c / (2.0 * math.sqrt(q))                                         # (MC3)
    out = {"sigma_c_Pa": sigma_c, "q": q, "phi_deg": math.degrees(phi), "cohesion_Pa": c, "n": int(n),
           "r2": 1.0 - rss / tss if tss > 0 else 1.0, "residual_std_Pa": math.sqrt(rss / (n - 2)) if n > 2 else None,
           "sigma_c_se_Pa": None, "q_se": None, "phi_se_deg": None, "cohesion_se_Pa": None, "cov": None,
           "equations": "sigma_1 = sigma_c + q sigma_3; sin phi = (q - 1)/(q + 1); c = sigma_c / (2 sqrt(q))"}
    if cov is not None:
        j_phi = np.array([0.0, 1.0 / ((1.0 + q) * math.sqrt(q))])
        j_c = np.array([1.0 / (2.0 * math.sqrt(q)), -sigma_c / (4.0 * q ** 1.5)])
        out.update({"sigma_c_se_Pa": math.sqrt(cov[0, 0]), "q_se": math.sqrt(cov[1, 1]),
                    "phi_se_deg": math.degrees(math.sqrt(j_phi @ cov @ j_phi)),
                    "cohesion_se_Pa": math.sqrt(j_c @ cov @ j_c), "cov": cov.tolist()})
    return out


def plot_envelope(sigma3, sigma1, fit: dict, path: Path) -> Path:
    """Left: sigma_1 against sigma_3 with the fitted line (MC1). Right: the Mohr circles of the points and the
    envelope tau = c + sigma tan(phi)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.asarray(sigma3, float) / 1e6
    y = np.asarray(sigma1, float) / 1e6
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    a1.plot(x, y, "o", label="peaks (each variant)")
    xs = np.linspace(0, max(x.max(), 1e-9) * 1.1, 50)
    se = (f" +- {fit['phi_se_deg']:.2g}" if fit["phi_se_deg"] is not None else "")
    a1.plot(xs, fit["sigma_c_Pa"] / 1e6 + fit["q"] * xs, "r-",
            label=f"sigma_1 = {fit['sigma_c_Pa'] / 1e6:.4g} MPa + {fit['q']:.3g} sigma_3")
    a1.set_xlabel("confining stress sigma_3 [MPa]")
    a1.set_ylabel("peak axial stress sigma_1 [MPa]")
    a1.set_title(f"Mohr-Coulomb: phi = {fit['phi_deg']:.3g}{se} deg, c = {fit['cohesion_Pa'] / 1e6:.3g} MPa")
    a1.legend(fontsize=8)
    t = np.linspace(0, np.pi, 100)
    for s3, s1 in zip(x, y):
        centre, radius = (s1 + s3) / 2, (s1 - s3) / 2
        a2.plot(centre + radius * np.cos(t), radius * np.sin(t), lw=0.8)
    ss = np.linspace(0, y.max() * 1.05, 50)
    a2.plot(ss, fit["cohesion_Pa"] / 1e6 + ss * math.tan(math.radians(fit["phi_deg"])), "r-", label="envelope")
    a2.set_xlabel("normal stress sigma [MPa]")
    a2.set_ylabel("shear stress tau [MPa]")
    a2.set_aspect("equal", adjustable="datalim")
    a2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def sweep_envelope(table, keys, plot_dir: Path) -> dict | None:
    """The envelope of a sweep over test.confining_stress (sweep_report): the fit of strength_Pa against the key
    over every variant with a strength, and plots/envelope.png. None when the sweep does not vary it, has no
    strengths, or the fit is impossible (the reason in {"error": ...})."""
    key = "test.confining_stress"
    if key not in keys or "strength_Pa" not in table:
        return None
    sub = table[[key, "strength_Pa"]].apply(lambda s: np.asarray(s, dtype=float) if s.dtype != object else
                                            np.array([float(v) if v not in (None, "") else np.nan for v in s]))
    sub = sub[np.isfinite(sub[key]) & np.isfinite(sub["strength_Pa"])]
    if not len(sub):
        return None
    try:
        fit = mohr_coulomb(sub[key], sub["strength_Pa"])
    except ValueError as exc:
        return {"error": str(exc)}
    plot_dir.mkdir(parents=True, exist_ok=True)
    fit["plot"] = plot_envelope(sub[key], sub["strength_Pa"], fit, plot_dir / "envelope.png")
    return fit
