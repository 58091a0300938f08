"""Figures of a test run to failure (fragmentation.breakage = "strength"), in the style of postprocess.plots:
each ``figN_*`` writes one PNG and returns its path (None without the data), its ``draw_figN_*`` twin returns the
Figure. Their input is postprocess.failure.post_failure's result.

    fig12  the stress-strain curve to the stop, the peak, the crack initiation and the pre-peak E line; the count
           of broken bonds on a second axis
    fig13  where the bonds broke: x-z and y-z projections of the broken bonds' midpoints coloured by the axial
           strain at the break, over the specimen's particles (grey)
    fig14  the broken bonds' orientations: histogram of the angle to the load axis by mode, against the
           distribution of all the specimen's bonds scaled to the same count
    fig15  the broken-bond count against the axial strain, by failure mode
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .breakage import MODES, UNKNOWN
from .plots import _figure, _finish, _save

MODE_COLOURS = {"tension": "C3", "shear": "C0", "bending": "C2", "twisting": "C4", UNKNOWN: "0.5"}
TEST_LABEL = {"uniaxial_compression": ("axial stress σ (MPa, compressive positive)", "uniaxial compression"),
              "direct_tension": ("axial stress σ (MPa, tensile positive)", "direct tension"),
              "brazilian": ("splitting stress k·2P/(πDt) (MPa; k = 1 for walls)", "Brazilian test (strain = δ/D)")}


def _strain_axis(ax) -> None:
    """Strain ticks as a x 10^k (small strains otherwise print as long overlapping decimals)."""
    ax.ticklabel_format(axis="x", style="sci", scilimits=(-2, 3), useMathText=True)


def _labels(fail: dict) -> tuple[str, str]:
    return TEST_LABEL.get(fail.get("kind"), TEST_LABEL["uniaxial_compression"])


def draw_fig12_stress_strain(fail: dict):
    curve = fail.get("curve")
    if curve is None or not len(curve):
        return None
    res, mod = fail["strength"], fail.get("mod") or {}
    ylabel, test = _labels(fail)
    fig, ax = _figure(7.2, 4.8)
    ax.plot(curve["axial_strain"], curve["axial_stress_Pa"] / 1e6, "-", lw=1.2, color="k", label="DEM")
    if res.get("strength_Pa") is not None:
        ax.plot([res["strain_at_peak"]], [res["strength_Pa"] / 1e6], "v", ms=9, color="C3",
                label=f"peak: strength {res['strength_Pa'] / 1e6:.4g} MPa at ε = {res['strain_at_peak']:.3g}")
    if res.get("crack_initiation_stress_Pa") is not None:
        ax.plot([res["crack_initiation_strain"]], [res["crack_initiation_stress_Pa"] / 1e6], "o", ms=8, mfc="none",
                color="C1", label=f"crack initiation {res['crack_initiation_stress_Pa'] / 1e6:.4g} MPa "
                                  f"(broken bond {res['crack_initiation_count']} of the "
                                  f"{res['n_bonds_broken_at_peak']} by the peak)")
    if mod.get("E_Pa") is not None:
        lo, hi = mod["window_strain"]
        e = np.linspace(lo, hi, 2)
        ax.plot(e, (mod["E_Pa"] * e + mod["intercept_Pa"]) / 1e6, "r-", lw=2.5, alpha=0.6,
                label=f"E = {mod['E_Pa'] / 1e9:.3g} GPa (pre-peak window)")
    ax.set_xlabel("axial strain ε (1)")
    _strain_axis(ax)
    ax.set_ylabel(ylabel)
    ax.set_ylim(bottom=min(0.0, float(np.nanmin(curve["axial_stress_Pa"])) / 1e6))
    count = None
    for c in ("n_bonds_broken", "n_bonds_broken_catalogue"):
        if c in curve:
            count = c
            break
    handles, labels = ax.get_legend_handles_labels()
    if count is not None:
        ax2 = ax.twinx()
        line, = ax2.plot(curve["axial_strain"], curve[count], "--", color="C0", lw=1.2)
        ax2.set_ylabel("broken bonds (count)", color="C0")
        ax2.tick_params(axis="y", colors="C0")
        ax2.set_ylim(bottom=0)
        handles.append(line)
        labels.append("broken bonds (right axis)")
    ax.legend(handles, labels, fontsize=8, loc="upper left")
    ax.set_title(f"Stress-strain curve to failure ({test})")
    return _finish(fig)


def fig12_stress_strain(fail: dict, path: Path) -> Path | None:
    fig = draw_fig12_stress_strain(fail)
    return None if fig is None else _save(fig, path)


def draw_fig13_broken_map(fail: dict):
    cat = fail.get("catalogue")
    if cat is None or not len(cat):
        return None
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    fig, axes = _figure(8.0, 6.0, ncols=2)
    ref = fail.get("reference")
    norm = Normalize(vmin=float(cat["axial_strain"].min()), vmax=float(cat["axial_strain"].max()) or 1e-12)
    for ax, (h, hl) in zip(axes, (("x_m", "x"), ("y_m", "y"))):
        if ref is not None and len(ref["positions"]):
            k = 0 if h == "x_m" else 1
            ax.scatter(ref["positions"][:, k] * 1e3, ref["positions"][:, 2] * 1e3, s=4, color="0.85", lw=0,
                       label="particles (bonding state)")
        ax.scatter(cat[h] * 1e3, cat["z_m"] * 1e3, c=cat["axial_strain"], cmap="viridis", norm=norm, s=14,
                   edgecolors="k", linewidths=0.2, label="broken bonds (midpoint)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel(f"{hl} (mm)")
        ax.set_title(f"{hl}-z projection")
    axes[0].set_ylabel("z (mm), load axis")
    fig.legend(*axes[0].get_legend_handles_labels(), loc="lower center", ncol=2, fontsize=8)
    fig.subplots_adjust(left=0.08, right=0.78, bottom=0.16, wspace=0.25)
    fig.colorbar(ScalarMappable(norm=norm, cmap="viridis"), cax=fig.add_axes((0.82, 0.15, 0.025, 0.7)),
                 label="axial strain at the break (1)")
    fig.suptitle(f"Where the bonds broke ({len(cat)} bonds)")
    return fig


def fig13_broken_map(fail: dict, path: Path) -> Path | None:
    fig = draw_fig13_broken_map(fail)
    return None if fig is None else _save(fig, path)


def draw_fig14_orientation(fail: dict):
    cat = fail.get("catalogue")
    if cat is None or not len(cat):
        return None
    fig, ax = _figure(6.8, 4.8)
    bins = np.linspace(0, 90, 19)
    present = [m for m in MODES + (UNKNOWN,) if (cat["mode"] == m).any()]
    ax.hist([cat.loc[cat["mode"] == m, "angle_to_load_axis_deg"].dropna() for m in present], bins=bins,
            stacked=True, color=[MODE_COLOURS[m] for m in present], label=present, edgecolor="white")
    angles = fail.get("all_bond_angles")
    if angles is not None and len(angles):
        h, _ = np.histogram(angles, bins=bins)
        ax.step(bins, np.append(h, h[-1]) * len(cat) / len(angles), where="post", color="k", lw=1.2,
                label=f"all {len(angles)} bonds, scaled to {len(cat)}")
    ax.set_xlim(0, 90)
    ax.set_xlabel("angle between the bond and the load axis (deg; 0 = along the load)")
    ax.set_ylabel("broken bonds per 5° bin")
    ax.set_title("Orientation of the broken bonds, by failure mode")
    return _finish(fig, ax)


def fig14_orientation(fail: dict, path: Path) -> Path | None:
    fig = draw_fig14_orientation(fail)
    return None if fig is None else _save(fig, path)


def draw_fig15_modes(fail: dict):
    cat = fail.get("catalogue")
    if cat is None or not len(cat):
        return None
    fig, ax = _figure(6.8, 4.8)
    c = cat.sort_values("step", kind="stable")
    e = c["axial_strain"].to_numpy()
    ax.step(np.r_[0.0, e], np.r_[0, np.arange(1, len(c) + 1)], where="post", color="0.6", lw=4, alpha=0.6,
            label=f"all ({len(c)})")
    for m in MODES + (UNKNOWN,):
        sel = (c["mode"] == m).to_numpy()
        if sel.any():
            ax.step(np.r_[0.0, e[sel]], np.r_[0, np.arange(1, sel.sum() + 1)], where="post", color=MODE_COLOURS[m],
                    lw=1.2,
                    label=f"{m} ({int(sel.sum())})")
    peak = (fail.get("strength") or {}).get("strain_at_peak")
    if peak is not None:
        ax.axvline(peak, color="C3", ls=":", lw=1, label=f"peak stress (ε = {peak:.3g})")
    ax.set_xlabel("axial strain ε (1)")
    _strain_axis(ax)
    ax.set_ylabel("broken bonds (cumulative count)")
    ax.set_xlim(left=0)
    ax.set_title("Broken bonds against strain, by failure mode")
    return _finish(fig, ax)


def fig15_modes(fail: dict, path: Path) -> Path | None:
    fig = draw_fig15_modes(fail)
    return None if fig is None else _save(fig, path)


def figures(fail: dict, pdir: Path) -> dict:
    """{figure key: a function that draws it} for postprocess.pipeline's figure loop."""
    return {"fig12": lambda: fig12_stress_strain(fail, pdir / "fig12_stress_strain.png"),
            "fig13": lambda: fig13_broken_map(fail, pdir / "fig13_broken_bonds_map.png"),
            "fig14": lambda: fig14_orientation(fail, pdir / "fig14_broken_bonds_orientation.png"),
            "fig15": lambda: fig15_modes(fail, pdir / "fig15_broken_bonds_modes.png")}
