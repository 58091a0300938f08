"""Figures mirroring the paper (matplotlib, Agg backend, PNG). Each function takes the metric tables,
writes one PNG and returns its path (None when the data for it are absent)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from .fits import coordination_arzt, pressure_power_law  # noqa: E402

DPI = 120


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def fig4_compaction(comp: pd.DataFrame, summary: dict, path: Path) -> Path | None:
    """Fig. 4: (a) side- and end-wall pressure vs time, (b) packing density vs time; T_1 marked."""
    if comp is None or not len(comp):
        return None
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2))
    t = comp["time_s"]
    if "side_wall_pressure_Pa" in comp:
        a.plot(t, comp["side_wall_pressure_Pa"] / 1e6, label="side walls (mean of 4)")
    if "end_wall_pressure_Pa" in comp:
        a.plot(t, comp["end_wall_pressure_Pa"] / 1e6, label="end walls (mean of 2)", alpha=0.8)
    a.set_xlabel("time t (s)")
    a.set_ylabel("wall pressure p (MPa)")
    a.set_title("(a) wall pressure")
    b.plot(t, comp["packing_density"], color="k")
    b.set_xlabel("time t (s)")
    b.set_ylabel("packing density D (1)")
    b.set_title("(b) packing density")
    T1 = summary.get("T_transition")
    if T1 is not None:
        for ax in (a, b):
            ax.axvline(T1, color="r", ls="--", lw=1, label=f"T_1 = {T1:.4g} s")
        if summary.get("D_transition") is not None:
            b.plot([T1], [summary["D_transition"]], "ro")
    a.legend()
    if T1 is not None:
        b.legend()
    return _save(fig, path)


def fig5_coordination(comp: pd.DataFrame, frames: pd.DataFrame | None, fit15: dict | None, summary: dict,
                      path: Path) -> Path | None:
    """Fig. 5: coordination number Z vs packing density D with the Eq. (15) fit."""
    have_thermo = comp is not None and "coordination_number_thermo" in comp
    have_frames = frames is not None and len(frames) and "packing_density" in frames
    if not (have_thermo or have_frames):
        return None
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    if have_thermo:
        ax.plot(comp["packing_density"], comp["coordination_number_thermo"], ".", ms=2,
                label="engine: 2 n_contacts / N (thermo)")
    if have_frames:
        if frames["coordination_number_dump"].notna().any():
            ax.plot(frames["packing_density"], frames["coordination_number_dump"], "s", mfc="none",
                    label="engine: mean c_contacts (dump)")
        ax.plot(frames["packing_density"], frames["coordination_number_geometric"], "x",
                label="geometry: overlap >= 0 (dump)")
    if fit15:
        lo = fit15["D_i"]
        hi = float(comp["packing_density"].max()) if comp is not None else lo * 1.1
        D = np.linspace(lo, max(hi, lo * 1.001), 200)
        ax.plot(D, coordination_arzt(D, fit15["Z_0"], fit15["C"], fit15["D_i"]), "r-",
                label=f"Eq. (15): Z_0={fit15['Z_0']:.3g}, C={fit15['C']:.3g}, D_i={fit15['D_i']:.3g}")
    if summary.get("D_transition") is not None:
        ax.axvline(summary["D_transition"], color="gray", ls=":", lw=1, label="D_1 (transition)")
    ax.set_xlabel("packing density D (1)")
    ax.set_ylabel("coordination number Z (1)")
    ax.set_title("Fig. 5: coordination number vs packing density")
    ax.legend(fontsize=8)
    return _save(fig, path)


def fig6_pressure_density(comp: pd.DataFrame, fit16: dict | None, mask, path: Path) -> Path | None:
    """Fig. 6b: side-wall pressure vs packing density with the Eq. (16) fit (fitted points marked)."""
    if comp is None or "side_wall_pressure_Pa" not in comp:
        return None
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    D, p = comp["packing_density"], comp["side_wall_pressure_Pa"] / 1e6
    ax.plot(D, p, ".", ms=2, color="0.6", label="DEM, all rows")
    if mask is not None:
        ax.plot(D[mask], p[mask], ".", ms=3, label="DEM, fitted (solid phase)")
    if fit16:
        Dg = np.linspace(fit16["D_c"], float(D.max()), 200)
        ax.plot(Dg, pressure_power_law(Dg, fit16["p_c"], fit16["D_c"]) / 1e6, "r-",
                label=f"Eq. (16): D_c={fit16['D_c']:.4f}, p_c={fit16['p_c']:.4g} Pa, f={fit16['f']:.3f}")
    ax.set_xlabel("packing density D (1)")
    ax.set_ylabel("side-wall pressure p (MPa)")
    ax.set_title("Fig. 6: pressure vs packing density")
    ax.legend(fontsize=8)
    return _save(fig, path)


def fig7_kinetic_energy(stab: pd.DataFrame, path: Path) -> Path | None:
    """Fig. 7: translational and rotational kinetic energy vs time in stabilisation (log y)."""
    if stab is None or not any(c in stab for c in ("ke_translational_J", "ke_rotational_J")):
        return None
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for c, lab in (("ke_translational_J", "translational"), ("ke_rotational_J", "rotational")):
        if c in stab:
            v = stab[c].where(stab[c] > 0)
            ax.plot(stab["stage_time_s"], v, label=lab)
    ax.set_yscale("log")
    ax.set_xlabel("time since fragmentation t (s)")
    ax.set_ylabel("kinetic energy (J)")
    ax.set_title("Fig. 7: kinetic energy during stabilisation")
    ax.legend()
    return _save(fig, path)


def fig8_distortion(stab: pd.DataFrame, path: Path, robust: pd.DataFrame | None = None) -> Path | None:
    """Shape distortion vs time in stabilisation (the paper reports only the final value): each face of the
    bounding box, their largest, and the robust counterpart (largest outer-layer displacement) when given."""
    if stab is None or "distortion_percent" not in stab:
        return None
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for f in ("xmin", "xmax", "ymin", "ymax", "zmin", "zmax"):
        ax.plot(stab["stage_time_s"], stab[f"distortion_{f}_percent"], lw=0.8, label=f)
    ax.plot(stab["stage_time_s"], stab["distortion_percent"], "k-", lw=1.5, label="largest (bounding box)")
    if robust is not None and "stage_time_s" in robust:
        ax.plot(robust["stage_time_s"], robust["distortion_robust_percent"], "ro--", ms=4, lw=1.2,
                label="largest (outer-layer mean, robust)")
    ax.set_xlabel("time since fragmentation t (s)")
    ax.set_ylabel("face deviation from the compacted body (% of its length)")
    ax.set_title("Shape distortion during stabilisation")
    ax.legend(fontsize=8, ncol=2)
    return _save(fig, path)


def _lines(ax, paths: list) -> None:
    """One polyline per particle, drawn as one LineCollection (colours cycling as ax.plot would) and autoscaled."""
    from matplotlib.collections import LineCollection

    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    ax.add_collection(LineCollection(paths, linewidths=0.7, colors=[colours[i % len(colours)] for i in range(len(paths))]))
    ax.autoscale_view()


def fig9_trajectories(traj: pd.DataFrame, path: Path) -> Path | None:
    """Fig. 9: trajectories of the sampled particles, projections on x-z and y-z (mm), start marked."""
    if traj is None or not len(traj):
        return None
    fig, (a, b) = plt.subplots(1, 2, figsize=(8, 7))
    groups = [g for _, g in traj.groupby("id", sort=True)]
    for ax, c in ((a, "x_m"), (b, "y_m")):
        _lines(ax, [np.column_stack([g[c] * 1e3, g["z_m"] * 1e3]) for g in groups])
        ax.plot([g[c].iloc[0] * 1e3 for g in groups], [g["z_m"].iloc[0] * 1e3 for g in groups], "k.", ms=2)
    for ax, lab in ((a, "x"), (b, "y")):
        ax.set_xlabel(f"{lab} (mm)")
        ax.set_ylabel("z (mm)")
        ax.set_aspect("equal", adjustable="datalim")
    n = traj["id"].nunique()
    a.set_title(f"x-z projection ({n} particles)")
    b.set_title("y-z projection")
    fig.suptitle("Fig. 9: trajectories of the sampled particles (stabilisation; dot = start)")
    return _save(fig, path)


def fig9_displacements(traj: pd.DataFrame, path: Path) -> Path | None:
    """Displacements from the first frame, magnified view (x-z and y-z, micrometres)."""
    if traj is None or not len(traj):
        return None
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 4.5))
    moves = [{c: (g[c] - g[c].iloc[0]).to_numpy() * 1e6 for c in ("x_m", "y_m", "z_m")}
             for _, g in traj.groupby("id", sort=True)]
    _lines(a, [np.column_stack([m["x_m"], m["z_m"]]) for m in moves])
    _lines(b, [np.column_stack([m["y_m"], m["z_m"]]) for m in moves])
    for ax, lab in ((a, "x"), (b, "y")):
        ax.set_xlabel(f"displacement {lab} (µm)")
        ax.set_ylabel("displacement z (µm)")
    fig.suptitle("Displacements of the sampled particles from their start (stabilisation)")
    return _save(fig, path)


def fig10_compression(table: pd.DataFrame, mod: dict, path: Path) -> Path | None:
    """Fig. 10: end-wall pressure vs axial strain, the fitted linear segment highlighted."""
    if table is None or not len(table):
        return None
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    ax.plot(table["axial_strain"], table["end_wall_pressure_Pa"] / 1e6, ".-", ms=3, lw=0.8, color="0.4",
            label="DEM")
    if mod.get("E_Pa") is not None and "in_fit" in table:
        sel = table["in_fit"].to_numpy(bool)
        ax.plot(table["axial_strain"][sel], table["end_wall_pressure_Pa"][sel] / 1e6, "o", ms=4, mfc="none",
                color="C1", label="fitted segment")
        lo, hi = mod["window_strain"]
        e = np.linspace(lo, hi, 2)
        ax.plot(e, (mod["E_Pa"] * e + mod["intercept_Pa"]) / 1e6, "r-", lw=2,
                label=f"E = {mod['E_Pa'] / 1e9:.3g} GPa (R² = {mod['r2']:.4f})")
    ax.set_xlabel("axial strain ε (1)")
    ax.set_ylabel("end-wall pressure p (MPa)")
    ax.set_title("Fig. 10: pressure vs axial strain (compression)")
    ax.legend(fontsize=8)
    return _save(fig, path)


def fig11_poisson(table: pd.DataFrame, nu: dict, path: Path) -> Path | None:
    """Lateral strain vs axial strain of the body's outer layers per compression dump frame; the frames of the
    nu fit (inside the E window) and the fitted line."""
    if table is None or not len(table):
        return None
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    ax.plot(table["axial_strain_layers"], table["lateral_strain"], "o-", ms=3, lw=0.8, color="0.4",
            label="outer layers, mean of x and y")
    for c, lab in (("lateral_strain_x", "x"), ("lateral_strain_y", "y")):
        ax.plot(table["axial_strain_layers"], table[c], lw=0.6, alpha=0.6, label=lab)
    if nu.get("nu") is not None:
        sel = table["in_fit"].to_numpy(bool)
        e = table["axial_strain_layers"][sel].to_numpy()
        y = table["lateral_strain"][sel].to_numpy()
        ax.plot(e, y, "o", ms=6, mfc="none", color="C3", label="frames in the E window")
        b = float(np.mean(y - nu["nu"] * e))
        ee = np.linspace(e.min(), e.max(), 2)
        ax.plot(ee, nu["nu"] * ee + b, "r-", lw=2, label=f"nu = {nu['nu']:.4g}")
    ax.set_xlabel("axial strain of the body (shortening, 1)")
    ax.set_ylabel("lateral strain (expansion, 1)")
    ax.set_title("Poisson ratio: lateral vs axial strain (compression)")
    ax.legend(fontsize=8)
    return _save(fig, path)
