"""Metrics of the three engine stages (compaction, stabilisation, compression), on DataFrames and arrays.

Everything here is pure (no file I/O except :func:`trajectories_long`, which streams a dump); the
pipeline in :mod:`postprocess.pipeline` reads the run directory and writes ``RUN_DIR/metrics/*.csv``.
Column names carry SI units (``time_s``, ``side_wall_pressure_Pa``); dimensionless quantities carry none.

Rules (also in postprocess/README.md):

* Packing density D(t) = sum_i 4/3 pi R_i^3 / ((xhi-xlo)(yhi-ylo)(zhi-zlo)), walls from thermo.csv.
* Wall pressure of wall w = |wall_w_force_N| / current area of that face; side = mean of xlo xhi ylo yhi,
  end = mean of zlo zhi.
* Gas->solid transition: T_1 is the time of the first thermo row i such that the side-wall pressure is
  above p_thr in rows i, i+1, ..., i+k-1 (k = 10 consecutive rows; fewer if the file ends first), with
  p_thr = max(threshold_Pa, threshold_fraction * max p) (defaults 0 Pa and 1 % of the largest side-wall
  pressure of the stage). D_1 = D(T_1), Z_min = Z(T_1), Z_max = Z at the last row.
* Coordination number: engine Z = 2 n_contacts / N (thermo) and mean c_contacts (dump); geometric Z =
  2 n_pairs / N with n_pairs the pairs with |x_ij| <= (R_i + R_j)(1 + rel_tol) (cKDTree), rel_tol = TOUCH_TOLERANCE
  to absorb round-off for exactly touching spheres.
* Shape distortion (stabilisation): for each face of the body's bounding box (xmin_m .. zmax_m), the
  deviation from the compacted box (final compaction wall positions) in % of the box length along that
  axis; distortion = the largest of the six; :func:`distortion_statistic` gives its mean over the last tenth of
  the stabilisation with the band (min to max) over that window (the secondary number: the headline is the
  outer layers', below).
* Compression: L0 = zmax_m - zmin_m and A0 = (xmax_m - xmin_m)(ymax_m - ymin_m) at the first row of the
  stage; axial strain = (L0 - min(L0, wall_zhi - wall_zlo)) / L0 (0 until the walls touch the body),
  body strain = (L0 - (zmax_m - zmin_m)) / L0 as a second column; pressure = mean |F| of the two end
  walls / A0.
* E window (see :func:`linear_segment`): among the points after the walls touch (strain > 0 and p > 0),
  the longest run of consecutive points whose straight-line fit has R^2 >= 0.995 AND whose first, middle
  and last thirds have slopes within 5 % of the run's slope; ties -> the larger slope. If no run of at
  least ``min_points`` qualifies, the run of at least a third of the points with the best R^2 is used and
  ``rule_satisfied`` is False. ``e_window=(lo, hi)`` fits the points with lo <= strain <= hi instead. A curve
  to failure: the rows up to the peak, the window starting below PRE_CRACK_FRACTION of the peak stress.
* No E from an unloaded compression (:func:`loaded_rows`): fewer than 6 loaded rows (walls on the body, both
  end walls carrying force, pressure > p_min_Pa) or a fitted pressure rise that is not positive or below 1 %
  of the window's largest pressure -> E is None with a reason.
* Outer layers (:func:`outer_layers`, :func:`layer_displacement`): the robust counterpart of the bounding box;
  the robust shape distortion (:func:`robust_distortion_table`) and the Poisson ratio (:func:`poisson_ratio`,
  over the dump frames inside the E window) are measured on them.

Size: ~860 lines, over the project's ~500: pure functions on DataFrames for every stage, grouped by stage below
(geometry and outer layers, compaction, stabilisation, compression and the fit's trust), sharing the column-name
conventions; the compression group is the candidate for a module of its own.
"""
from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Iterable

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from demspec.generator.physics import TOUCH_TOLERANCE, packing_density, sphere_volume   # the one definition of each
from demspec.runner.rundir import END_WALLS, SIDE_WALLS, iter_dump, require_columns

ALL_WALLS = SIDE_WALLS + END_WALLS
FACES = ("xmin", "xmax", "ymin", "ymax", "zmin", "zmax")
_FACE_WALL = {"xmin": "xlo", "xmax": "xhi", "ymin": "ylo", "ymax": "yhi", "zmin": "zlo", "zmax": "zhi"}


# ------------------------------------------------------------------------------------------------- geometry

def solid_volume(radii) -> float:
    """Sum of sphere volumes 4/3 pi R^3 (m^3)."""
    return float(sphere_volume(radii).sum())


def packing_density_box(radii, box_lengths) -> float:
    """Solid volume / box volume (1)."""
    return packing_density(radii, float(np.prod(box_lengths)))


def geometric_contacts(positions, radii, rel_tol: float = TOUCH_TOLERANCE, periodic_box=None):
    """Pairs in contact by geometry: |x_ij| <= (R_i + R_j)(1 + rel_tol), i.e. overlap >= 0.

    Returns (pairs (m, 2) int array with i < j, per-particle contact counts (n,)). ``periodic_box`` (3,)
    lengths enables minimum-image distances (cKDTree boxsize; positions must be inside [0, L)).
    """
    x = np.asarray(positions, dtype=float)
    r = np.asarray(radii, dtype=float)
    n = len(x)
    if n < 2:
        return np.empty((0, 2), dtype=np.int64), np.zeros(n, dtype=np.int64)
    tree = cKDTree(x, boxsize=periodic_box)
    cutoff = 2.0 * r.max() * (1.0 + rel_tol)
    pairs = tree.query_pairs(cutoff, output_type="ndarray")
    if len(pairs):
        d = x[pairs[:, 0]] - x[pairs[:, 1]]
        if periodic_box is not None:
            L = np.asarray(periodic_box, dtype=float)
            d -= L * np.round(d / L)
        dist = np.sqrt(np.einsum("ij,ij->i", d, d))
        pairs = pairs[dist <= (r[pairs[:, 0]] + r[pairs[:, 1]]) * (1.0 + rel_tol)]
    counts = np.bincount(pairs.ravel(), minlength=n) if len(pairs) else np.zeros(n, dtype=np.int64)
    return pairs.astype(np.int64), counts


def coordination_geometric(positions, radii, rel_tol: float = TOUCH_TOLERANCE) -> float:
    """Mean coordination number 2 n_pairs / N from geometry (see :func:`geometric_contacts`)."""
    pairs, _ = geometric_contacts(positions, radii, rel_tol)
    n = len(np.asarray(radii))
    return 2.0 * len(pairs) / n if n else math.nan


def fabric_tensor(positions, radii, rel_tol: float = TOUCH_TOLERANCE) -> np.ndarray:
    """Contact-normal fabric tensor F_ij = <n_i n_j> over the geometric contacts (:func:`geometric_contacts`),
    n the unit branch vector of a pair (Satake 1982, "Fabric tensor in granular materials", IUTAM Symp. Deft;
    Oda 1982). Dimensionless, symmetric, trace 1; an isotropic contact network gives I/3, a deviator
    (e.g. F_zz - (F_xx + F_yy)/2, or F_xx - F_yy in the cross-section) measures its anisotropy. All NaN
    without contacts."""
    x = np.asarray(positions, dtype=float)
    pairs, _ = geometric_contacts(x, radii, rel_tol)
    if len(pairs) == 0:
        return np.full((3, 3), math.nan)
    n = x[pairs[:, 1]] - x[pairs[:, 0]]
    n /= np.linalg.norm(n, axis=1)[:, None]
    return n.T @ n / len(n)


# ------------------------------------------------------------------------ outer layers (robust face positions)

_FACE_AXIS = {"xmin": 0, "xmax": 0, "ymin": 1, "ymax": 1, "zmin": 2, "zmax": 2}


def outer_layers(positions, radii, thickness: float | None = None) -> dict[str, np.ndarray]:
    """The outer layer of particles of each face of a box-shaped body: {face: indices into positions}.

    For face ``xmin`` the surface coordinate of particle i is s_i = x_i - R_i (``xmax``: x_i + R_i). The face
    plane is found robustly: the face is cut into square columns of one mean diameter 2 R_mean (in the two
    other axes), the outermost s_i of each column is taken, and the face plane s_f is their MEDIAN, so that
    neither a particle standing out of the body nor an empty column moves it. The outer layer is every
    particle with s_i within ``thickness`` (default one mean radius) of s_f on the inside, plus any standing
    out beyond it. On a <100> face of an FCC block this is exactly the face's atomic layer (the next one lies
    sqrt(2) R deeper).
    """
    x = np.asarray(positions, dtype=float)
    r = np.asarray(radii, dtype=float)
    if len(x) == 0:
        return {f: np.empty(0, dtype=np.int64) for f in FACES}
    r_mean = float(r.mean())
    t = r_mean if thickness is None else float(thickness)
    out = {}
    for f in FACES:
        ax = _FACE_AXIS[f]
        sign = 1.0 if f.endswith("max") else -1.0
        s = sign * (x[:, ax] + sign * r)          # outward coordinate of each particle's surface
        others = [a for a in range(3) if a != ax]
        col = np.floor((x[:, others] - x[:, others].min(axis=0)) / (2.0 * r_mean)).astype(np.int64)
        key = col[:, 0] * (int(col[:, 1].max()) + 1) + col[:, 1]
        order = np.lexsort((-s, key))             # per column, outermost first
        first = order[np.r_[True, key[order][1:] != key[order][:-1]]]
        s_face = float(np.median(s[first]))
        out[f] = np.flatnonzero(s >= s_face - t)
    return out


def _matching(frame_ids, want) -> tuple[np.ndarray, np.ndarray]:
    """(rows in the frame, rows in ``want``) of the atom ids ``want`` present in a frame (ids sorted ascending,
    as :func:`runner.readers.iter_dump` yields them); lost atoms are skipped."""
    ids = np.asarray(frame_ids)
    k = np.searchsorted(ids, want)
    inside = np.flatnonzero(k < len(ids))
    hit = inside[ids[k[inside]] == want[inside]]
    return k[hit], hit


#: fraction of a layer's particle displacements cut at EACH end before averaging (:func:`trim_mean`)
LAYER_TRIM = 0.1


def trim_mean(u: np.ndarray, cut: float) -> float:
    """Mean of the 1-D array u after cutting int(cut n) values at each end: scipy.stats.trim_mean's rule and
    arithmetic (np.partition, then the mean of the middle), without importing scipy.stats (0.4 s)."""
    n = len(u)
    lo = int(cut * n)
    hi = n - lo
    if lo >= hi:
        raise ValueError("trim_mean: nothing left after cutting")
    return float(np.mean(np.partition(u, (lo, hi - 1))[lo:hi]))


def layer_displacement(u, thickness: float, trim: float = LAYER_TRIM) -> tuple[float, int]:
    """Displacement (m) of a face's outer layer from its particles' displacements ``u`` along the face normal: the
    mean of the central 80 % of them (``trim`` = 10 % cut at each end, scipy.stats.trim_mean), so that up to a
    tenth of the layer's particles can leave it in either direction (an unbonded particle drifting through the
    body, one standing out of the surface) without moving the face. Also returns the number of particles that
    left the layer, i.e. moved farther than ``thickness`` from the layer's median displacement (a diagnostic)."""
    u = np.asarray(u, dtype=float)
    u = u[np.isfinite(u)]
    if not len(u):
        return math.nan, 0
    left = int(np.sum(np.abs(u - np.median(u)) > thickness))
    return float(trim_mean(u, trim)), left


def layer_table(frames: Iterable, thermo: pd.DataFrame | None = None, thickness: float | None = None
                ) -> tuple[pd.DataFrame, dict]:
    """Mean position of the outer layer of each face per dump frame (the robust counterpart of the bounding
    box). The layers are chosen once, in the FIRST frame (:func:`outer_layers`), and followed by atom id; a
    layer's position is its mean centre in the first frame plus its displacement (:func:`layer_displacement`).

    frames : dump frames (:class:`runner.readers.Frame`, with a ``radius`` column), in time order.
    Returns (table, info): table columns step, time_s (if thermo), layer_<face>_m (6 faces), left_<face> (layer
    particles not averaged in that frame); info = {n_<face>: particles in each layer, reference_step,
    thickness_m, body_length_<ax>_m (between the opposite layers' mean surfaces in the first frame)}.
    """
    rows, info, layers, ref, t = [], {}, None, {}, 0.0
    for fr in frames:
        x = fr.positions()
        if layers is None:
            r = fr["radius"]
            idx = outer_layers(x, r, thickness)
            layers = {f: fr.ids[i] for f, i in idx.items()}
            ref = {f: x[i, _FACE_AXIS[f]] for f, i in idx.items()}
            t = float(r.mean()) if thickness is None else float(thickness)
            info = {f"n_{f}": int(len(i)) for f, i in idx.items()}
            info["reference_step"] = int(fr.timestep)
            info["thickness_m"] = t
            for ax, a in (("x", 0), ("y", 1), ("z", 2)):
                hi = float(np.mean(x[idx[f"{ax}max"], a] + r[idx[f"{ax}max"]]))
                lo = float(np.mean(x[idx[f"{ax}min"], a] - r[idx[f"{ax}min"]]))
                info[f"body_length_{ax}_m"] = hi - lo
        row = {"step": int(fr.timestep)}
        for f in FACES:
            rows_now, rows_ref = _matching(fr.ids, layers[f])
            u, left = layer_displacement(x[rows_now, _FACE_AXIS[f]] - ref[f][rows_ref], t)
            row[f"layer_{f}_m"] = float(ref[f].mean()) + u if len(ref[f]) else math.nan
            row[f"left_{f}"] = left + len(ref[f]) - len(rows_ref)
        rows.append(row)
    df = pd.DataFrame(rows, columns=["step"] + [f"layer_{f}_m" for f in FACES] + [f"left_{f}" for f in FACES])
    df = df.drop_duplicates("step", keep="last").reset_index(drop=True)
    if thermo is not None and len(df):
        df.insert(1, "time_s", frame_times(df["step"], thermo))
    return df, info


def robust_distortion_table(layers: pd.DataFrame, info: dict) -> pd.DataFrame:
    """Robust shape distortion per dump frame, from :func:`layer_table`: for each face, the displacement of the
    mean position of its outer layer from the first frame (expansion_robust_<face>_m, > 0 outwards) and that in %
    of the body's length along the axis (distortion_robust_<face>_percent); distortion_robust_percent = the
    largest of the six. Single particles moving out of a face, or through it, do not move it
    (:func:`layer_displacement`)."""
    out = layers[[c for c in ("step", "time_s") if c in layers]].copy()
    cols = []
    for f in FACES:
        sign = 1.0 if f.endswith("max") else -1.0
        d = sign * (layers[f"layer_{f}_m"] - layers[f"layer_{f}_m"].iloc[0])
        out[f"expansion_robust_{f}_m"] = d
        out[f"distortion_robust_{f}_percent"] = 100.0 * d.abs() / info[f"body_length_{f[0]}_m"]
        cols.append(f"distortion_robust_{f}_percent")
    out["distortion_robust_percent"] = out[cols].max(axis=1)
    return out


def lateral_strain_table(layers: pd.DataFrame) -> pd.DataFrame:
    """Strains of the body per dump frame of the compression from its outer layers (:func:`layer_table`):
    widths between the mean centres of opposite layers, relative to the first frame.
    lateral_strain_<ax> = W_ax / W_ax(0) - 1 (x, y; > 0 = expansion), lateral_strain = their mean,
    axial_strain_layers = 1 - H / H(0) with H between the zmin and zmax layers (> 0 = shortening)."""
    out = layers[[c for c in ("step", "time_s") if c in layers]].copy()
    for ax in "xy":
        w = layers[f"layer_{ax}max_m"] - layers[f"layer_{ax}min_m"]
        out[f"lateral_strain_{ax}"] = w / w.iloc[0] - 1.0
    out["lateral_strain"] = (out["lateral_strain_x"] + out["lateral_strain_y"]) / 2.0
    h = layers["layer_zmax_m"] - layers["layer_zmin_m"]
    out["axial_strain_layers"] = 1.0 - h / h.iloc[0]
    return out


#: how nu_macro is measured (summary.json["nu_method"], the report)
NU_METHOD = ("nu = -d(lateral strain)/d(axial strain) by least squares over the dump frames inside the E window; "
             "strains of the outer particle layers of the faces (layers chosen at the first compression frame and "
             "followed by atom id, each moving by the 10 %-trimmed mean of its particles' displacements; lateral = "
             "mean of x and y), not of the bounding box")


def poisson_ratio(lateral: pd.DataFrame, compression: pd.DataFrame, step_window: tuple[int, int] | None,
                  min_frames: int = 2) -> dict:
    """Macroscopic Poisson ratio nu = d(lateral_strain) / d(axial_strain_layers) (strains of
    :func:`lateral_strain_table`; lateral expansion and axial shortening both > 0) over the frames whose step
    lies in ``step_window`` (the first and last step of the E fit), at least ``min_frames`` of them.

    compression : :func:`compression_table` output (its axial_strain is interpolated to each frame as
    ``axial_strain_walls``, for the table). Returns {nu, r2, n_frames, window_step, method, reason, table};
    nu None with a reason when it cannot be measured.
    """
    table = lateral.copy()
    table["axial_strain_walls"] = np.interp(table["step"], compression["step"], compression["axial_strain"])
    table["in_fit"] = False
    result = {"nu": None, "r2": None, "n_frames": 0, "window_step": None, "method": NU_METHOD, "reason": None}
    if step_window is None:
        return result | {"reason": "no E window (no E)", "table": table}
    lo, hi = step_window
    sel = np.flatnonzero((table["step"] >= lo) & (table["step"] <= hi)
                         & np.isfinite(table["lateral_strain"]) & np.isfinite(table["axial_strain_layers"]))
    result["n_frames"], result["window_step"] = int(len(sel)), [int(lo), int(hi)]
    if len(sel) < min_frames:
        return result | {"reason": f"{len(sel)} dump frame(s) inside the E window (steps {lo}-{hi}), at least "
                                   f"{min_frames} needed: lower compression.strain_per_dump", "table": table}
    ea = table["axial_strain_layers"].to_numpy()[sel]
    el = table["lateral_strain"].to_numpy()[sel]
    if np.ptp(ea) <= 0:
        return result | {"reason": "the axial strain of the layers does not change inside the E window",
                         "table": table}
    fit = _line_fit(ea, el)
    table.loc[table.index[sel], "in_fit"] = True
    return result | {"nu": fit["slope"], "r2": fit["r2"], "table": table}


def poisson_ratio_bounding_box(compression: pd.DataFrame, thermo: pd.DataFrame) -> float | None:
    """The bounding-box counterpart of :func:`poisson_ratio` (for comparison only: single particles move it):
    slope of the mean lateral strain of the bounding box (thermo xmin_m..ymax_m) against its axial strain
    (axial_strain_body) over the thermo rows of the E fit (``in_fit``). None without those columns."""
    if "in_fit" not in compression or "axial_strain_body" not in compression or \
            not all(f"{f}_m" in thermo for f in FACES[:4]):
        return None
    sel = compression["in_fit"].to_numpy(bool)
    if sel.sum() < 2:
        return None
    wx = (thermo["xmax_m"] - thermo["xmin_m"]).to_numpy()
    wy = (thermo["ymax_m"] - thermo["ymin_m"]).to_numpy()
    lat = (wx / wx[0] + wy / wy[0]) / 2.0 - 1.0
    ax = compression["axial_strain_body"].to_numpy()
    if np.ptp(ax[sel]) <= 0:
        return None
    return _line_fit(ax[sel], lat[sel])["slope"]


# ----------------------------------------------------------------------------------------------- compaction

def wall_lengths(thermo: pd.DataFrame) -> pd.DataFrame:
    """Box lengths between the walls (m): columns box_x_m, box_y_m, box_z_m (NaN where walls are absent)."""
    out = pd.DataFrame(index=thermo.index)
    for ax in "xyz":
        lo, hi = f"wall_{ax}lo_position_m", f"wall_{ax}hi_position_m"
        out[f"box_{ax}_m"] = (thermo[hi] - thermo[lo]) if lo in thermo and hi in thermo else np.nan
    return out


def wall_pressures(thermo: pd.DataFrame, walls: Iterable[str], areas: dict[str, pd.Series | float]) -> pd.DataFrame:
    """|wall_w_force_N| / area_w for each wall w (Pa); columns pressure_<w>_Pa."""
    out = pd.DataFrame(index=thermo.index)
    for w in walls:
        out[f"pressure_{w}_Pa"] = thermo[f"wall_{w}_force_N"].abs() / areas[w]
    return out


def compaction_table(thermo: pd.DataFrame, radii, n_particles: int | None = None,
                     source: str = "compaction/thermo.csv") -> pd.DataFrame:
    """Per thermo row: time, box, packing density, wall pressures, engine coordination number.

    Needs the six wall positions; forces and n_contacts are used when present.
    """
    require_columns(thermo, ("time_s",) + tuple(f"wall_{w}_position_m" for w in ALL_WALLS),
                    metric="packing density", source=source)
    n = int(n_particles if n_particles is not None else len(np.asarray(radii)))
    out = pd.DataFrame({"step": thermo["step"] if "step" in thermo else np.arange(len(thermo)),
                        "time_s": thermo["time_s"]})
    L = wall_lengths(thermo)
    out = pd.concat([out, L], axis=1)
    out["box_volume_m3"] = L["box_x_m"] * L["box_y_m"] * L["box_z_m"]
    out["packing_density"] = solid_volume(radii) / out["box_volume_m3"]
    areas = {"xlo": L["box_y_m"] * L["box_z_m"], "xhi": L["box_y_m"] * L["box_z_m"],
             "ylo": L["box_x_m"] * L["box_z_m"], "yhi": L["box_x_m"] * L["box_z_m"],
             "zlo": L["box_x_m"] * L["box_y_m"], "zhi": L["box_x_m"] * L["box_y_m"]}
    have = [w for w in ALL_WALLS if f"wall_{w}_force_N" in thermo]
    P = wall_pressures(thermo, have, areas)
    out = pd.concat([out, P], axis=1)
    if all(w in have for w in SIDE_WALLS):
        out["side_wall_pressure_Pa"] = P[[f"pressure_{w}_Pa" for w in SIDE_WALLS]].mean(axis=1)
    if all(w in have for w in END_WALLS):
        out["end_wall_pressure_Pa"] = P[[f"pressure_{w}_Pa" for w in END_WALLS]].mean(axis=1)
    if "n_contacts" in thermo and n > 0:
        out["coordination_number_thermo"] = 2.0 * thermo["n_contacts"] / n
    return out


def detect_transition(time, pressure, threshold_fraction: float = 0.01, threshold_Pa: float = 0.0,
                      k: int = 10) -> dict | None:
    """Gas->solid transition: first row i with pressure > p_thr in rows i .. i+k-1 (sustained rise).

    p_thr = max(threshold_Pa, threshold_fraction * max(pressure)). If fewer than k rows remain after i,
    all remaining rows must be above p_thr. Returns {index, time_s, threshold_Pa, k} or None (no rise,
    or an all-zero pressure).
    """
    t = np.asarray(time, dtype=float)
    p = np.asarray(pressure, dtype=float)
    if len(p) == 0 or not np.isfinite(p).any():
        return None
    pmax = float(np.nanmax(p))
    thr = max(float(threshold_Pa), threshold_fraction * pmax)
    if pmax <= 0 or pmax <= thr:
        return None
    above = np.nan_to_num(p, nan=-np.inf) > thr
    n = len(p)
    # run[i] = number of consecutive True starting at i
    run = np.zeros(n + 1, dtype=np.int64)
    for i in range(n - 1, -1, -1):  # O(n) and n = thermo rows (~10^3-10^5)
        run[i] = run[i + 1] + 1 if above[i] else 0
    need = np.minimum(k, n - np.arange(n))
    hits = np.flatnonzero(above & (run[:n] >= need))
    if not len(hits):
        return None
    i = int(hits[0])
    return {"index": i, "time_s": float(t[i]), "threshold_Pa": thr, "k": int(k)}


def frame_times(steps, thermo: pd.DataFrame) -> np.ndarray:
    """Simulation time of dump steps from thermo (step, time_s): linear interpolation, extrapolated with
    the mean time per step outside the thermo range."""
    steps = np.asarray(steps, dtype=float)
    s = thermo["step"].to_numpy(dtype=float)
    t = thermo["time_s"].to_numpy(dtype=float)
    if len(s) == 0:
        return np.full(len(steps), np.nan)
    if len(s) == 1:
        return np.full(len(steps), t[0])
    dt = (t[-1] - t[0]) / (s[-1] - s[0]) if s[-1] != s[0] else 0.0
    out = np.interp(steps, s, t)
    out = np.where(steps < s[0], t[0] + (steps - s[0]) * dt, out)
    out = np.where(steps > s[-1], t[-1] + (steps - s[-1]) * dt, out)
    return out


def frames_table(dump_path: str | Path, thermo: pd.DataFrame | None, radii_by_id: pd.Series | None = None,
                 comp: pd.DataFrame | None = None, rel_tol: float = TOUCH_TOLERANCE) -> pd.DataFrame:
    """Per dump frame: step, time_s, n_atoms, coordination_number_dump (mean c_contacts),
    coordination_number_geometric, packing_density (interpolated from ``comp`` at the frame time).

    Radii from the dump's ``radius`` column, else from ``radii_by_id`` (packing.csv).
    """
    rows = []
    for fr in iter_dump(dump_path, required=("id", "x", "y", "z")):
        if "radius" in fr:
            r = fr["radius"]
        elif radii_by_id is not None:
            r = radii_by_id.reindex(fr.ids).to_numpy()
            if np.isnan(r).any():
                raise ValueError(f"{dump_path}: frame {fr.index} (timestep {fr.timestep}): atom ids not in "
                                 f"packing.csv")
        else:
            raise ValueError(f"{dump_path}: no radius column and no packing.csv radii")
        row = {"step": fr.timestep, "n_atoms": fr.natoms,
               "coordination_number_dump": float(np.mean(fr["c_contacts"])) if "c_contacts" in fr else math.nan,
               "coordination_number_geometric": coordination_geometric(fr.positions(), r, rel_tol)}
        rows.append(row)
    df = pd.DataFrame(rows, columns=["step", "n_atoms", "coordination_number_dump",
                                     "coordination_number_geometric"])
    if thermo is not None and len(df):
        df.insert(1, "time_s", frame_times(df["step"], thermo))
        if comp is not None and "packing_density" in comp:
            df["packing_density"] = np.interp(df["time_s"], comp["time_s"], comp["packing_density"])
    return df


def compaction_summary(comp: pd.DataFrame, frames: pd.DataFrame | None = None, **transition_kw) -> dict:
    """D_initial, D_final, transition (T_1, D_1), Z_min at T_1 and Z_max at the end, from
    :func:`compaction_table` (engine Z; dump Z nearest in time if thermo has no n_contacts)."""
    out = {"D_initial": float(comp["packing_density"].iloc[0]), "D_final": float(comp["packing_density"].iloc[-1]),
           "T_transition": None, "D_transition": None, "Z_min": None, "Z_max": None, "transition": None,
           "side_wall_pressure_final_Pa": None, "Z_source": None}
    if "side_wall_pressure_Pa" in comp:
        out["side_wall_pressure_final_Pa"] = float(comp["side_wall_pressure_Pa"].iloc[-1])
        tr = detect_transition(comp["time_s"], comp["side_wall_pressure_Pa"], **transition_kw)
        out["transition"] = tr
        if tr:
            out["T_transition"] = tr["time_s"]
            out["D_transition"] = float(comp["packing_density"].iloc[tr["index"]])
    zcol, zt, zv = None, None, None
    if "coordination_number_thermo" in comp:
        zt, zv, out["Z_source"] = comp["time_s"].to_numpy(), comp["coordination_number_thermo"].to_numpy(), "thermo n_contacts"
    elif frames is not None and len(frames) and "time_s" in frames:
        for zcol in ("coordination_number_dump", "coordination_number_geometric"):
            if frames[zcol].notna().any():
                zt, zv, out["Z_source"] = frames["time_s"].to_numpy(), frames[zcol].to_numpy(), f"dump {zcol}"
                break
    if zv is not None and len(zv):
        out["Z_max"] = float(zv[-1])
        if out["T_transition"] is not None:
            out["Z_min"] = float(zv[int(np.argmin(np.abs(zt - out["T_transition"])))])
    return out


# --------------------------------------------------------------------------------------------- stabilisation

def compacted_box(comp_thermo: pd.DataFrame) -> dict[str, float]:
    """Final wall positions of compaction: {xlo: .., xhi: .., ..} (m)."""
    return {w: float(comp_thermo[f"wall_{w}_position_m"].iloc[-1]) for w in ALL_WALLS
            if f"wall_{w}_position_m" in comp_thermo}


def stabilisation_table(thermo: pd.DataFrame, box: dict[str, float] | None,
                        source: str = "stabilisation/thermo.csv") -> pd.DataFrame:
    """Per row: time_s, stage_time_s, kinetic energies (J) and shape distortion (%).

    ``box`` = compacted box (:func:`compacted_box`); None -> the body's bounding box at the first row is
    the reference (stated in the summary).
    """
    out = pd.DataFrame({"step": thermo["step"] if "step" in thermo else np.arange(len(thermo)),
                        "time_s": thermo["time_s"]})
    out["stage_time_s"] = out["time_s"] - out["time_s"].iloc[0]
    for c in ("ke_translational_J", "ke_rotational_J"):
        if c in thermo:
            out[c] = thermo[c]
    if all(f"{f}_m" in thermo for f in FACES):
        if box is None or not all(w in box for w in ALL_WALLS):
            box = {_FACE_WALL[f]: float(thermo[f"{f}_m"].iloc[0]) for f in FACES}
        length = {ax: box[f"{ax}hi"] - box[f"{ax}lo"] for ax in "xyz"}
        cols = []
        for f in FACES:
            c = f"distortion_{f}_percent"
            out[c] = 100.0 * (thermo[f"{f}_m"] - box[_FACE_WALL[f]]).abs() / length[f[0]]
            cols.append(c)
        out["distortion_percent"] = out[cols].max(axis=1)
        # signed: positive = the body is larger than the box on that face (expansion)
        for f in FACES:
            sign = 1.0 if f.endswith("max") else -1.0
            out[f"expansion_{f}_m"] = sign * (thermo[f"{f}_m"] - box[_FACE_WALL[f]])
    return out


def held_body_thermo(thermo: pd.DataFrame) -> pd.DataFrame | None:
    """The stabilisation thermo with the held body's bounding box (held_xmin_m.., reported when the body keeps loose
    particles: generator.loose) in place of the all-particle one (xmin_m..); None without those columns."""
    held = [f"held_{f}_m" for f in FACES]
    if not all(c in thermo for c in held):
        return None
    return thermo.drop(columns=[f"{f}_m" for f in FACES]).rename(columns=dict(zip(held, (f"{f}_m" for f in FACES))))


#: the headline shape distortion is the mean over the last DISTORTION_TAIL of the stabilisation time
DISTORTION_TAIL = 0.1


def distortion_statistic(stab: pd.DataFrame, tail: float = DISTORTION_TAIL) -> dict | None:
    """The headline shape distortion (%) of a :func:`stabilisation_table`: the mean of ``distortion_percent`` over
    the rows with stage_time_s >= (1 - tail) x the stage's duration (the last tenth by default), with its band
    over that window (min, max, sample std) and the last sample. The signal swings with the body's vibration
    (0 to ~0.01 % in tiny), so one sample is not a statistic. None without the column or rows."""
    if stab is None or "distortion_percent" not in stab or not len(stab):
        return None
    t = stab["stage_time_s"].to_numpy(float)
    d = stab["distortion_percent"].to_numpy(float)
    t_from = (1.0 - tail) * float(t[-1])
    w = d[t >= t_from]
    return {"mean_percent": float(np.mean(w)), "min_percent": float(np.min(w)), "max_percent": float(np.max(w)),
            "std_percent": float(np.std(w, ddof=1)) if len(w) > 1 else 0.0, "last_percent": float(d[-1]),
            "window_s": [t_from, float(t[-1])], "rows": int(len(w)), "tail": tail,
            "definition": (f"mean of the bounding-box distortion over the last {tail:.0%} of the stabilisation "
                           f"(stage time {t_from:.4g} to {float(t[-1]):.4g} s, {len(w)} thermo rows); band = min "
                           f"to max over that window")}


def trajectories_long(dump_path: str | Path, thermo: pd.DataFrame | None) -> pd.DataFrame:
    """Trajectories of the dumped (sampled) particles, long format: id, step, time_s, x_m, y_m, z_m."""
    ids, steps, xyz = [], [], []
    for fr in iter_dump(dump_path, required=("id", "x", "y", "z")):
        ids.append(np.asarray(fr.ids))
        steps.append(np.full(len(fr.ids), fr.timestep, dtype=np.int64))
        xyz.append(fr.positions())
    if not ids:
        return pd.DataFrame(columns=["id", "step", "time_s", "x_m", "y_m", "z_m"])
    x = np.concatenate(xyz)   # one table at the end: a DataFrame per frame cost ~1.5 ms x thousands of frames
    df = pd.DataFrame({"id": np.concatenate(ids), "step": np.concatenate(steps), "x_m": x[:, 0], "y_m": x[:, 1],
                       "z_m": x[:, 2]})
    df.insert(2, "time_s", frame_times(df["step"], thermo) if thermo is not None else np.nan)
    return df.sort_values(["id", "step"], kind="stable").reset_index(drop=True)


# ----------------------------------------------------------------------------------------------- compression

def compression_table(thermo: pd.DataFrame, L0: float | None = None, A0: float | None = None,
                      source: str = "compression/thermo.csv") -> tuple[pd.DataFrame, float, float]:
    """Axial strain and end-wall pressure per row. Returns (table, L0_m, A0_m2).

    L0 (m): initial specimen length, default zmax_m - zmin_m at the first row. A0 (m^2): cross-section,
    default (xmax_m - xmin_m)(ymax_m - ymin_m) at the first row. Pass them explicitly for a test geometry.
    """
    require_columns(thermo, ("time_s", "wall_zlo_force_N", "wall_zhi_force_N"), metric="compression",
                    source=source)
    if L0 is None:
        require_columns(thermo, ("zmin_m", "zmax_m"), metric="compression length L0", source=source)
        L0 = float(thermo["zmax_m"].iloc[0] - thermo["zmin_m"].iloc[0])
    if A0 is None:
        require_columns(thermo, ("xmin_m", "xmax_m", "ymin_m", "ymax_m"), metric="compression area A0",
                        source=source)
        A0 = float((thermo["xmax_m"].iloc[0] - thermo["xmin_m"].iloc[0])
                   * (thermo["ymax_m"].iloc[0] - thermo["ymin_m"].iloc[0]))
    out = pd.DataFrame({"step": thermo["step"] if "step" in thermo else np.arange(len(thermo)),
                        "time_s": thermo["time_s"]})
    if "wall_zlo_position_m" in thermo and "wall_zhi_position_m" in thermo:
        gap = thermo["wall_zhi_position_m"] - thermo["wall_zlo_position_m"]
        out["wall_gap_m"] = gap
        out["axial_strain"] = (L0 - np.minimum(gap, L0)) / L0
    if "zmin_m" in thermo and "zmax_m" in thermo:
        out["specimen_length_m"] = thermo["zmax_m"] - thermo["zmin_m"]
        out["axial_strain_body"] = (L0 - out["specimen_length_m"]) / L0
        if "axial_strain" not in out:
            out["axial_strain"] = out["axial_strain_body"]
    if "axial_strain" not in out:
        raise ValueError(f"{source}: neither end-wall positions nor zmin_m/zmax_m: no axial strain")
    out["end_wall_pressure_Pa"] = (thermo["wall_zlo_force_N"].abs() + thermo["wall_zhi_force_N"].abs()) / 2.0 / A0
    return out, L0, A0


def _window_stats(P, i, j):
    L = j - i
    sx, sy, sxx, syy, sxy = (p[j] - p[i] for p in P)
    vxx = sxx - sx * sx / L
    vyy = syy - sy * sy / L
    vxy = sxy - sx * sy / L
    with np.errstate(all="ignore"):
        slope = vxy / vxx
        r2 = np.where(vyy > 0, vxy * vxy / (vxx * vyy), 1.0)
    return slope, r2


def linear_segment(x, y, r2_min: float = 0.995, slope_tol: float = 0.05, min_points: int = 6,
                   max_start: int | None = None) -> dict:
    """Longest run of consecutive points that is a straight line (the E window rule).

    A run qualifies if its least-squares line has R^2 >= r2_min and the slopes of its first, middle and
    last thirds (each at least 3 points) are all within slope_tol x its slope. The longest qualifying run
    wins; ties -> the larger slope. Fallback when none of >= min_points qualifies: the run of at least
    max(min_points, n // 3) points with the highest R^2 (``rule_satisfied`` False). ``max_start``: only runs
    that start at or before this index count (a test to failure: the elastic part, compression_modulus).
    Returns {slope, intercept, r2, i0, i1 (inclusive), x_lo, x_hi, n_points, rule_satisfied}.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    n = len(x)
    if n < max(3, min_points):
        raise ValueError(f"linear segment needs at least {max(3, min_points)} points, got {n}")
    xm, xs = x.mean(), x.std() or 1.0
    ym, ys = y.mean(), y.std() or 1.0
    u, v = (x - xm) / xs, (y - ym) / ys

    def csum(a):
        return np.concatenate([[0.0], np.cumsum(a)])

    P = [csum(u), csum(v), csum(u * u), csum(v * v), csum(u * v)]
    best = None
    last_start = n if max_start is None else max(0, int(max_start))
    for L in range(n, min_points - 1, -1):
        i = np.arange(0, min(n - L, last_start) + 1)
        j = i + L
        s, r2 = _window_stats(P, i, j)
        t = max(3, L // 3)
        s1, _ = _window_stats(P, i, i + t)
        m0 = (i + j) // 2 - t // 2
        s2, _ = _window_stats(P, m0, m0 + t)
        s3, _ = _window_stats(P, j - t, j)
        dev = np.maximum(np.maximum(np.abs(s1 - s), np.abs(s2 - s)), np.abs(s3 - s))
        ok = np.flatnonzero((r2 >= r2_min) & (dev <= slope_tol * np.abs(s)) & np.isfinite(s))
        if len(ok):
            k = ok[np.argmax(s[ok])]
            best = (int(i[k]), int(j[k]), True)
            break
    if best is None:
        Lmin = max(min_points, n // 3)
        cand = []
        for L in range(n, Lmin - 1, -1):
            i = np.arange(0, min(n - L, last_start) + 1)
            s, r2 = _window_stats(P, i, i + L)
            r2 = np.where(np.isfinite(s), r2, -np.inf)
            k = int(np.argmax(r2))
            cand.append((r2[k], L, int(i[k])))
        r2b, L, i0 = max(cand)
        best = (i0, i0 + L, False)
    i0, j0, satisfied = best
    return _line_fit(x[i0:j0], y[i0:j0]) | {"i0": i0, "i1": j0 - 1, "rule_satisfied": satisfied}


def _line_fit(x, y) -> dict:
    slope, intercept = np.polyfit(x, y, 1)
    res = y - (slope * x + intercept)
    sst = np.sum((y - y.mean()) ** 2)
    r2 = 1.0 - np.sum(res ** 2) / sst if sst > 0 else 1.0
    return {"slope": float(slope), "intercept": float(intercept), "r2": float(r2), "x_lo": float(x.min()),
            "x_hi": float(x.max()), "n_points": int(len(x))}


def loaded_rows(thermo: pd.DataFrame, table: pd.DataFrame, p_min_Pa: float = 0.0,
                stress: str = "end_wall_pressure_Pa") -> np.ndarray:
    """Boolean per compression row: the specimen is loaded, i.e. the walls have reached it (axial strain > 0),
    BOTH end walls carry a force and the end-wall pressure exceeds ``p_min_Pa`` (Pa; the pipeline passes
    1e-6 x material.youngs_modulus, far below any real loading and far above round-off forces). ``stress``: the
    table's stress column (a direct tension's grips: postprocess.strength.tension_table)."""
    eps = table["axial_strain"].to_numpy(dtype=float)
    p = table[stress].to_numpy(dtype=float)
    f_lo = thermo["wall_zlo_force_N"].abs().to_numpy(dtype=float)
    f_hi = thermo["wall_zhi_force_N"].abs().to_numpy(dtype=float)
    with np.errstate(invalid="ignore"):
        return (np.isfinite(eps) & np.isfinite(p) & (eps > 0) & (f_lo > 0) & (f_hi > 0) & (p > p_min_Pa))


#: a test to failure: its E window starts below this fraction of the peak stress, and the trust check looks only at the
#: rows below it (modulus_trust's cap_fraction): the pre-crack part of the curve
PRE_CRACK_FRACTION = 0.5


def compression_modulus(thermo: pd.DataFrame, L0: float | None = None, A0: float | None = None,
                        e_window: tuple[float, float] | None = None, r2_min: float = 0.995,
                        slope_tol: float = 0.05, min_points: int = 6, p_min_Pa: float = 0.0,
                        source: str = "compression/thermo.csv", *, table: pd.DataFrame | None = None,
                        stress: str = "end_wall_pressure_Pa", last_row: int | None = None) -> dict:
    """Macroscopic Young's modulus E (Pa) = slope of end-wall pressure vs axial strain.

    thermo : the compression stage's thermo DataFrame (columns of docs/run-directory.md).
    L0, A0 : specimen length (m) and cross-section (m^2); default from the first row's bounding box.
    e_window : (strain_lo, strain_hi) -> fit the points in that strain range (inclusive) instead of the
        automatic rule (:func:`linear_segment`).
    min_points, p_min_Pa : a compression that never loads the specimen gives NO E: the fit needs at least
        ``min_points`` loaded rows (:func:`loaded_rows`) and a positive slope whose pressure rise over the window
        exceeds p_min_Pa and 1 % of the window's largest pressure; otherwise E_Pa is None, ``reason`` says why
        and a warning is issued.
    table, stress : a loading table made elsewhere (a direct tension's, postprocess.strength.tension_table, with
        L0 and A0 given) and its stress column, instead of :func:`compression_table`'s end-wall pressure.
    last_row : the automatic rule looks only at rows up to this index (a test run to failure: the pre-peak curve,
        postprocess.strength); None = every row. The window must then also START where the stress is below
        PRE_CRACK_FRACTION of the peak's (the largest stress up to last_row): the elastic part of a curve to
        failure lies below half its peak (ISRM's tangent E at 50 % of the strength), and the longest straight run
        can otherwise be the damaged body's hardening just before the peak (measured on a confined poly test: a
        window from 69 % of the peak, E 0.98 GPa against 2.8 GPa below half of it).
    Returns {E_Pa, window_strain [lo, hi], r2, n_points, rule, rule_satisfied, L0_m, A0_m2, intercept_Pa,
    i0, i1, reason, table} (table: :func:`compression_table` output with boolean columns ``loaded``, ``in_fit``).
    """
    if table is None:
        table, L0, A0 = compression_table(thermo, L0, A0, source)
    eps = table["axial_strain"].to_numpy()
    p = table[stress].to_numpy()
    is_loaded = loaded_rows(thermo, table, p_min_Pa, stress)
    table["loaded"] = is_loaded
    loaded = np.flatnonzero(is_loaded)
    if last_row is not None:
        loaded = loaded[loaded <= last_row]              # the pre-peak curve only
    result = {"E_Pa": None, "window_strain": None, "r2": None, "n_points": 0, "L0_m": L0, "A0_m2": A0,
              "rule": None, "rule_satisfied": None, "intercept_Pa": None, "reason": None}
    table["in_fit"] = False

    def no_e(reason):
        warnings.warn(f"{source}: no E: {reason}", stacklevel=3)
        return result | {"reason": reason, "table": table}

    if not (eps > 0).any():
        return no_e("the end walls never reached the specimen (axial strain stays 0)")
    if e_window is not None:
        lo, hi = sorted(map(float, e_window))
        sel = np.flatnonzero((eps >= lo) & (eps <= hi) & np.isfinite(p))
        result["rule"] = f"e_window override: {lo:g} <= strain <= {hi:g}"
        n_loaded = int(is_loaded[sel].sum())
        if n_loaded < min_points:
            return no_e(f"e_window {lo:g}-{hi:g} holds {n_loaded} loaded rows (of {len(sel)}), at least "
                        f"{min_points} needed")
        fit = _line_fit(eps[sel], p[sel])
        idx = sel
        result["rule_satisfied"] = True
    else:
        result["rule"] = (f"longest consecutive run after the walls touch with R^2 >= {r2_min} and "
                          f"thirds' slopes within {slope_tol:.0%}; ties -> larger slope"
                          + (f"; before the peak, starting below {PRE_CRACK_FRACTION:.0%} of it" if last_row is not None
                             else ""))
        if len(loaded) < max(3, min_points):
            return no_e(f"only {len(loaded)} loaded rows (both end walls in contact, end-wall pressure > "
                        f"{p_min_Pa:.3g} Pa), at least {max(3, min_points)} needed: the compression never "
                        f"loaded the specimen")
        # loaded points are consecutive once the walls touch; use the span from the first to the last
        seg_idx = np.arange(loaded[0], loaded[-1] + 1)
        seg_idx = seg_idx[np.isfinite(eps[seg_idx]) & np.isfinite(p[seg_idx])]
        max_start = None
        if last_row is not None and len(seg_idx):
            peak_p = float(np.nanmax(p[seg_idx]))
            above = np.flatnonzero(p[seg_idx] >= PRE_CRACK_FRACTION * peak_p)
            max_start = int(above[0]) if len(above) else None
        fit = linear_segment(eps[seg_idx], p[seg_idx], r2_min, slope_tol, min_points, max_start)
        idx = seg_idx[fit["i0"]:fit["i1"] + 1]
        result["rule_satisfied"] = fit["rule_satisfied"]
        n_loaded = int(is_loaded[idx].sum())
        if n_loaded < min_points:
            return no_e(f"the fit window holds {n_loaded} loaded rows, at least {min_points} needed")
        if not fit["rule_satisfied"]:
            warnings.warn(f"{source}: no run satisfies the E window rule; best-R^2 fallback used", stacklevel=2)
    rise = fit["slope"] * (fit["x_hi"] - fit["x_lo"])          # Pa, the fitted pressure rise over the window
    p_win = float(np.nanmax(np.abs(p[idx])))
    if not (fit["slope"] > 0 and rise > max(p_min_Pa, 0.01 * p_win)):
        return no_e(f"the end-wall pressure does not rise over the fit window (slope {fit['slope']:.3g} Pa, rise "
                    f"{rise:.3g} Pa of {p_win:.3g} Pa; not positive or below 1 %): the specimen does not resist "
                    f"the compression")
    table.loc[table.index[idx], "in_fit"] = True
    result.update({"E_Pa": fit["slope"], "window_strain": [fit["x_lo"], fit["x_hi"]], "r2": fit["r2"],
                   "n_points": fit["n_points"], "intercept_Pa": fit["intercept"], "i0": int(idx[0]),
                   "i1": int(idx[-1])})
    return result | {"table": table}


#: a stable E needs at least this many loaded rows (after the load threshold, metrics.loaded_rows) ...
TRUST_MIN_POINTS = 20


def modulus_trust(mod: dict, slope_tol: float = 0.05, min_points: int = TRUST_MIN_POINTS,
                  last_row: int | None = None, cap_fraction: float | None = None) -> dict:
    """Whether the E of :func:`compression_modulus` can be trusted, and how much more axial strain it needs if not.

    Criterion (both must hold):
      (a) points: the loaded segment (the rows from the first loaded one, metrics.loaded_rows, to the end) holds at
          least ``min_points`` loaded rows;
      (b) settled: E_tail, the least-squares slope of the end-wall pressure over the LAST HALF of the loaded
          segment (by strain), is within ``slope_tol`` (the E window rule's tolerance) of E:
          |E_tail - E| / E <= slope_tol. A curve still stiffening (bedding not finished) fails (b).
    A test run to failure (``last_row`` = the peak's row, ``cap_fraction`` = 0.5): the segment ends at the peak and
    holds only the rows below cap_fraction x the peak stress, the pre-crack part whose slope E is (near the peak
    the curve softens as bonds break: that is failure, not bedding).
    More strain needed: for (b) the loaded strain span again (the loaded segment doubled, so that its last half
    lies past the strain reached now: an estimate, the curve beyond is not known); for (a) the missing rows times
    the median strain per loaded row; the larger of the two.
    Returns {trusted, reasons [..], E_tail_Pa, tail_deviation, n_loaded, loaded_strain [lo, hi], more_strain,
    criterion}."""
    out = {"trusted": None, "reasons": [], "E_tail_Pa": None, "tail_deviation": None, "n_loaded": 0,
           "loaded_strain": None, "more_strain": 0.0,
           "criterion": (f">= {min_points} loaded rows, and E of the last half of the loaded segment within "
                         f"{slope_tol:.0%} of E")}
    table, E = mod.get("table"), mod.get("E_Pa")
    if table is None or E is None or not len(table):
        return out
    eps = table["axial_strain"].to_numpy(float)
    p = table["end_wall_pressure_Pa"].to_numpy(float)
    loaded = np.flatnonzero(table["loaded"].to_numpy(bool))
    seg = np.arange(loaded[0], len(eps) if last_row is None else min(len(eps), last_row + 1))
    seg = seg[np.isfinite(eps[seg]) & np.isfinite(p[seg])]
    if cap_fraction is not None and len(seg):
        seg = seg[p[seg] <= cap_fraction * float(np.max(p[seg]))]
        loaded = loaded[np.isin(loaded, seg)]
    if not len(seg):
        return out
    lo, hi = float(eps[seg].min()), float(eps[seg].max())
    out.update(n_loaded=int(len(loaded)), loaded_strain=[lo, hi])
    more = []
    if len(loaded) < min_points:
        per_row = float(np.median(np.diff(eps[seg]))) if len(seg) > 1 else hi - lo
        out["reasons"].append(f"only {len(loaded)} loaded rows (at least {min_points})")
        more.append((min_points - len(loaded)) * max(per_row, 0.0))
    tail = seg[eps[seg] >= lo + 0.5 * (hi - lo)]
    if len(tail) >= 3 and np.ptp(eps[tail]) > 0:
        e_tail = float(np.polyfit(eps[tail], p[tail], 1)[0])
        dev = (e_tail - E) / E
        out.update(E_tail_Pa=e_tail, tail_deviation=dev)
        if abs(dev) > slope_tol:
            out["reasons"].append(f"E of the last half of the loaded segment ({e_tail / 1e9:.4g} GPa) differs from "
                                  f"E by {dev:+.1%} (tolerance {slope_tol:.0%}): bedding not finished")
            more.append(hi - lo)
    else:
        out["reasons"].append(f"the last half of the loaded segment holds {len(tail)} rows (at least 3)")
        more.append(hi - lo)
    out["trusted"] = not out["reasons"]
    out["more_strain"] = float(max(more)) if more else 0.0
    return out
