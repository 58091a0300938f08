"""Figures mirroring the paper (matplotlib's Agg canvas, PNG; pyplot is not used, so no GUI backend is ever
touched). Each ``figN_*`` function takes the metric tables, writes one PNG and returns its path (None when the data
for it are absent); its ``draw_figN_*`` twin returns the matplotlib Figure instead (tests read its artists).

Where the paper gives a value or a curve for a figure it is drawn, labelled "paper, <mono|poly>: ..." from
``paper`` (postprocess.marks.paper_for; empty for a run that is neither specimen). A paper mark far outside the
run's range (tiny's T_1 = 0.003 s beside the paper's 0.349 s) is listed in the legend as "beyond the axis" instead
of squashing the run's curve.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.layout_engine import TightLayoutEngine
from matplotlib.lines import Line2D

from .fits import coordination_arzt, pressure_power_law

DPI = 120
PAPER_COLOUR = "C2"      # every paper mark: green, dash-dot
PAPER_LS = "-."
#: a paper mark is drawn when it lies within this factor of the run's data range, else listed as beyond the axis
REACH = 3.0
#: Fig. 9: at most this many of the sampled particles (the lowest ids), so that each one's path stays readable
FIG9_PARTICLES = 30


def _figure(w: float, h: float, ncols: int = 1):
    fig = Figure(figsize=(w, h))
    axes = fig.subplots(1, ncols)
    return fig, axes


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


def _within(value: float, lo: float, hi: float) -> bool:
    """value lies within the run's range [lo, hi] widened by REACH times its width on each side."""
    span = max(hi - lo, abs(hi) * 1e-6, 1e-300)
    return lo - REACH * span <= value <= hi + REACH * span


def _beyond(ax, label: str) -> Line2D:
    """A legend entry (no data) for a paper mark outside the axis."""
    return ax.plot([], [], color=PAPER_COLOUR, ls=PAPER_LS, label=f"{label} (beyond the axis)")[0]


def _paper(paper: dict | None, key: str):
    return (paper or {}).get(key)


def _tag(paper: dict) -> str:
    return f"paper, {paper['material']}"


def _finish(fig: Figure, *axes, legend_kw: dict | None = None) -> Figure:
    for ax in axes:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(**(legend_kw or {"fontsize": 8}))
    # laid out once, without setting a layout engine on the figure (fig.tight_layout() leaves one, and savefig
    # then draws the whole figure twice)
    TightLayoutEngine().execute(fig)
    return fig


# ---------------------------------------------------------------------------------------------------- Fig. 4
def draw_fig4_compaction(comp, summary: dict, paper: dict | None = None) -> Figure | None:
    """Fig. 4: (a) side- and end-wall pressure vs time, (b) packing density vs time; our T_1 and D_1, the paper's
    T_1 and D_1. At a speed preset with faster walls (summary["compaction_wall_speed_factor"] = k != 1) the top
    axis is the time at the paper's wall speed (t x k) and the paper's T_1 sits at T_1 / k on this run's axis."""
    if comp is None or not len(comp):
        return None
    fig, (a, b) = _figure(11, 5.6, 2)
    t = comp["time_s"]
    if "side_wall_pressure_Pa" in comp:
        a.plot(t, comp["side_wall_pressure_Pa"] / 1e6, label="side walls (mean of 4)")
    if "end_wall_pressure_Pa" in comp:
        a.plot(t, comp["end_wall_pressure_Pa"] / 1e6, label="end walls (mean of 2)", alpha=0.8)
    a.set_xlabel("time t (s)")
    a.set_ylabel("wall pressure p (MPa)")
    a.set_title("(a) wall pressure")
    b.plot(t, comp["packing_density"], color="k", label="packing density (ours)")
    b.set_xlabel("time t (s)")
    b.set_ylabel("packing density D (1)")
    b.set_title("(b) packing density")
    k = summary.get("compaction_wall_speed_factor") or 1.0
    T1, D1 = summary.get("T_transition"), summary.get("D_transition")
    if T1 is not None:
        lab = f"T_1 = {T1:.4g} s (ours)"
        if k != 1:
            lab = f"T_1 = {T1:.4g} s (ours; = {T1 * k:.3g} s at the paper's wall speed)"
        for ax in (a, b):
            ax.axvline(T1, color="r", ls="--", lw=1, label=lab)
        if D1 is not None:
            b.plot([T1], [D1], "ro", label=f"D_1 = {D1:.4g} (ours)")
    t_unload = (summary.get("compaction") or {}).get("unloading_from_s")
    if t_unload is not None:
        for ax in (a, b):
            ax.axvspan(t_unload, float(t.max()), color="0.85", zorder=0,
                       label=f"unloading before bonding (compaction.unload), from t = {t_unload:.4g} s")
    if paper:
        tmin, tmax = float(t.min()), float(t.max())
        T1p, D1p = _paper(paper, "T_transition"), _paper(paper, "D_transition")
        if T1p is not None:
            lab = f"{_tag(paper)}: T_1 = {T1p:.4g} s"
            if k != 1:
                lab += f" (top axis; = {T1p / k:.3g} s on this run's)"
            for ax in (a, b):
                if _within(T1p / k, tmin, tmax):
                    ax.axvline(T1p / k, color=PAPER_COLOUR, ls=PAPER_LS, lw=1.2, label=lab)
                else:
                    _beyond(ax, lab)
        if D1p is not None:
            b.axhline(D1p, color=PAPER_COLOUR, ls=":", lw=1.2, label=f"{_tag(paper)}: D_1 = {D1p:.3g}")
    if k != 1:
        for ax in (a, b):
            top = ax.secondary_xaxis("top", functions=(lambda x, k=k: x * k, lambda x, k=k: x / k))
            top.set_xlabel(f"time at the paper's wall speed (s) = t x {k:.4g}", fontsize=8)
    fig.suptitle("Fig. 4: compaction" + (f" (walls {k:.4g} x the paper's speed)" if k != 1 else ""), fontsize=11)
    return _finish(fig, a, b, legend_kw={"fontsize": 7, "loc": "upper center", "bbox_to_anchor": (0.5, -0.14)})


def fig4_compaction(comp, summary: dict, path: Path, paper: dict | None = None) -> Path | None:
    fig = draw_fig4_compaction(comp, summary, paper)
    return None if fig is None else _save(fig, path)


# ---------------------------------------------------------------------------------------------------- Fig. 5
def draw_fig5_coordination(comp, frames, fit15: dict | None, summary: dict, paper: dict | None = None):
    """Fig. 5: coordination number Z vs packing density D with our Eq. (15) fit and the paper's Eq. (15) curve
    (its Z_0, C, D_i)."""
    have_thermo = comp is not None and "coordination_number_thermo" in comp
    have_frames = frames is not None and len(frames) and "packing_density" in frames
    if not (have_thermo or have_frames):
        return None
    fig, ax = _figure(6.8, 4.8)
    if have_thermo:
        ax.plot(comp["packing_density"], comp["coordination_number_thermo"], ".", ms=2,
                label="engine: 2 n_contacts / N (thermo)")
    if have_frames:
        if frames["coordination_number_dump"].notna().any():
            ax.plot(frames["packing_density"], frames["coordination_number_dump"], "s", mfc="none",
                    label="engine: mean c_contacts (dump)")
        ax.plot(frames["packing_density"], frames["coordination_number_geometric"], "x", color="C4",
                label="geometry: overlap >= 0 (dump)")
    D_all = comp["packing_density"] if comp is not None else frames["packing_density"]
    dmin, dmax = float(D_all.min()), float(D_all.max())
    if fit15:
        lo = fit15["D_i"]
        D = np.linspace(lo, max(dmax, lo * 1.001), 200)
        ax.plot(D, coordination_arzt(D, fit15["Z_0"], fit15["C"], fit15["D_i"]), "r-",
                label=f"Eq. (15), ours: Z_0={fit15['Z_0']:.3g}, C={fit15['C']:.3g}, D_i={fit15['D_i']:.3g}")
    if summary.get("D_transition") is not None:
        ax.axvline(summary["D_transition"], color="gray", ls=":", lw=1, label="D_1 (ours)")
    if paper and _paper(paper, "eq15_Z_0") is not None:
        Z0, C, Di = paper["eq15_Z_0"], paper["eq15_C"], paper["eq15_D_i"]
        D = np.linspace(Di, max(dmax, Di + 0.04), 200)
        ax.plot(D, coordination_arzt(D, Z0, C, Di), color=PAPER_COLOUR, ls=PAPER_LS, lw=1.5,
                label=f"{_tag(paper)}: Eq. (15) Z_0={Z0:.3g}, C={C:.3g}, D_i={Di:.3g}")
    ax.set_xlabel("packing density D (1)")
    ax.set_ylabel("coordination number Z (1)")
    ax.set_title("Fig. 5: coordination number vs packing density")
    return _finish(fig, ax, legend_kw={"fontsize": 7})


def fig5_coordination(comp, frames, fit15, summary: dict, path: Path, paper: dict | None = None) -> Path | None:
    fig = draw_fig5_coordination(comp, frames, fit15, summary, paper)
    return None if fig is None else _save(fig, path)


# ---------------------------------------------------------------------------------------------------- Fig. 6
def draw_fig6_pressure_density(comp, fit16: dict | None, mask, paper: dict | None = None):
    """Fig. 6b: side-wall pressure vs packing density (MPa) with our Eq. (16) fit and the paper's Eq. (16) curve.
    f of Eqs. (17)-(18) depends on the unit of p: shown with p in MPa (postprocess.marks.F_UNIT), the unit in which
    it compares with the paper's Table 2 (the paper states none); its p_c is read in MPa too."""
    if comp is None or "side_wall_pressure_Pa" not in comp:
        return None
    fig, ax = _figure(6.8, 4.8)
    D, p = comp["packing_density"], comp["side_wall_pressure_Pa"] / 1e6
    ax.plot(D, p, ".", ms=2, color="0.6", label="DEM, all rows")
    if mask is not None:
        ax.plot(D[mask], p[mask], ".", ms=3, label="DEM, fitted (solid phase)")
    if fit16:
        Dg = np.linspace(fit16["D_c"], float(D.max()), 200)
        f = fit16.get("f_MPa", fit16["f"])
        ax.plot(Dg, pressure_power_law(Dg, fit16["p_c"], fit16["D_c"]) / 1e6, "r-",
                label=f"Eq. (16), ours: D_c={fit16['D_c']:.4f}, p_c={fit16['p_c'] / 1e6:.4g} MPa, "
                      f"f={f:.3f} (p in MPa)")
    if paper and _paper(paper, "D_c") is not None:
        Dc, pc, fp = paper["D_c"], paper["p_c"], paper["f"]
        Dg = np.linspace(Dc, max(float(D.max()), Dc + 0.03), 200)
        ax.plot(Dg, pressure_power_law(Dg, pc, Dc), color=PAPER_COLOUR, ls=PAPER_LS, lw=1.5,
                label=f"{_tag(paper)}: D_c={Dc:.4f}, p_c={pc:.4g} (read as MPa), f={fp:.3f}")
    ax.set_xlabel("packing density D (1)")
    ax.set_ylabel("side-wall pressure p (MPa)")
    ax.set_title("Fig. 6: pressure vs packing density, Eq. (16)")
    return _finish(fig, ax, legend_kw={"fontsize": 7})


def fig6_pressure_density(comp, fit16, mask, path: Path, paper: dict | None = None) -> Path | None:
    fig = draw_fig6_pressure_density(comp, fit16, mask, paper)
    return None if fig is None else _save(fig, path)


# ---------------------------------------------------------------------------------------------------- Fig. 7
def draw_fig7_kinetic_energy(stab, inert: dict | None = None):
    """Fig. 7: translational and rotational kinetic energy vs time in stabilisation (log y). ``inert``
    (postprocess.marks.ke_rotational_inert): the rotational energy is constant under central bonds; said on the
    figure."""
    if stab is None or not any(c in stab for c in ("ke_translational_J", "ke_rotational_J")):
        return None
    fig, ax = _figure(6.8, 4.8)
    for c, lab in (("ke_translational_J", "translational"), ("ke_rotational_J", "rotational")):
        if c in stab:
            v = stab[c].where(stab[c] > 0)
            if c == "ke_rotational_J" and inert:
                lab = "rotational: 0 throughout (not drawn on a log axis)" if inert["zero"] else \
                    "rotational: constant (spin left over from the compaction)"
            ax.plot(stab["stage_time_s"], v, label=lab, color="C0" if c == "ke_translational_J" else "C1")
    ax.set_yscale("log")
    ax.set_xlabel("time since fragmentation t (s)")
    ax.set_ylabel("kinetic energy (J)")
    ax.set_title("Fig. 7: kinetic energy during stabilisation")
    if inert and not inert["zero"]:
        ax.text(0.02, 0.03, "central bonds, contacts excluded: no torque on any particle, so the rotational KE\n"
                "stays what the compaction left. fragmentation.bond_model = \"rotational\" (LAMMPS) damps it.",
                transform=ax.transAxes, fontsize=7, va="bottom", bbox={"fc": "w", "ec": "0.7", "alpha": 0.9})
    return _finish(fig, ax, legend_kw={"fontsize": 8, "loc": "center right"})


def fig7_kinetic_energy(stab, path: Path, inert: dict | None = None) -> Path | None:
    fig = draw_fig7_kinetic_energy(stab, inert)
    return None if fig is None else _save(fig, path)


# ---------------------------------------------------------------------------------------------------- Fig. 8
def draw_fig8_distortion(stab, robust=None, stat: dict | None = None, paper: dict | None = None):
    """Shape distortion vs time in stabilisation (the paper reports only its final value, 0.11 % mono, 0.07 %
    poly; drawn as a line): each face of the bounding box, their largest, the robust counterpart (outer-layer
    displacement, the headline at its last point) when given, and the bounding box's statistic ``stat``
    (postprocess.metrics.distortion_statistic: the mean over the last tenth, its min-max band shaded; the headline
    when there is no robust counterpart). The y axis is logarithmic when the paper's value is more
    than 5x the run's largest distortion, so that both are readable."""
    if stab is None or "distortion_percent" not in stab:
        return None
    fig, ax = _figure(7.2, 5.6)
    t = stab["stage_time_s"]
    for i, f in enumerate(("xmin", "xmax", "ymin", "ymax", "zmin", "zmax")):
        ax.plot(t, stab[f"distortion_{f}_percent"], lw=0.5, color="0.65",
                label="each face of the bounding box (6)" if i == 0 else None)
    ax.plot(t, stab["distortion_percent"], "k-", lw=1.0, label="largest face (bounding box)")
    if robust is not None and "stage_time_s" in robust:
        r = robust["distortion_robust_percent"]
        ax.plot(robust["stage_time_s"], r.where(r > 0), "ro--", ms=4, lw=1.2,
                label="largest face, outer-layer mean (the headline: its last point)")
    if stat:
        lo, hi = stat["window_s"]
        ax.fill_between([lo, hi], [stat["min_percent"]] * 2, [stat["max_percent"]] * 2, color="C4", alpha=0.25,
                        label=f"band over the last {stat['tail']:.0%}: {stat['min_percent']:.2g} - "
                              f"{stat['max_percent']:.2g} %")
        ax.plot([lo, hi], [stat["mean_percent"]] * 2, color="C4", lw=2.5,
                label=(f"bounding box: mean over the last {stat['tail']:.0%} = {stat['mean_percent']:.2g} %"
                       + ("" if robust is not None and "stage_time_s" in robust else " (the headline)")))
    top = float(np.nanmax(stab["distortion_percent"]))
    dp = _paper(paper, "distortion_percent")
    if dp is not None:
        ax.axhline(dp, color=PAPER_COLOUR, ls=PAPER_LS, lw=1.5,
                   label=f"{_tag(paper)}: {dp:g} % (after 0.06 s)")
        if top > 0 and dp > 5 * top:
            ax.set_yscale("log")
            ax.set_ylim(bottom=max(top * 3e-3, 1e-12), top=dp * 2)
    ax.set_xlabel("time since fragmentation t (s)")
    ax.set_ylabel("face deviation from the compacted body (% of its length)")
    ax.set_title("Fig. 8: shape distortion during stabilisation")
    return _finish(fig, ax, legend_kw={"fontsize": 7, "ncol": 2, "loc": "upper center",
                                       "bbox_to_anchor": (0.5, -0.14)})


def fig8_distortion(stab, path: Path, robust=None, stat: dict | None = None, paper: dict | None = None):
    fig = draw_fig8_distortion(stab, robust, stat, paper)
    return None if fig is None else _save(fig, path)


# ---------------------------------------------------------------------------------------------------- Fig. 9
def _lines(ax, paths: list, colours=None, lw: float = 0.8) -> None:
    """One polyline per particle, drawn as one LineCollection (colours cycling as ax.plot would) and autoscaled."""
    from matplotlib import rcParams
    from matplotlib.collections import LineCollection

    cycle = rcParams["axes.prop_cycle"].by_key()["color"]
    colours = colours or [cycle[i % len(cycle)] for i in range(len(paths))]
    ax.add_collection(LineCollection(paths, linewidths=lw, colors=colours))
    ax.autoscale_view()


def _subset(traj):
    """The trajectories of at most FIG9_PARTICLES particles (lowest ids), one DataFrame per particle."""
    ids = np.sort(traj["id"].unique())[:FIG9_PARTICLES]
    return [g for _, g in traj[traj["id"].isin(ids)].groupby("id", sort=True)], int(traj["id"].nunique())


def _spacing(starts: np.ndarray) -> float:
    """The median distance from each start position to its nearest neighbour (m)."""
    if len(starts) < 2:
        return 1e-3
    d = np.linalg.norm(starts[:, None, :] - starts[None, :, :], axis=2)
    np.fill_diagonal(d, np.inf)
    return float(np.median(d.min(axis=1)))


def magnification(max_displacement: float, length: float, target: float = 0.4) -> float:
    """The round factor (1, 2 or 5 x 10^k, at most ``raw``) that draws the largest displacement at about
    ``target`` x ``length`` (the median spacing of the drawn particles): paths stay apart; 1 when nothing moved."""
    if not max_displacement > 0 or not length > 0:
        return 1.0
    raw = target * length / max_displacement
    e = np.floor(np.log10(raw))
    m = raw / 10 ** e
    return float((5 if m >= 5 else 2 if m >= 2 else 1) * 10 ** e)


def draw_fig9_trajectories(traj):
    """Fig. 9: trajectories of the sampled particles, x-z and y-z projections (mm): each particle at its start
    (dot) with its path drawn as start + M (r(t) - start), the displacement magnified M times (M stated; at mm
    scale the real paths are ~um and show only dots), its end marked by a cross."""
    if traj is None or not len(traj):
        return None
    groups, n_all = _subset(traj)
    starts = np.array([[g[c].iloc[0] for c in ("x_m", "y_m", "z_m")] for g in groups])
    moves = [g[["x_m", "y_m", "z_m"]].to_numpy() - s for g, s in zip(groups, starts)]
    umax = max(float(np.max(np.linalg.norm(m, axis=1))) for m in moves)
    M = magnification(umax, _spacing(starts))
    fig, (a, b) = _figure(8.5, 7.2, 2)
    for ax, i in ((a, 0), (b, 1)):
        _lines(ax, [np.column_stack([(s[i] + M * m[:, i]) * 1e3, (s[2] + M * m[:, 2]) * 1e3])
                    for s, m in zip(starts, moves)], lw=1.0)
        ax.plot(starts[:, i] * 1e3, starts[:, 2] * 1e3, "k.", ms=3, label="start")
        ends = np.array([s + M * m[-1] for s, m in zip(starts, moves)])
        ax.plot(ends[:, i] * 1e3, ends[:, 2] * 1e3, "x", color="0.3", ms=3, mew=0.8,
                label=f"end (displacement x {M:g})")
        ax.set_xlabel(f"{'xy'[i]} (mm)")
        ax.set_ylabel("z (mm)")
        ax.set_aspect("equal", adjustable="datalim")
    shown = f"{len(groups)} of {n_all}" if len(groups) < n_all else f"{n_all}"
    a.set_title(f"x-z projection ({shown} sampled particles)", fontsize=9)
    b.set_title("y-z projection", fontsize=9)
    fig.suptitle(f"Fig. 9: trajectories during stabilisation, displacements magnified x {M:g}\n"
                 f"(largest displacement {umax * 1e6:.3g} um)", fontsize=10)
    return _finish(fig, a, legend_kw={"fontsize": 7, "loc": "lower left"})


def fig9_trajectories(traj, path: Path) -> Path | None:
    fig = draw_fig9_trajectories(traj)
    return None if fig is None else _save(fig, path)


def draw_fig9_displacements(traj):
    """Fig. 9b: the distance |r(t) - r(0)| of the sampled particles from their start vs time (um): the band of 10 to
    90 % of the particles, the median and the largest: how far and how fast the particles settle."""
    if traj is None or not len(traj):
        return None
    fig, ax = _figure(6.8, 4.6)
    groups = [g for _, g in traj.groupby("id", sort=True)]
    t0 = float(traj["time_s"].min())
    dist = []
    for g in groups:
        u = g[["x_m", "y_m", "z_m"]].to_numpy() - g[["x_m", "y_m", "z_m"]].to_numpy()[0]
        dist.append(np.column_stack([g["time_s"].to_numpy() - t0, np.linalg.norm(u, axis=1) * 1e6]))
    if len({len(d) for d in dist}) == 1:                   # one time axis: the spread over the particles
        tt = dist[0][:, 0]
        stack = np.stack([d[:, 1] for d in dist])
        lo, hi = np.percentile(stack, [10, 90], axis=0)
        ax.fill_between(tt, lo, hi, color="0.8", label=f"10-90 % of the {len(groups)} sampled particles")
        ax.plot(tt, np.median(stack, axis=0), "k-", lw=1.5, label="median")
        ax.plot(tt, stack.max(axis=0), "r-", lw=0.8, label="largest")
    else:
        _lines(ax, dist, colours=["0.6"] * len(dist), lw=0.6)
        ax.plot([], [], color="0.6", lw=0.6, label=f"each of {len(groups)} sampled particles")
    ax.set_xlabel("time since fragmentation t (s)")
    ax.set_ylabel("distance from its start |r(t) - r(0)| (um)")
    ax.set_title("Fig. 9b: displacement of the sampled particles during stabilisation", fontsize=10)
    return _finish(fig, ax)


def fig9_displacements(traj, path: Path) -> Path | None:
    fig = draw_fig9_displacements(traj)
    return None if fig is None else _save(fig, path)


# --------------------------------------------------------------------------------------------------- Fig. 10
#: what Fig. 10 plots for each test kind: (stress column, y label, title)
FIG10 = {"uniaxial_compression": ("end_wall_pressure_Pa", "end-wall pressure p (MPa)",
                                  "Fig. 10: pressure vs axial strain (compression)"),
         "direct_tension": ("axial_stress_Pa", "grip stress σ (MPa, tensile positive)",
                            "Fig. 10 (direct tension): stress vs elongation")}


def draw_fig10_compression(table, mod: dict, paper: dict | None = None, kind: str = "uniaxial_compression"):
    """Fig. 10: end-wall pressure vs axial strain, the fitted linear segment highlighted, and a line of the
    paper's slope E (1.78 GPa mono, 3.7 GPa poly) through the start of our fitted segment. ``kind``
    "direct_tension": the grips' stress against the elongation (FIG10)."""
    if table is None or not len(table):
        return None
    stress, ylabel, title = FIG10[kind]
    fig, ax = _figure(6.8, 4.8)
    ax.plot(table["axial_strain"], table[stress] / 1e6, ".-", ms=3, lw=0.8, color="0.4",
            label="DEM")
    Ep = _paper(paper, "E_macro_Pa")
    if mod.get("E_Pa") is not None and "in_fit" in table:
        sel = table["in_fit"].to_numpy(bool)
        ax.plot(table["axial_strain"][sel], table[stress][sel] / 1e6, "o", ms=4, mfc="none",
                color="C1", label="fitted segment")
        lo, hi = mod["window_strain"]
        e = np.linspace(lo, hi, 2)
        ax.plot(e, (mod["E_Pa"] * e + mod["intercept_Pa"]) / 1e6, "r-", lw=2,
                label=f"E = {mod['E_Pa'] / 1e9:.3g} GPa, ours (R² = {mod['r2']:.4f})")
        if Ep is not None:
            p0 = mod["E_Pa"] * lo + mod["intercept_Pa"]
            ax.plot(e, (p0 + Ep * (e - lo)) / 1e6, color=PAPER_COLOUR, ls=PAPER_LS, lw=1.8,
                    label=f"{_tag(paper)}: E = {Ep / 1e9:.3g} GPa (slope, through our segment's start)")
    elif Ep is not None:
        ax.plot([], [], color=PAPER_COLOUR, ls=PAPER_LS, label=f"{_tag(paper)}: E = {Ep / 1e9:.3g} GPa (no fit "
                                                                   "of ours to compare)")
    ax.set_xlabel("axial strain ε (1)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    return _finish(fig, ax)


def fig10_compression(table, mod: dict, path: Path, paper: dict | None = None,
                      kind: str = "uniaxial_compression") -> Path | None:
    fig = draw_fig10_compression(table, mod, paper, kind)
    return None if fig is None else _save(fig, path)


# --------------------------------------------------------------------------------------------------- Fig. 11
def draw_fig11_poisson(table, nu: dict):
    """Lateral strain vs axial strain of the body's outer layers per compression dump frame; the frames of the
    nu fit (inside the E window) and the fitted line. The paper reports no Poisson ratio."""
    if table is None or not len(table):
        return None
    fig, ax = _figure(6.8, 4.8)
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
    ax.set_title("Fig. 11: Poisson ratio, lateral vs axial strain (compression; not in the paper)", fontsize=10)
    return _finish(fig, ax)


def fig11_poisson(table, nu: dict, path: Path) -> Path | None:
    fig = draw_fig11_poisson(table, nu)
    return None if fig is None else _save(fig, path)
