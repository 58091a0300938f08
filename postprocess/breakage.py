"""The catalogue of broken bonds of a loading stage (LAMMPS bpm/rotational with fragmentation.breakage =
"strength"): which bond broke when, where, how (the failure mode) and at what angle to the load axis.

Inputs, all in the run directory:

* ``<stage>/broken_bonds.dump``: LAMMPS ``dump local`` of the bond style's ``store/local`` data, columns
  ``id1 id2 time x y z`` (``time`` is the STEP of the break, LAMMPS's update->ntimestep; x y z the bond's midpoint
  then). A column named ``step``, or unnamed ``f_<fix>[1..6]`` columns in that order, are read the same way.
* ``<stage>/particles.dump`` with ``quatw quati quatj quatk`` (or ``c_<compute>[1..4]`` of a compute
  property/atom quatw quati quatj quatk): the particles' orientations.
* ``fragmentation/bonded.data``: the reference state of every bond (LAMMPS stores r0 at the bond's first force
  computation, the bonding state; every quaternion is (1, 0, 0, 0) there), the radii, and the bond stiffnesses of
  its Bond Coeffs (bpm/rotational order k_r k_s k_t k_b ...).
* the scenario's strengths, mapped to LAMMPS's limits by :func:`bond_limits`.

The failure mode of a bond is the largest of the four terms of the criterion (postprocess.bpm_terms) evaluated at
the last particle frame BEFORE its break step: "tension" (F_r / f_rc), "shear" (|F_s| / f_sc), "bending"
(|T_b| / tau_bc) or "twisting" (|T_t| / tau_tc); "unknown" when there is no such frame, no quaternions or no
stiffnesses. The dump interval bounds the error of the terms (each is a fraction frame_step / break_step of its
value at the break under steady loading); the ranking is what the mode needs. The angle to the load axis (z) is
that of the bond vector in the same frame (the reference state without a frame), 0 = along the load, 90 = across.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Iterable

import numpy as np
import pandas as pd

from .bpm_terms import criterion_terms

MODES = ("tension", "shear", "bending", "twisting")
UNKNOWN = "unknown"
TERMS = tuple(f"term_{m}" for m in MODES)
#: the columns of broken_bonds.csv, in order
CATALOGUE_COLUMNS = ("step", "time_s", "axial_strain", "id1", "id2", "x_m", "y_m", "z_m", "mode",
                     "angle_to_load_axis_deg", "frame_step") + TERMS + ("B_frame",)
QUATERNIONS = (("quatw", "quati", "quatj", "quatk"),)
LOAD_AXIS = np.array([0.0, 0.0, 1.0])
BROKEN_DUMP = "broken_bonds.dump"
CATALOGUE_CSV = "broken_bonds.csv"


def settings(scenario: dict) -> dict | None:
    """The breakage keys of a scenario, or None when its bonds do not break (fragmentation.breakage = "none", the
    default; a scenario written before the keys existed)."""
    frag = (scenario or {}).get("fragmentation") or {}
    if frag.get("breakage", "none") != "strength":
        return None
    return {"breakage": "strength", "bond_tensile_strength": frag.get("bond_tensile_strength"),
            "bond_shear_strength": frag.get("bond_shear_strength"),
            "bond_radius_ratio": frag.get("bond_radius_ratio", 1.0)}


def bond_limits(radius_i, radius_j, sigma_t: float, tau_s: float, ratio: float) -> dict[str, np.ndarray]:
    """LAMMPS bpm/rotational limits of bonds between radii R_i, R_j [m] from the strengths [Pa]:

        r_b = lambda min(R_i, R_j)   A = pi r_b^2   I = pi r_b^4 / 4   J = pi r_b^4 / 2
        f_rc = sigma_t A [N]   f_sc = tau_s A [N]   tau_bc = sigma_t I / r_b [N m]   tau_tc = tau_s J / r_b [N m]
    """
    r_b = ratio * np.minimum(np.asarray(radius_i, float), np.asarray(radius_j, float))
    A, I, J = math.pi * r_b ** 2, math.pi * r_b ** 4 / 4.0, math.pi * r_b ** 4 / 2.0
    return {"f_rc": sigma_t * A, "f_sc": tau_s * A, "tau_bc": sigma_t * I / r_b, "tau_tc": tau_s * J / r_b}


# ---- readers --------------------------------------------------------------------------------------------------

def read_broken_dump(path: str | Path) -> pd.DataFrame:
    """The records of a ``dump local`` of broken bonds: id1, id2 (id1 < id2), step, x_m, y_m, z_m, sorted by step.

    Accepts the columns named ``id1 id2 time|step x y z`` (extra columns such as x/ref are ignored) or unnamed
    (the first six in that order). A truncated last block is dropped; a non-numeric value raises ValueError
    naming the file and line."""
    path = Path(path)
    rows, names = [], None
    lines = path.read_text().splitlines()
    i = 0
    while i < len(lines):
        if not lines[i].startswith("ITEM: NUMBER OF ENTRIES"):
            i += 1
            continue
        n = int(lines[i + 1])
        j = i + 2
        while j < len(lines) and not lines[j].startswith("ITEM: ENTRIES"):
            j += 1
        if j >= len(lines):
            break
        names = names or lines[j].split()[2:]
        block = lines[j + 1:j + 1 + n]
        if len(block) < n:
            break                                            # truncated last block
        for k, line in enumerate(block):
            try:
                rows.append([float(v) for v in line.split()])
            except ValueError:
                raise ValueError(f"{path}:{j + 2 + k}: not a number in {line!r}") from None
        i = j + 1 + n
    cols = ["id1", "id2", "step", "x_m", "y_m", "z_m"]
    if not rows:
        return pd.DataFrame({c: pd.Series(dtype=np.int64 if c in ("id1", "id2", "step") else float) for c in cols})
    data = np.array(rows, dtype=float)
    names = names or []
    lookup = {"id1": ("id1",), "id2": ("id2",), "step": ("time", "step"), "x_m": ("x",), "y_m": ("y",),
              "z_m": ("z",)}
    index = []
    for pos, c in enumerate(cols):
        found = [names.index(n) for n in lookup[c] if n in names]
        index.append(found[0] if found else pos)
    df = pd.DataFrame({c: data[:, k] for c, k in zip(cols, index)})
    a, b = df["id1"].astype(np.int64).to_numpy(), df["id2"].astype(np.int64).to_numpy()
    df["id1"], df["id2"] = np.minimum(a, b), np.maximum(a, b)
    df["step"] = df["step"].round().astype(np.int64)
    return df.sort_values(["step", "id1", "id2"], kind="stable").reset_index(drop=True)


def read_bonded_data(path: str | Path) -> dict:
    """A LAMMPS bpm/sphere data file: {"ids", "radii", "positions" (sorted by id), "bonds" (DataFrame id1 id2 type,
    id1 < id2), "coefficients" ({type: row}, or {} without a Bond Coeffs section)}."""
    sections: dict[str, list[str]] = {}
    current = None
    for line in Path(path).read_text().splitlines():
        text = line.split("#", 1)[0].strip()
        if text in ("Atoms", "Bonds", "Bond Coeffs", "Velocities", "Masses", "Pair Coeffs"):
            current = text
            sections[current] = []
            continue
        if current and text:
            if text[0].isalpha():
                current = None
                continue
            sections[current].append(text)
    # Atoms # bpm/sphere: id molecule type diameter density x y z
    atoms = np.array([l.split()[:8] for l in sections.get("Atoms", [])], dtype=float).reshape(-1, 8)
    order = np.argsort(atoms[:, 0])
    atoms = atoms[order]
    bonds = np.array([l.split()[:4] for l in sections.get("Bonds", [])], dtype=np.int64).reshape(-1, 4)
    b = pd.DataFrame({"id1": np.minimum(bonds[:, 2], bonds[:, 3]), "id2": np.maximum(bonds[:, 2], bonds[:, 3]),
                      "type": bonds[:, 1]})
    coefficients = {int(l.split()[0]): np.array(l.split()[1:], dtype=float) for l in sections.get("Bond Coeffs", [])}
    return {"ids": atoms[:, 0].astype(np.int64), "radii": atoms[:, 3] / 2.0, "positions": atoms[:, 5:8],
            "bonds": b, "coefficients": coefficients}


def quaternion_columns(frame) -> tuple[str, ...] | None:
    """The names of a frame's orientation columns (w, i, j, k), or None."""
    for names in QUATERNIONS:
        if all(n in frame for n in names):
            return names
    for name in frame.columns:                              # c_<compute>[1..4] of compute property/atom quat*
        if name.startswith("c_") and name.endswith("[1]"):
            base = name[:-3]
            names = tuple(f"{base}[{k}]" for k in range(1, 5))
            if all(n in frame for n in names):
                return names
    return None


# ---- the catalogue ----------------------------------------------------------------------------------------------

def bond_properties(broken: pd.DataFrame, reference: dict, scenario_settings: dict | None,
                    stiffness: dict | None = None) -> pd.DataFrame:
    """Per broken bond (rows of ``broken``): r0 (x(id1) - x(id2) at the reference state), k_r k_s k_t k_b and the
    four limits. ``reference``: :func:`read_bonded_data`'s dict. Stiffnesses from its Bond Coeffs by bond type,
    else from ``stiffness`` ({k_r, k_s, k_t, k_b}: scalars); NaN when neither. Limits from the scenario's strengths
    (:func:`bond_limits`), NaN without them."""
    ids = reference["ids"]
    pos = {int(i): n for n, i in enumerate(ids)}
    i1 = np.array([pos.get(int(a), -1) for a in broken["id1"]], dtype=np.int64)
    i2 = np.array([pos.get(int(b), -1) for b in broken["id2"]], dtype=np.int64)
    known = (i1 >= 0) & (i2 >= 0)
    out = pd.DataFrame(index=broken.index)
    x = reference["positions"]
    r0 = np.full((len(broken), 3), np.nan)
    r0[known] = x[i1[known]] - x[i2[known]]
    out["r0x"], out["r0y"], out["r0z"] = r0.T
    out["i1"], out["i2"] = i1, i2
    k = np.full((len(broken), 4), np.nan)
    coeffs, bonds = reference.get("coefficients") or {}, reference.get("bonds")
    if coeffs and bonds is not None and len(bonds):
        types = bonds.set_index(["id1", "id2"])["type"]
        keys = list(zip(broken["id1"].astype(int), broken["id2"].astype(int)))
        t = types.reindex(pd.MultiIndex.from_tuples(keys, names=["id1", "id2"])).to_numpy() if keys else []
        for n, tt in enumerate(t):
            if not pd.isna(tt) and int(tt) in coeffs and len(coeffs[int(tt)]) >= 4:
                k[n] = coeffs[int(tt)][:4]
    elif stiffness:
        k[:] = [stiffness[c] for c in ("k_r", "k_s", "k_t", "k_b")]
    out["k_r"], out["k_s"], out["k_t"], out["k_b"] = k.T
    limits = dict.fromkeys(("f_rc", "f_sc", "tau_bc", "tau_tc"), np.full(len(broken), np.nan))
    st = scenario_settings or {}
    if st.get("bond_tensile_strength") and st.get("bond_shear_strength"):
        r = reference["radii"]
        ri = np.where(known, r[np.clip(i1, 0, None)], np.nan)
        rj = np.where(known, r[np.clip(i2, 0, None)], np.nan)
        limits = bond_limits(ri, rj, float(st["bond_tensile_strength"]), float(st["bond_shear_strength"]),
                             float(st.get("bond_radius_ratio") or 1.0))
    for c, v in limits.items():
        out[c] = v
    return out


def catalogue(broken: pd.DataFrame, frames: Iterable, props: pd.DataFrame,
              axis: np.ndarray = LOAD_AXIS) -> pd.DataFrame:
    """One row per broken bond: step, id1, id2, x_m, y_m, z_m (midpoint at the break), mode,
    angle_to_load_axis_deg, frame_step (the frame the terms come from, -1 for none), term_<mode> and B_frame (their
    sum, >= 0 as LAMMPS clips it). ``frames``: the stage's particle frames in step order (streamed: each is kept
    only until the next arrives); ``props``: :func:`bond_properties` of the same rows."""
    n = len(broken)
    steps = broken["step"].to_numpy(dtype=np.int64)
    terms = np.full((n, 4), np.nan)
    angle = np.full(n, np.nan)
    frame_step = np.full(n, -1, dtype=np.int64)
    r0 = props[["r0x", "r0y", "r0z"]].to_numpy(dtype=float)
    ids1, ids2 = broken["id1"].to_numpy(np.int64), broken["id2"].to_numpy(np.int64)

    def evaluate(frame, rows):
        if not len(rows):
            return
        fid = frame["id"]
        j1, j2 = np.searchsorted(fid, ids1[rows]), np.searchsorted(fid, ids2[rows])
        j1, j2 = np.clip(j1, 0, len(fid) - 1), np.clip(j2, 0, len(fid) - 1)
        ok = (fid[j1] == ids1[rows]) & (fid[j2] == ids2[rows])
        rows, j1, j2 = rows[ok], j1[ok], j2[ok]
        x = frame.positions()
        d = x[j1] - x[j2]
        frame_step[rows] = frame.timestep
        norm = np.linalg.norm(d, axis=1)
        angle[rows] = np.degrees(np.arccos(np.clip(np.abs(d @ axis) / norm, 0, 1)))
        qn = quaternion_columns(frame)
        p = props.iloc[rows]
        good = np.isfinite(r0[rows]).all(axis=1) & np.isfinite(p[["k_r", "k_s", "k_t", "k_b"]].to_numpy()).all(axis=1)
        if qn is None or not good.any():
            return
        q = np.column_stack([frame[c] for c in qn])
        g = rows[good]
        Fr, Fs, Tb, Tt = criterion_terms(x[j1[good]], x[j2[good]], q[j1[good]], q[j2[good]], r0[g],
                                         *(p[c].to_numpy()[good] for c in ("k_r", "k_s", "k_t", "k_b")))
        lim = p[["f_rc", "f_sc", "tau_bc", "tau_tc"]].to_numpy()[good]
        terms[g] = np.column_stack([Fr, Fs, Tb, Tt]) / lim

    prev = None
    for frame in frames:
        if prev is not None:
            evaluate(prev, np.flatnonzero((steps > prev.timestep) & (steps <= frame.timestep)))
        prev = frame
    if prev is not None:
        evaluate(prev, np.flatnonzero(steps > prev.timestep))
    no_frame = frame_step < 0
    if no_frame.any():                                      # no frame before the break: the reference state
        d = r0[no_frame]
        with np.errstate(invalid="ignore"):
            angle[no_frame] = np.degrees(np.arccos(np.clip(np.abs(d @ axis) / np.linalg.norm(d, axis=1), 0, 1)))
    finite = np.isfinite(terms).all(axis=1)
    mode = np.full(n, UNKNOWN, dtype=object)
    mode[finite] = np.array(MODES, dtype=object)[np.argmax(terms[finite], axis=1)]
    out = pd.DataFrame({"step": steps, "id1": ids1, "id2": ids2,
                        "x_m": broken["x_m"].to_numpy(float), "y_m": broken["y_m"].to_numpy(float),
                        "z_m": broken["z_m"].to_numpy(float), "mode": mode, "angle_to_load_axis_deg": angle,
                        "frame_step": frame_step})
    for k, c in enumerate(TERMS):
        out[c] = terms[:, k]
    out["B_frame"] = np.where(finite, np.clip(terms.sum(axis=1), 0, None), np.nan)
    return out


def mode_counts(cat: pd.DataFrame) -> dict[str, int]:
    """{mode: number of broken bonds} over MODES and "unknown" (every key present)."""
    counts = cat["mode"].value_counts() if len(cat) else {}
    return {m: int(counts.get(m, 0)) for m in MODES + (UNKNOWN,)}
