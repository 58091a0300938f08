"""What the figures and the report state beside the paper (Maknickas, Kacianauskas & Kutas 2008): the paper's
values per specimen, and the facts of a run that change how a figure compares with them. Pure (no matplotlib, no
jinja2): postprocess.pipeline computes these into summary.json, plots.py draws them, report.py writes them.

    PAPER_VALUES            the paper's numbers per specimen ("mono", "poly"); None = not reported
    t1_at_paper_speed       T_1 scaled to the paper's wall speed (the speed preset's wall factor)
    ke_rotational_inert     Fig. 7: is the rotational energy constant (central bonds, no contacts)?
"""
from __future__ import annotations

import numpy as np

from .fits import PAPER_EQ15, PAPER_TABLE2

#: Values the paper reports, per material. None = not reported. E in Pa, T_1 in s, distortion in %.
PAPER_VALUES = {
    "mono": {"D_transition": 0.60, "T_transition": 0.349, "Z_min": 5.72, "Z_max": 6.9,
             "Z_before_bonding": 8.0, "Z_after_bonding": 10.49, "distortion_percent": 0.11, "E_macro_Pa": 1.78e9,
             "D_c": PAPER_TABLE2["DEM mono"]["D_c"], "p_c": PAPER_TABLE2["DEM mono"]["p_c"],
             "f": PAPER_TABLE2["DEM mono"]["f"], **{f"eq15_{k}": v for k, v in PAPER_EQ15["mono"].items()}},
    "poly": {"D_transition": 0.61, "T_transition": 0.137, "Z_min": 4.292, "Z_max": None,
             "Z_before_bonding": 6.9, "Z_after_bonding": 10.3, "distortion_percent": 0.07, "E_macro_Pa": 3.7e9,
             "D_c": PAPER_TABLE2["DEM poly"]["D_c"], "p_c": PAPER_TABLE2["DEM poly"]["p_c"],
             "f": PAPER_TABLE2["DEM poly"]["f"], **{f"eq15_{k}": v for k, v in PAPER_EQ15["poly"].items()}},
}

#: the unit of p in which our f of Eqs. (17)-(18) compares with the paper's (its Table 2 does not state one; with
#: p in MPa our poly f is ~0.84 beside its 0.797, with p in Pa ~0.005)
F_UNIT = "MPa"

#: Fig. 7: the rotational energy counts as constant when (max - min) / max over the stabilisation is below this
KE_FLAT_SPREAD = 0.01


def paper_for(material: str | None) -> dict:
    """The paper's values for "mono" or "poly" with their specimen under "material"; {} for anything else."""
    values = PAPER_VALUES.get(material or "")
    return {"material": material, **values} if values else {}


def wall_speed_factor(run_dir) -> float:
    """The factor by which the speed preset multiplied the compaction's wall speeds (1 at the paper's rates), from
    the run directory's resolved scenario.toml (the factor is resolved again from it: scenario.toml keeps the given
    rates). 1 when there is no scenario.toml or it does not validate (a warning says so)."""
    import warnings
    from pathlib import Path

    from demspec.errors import ScenarioError
    from demspec.generator.scenario import load_scenario
    from demspec.layout import scenario_path

    path = scenario_path(Path(run_dir))
    if not path.is_file():
        return 1.0
    try:
        fast = (load_scenario(path).get("speed_resolution") or {}).get("fast") or {}
    except (ScenarioError, ValueError, OSError) as exc:
        warnings.warn(f"{path}: no speed-preset wall factor ({exc}); T_1 is not rescaled")
        return 1.0
    return float(fast.get("compaction_speed_factor", 1.0))


def t1_at_paper_speed(T_1: float | None, factor: float) -> float | None:
    """T_1 (s) at the paper's wall speed: T_1 x the factor by which the speed preset multiplied the compaction's
    wall speeds (wall_speed_factor); the walls' travel at T_1 is what compares."""
    return None if T_1 is None else T_1 * factor


def ke_rotational_inert(stab, scenario: dict | None) -> dict | None:
    """Fig. 7: with central bonds (fragmentation.bond_model = "central") and contacts excluded nothing exerts a
    torque on a particle, so the rotational kinetic energy stays what the compaction left. Returns {spread (relative
    range), ratio (final rotational / final translational KE), zero (bool), note} when the rotational KE of the
    stabilisation is constant to KE_FLAT_SPREAD under that model, else None."""
    frag = (scenario or {}).get("fragmentation") or {}
    if stab is None or "ke_rotational_J" not in stab or not len(stab):
        return None
    if frag.get("bond_model", "central") != "central" or frag.get("contacts", "exclude") != "exclude":
        return None
    rot = stab["ke_rotational_J"].to_numpy(float)
    top = float(np.max(np.abs(rot)))
    spread = 0.0 if top == 0 else float((np.max(rot) - np.min(rot)) / top)
    if spread > KE_FLAT_SPREAD:
        return None
    trans = float(stab["ke_translational_J"].iloc[-1]) if "ke_translational_J" in stab else None
    ratio = rot[-1] / trans if trans else None
    if top == 0:
        note = ("rotational KE is 0 throughout: central bonds exert no torque and nothing spun at the release")
    else:
        note = (f"rotational KE is constant (spread {spread:.1e}): central bonds and excluded contacts exert no "
                f"torque, so it is the spin left over from the compaction"
                + (f", {ratio:.3g} x the final translational KE" if ratio else "")
                + '; fragmentation.bond_model = "rotational" (LAMMPS) lets bonds damp it')
    return {"spread": spread, "ratio": None if ratio is None else float(ratio), "zero": top == 0, "note": note}
