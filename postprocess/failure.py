"""The post-processing of a loading stage run to failure (fragmentation.breakage = "strength"), called by the
loading stages' post functions in postprocess.pipeline: the stress-strain curve, the strength metrics
(postprocess.strength), the catalogue of broken bonds (postprocess.breakage) and what the figures and the ParaView
series need.

Where the catalogue goes: ``RUN_DIR/<stage>/broken_bonds.csv`` beside the engine's broken_bonds.dump when the stage
folder is this run's own (a folder, writable); when RUN_DIR/<stage> is a link into a stage store (sweeps,
calibrations) or not writable, ``RUN_DIR/metrics/broken_bonds.csv`` instead: post never writes into a store entry,
which other run directories share. summary["breakage"]["catalogue_csv"] says which.

Without breakage nothing here runs: the summary of such a run has exactly the keys and values it had before.
"""
from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from demspec.layout import METRICS
from demspec.pipeline import DEFAULT_TEST_KIND
from demspec.runner.rundir import iter_dump, stage_folder

from . import breakage, strength

#: the summary's top-level keys of a test run to failure (in demspec.pipeline's Stage.metrics of the loading stages)
STRENGTH_KEYS = ("strength_Pa", "strain_at_peak", "n_bonds_broken", "bonds_broken_fraction",
                 "crack_initiation_stress_Pa")


def enabled(scenario: dict) -> bool:
    return breakage.settings(scenario) is not None


def test_kind_name(scenario: dict) -> str:
    return ((scenario or {}).get("test") or {}).get("kind", DEFAULT_TEST_KIND)


def peak_row(table: pd.DataFrame, stress: str) -> int | None:
    """Index of the largest stress of a loading table (the end of E's pre-peak window), None without one."""
    s = table[stress].to_numpy(dtype=float)
    return int(np.nanargmax(s)) if np.isfinite(s).any() else None


def _reference(run_dir: Path, d: Path, packing: pd.DataFrame | None) -> tuple[dict | None, str]:
    """The bonds' reference state: fragmentation/bonded.data, else the stage's first particle frame (radii from
    packing.csv; no bond list, no stiffnesses)."""
    frag, _ = stage_folder(run_dir, "fragmentation")
    if frag is not None and (frag / "bonded.data").is_file():
        return breakage.read_bonded_data(frag / "bonded.data"), "fragmentation/bonded.data"
    if (d / "particles.dump").is_file():
        for fr in iter_dump(d / "particles.dump", required=("id", "x", "y", "z")):
            radii = np.full(len(fr["id"]), np.nan)
            if "radius" in fr:
                radii = fr["radius"]
            elif packing is not None:
                radii = packing.set_index("id")["radius"].reindex(fr["id"]).to_numpy(dtype=float)
            return ({"ids": fr["id"], "radii": radii, "positions": fr.positions(), "bonds": None,
                     "coefficients": {}}, f"{d.name}/particles.dump frame {fr.timestep} (no bonded.data)")
    return None, "none"


def _catalogue_path(run_dir: Path, d: Path) -> Path:
    own = not (run_dir / d.name).is_symlink() and os.access(d, os.W_OK)
    return d / breakage.CATALOGUE_CSV if own else run_dir / METRICS / breakage.CATALOGUE_CSV


def _n_bonds_total(reference: dict | None, thermo: pd.DataFrame, summary: dict) -> int | None:
    if reference is not None and reference.get("bonds") is not None and len(reference["bonds"]):
        return int(len(reference["bonds"]))
    if "n_bonds" in thermo and len(thermo):
        broken0 = thermo["n_bonds_broken"].iloc[0] if "n_bonds_broken" in thermo else 0
        return int(thermo["n_bonds"].iloc[0] + broken0)
    n = (summary.get("fragmentation") or {}).get("n_bonds")
    return int(n) if n is not None else None


def atoms_lost(thermo: pd.DataFrame, curve: pd.DataFrame, peak_row: int | None) -> dict | None:
    """The particles a test to failure lost out of the box (thermo column n_atoms; LAMMPS `thermo_modify lost
    ignore`): in all, and by the peak (rows at or before the curve's peak step). None without the column."""
    if "n_atoms" not in thermo or not len(thermo):
        return None
    n = thermo["n_atoms"].to_numpy(float)
    before = n[0] - n[-1]
    if peak_row is not None and len(curve):
        at_peak = thermo["step"].to_numpy(float) <= float(curve["step"].iloc[peak_row])
        before = n[0] - (n[at_peak][-1] if at_peak.any() else n[0])
    return {"atoms_lost": int(n[0] - n[-1]), "atoms_lost_before_peak": int(before)}


def post_failure(run, run_dir: Path, d: Path, stage: str, table: pd.DataFrame, stress: str,
                 thermo: pd.DataFrame, mod: dict | None) -> dict:
    """Fill the summary's strength keys and summary["breakage"]; write metrics/<stage>_stress_strain.csv and the
    catalogue. Returns {curve, catalogue, strength, reference, all_bond_angles} for the figures and the VTK series."""
    from .pipeline import write_csv

    summary, art = run.summary, run.art
    st = breakage.settings(run.scenario)
    kind = test_kind_name(run.scenario)
    cat, reference, ref_source = None, None, "none"
    dump = d / breakage.BROKEN_DUMP
    if dump.is_file():
        broken = breakage.read_broken_dump(dump)
        reference, ref_source = _reference(run_dir, d, run.packing)
        if reference is None:
            reference = {"ids": np.zeros(0, np.int64), "radii": np.zeros(0), "positions": np.zeros((0, 3)),
                         "bonds": None, "coefficients": {}}
        props = breakage.bond_properties(broken, reference, st)
        frames = iter_dump(d / "particles.dump", required=("id", "x", "y", "z")) \
            if (d / "particles.dump").is_file() else ()
        cat = breakage.catalogue(broken, frames, props)
        steps = table["step"].to_numpy(dtype=float)
        cat.insert(1, "time_s", np.interp(cat["step"], steps, table["time_s"].to_numpy(dtype=float)))
        cat.insert(2, "axial_strain", np.interp(cat["step"], steps, table["axial_strain"].to_numpy(dtype=float)))
        cat = cat[list(breakage.CATALOGUE_COLUMNS)]
    else:
        warnings.warn(f"{dump} missing: no catalogue of broken bonds (failure modes, positions, orientations)")
    curve = strength.stress_strain_curve(table, stress, thermo, cat)
    art["metrics"].append(write_csv(curve, run_dir / METRICS / f"{stage}_stress_strain.csv"))
    n_total = _n_bonds_total(reference, thermo, summary)
    res = strength.strength_summary(curve, cat, n_total)
    lost = atoms_lost(thermo, curve, res.pop("peak_row", None))
    for k in STRENGTH_KEYS:
        summary[k] = res[k]
    info = {k: v for k, v in res.items() if k not in STRENGTH_KEYS}
    info.update({"stage": stage, "test_kind": kind, "stress_sense": strength.STRESS_SENSE.get(kind),
                 "crack_initiation_rule": strength.CRACK_INITIATION_RULE,
                 "E_window": "the E window rule over the rows up to the peak" if mod and mod.get("E_Pa") else None,
                 "strengths": st, "reference_state": ref_source})
    if lost is not None:
        info.update(lost)
        if lost["atoms_lost_before_peak"]:
            warnings.warn(f"{stage}: {lost['atoms_lost_before_peak']} particle(s) left the box before the peak: the "
                          "peak may be that of a body that lost part of itself (the thermo column n_atoms)")
    if cat is not None:
        path = _catalogue_path(run_dir, d)
        write_csv(cat, path)
        art["metrics"].append(path)
        info["catalogue_csv"] = str(path.relative_to(run_dir))
        info["modes"] = breakage.mode_counts(cat)
        info["mode_rule"] = ("the largest term of LAMMPS's criterion at the last particle frame before the break "
                             "(postprocess.breakage)")
        nb = res["n_bonds_broken"]
        if nb is not None and nb != len(cat):
            warnings.warn(f"{dump}: {len(cat)} broken bonds recorded, the engine counted {nb} (store/local records "
                          f"of the last interval are lost when a run does not stop on a dump step)")
    summary["breakage"] = info
    angles = None
    if reference is not None and reference.get("bonds") is not None and len(reference["bonds"]):
        pos = {int(i): n for n, i in enumerate(reference["ids"])}
        b = reference["bonds"]
        i1 = np.array([pos[int(i)] for i in b["id1"]])
        i2 = np.array([pos[int(i)] for i in b["id2"]])
        dv = reference["positions"][i1] - reference["positions"][i2]
        angles = np.degrees(np.arccos(np.clip(np.abs(dv[:, 2]) / np.linalg.norm(dv, axis=1), 0, 1)))
    return {"stage": stage, "curve": curve, "catalogue": cat, "strength": res, "reference": reference,
            "all_bond_angles": angles, "kind": kind, "mod": mod}
