"""Strength of a test run to failure: the stress-strain curve to the stop, its peak, the crack initiation and the
count of broken bonds (pure functions on DataFrames; postprocess.pipeline reads and writes the files).

Definitions (also in postprocess/README.md):

* Axial stress, positive in the test's own sense: uniaxial compression = the end-wall pressure of
  :func:`postprocess.metrics.compression_table` (mean |F| of the two end walls / A0, compressive positive); direct
  tension = :func:`tension_table` (mean |F| of the two grips / A0, tensile positive). A0 = the body's bounding-box
  cross-section at the first row.
* Axial strain: compression as today ((L0 - min(L0, gap)) / L0, shortening positive); direct tension
  (gap - gap_0) / gap_0, elongation positive, gap = wall_zhi_position_m - wall_zlo_position_m (the grips'
  positions as the engine records them; gap_0 at the first row), else the bounding box's length.
* strength_Pa = the largest axial stress of the curve, strain_at_peak its strain, peak_step its step.
* n_bonds_broken = the engine's count at the last thermo row (thermo ``n_bonds_broken``), else the rows of the
  catalogue; bonds_broken_fraction = n_bonds_broken / the bonds of the specimen (``n_bonds_total``).
* Crack initiation: the stress at the break that brings the count of broken bonds to
  max(1, ceil(CRACK_INITIATION_FRACTION x n_peak)), n_peak = the bonds broken at or before the peak step
  (CRACK_INITIATION_FRACTION = 1 %). Counted from the catalogue's break steps (exact steps) with the stress
  interpolated linearly in step between thermo rows; without a catalogue, from thermo's ``n_bonds_broken`` at the
  first row that reaches the count. None when no bond broke.
* E of a test run to failure: the E window rule of postprocess.metrics over the rows up to the peak.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from demspec.runner.rundir import require_columns

CRACK_INITIATION_FRACTION = 0.01
CRACK_INITIATION_RULE = ("the axial stress at the break that brings the broken bonds to max(1, ceil(1 % of the "
                         "bonds broken at or before the peak))")
STRESS_SENSE = {"uniaxial_compression": "compressive positive (mean end-wall force / A0)",
                "direct_tension": "tensile positive (mean grip force / A0)",
                "brazilian": "splitting stress 2 P / (pi D t), P the mean end-wall force (postprocess.brazilian)"}


def tension_table(thermo: pd.DataFrame, source: str = "tension/thermo.csv", A0: float | None = None
                  ) -> tuple[pd.DataFrame, float, float]:
    """Axial strain (elongation positive) and axial stress (tensile positive) per row of a direct tension.

    Returns (table with step, time_s, [grip_gap_m], [specimen_length_m], axial_strain, axial_stress_Pa, L0_m,
    A0_m2). L0 = the grips' gap at the first row (the free length that stretches), else the bounding box's length.
    A0 [m^2]: the cross-section, default the bounding box's at the first row (a cylinder's: postprocess.shapes).
    """
    require_columns(thermo, ("time_s", "wall_zlo_force_N", "wall_zhi_force_N", "xmin_m", "xmax_m", "ymin_m",
                             "ymax_m"), metric="direct tension", source=source)
    if A0 is None:
        A0 = float((thermo["xmax_m"].iloc[0] - thermo["xmin_m"].iloc[0])
                   * (thermo["ymax_m"].iloc[0] - thermo["ymin_m"].iloc[0]))
    out = pd.DataFrame({"step": thermo["step"] if "step" in thermo else np.arange(len(thermo)),
                        "time_s": thermo["time_s"]})
    if "wall_zlo_position_m" in thermo and "wall_zhi_position_m" in thermo:
        gap = thermo["wall_zhi_position_m"] - thermo["wall_zlo_position_m"]
        L0 = float(gap.iloc[0])
        out["grip_gap_m"] = gap
        out["axial_strain"] = (gap - L0) / L0
    else:
        require_columns(thermo, ("zmin_m", "zmax_m"), metric="direct tension strain", source=source)
        length = thermo["zmax_m"] - thermo["zmin_m"]
        L0 = float(length.iloc[0])
        out["axial_strain"] = (length - L0) / L0
    if "zmin_m" in thermo and "zmax_m" in thermo:
        out["specimen_length_m"] = thermo["zmax_m"] - thermo["zmin_m"]
    out["axial_stress_Pa"] = (thermo["wall_zlo_force_N"].abs() + thermo["wall_zhi_force_N"].abs()) / 2.0 / A0
    return out, L0, A0


def stress_strain_curve(table: pd.DataFrame, stress: str, thermo: pd.DataFrame,
                        catalogue: pd.DataFrame | None = None) -> pd.DataFrame:
    """The whole curve to the stop: step, time_s, axial_strain, axial_stress_Pa, and the bond counts of thermo
    (n_bonds, n_bonds_broken) and of the catalogue (n_bonds_broken_catalogue: breaks at or before the row's step)."""
    out = pd.DataFrame({"step": table["step"].to_numpy(), "time_s": table["time_s"].to_numpy(),
                        "axial_strain": table["axial_strain"].to_numpy(dtype=float),
                        "axial_stress_Pa": table[stress].to_numpy(dtype=float)})
    for c in ("n_bonds", "n_bonds_broken"):
        if c in thermo:
            out[c] = thermo[c].to_numpy()
    if catalogue is not None:
        steps = np.sort(catalogue["step"].to_numpy())
        out["n_bonds_broken_catalogue"] = np.searchsorted(steps, out["step"].to_numpy(), side="right")
    return out


def at_steps(curve: pd.DataFrame, column: str, steps) -> np.ndarray:
    """``column`` of the curve at the given steps (linear in step between rows; the end values outside)."""
    return np.interp(np.asarray(steps, float), curve["step"].to_numpy(float), curve[column].to_numpy(float))


def strength_summary(curve: pd.DataFrame, catalogue: pd.DataFrame | None, n_bonds_total: int | None) -> dict:
    """{strength_Pa, strain_at_peak, peak_step, n_bonds_broken, n_bonds_catalogued, n_bonds_total,
    bonds_broken_fraction, n_bonds_broken_at_peak, crack_initiation_stress_Pa, crack_initiation_strain,
    crack_initiation_step, crack_initiation_count} of a curve (:func:`stress_strain_curve`); see the module
    docstring for each definition."""
    s = curve["axial_stress_Pa"].to_numpy(dtype=float)
    out = dict.fromkeys(("strength_Pa", "strain_at_peak", "peak_step", "n_bonds_broken", "n_bonds_catalogued",
                         "bonds_broken_fraction", "n_bonds_broken_at_peak", "crack_initiation_stress_Pa",
                         "crack_initiation_strain", "crack_initiation_step", "crack_initiation_count"))
    out["n_bonds_total"] = n_bonds_total
    if not np.isfinite(s).any():
        return out
    i = int(np.nanargmax(s))
    peak_step = int(curve["step"].iloc[i])
    out.update(strength_Pa=float(s[i]), strain_at_peak=float(curve["axial_strain"].iloc[i]), peak_step=peak_step,
               peak_row=i)
    if catalogue is not None:
        out["n_bonds_catalogued"] = int(len(catalogue))
    if "n_bonds_broken" in curve and len(curve):
        out["n_bonds_broken"] = int(curve["n_bonds_broken"].iloc[-1])
    elif catalogue is not None:
        out["n_bonds_broken"] = int(len(catalogue))
    if out["n_bonds_broken"] is not None and n_bonds_total:
        out["bonds_broken_fraction"] = out["n_bonds_broken"] / n_bonds_total
    if catalogue is not None and len(catalogue):
        steps = np.sort(catalogue["step"].to_numpy(dtype=np.int64))
        n_peak = int(np.searchsorted(steps, peak_step, side="right"))
        k = max(1, math.ceil(CRACK_INITIATION_FRACTION * n_peak))
        at = int(steps[k - 1])
        out.update(n_bonds_broken_at_peak=n_peak, crack_initiation_count=k, crack_initiation_step=at,
                   crack_initiation_stress_Pa=float(at_steps(curve, "axial_stress_Pa", [at])[0]),
                   crack_initiation_strain=float(at_steps(curve, "axial_strain", [at])[0]))
    elif "n_bonds_broken" in curve and (curve["n_bonds_broken"] > 0).any():
        nb = curve["n_bonds_broken"].to_numpy()
        n_peak = int(nb[i])
        k = max(1, math.ceil(CRACK_INITIATION_FRACTION * n_peak))
        j = int(np.flatnonzero(nb >= k)[0])
        out.update(n_bonds_broken_at_peak=n_peak, crack_initiation_count=k,
                   crack_initiation_step=int(curve["step"].iloc[j]), crack_initiation_stress_Pa=float(s[j]),
                   crack_initiation_strain=float(curve["axial_strain"].iloc[j]))
    return out
