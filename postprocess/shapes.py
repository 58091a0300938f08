"""Shape-aware measures of a carved specimen ([specimen] shape = "cylinder" | "disc"; generator.shapes), beside the
box measures of postprocess.metrics, which a prism keeps (every function here gives the prism exactly what
metrics gives it).

* Cross-section A0 of a uniaxial test on a cylinder: pi D^2 / 4 with D the nominal diameter of the cut
  (generator.shapes.loading_area): the particles are kept by their centre, so the solid per nominal volume is the
  compacted packing's; the bounding box (the prism's A0) would add the particles standing out of the cut.
* Lateral strain of a cylinder: from the RADIAL positions of its outer layer (the mantle). The layer is chosen in
  the first frame: the particles whose outer surface r_i + R_i (r_i the distance of the centre from the body's axis)
  lies within one mean radius of the mantle's surface, found as the median of the outermost r_i + R_i of the
  mantle's cells (angular sectors x axial bins of one mean diameter), as metrics.outer_layers finds a face plane.
  Per frame the axis passes through the body's centroid; lateral_strain is the 10 %-trimmed mean
  (metrics.layer_displacement) of the layer particles' own radial strains r_i / r_i(0) - 1 (> 0 = expansion); the
  layer's radial displacement u_r (the trimmed mean of r_i - r_i(0)) gives its distortion. The axial strain of the layers is that of the two flat end
  faces' outer layers (metrics.outer_layers on the zmin and zmax faces), as for the prism.
* Distortion against the shape: the faces of a round shape are its two flat faces and the four quadrants of its
  mantle (the quadrant of a layer particle is that of its angle about the axis in the first frame: +a, +b, -a, -b
  of the two axes across it). Each face's outer-layer displacement from the first frame (outwards > 0), in % of the
  body's length across that face (the diameter 2 (r_layer + R_mean) for the mantle, the length between the flat
  faces' layers for them); the distortion is the largest of the six. A body that swells evenly, or turns into an
  oval, shows it; a particle swinging out of the surface does not.
* The cut surface against the interior: the solid fraction (a point-sampling of the spheres on a grid) and the
  mean bond count per particle in the interior (centres more than 2 R_max inside the nominal surface) and in the
  surface shell (centres within one mean diameter of it, inside).
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from demspec.generator import shapes as gshapes

from . import metrics

specimen = gshapes.specimen
is_carved = gshapes.is_carved
QUADRANTS = ("pa", "pb", "na", "nb")        # +a, +b, -a, -b: the mantle's quadrants about the axis


def loading_area(scenario: dict) -> float | None:
    """A0 [m^2] of a uniaxial test (None: the bounding box's, as before): generator.shapes.loading_area."""
    return gshapes.loading_area(specimen(scenario))


def _axes(spec: dict) -> tuple[int, int, int]:
    axis = gshapes.SHAPE_AXIS[spec["shape"]]
    a, b = [k for k in range(3) if k != axis]
    return axis, a, b


def mantle_layer(positions, radii, spec: dict, thickness: float | None = None) -> dict:
    """The mantle's outer layer in one frame: {index, r_face, thickness, quadrant (per layer particle)}."""
    x = np.asarray(positions, dtype=float)
    r = np.asarray(radii, dtype=float)
    axis, a, b = _axes(spec)
    c = x.mean(axis=0)
    rho = np.hypot(x[:, a] - c[a], x[:, b] - c[b])
    theta = np.arctan2(x[:, b] - c[b], x[:, a] - c[a])
    s = rho + r
    r_mean = float(r.mean())
    t = r_mean if thickness is None else float(thickness)
    r_out = max(float(np.median(s)), r_mean)
    n_sectors = max(4, int(2 * math.pi * r_out / (2 * r_mean)))
    sector = np.floor((theta + math.pi) / (2 * math.pi) * n_sectors).astype(np.int64) % n_sectors
    level = np.floor((x[:, axis] - x[:, axis].min()) / (2 * r_mean)).astype(np.int64)
    key = level * n_sectors + sector
    order = np.lexsort((-s, key))
    first = order[np.r_[True, key[order][1:] != key[order][:-1]]]
    s_face = float(np.median(s[first]))
    idx = np.flatnonzero(s >= s_face - t)
    q = np.floor(((theta[idx] + math.pi / 4) % (2 * math.pi)) / (math.pi / 2)).astype(np.int64)  # 0:+a 1:+b 2:-a 3:-b
    return {"index": idx, "r_face": s_face, "thickness": t, "quadrant": q}


def _frames(frames):
    return [fr for fr in frames]


def round_layer_table(frames, thermo: pd.DataFrame | None, spec: dict, thickness: float | None = None
                      ) -> tuple[pd.DataFrame, dict]:
    """Per dump frame of a round shape: the mantle layer's radial displacement (all, and per quadrant) and the flat
    faces' layer positions. Columns step, [time_s], radial_m (the layer's mean centre radius + u_r),
    radial_<q>_m, radial_strain (the trimmed mean of r_i / r_i(0) - 1), radial_strain_<q>, layer_<lo>_m, layer_<hi>_m
    (the flat faces along the axis), left (mantle particles not averaged).
    info: n_mantle, n_<q>, n_<face>, reference_step, thickness_m, r_layer_m, diameter_m, body_length_m."""
    axis, a, b = _axes(spec)
    ax = "xyz"[axis]
    lo_face, hi_face = f"{ax}min", f"{ax}max"
    rows, info, ref = [], {}, None
    for fr in frames:
        x = fr.positions()
        c = x.mean(axis=0)
        rho = np.hypot(x[:, a] - c[a], x[:, b] - c[b])
        if ref is None:
            r = np.asarray(fr["radius"], dtype=float)
            layer = mantle_layer(x, r, spec, thickness)
            faces = metrics.outer_layers(x, r, thickness)
            t = layer["thickness"]
            ref = {"ids": fr.ids[layer["index"]], "rho": rho[layer["index"]], "q": layer["quadrant"],
                   "lo": fr.ids[faces[lo_face]], "hi": fr.ids[faces[hi_face]],
                   "lo_x": x[faces[lo_face], axis], "hi_x": x[faces[hi_face], axis], "t": t}
            r_layer = float(ref["rho"].mean())
            info = {"n_mantle": int(len(ref["ids"])), **{f"n_{q}": int(np.sum(ref["q"] == k))
                                                         for k, q in enumerate(QUADRANTS)},
                    f"n_{lo_face}": int(len(ref["lo"])), f"n_{hi_face}": int(len(ref["hi"])),
                    "reference_step": int(fr.timestep), "thickness_m": t, "r_layer_m": r_layer,
                    "diameter_m": 2.0 * (r_layer + float(r.mean())), "axis": ax,
                    "body_length_m": float(np.mean(x[faces[hi_face], axis] + r[faces[hi_face]])
                                           - np.mean(x[faces[lo_face], axis] - r[faces[lo_face]]))}
        row = {"step": int(fr.timestep)}
        now, was = metrics._matching(fr.ids, ref["ids"])
        u, left = metrics.layer_displacement(rho[now] - ref["rho"][was], ref["t"])
        row["radial_m"] = float(ref["rho"].mean()) + u
        strain = rho[now] / ref["rho"][was] - 1.0               # each layer particle's own radial strain
        row["radial_strain"] = metrics.layer_displacement(strain, math.inf)[0]
        row["left"] = left + len(ref["ids"]) - len(was)
        for k, q in enumerate(QUADRANTS):
            sel = ref["q"][was] == k
            uq = metrics.layer_displacement(rho[now][sel] - ref["rho"][was][sel], ref["t"])[0] if sel.any() \
                else math.nan
            row[f"radial_{q}_m"] = float(ref["rho"].mean()) + uq
            row[f"radial_strain_{q}"] = metrics.layer_displacement(strain[sel], math.inf)[0] if sel.any() \
                else math.nan
        for face, ids, x0 in ((lo_face, ref["lo"], ref["lo_x"]), (hi_face, ref["hi"], ref["hi_x"])):
            n, w = metrics._matching(fr.ids, ids)
            uf = metrics.layer_displacement(x[n, axis] - x0[w], ref["t"])[0]
            row[f"layer_{face}_m"] = float(x0.mean()) + uf
        rows.append(row)
    df = pd.DataFrame(rows).drop_duplicates("step", keep="last").reset_index(drop=True) if rows else \
        pd.DataFrame(columns=["step", "radial_m"])
    if thermo is not None and len(df):
        df.insert(1, "time_s", metrics.frame_times(df["step"], thermo))
    return df, info


#: how nu is measured on a cylinder (summary["nu_method"])
NU_METHOD_CYLINDER = ("nu = -d(lateral strain)/d(axial strain) by least squares over the dump frames inside the E "
                      "window; lateral strain = the 10 %-trimmed mean radial strain of the particles of the cylinder's outer "
                      "(mantle) layer, r_i/r_i(0) - 1 (layer chosen at the first frame, followed by atom id; "
                      "the axis through the body's centroid), axial strain of the end faces' outer layers")


def lateral_table(frames, thermo: pd.DataFrame | None, scenario: dict) -> tuple[pd.DataFrame, dict, str]:
    """(lateral table for metrics.poisson_ratio: step, [time_s], lateral_strain, axial_strain_layers, ...; info;
    method). The prism: metrics.layer_table + metrics.lateral_strain_table (as before); the cylinder: the radial
    strain of its mantle layer and the axial strain of its end layers (the module docstring)."""
    spec = specimen(scenario)
    if spec["shape"] != "cylinder":
        layers, info = metrics.layer_table(frames, thermo)
        return (metrics.lateral_strain_table(layers) if len(layers) else layers), info, metrics.NU_METHOD
    table, info = round_layer_table(frames, thermo, spec)
    if not len(table):
        return table, info, NU_METHOD_CYLINDER
    out = table[[c for c in ("step", "time_s") if c in table]].copy()
    out["lateral_strain"] = table["radial_strain"]
    for q in QUADRANTS:
        out[f"lateral_strain_{q}"] = table[f"radial_strain_{q}"]
    # the x and y strains of the figures: the radial strain of the mantle's quadrants facing +-x and +-y
    out["lateral_strain_x"] = (out["lateral_strain_pa"] + out["lateral_strain_na"]) / 2.0
    out["lateral_strain_y"] = (out["lateral_strain_pb"] + out["lateral_strain_nb"]) / 2.0
    h = table["layer_zmax_m"] - table["layer_zmin_m"]
    out["axial_strain_layers"] = 1.0 - h / h.iloc[0]
    return out, info, NU_METHOD_CYLINDER


def shape_distortion_table(table: pd.DataFrame, info: dict) -> pd.DataFrame:
    """Distortion against the shape per frame of :func:`round_layer_table`: each of the six faces' outer-layer
    displacement from the first frame (expansion_<face>_m, outwards > 0) and in % of the body's length across it
    (distortion_<face>_percent); distortion_shape_percent = the largest."""
    out = table[[c for c in ("step", "time_s") if c in table]].copy()
    cols = []
    for q in QUADRANTS:
        d = table[f"radial_{q}_m"] - table[f"radial_{q}_m"].iloc[0]
        out[f"expansion_mantle_{q}_m"] = d
        out[f"distortion_mantle_{q}_percent"] = 100.0 * d.abs() / info["diameter_m"]
        cols.append(f"distortion_mantle_{q}_percent")
    ax = info["axis"]
    for face, sign in ((f"{ax}min", -1.0), (f"{ax}max", 1.0)):
        d = sign * (table[f"layer_{face}_m"] - table[f"layer_{face}_m"].iloc[0])
        out[f"expansion_{face}_m"] = d
        out[f"distortion_{face}_percent"] = 100.0 * d.abs() / info["body_length_m"]
        cols.append(f"distortion_{face}_percent")
    out["distortion_shape_percent"] = out[cols].max(axis=1)
    return out


SHAPE_DISTORTION_METHOD = ("largest displacement of the outer particle layer of one of the shape's six faces (the "
                           "two flat faces and the four quadrants of the mantle, radially about the body's axis) from "
                           "the first stabilisation frame, in % of the body's length across that face (10 %-trimmed "
                           "mean of the layer's particles; layers chosen in the first frame, followed by atom id)")


def stabilisation_shape(frames, thermo: pd.DataFrame | None, scenario: dict) -> tuple[pd.DataFrame, dict] | None:
    """(distortion table, summary part) of a carved specimen's stabilisation; None for the prism or < 2 frames.
    The summary part: distortion_percent (the headline: distortion_shape_percent at the last frame),
    distortion_shape_faces_percent, distortion_shape_max_during_percent, distortion_shape_layers,
    distortion_shape_method."""
    spec = specimen(scenario)
    if spec["shape"] == "prism":
        return None
    table, info = round_layer_table(frames, thermo, spec)
    if len(table) < 2:
        return None
    dist = shape_distortion_table(table, info)
    last = dist.iloc[-1]
    faces = {c[len("distortion_"):-len("_percent")]: float(last[c]) for c in dist
             if c.startswith("distortion_") and c.endswith("_percent") and c != "distortion_shape_percent"}
    part = {"distortion_percent": float(last["distortion_shape_percent"]),
            "distortion_shape_faces_percent": faces,
            "distortion_shape_max_during_percent": float(dist["distortion_shape_percent"].max()),
            "distortion_shape_layers": info, "distortion_shape_method": SHAPE_DISTORTION_METHOD,
            "distortion_body": f"the {spec['shape']}'s outer layers (distortion against the shape)"}
    return table.merge(dist, on=[c for c in ("step", "time_s") if c in dist]), part


def post_stabilisation(run, frames, thermo: pd.DataFrame | None) -> None:
    """A carved specimen's stabilisation post (postprocess.pipeline): metrics/stabilisation_shape.csv and the
    summary's distortion against the shape (:func:`stabilisation_shape`); the bounding box's headline stays as
    distortion_bounding_box_percent."""
    from .pipeline import write_csv

    shaped = stabilisation_shape(frames, thermo, run.scenario)
    if shaped is None:
        return
    run.art["metrics"].append(write_csv(shaped[0], run.art["mdir"] / "stabilisation_shape.csv"))
    run.summary["distortion_bounding_box_percent"] = run.summary.get("distortion_percent")
    run.summary.update(shaped[1])


# ---- the cut surface against the interior ---------------------------------------------------------------------------

def solid_fraction(positions, radii, inside_fn, bounds, spacing: float) -> float:
    """Solid fraction of a region (inside_fn(points) -> bool) by point-sampling the spheres on a cubic grid of
    `spacing` [m] over `bounds` ((lo, hi) per axis): the grid points inside the region that lie in some sphere, over
    the grid points inside the region (the error of n points is of order 1 / n^(2/3), the boundary's share)."""
    from scipy.spatial import cKDTree

    axes = [np.arange(lo + spacing / 2, hi, spacing) for lo, hi in bounds]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    g = g[inside_fn(g)]
    if not len(g):
        return math.nan
    hit = np.zeros(len(g), dtype=bool)
    for idx in cKDTree(g).query_ball_point(np.asarray(positions, float), np.asarray(radii, float)):
        hit[idx] = True
    return float(hit.mean())


#: the point sampling of surface_vs_interior: at most this many grid points over the body's bounding box
SAMPLING_POINTS = 2_000_000


def surface_depth(points, spec: dict, centre) -> np.ndarray:
    """Distance [m] of each point inside the nominal shape from its surface (< 0 outside)."""
    x = np.asarray(points, dtype=float) - np.asarray(centre, dtype=float)
    axis = gshapes.SHAPE_AXIS[spec["shape"]]
    a, b = [k for k in range(3) if k != axis]
    half = spec["height"] / 2.0 if spec["shape"] == "cylinder" else spec["thickness"] / 2.0
    return np.minimum(spec["diameter"] / 2.0 - np.hypot(x[:, a], x[:, b]), half - np.abs(x[:, axis]))


def surface_vs_interior(positions, radii, bond_pairs, spec: dict, centre, spacing: float | None = None) -> dict:
    """The cut surface against the interior of a carved body at its bonding state: solid fraction and bonds per
    particle (Z after bonding) in the interior (depth > 2 R_max) and in the surface shell (centres within one mean
    diameter of the nominal surface, inside; the solid fraction over the same shell of the nominal shape)."""
    x, r = np.asarray(positions, float), np.asarray(radii, float)
    d_mean, r_max = 2.0 * float(r.mean()), float(r.max())
    lo, hi = (x - r[:, None]).min(axis=0), (x + r[:, None]).max(axis=0)
    spacing = spacing or max(float(r.min()) / 3.0, float(np.prod(hi - lo) / SAMPLING_POINTS) ** (1 / 3))
    depth = surface_depth(x, spec, centre)
    per = np.bincount(np.asarray(bond_pairs, dtype=np.int64).ravel(), minlength=len(x)) if len(bond_pairs) \
        else np.zeros(len(x))
    interior, shell = depth > 2.0 * r_max, (depth >= 0) & (depth <= d_mean)
    bounds = list(zip(lo, hi))
    out = {"interior_rule": f"centres deeper than 2 R_max = {2 * r_max:.4g} m inside the nominal surface",
           "shell_rule": f"centres within one mean diameter {d_mean:.4g} m of the nominal surface, inside",
           "n_interior": int(interior.sum()), "n_shell": int(shell.sum()),
           "Z_interior": float(per[interior].mean()) if interior.any() else None,
           "Z_shell": float(per[shell].mean()) if shell.any() else None,
           "solid_fraction_interior": solid_fraction(x, r, lambda g: surface_depth(g, spec, centre) > 2.0 * r_max,
                                                     bounds, spacing),
           "solid_fraction_shell": solid_fraction(x, r, lambda g: (surface_depth(g, spec, centre) >= 0)
                                                  & (surface_depth(g, spec, centre) <= d_mean), bounds, spacing),
           "grid_spacing_m": spacing}
    return out


def _first_frame(d):
    """The first particle frame of a stage folder (particles.dump), else its final.dump; None without either."""
    from demspec.runner.rundir import iter_dump, read_last_frame

    if d is None:
        return None
    if (d / "particles.dump").is_file():
        for fr in iter_dump(d / "particles.dump", required=("id", "x", "y", "z", "radius")):
            return fr
    if (d / "final.dump").is_file():
        return read_last_frame(d / "final.dump", required=("id", "x", "y", "z", "radius"))
    return None


def post_specimen(run, dirs: dict) -> None:
    """summary["specimen"] of a carved specimen: the shape, its nominal volume, the particles kept and carved away
    (fragmentation.json "specimen"), and the cut surface against the interior (:func:`surface_vs_interior`) at the
    start of the stabilisation (the bonding state); run.results["specimen_state"] for the shape figure. Nothing
    for the prism."""
    import json

    spec = specimen(run.scenario)
    if spec["shape"] == "prism":
        return
    out = {"shape": spec["shape"], **{k: spec[k] for k in gshapes.SHAPE_KEYS[spec["shape"]]},
           "axis": "xyz"[gshapes.SHAPE_AXIS[spec["shape"]]], "volume_m3": gshapes.volume(spec),
           "loading_area_m2": gshapes.loading_area(spec),
           "placement": "centred on the box centre (the compacted box's centre)"}
    frag = dirs.get("fragmentation")
    if frag is not None and (frag / "fragmentation.json").is_file():
        carved = (json.loads((frag / "fragmentation.json").read_text()).get("specimen") or {})
        out.update({k: carved.get(k) for k in ("n_compacted", "n_kept", "n_contacts_kept", "centre_m")})
    fr = _first_frame(dirs.get("stabilisation"))
    if fr is not None:
        x, r = fr.positions(), np.asarray(fr["radius"], float)
        centre = np.asarray(out.get("centre_m") or x.mean(axis=0), float)
        run.results["specimen_state"] = {"positions": x, "radii": r, "centre": centre}
        pairs = np.zeros((0, 2), dtype=np.int64)
        if frag is not None and (frag / "bonds.csv").is_file():
            b = pd.read_csv(frag / "bonds.csv", usecols=["i_id", "j_id"])
            pos = {int(i): k for k, i in enumerate(fr.ids)}
            pairs = np.array([(pos[i], pos[j]) for i, j in zip(b["i_id"], b["j_id"]) if i in pos and j in pos],
                             dtype=np.int64).reshape(-1, 2)
        out["surface"] = surface_vs_interior(x, r, pairs, spec, centre)
        out["surface"]["state"] = f"stabilisation frame {fr.timestep} (the bonded body at its start)"
    run.summary["specimen"] = out
