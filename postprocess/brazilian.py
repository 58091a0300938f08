"""The Brazilian test's post-processing (test.kind = "brazilian"; the deck: generator/brazilian.py): the load against
the walls' approach, the splitting tensile strength, where the first bonds broke, and the failure figures.

Definitions:

* Load P [N]: the mean |F| of the two end walls zlo and zhi (the force the disc exerts on them along z).
* Displacement delta [m]: the walls' approach, gap_0 - gap, gap = wall_zhi_position_m - wall_zlo_position_m
  (gap_0 at the first row: each wall starts just off the disc). The table's axial_strain is delta / D (the
  diametral strain; D the nominal diameter), the strain axis of the failure figures.
* Splitting stress: sigma = 2 P / (pi D t) [Pa], D and t the nominal diameter and thickness [m] of the disc
  (specimen.diameter, specimen.thickness): Hondros's solution of a disc under two opposite line loads, the tensile
  stress across the loaded diameter at the centre (ISRM 1978, ASTM D3967).
* With curved jaws (compression.jaw_angle 2 alpha > 0, generator.brazilian) the load is spread over the arc 2 alpha
  and the centre's tensile stress is k 2 P / (pi D t), k = (sin 2 alpha - alpha) / alpha (Hondros 1959; k = 1 for
  the walls' line load): the splitting stress and sigma_t carry k.
* tensile_strength_Pa = sigma_t = k 2 P_max / (pi D t), P_max the peak load of the curve; strength_Pa is the same
  number (the test's strength, as for the other test kinds, postprocess.strength), strain_at_peak its delta / D.
* Where the first bonds broke: the bonds broken at the first break step, and the first 1 % of those broken by the
  peak (at least one; the crack initiation count of postprocess.strength): the distance of each midpoint from the
  loaded diameter (|x - x_c|, in the disc's plane x-z, x_c the disc's centre at the bonding state) and from the
  centre (sqrt((x - x_c)^2 + (z - z_c)^2)), both also over the radius D / 2. They should start near the centre line.
"""
from __future__ import annotations

import math
import warnings

import numpy as np
import pandas as pd

from demspec.generator.brazilian import arc_factor
from demspec.runner.rundir import require_columns

from . import failure, shapes

EQUATION = "sigma_t = 2 P / (pi D t) [Pa]; P the peak load [N], D the diameter and t the thickness of the disc [m]"
EQUATION_JAWS = ("sigma_t = k 2 P / (pi D t) [Pa], k = (sin 2 alpha - alpha) / alpha (Hondros 1959: a uniform radial "
                 "pressure over the arc 2 alpha of each jaw); P the peak load [N], D, t the disc's diameter and "
                 "thickness [m]")


def splitting_stress(load_N, diameter_m: float, thickness_m: float, k: float = 1.0):
    """sigma = k 2 P / (pi D t) [Pa] of a disc of diameter D [m] and thickness t [m] under the diametral load P [N];
    k the arc factor of curved jaws (generator.brazilian.arc_factor; 1 for a line load)."""
    return k * 2.0 * np.asarray(load_N, dtype=float) / (math.pi * diameter_m * thickness_m)


def brazilian_table(thermo: pd.DataFrame, diameter_m: float, thickness_m: float,
                    source: str = "brazilian/thermo.csv", k: float = 1.0) -> pd.DataFrame:
    """step, time_s, wall_gap_m, displacement_m, axial_strain (delta / D), load_N, splitting_stress_Pa per row."""
    require_columns(thermo, ("time_s", "wall_zlo_force_N", "wall_zhi_force_N", "wall_zlo_position_m",
                             "wall_zhi_position_m"), metric="Brazilian test", source=source)
    gap = (thermo["wall_zhi_position_m"] - thermo["wall_zlo_position_m"]).to_numpy(dtype=float)
    load = (thermo["wall_zlo_force_N"].abs() + thermo["wall_zhi_force_N"].abs()).to_numpy(dtype=float) / 2.0
    out = pd.DataFrame({"step": thermo["step"] if "step" in thermo else np.arange(len(thermo)),
                        "time_s": thermo["time_s"], "wall_gap_m": gap, "displacement_m": gap[0] - gap})
    out["axial_strain"] = out["displacement_m"] / diameter_m
    out["load_N"] = load
    out["splitting_stress_Pa"] = splitting_stress(load, diameter_m, thickness_m, k)
    return out


def first_breaks(catalogue: pd.DataFrame, centre_xz, radius_m: float, count: int | None) -> dict | None:
    """Where the first bonds broke (module docstring): {first_step, n_first, first: {...}, initiation: {...}}, each
    with the distances from the loaded diameter and the centre (m and over the radius; median and largest)."""
    if catalogue is None or not len(catalogue):
        return None
    c = catalogue.sort_values("step", kind="stable")
    dx = c["x_m"].to_numpy(float) - centre_xz[0]
    dz = c["z_m"].to_numpy(float) - centre_xz[1]
    line, centre = np.abs(dx), np.hypot(dx, dz)

    def where(sel) -> dict:
        return {"n": int(sel.sum()),
                "from_loaded_diameter_m": {"median": float(np.median(line[sel])), "max": float(line[sel].max())},
                "from_loaded_diameter_over_radius": {"median": float(np.median(line[sel]) / radius_m),
                                                     "max": float(line[sel].max() / radius_m)},
                "from_centre_over_radius": {"median": float(np.median(centre[sel]) / radius_m),
                                            "max": float(centre[sel].max() / radius_m)}}

    steps = c["step"].to_numpy()
    out = {"first_step": int(steps[0]), "first": where(steps == steps[0]),
           "all": where(np.ones(len(c), dtype=bool))}
    if count:
        k = np.zeros(len(c), dtype=bool)
        k[:int(count)] = True
        out["initiation"] = where(k)
    out["rule"] = ("midpoints of the broken bonds: |x - x_c| from the loaded diameter (the line x = x_c in the disc's "
                   "plane x-z) and the distance from the centre (x_c, z_c) at the bonding state; 'first' = the bonds "
                   "broken at the first break step, 'initiation' = the first crack_initiation_count breaks")
    return out


def post_brazilian(run, d):
    """The post function of the Brazilian stage (postprocess.pipeline.POST["brazilian"]): metrics/brazilian.csv,
    the summary's tensile_strength_Pa (= strength_Pa), "brazilian" and the failure keys (postprocess.failure).
    Returns the failure result (the figures) or None."""
    from .pipeline import _stage_thermo, write_csv

    summary, why = run.summary, run.why
    if d is None:
        return None
    summary["tensile_strength_Pa"] = None
    if not (d / "thermo.csv").exists():
        why["tensile_strength_Pa"] = f"{d / 'thermo.csv'} missing"
        return None
    spec = shapes.specimen(run.scenario)
    if spec["shape"] != "disc" or spec["diameter"] <= 0 or spec["thickness"] <= 0:
        why["tensile_strength_Pa"] = "the scenario's [specimen] is not a disc with a diameter and a thickness"
        return None
    fail = None
    with run.errors.guard("Brazilian metrics"):
        source = str(d / "thermo.csv")
        th = _stage_thermo(d / "thermo.csv")
        angle = float(run.scenario["compression"].get("jaw_angle", 0.0) or 0.0)
        k = arc_factor(angle)
        table = brazilian_table(th, spec["diameter"], spec["thickness"], source, k)
        run.art["metrics"].append(write_csv(table, run.art["mdir"] / "brazilian.csv"))
        i = int(np.nanargmax(table["load_N"].to_numpy()))
        info = {"diameter_m": spec["diameter"], "thickness_m": spec["thickness"],
                "equation": EQUATION_JAWS if angle > 0 else EQUATION, "jaw_angle_deg": angle, "arc_factor": k,
                "peak_load_N": float(table["load_N"].iloc[i]),
                "displacement_at_peak_m": float(table["displacement_m"].iloc[i]),
                "load_definition": "mean |F| of the " + ("jaws" if angle > 0 else "end walls") + " zlo and zhi",
                "strength_Pa_is": "tensile_strength_Pa (the splitting stress at the peak load)"}
        summary["tensile_strength_Pa"] = float(table["splitting_stress_Pa"].iloc[i])
        if failure.enabled(run.scenario):
            fail = failure.post_failure(run, run.run_dir, d, "brazilian", table, "splitting_stress_Pa", th, None)
            fail["table"] = table
            ref = fail.get("reference")
            if ref is not None and len(ref["positions"]):
                centre = ref["positions"].mean(axis=0)
                info["centre_m"] = centre.tolist()
                info["first_breaks"] = first_breaks(fail["catalogue"], (centre[0], centre[2]),
                                                    spec["diameter"] / 2.0,
                                                    (fail["strength"] or {}).get("crack_initiation_count"))
        else:
            warnings.warn(f"{d}: a Brazilian test without breakage: no strength")
        summary["brazilian"] = info
    if summary["tensile_strength_Pa"] is None:
        why.setdefault("tensile_strength_Pa", "no Brazilian table (see the errors)")
    return fail
