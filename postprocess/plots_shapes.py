"""Figures of a carved specimen and of the Brazilian test, in the style of postprocess.plots (each ``fig_*`` writes one
PNG and returns its path, None without the data; its ``draw_*`` twin returns the Figure).

    shape      the specimen drawn: its particles at the start of the stabilisation (the bonding state), as circles
               of their radius, in a slice through the centre across the shape's axis and in the projection along
               it, with the nominal
               outline of the shape (dashed) over which A0, the volume and the lateral measures are taken
    brazilian  load against the walls' approach of the Brazilian test, the peak and sigma_t = 2 P / (pi D t)
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import shapes
from .plots import _figure, _finish, _save


def draw_shape(positions, radii, spec: dict, centre):
    """The specimen with its nominal outline: a slice through its centre across the axis and the projection along
    it (None for the prism or without particles)."""
    if spec["shape"] == "prism" or positions is None or not len(positions):
        return None
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle, Rectangle

    x, r = np.asarray(positions, float) * 1e3, np.asarray(radii, float) * 1e3
    c = np.asarray(centre, float) * 1e3
    axis = "xyz".index("z" if spec["shape"] == "cylinder" else "y")
    a, b = [k for k in range(3) if k != axis]
    D = spec["diameter"] * 1e3
    L = (spec["height"] if spec["shape"] == "cylinder" else spec["thickness"]) * 1e3
    fig, axes = _figure(9.0, 5.0, ncols=2)
    mid = np.abs(x[:, axis] - c[axis]) <= r.mean() * 2      # the slice of one mean diameter through the centre
    views = (((a, b), f"mid slice across the axis ({'xyz'[a]}-{'xyz'[b]}, |{'xyz'[axis]} - centre| <= 2 R_mean)", Circle((c[a], c[b]), D / 2, fill=False, ls="--",
                                                                      color="C3", lw=1.5, label="nominal outline")),
             ((a, axis), f"along the axis ({'xyz'[a]}-{'xyz'[axis]})",
              Rectangle((c[a] - D / 2, c[axis] - L / 2), D, L, fill=False, ls="--", color="C3", lw=1.5)))
    for k, (ax, ((h, v), title, outline)) in enumerate(zip(axes, views)):
        order = np.argsort(x[:, 3 - h - v])          # far particles first
        if k == 0:
            order = order[mid[order]]
        ax.add_collection(PatchCollection([Circle((x[i, h], x[i, v]), r[i]) for i in order], facecolor="0.75",
                                          edgecolor="0.35", linewidths=0.3))
        ax.add_patch(outline)
        ax.set_xlim(x[:, h].min() - r.max() * 2, x[:, h].max() + r.max() * 2)
        ax.set_ylim(x[:, v].min() - r.max() * 2, x[:, v].max() + r.max() * 2)
        ax.set_aspect("equal")
        ax.set_xlabel(f"{'xyz'[h]} (mm)")
        ax.set_ylabel(f"{'xyz'[v]} (mm)")
        ax.set_title(title)
    what = (f"cylinder D = {D:.4g} mm, H = {L:.4g} mm (axis z)" if spec["shape"] == "cylinder"
            else f"disc D = {D:.4g} mm, t = {L:.4g} mm (axis y)")
    fig.suptitle(f"The specimen: {what}, {len(x)} particles")
    axes[0].legend(fontsize=8, loc="upper right")
    return _finish(fig)


def fig_shape(positions, radii, spec: dict, centre, path: Path) -> Path | None:
    fig = draw_shape(positions, radii, spec, centre)
    return None if fig is None else _save(fig, path)


def draw_brazilian(table, info: dict | None):
    if table is None or not len(table):
        return None
    fig, ax = _figure(7.2, 4.8)
    big = float(table["load_N"].max()) >= 1e3                  # kN for a kN-scale load, else N
    unit, scale = ("kN", 1e-3) if big else ("N", 1.0)
    ax.plot(table["displacement_m"] * 1e3, table["load_N"] * scale, "-", color="k", lw=1.2, label="DEM")
    jaws = bool(info and info.get("jaw_angle_deg"))
    if info and info.get("peak_load_N") is not None:
        k = float(info.get("arc_factor") or 1.0)
        sigma = k * 2.0 * info["peak_load_N"] / (np.pi * info["diameter_m"] * info["thickness_m"])
        formula = f"{k:.3g}·2P/(πDt)" if jaws else "2P/(πDt)"
        ax.plot([info["displacement_at_peak_m"] * 1e3], [info["peak_load_N"] * scale], "v", ms=9, color="C3",
                label=f"peak P = {info['peak_load_N'] * scale:.4g} {unit}: σ_t = {formula} = {sigma / 1e6:.4g} MPa "
                      f"(D = {info['diameter_m'] * 1e3:.4g} mm, t = {info['thickness_m'] * 1e3:.4g} mm"
                      + (f", jaws 2α = {info['jaw_angle_deg']:.3g}°)" if jaws else ")"))
    what = "jaws" if jaws else "walls"
    ax.set_xlabel(f"{what}' approach δ (mm; from the {what}' start)")
    ax.set_ylabel(f"load P ({unit}), mean of the two {what}")
    ax.set_xlim(left=0)
    ax.set_title("Brazilian test: load against displacement")
    return _finish(fig, ax)


def fig_brazilian(table, info: dict | None, path: Path) -> Path | None:
    fig = draw_brazilian(table, info)
    return None if fig is None else _save(fig, path)


def figures(run, pdir: Path) -> dict:
    """{figure key: a function that draws it} for postprocess.pipeline's figure loop: the shape of a carved
    specimen, the Brazilian test's load curve."""
    out = {}
    spec = shapes.specimen(run.scenario)
    state = run.results.get("specimen_state")
    if spec["shape"] != "prism" and state is not None:
        out["shape"] = lambda: fig_shape(state["positions"], state["radii"], spec, state["centre"],
                                         pdir / "shape_specimen.png")
    fail = run.results.get("brazilian")
    if fail is not None and fail.get("table") is not None:
        out["brazilian"] = lambda: fig_brazilian(fail["table"], run.summary.get("brazilian"),
                                                 pdir / "brazilian_load.png")
    return out
