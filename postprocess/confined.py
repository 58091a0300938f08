"""The confined compression's measures (test.kind = "confined_compression"; docs/confined.md): the deviatoric
stress against the axial strain, the volumetric strain, E and nu under confinement, the peak when bonds break, and
how well the servo held sigma_3.

Conventions (the table of :func:`confined_table`, metrics/confined.csv): compression positive for stresses and for
the axial and volumetric strains, lateral strains positive in expansion (as metrics.lateral_strain_table).
The reference state is the first row of the loading (thermo column `phase` = 1; the consolidated body):

    eps_a   = (L0 - min(g, L0)) / L0          g the end walls' gap, L0 = min(g, body length) at the reference
    sigma_1 = (|F_zlo| + |F_zhi|) / 2 / A0    A0 the reference cross-section (engineering stress, as the uniaxial E)
    sigma_w = |F_w| / A_w                     each side wall, A_w its current face area from the walls' positions
    q       = sigma_1 - (sigma_xlo + sigma_xhi + sigma_ylo + sigma_yhi) / 4     the deviatoric stress
    eps_x   = W_x / W_x0 - 1                  W_x the side walls' gap (sigma_3 > 0) or the body's width (sigma_3 = 0)
    eps_v   = 1 - (1 - eps_a)(1 + eps_x)(1 + eps_y)                             volumetric strain, compaction > 0
    e_w     = (sigma_w - sigma_3) / sigma_3   the servo's relative error on wall w

E = dq/d eps_a over the E window rule (metrics.compression_modulus on q); nu = d eps_lat / d eps_a by the outer
layers over the same window (metrics.poisson_ratio, as the uniaxial test), and nu_walls from the side walls' gaps.
For a linear elastic body, q = E eps_a and eps_lat = nu eps_a whatever sigma_3 (superposition): the checks of
tests/engine/test_confined.py.
"""
from __future__ import annotations

import warnings

import numpy as np
import pandas as pd

from demspec.layout import SIDE_WALLS
from . import failure, metrics

#: the summary keys the confined compression sets (docs/confined.md; demspec.pipeline.CONFINED_METRICS)
SUMMARY_KEYS = ("confining_stress_Pa", "servo_error_max", "deviator_peak_Pa", "volumetric_strain_final")


def _positions(th: pd.DataFrame, w: str) -> np.ndarray:
    return th[f"wall_{w}_position_m"].to_numpy(dtype=float)


def confined_table(thermo: pd.DataFrame, sigma3: float) -> tuple[pd.DataFrame, dict]:
    """The loading rows of a confined compression's thermo (phase = 1) with the columns of the module docstring;
    and the reference {L0_m, A0_m2, W_x0_m, W_y0_m, loading_step}. ValueError without loading rows."""
    phase = thermo["phase"].to_numpy(dtype=float) if "phase" in thermo else np.ones(len(thermo))
    rows = np.flatnonzero(phase > 0.5)
    if not len(rows):
        raise ValueError("no loading rows (thermo column phase = 1): the consolidation did not finish")
    first = max(int(rows[0]) - 1, 0) if rows[0] > 0 else 0       # the last consolidated row is the reference
    th = thermo.iloc[first:].reset_index(drop=True)
    servoed = sigma3 > 0
    gap = _positions(th, "zhi") - _positions(th, "zlo")
    body = (th["zmax_m"] - th["zmin_m"]).to_numpy(dtype=float)
    L0 = float(min(gap[0], body[0]))
    widths = {}
    for ax in "xy":
        if servoed:
            widths[ax] = _positions(th, f"{ax}hi") - _positions(th, f"{ax}lo")
        else:
            widths[ax] = (th[f"{ax}max_m"] - th[f"{ax}min_m"]).to_numpy(dtype=float)
    A0 = float(widths["x"][0] * widths["y"][0])
    out = pd.DataFrame({"step": th["step"].to_numpy(), "time_s": th["time_s"].to_numpy(dtype=float)})
    eps_a = (L0 - np.minimum(gap, L0)) / L0
    out["axial_strain"] = eps_a
    out["axial_stress_Pa"] = (th["wall_zlo_force_N"].abs() + th["wall_zhi_force_N"].abs()).to_numpy() / 2.0 / A0
    side = []
    for w in SIDE_WALLS:
        u, v = [a for a in "xyz" if a != w[0]]
        area = ((_positions(th, f"{u}hi") - _positions(th, f"{u}lo"))
                * (_positions(th, f"{v}hi") - _positions(th, f"{v}lo")))
        out[f"side_stress_{w}_Pa"] = th[f"wall_{w}_force_N"].abs().to_numpy() / area
        side.append(out[f"side_stress_{w}_Pa"].to_numpy())
        if servoed:
            out[f"servo_error_{w}"] = (out[f"side_stress_{w}_Pa"] - sigma3) / sigma3
    out["lateral_stress_Pa"] = np.mean(side, axis=0)
    out["deviator_Pa"] = out["axial_stress_Pa"] - out["lateral_stress_Pa"]
    for ax in "xy":
        out[f"lateral_strain_{ax}"] = widths[ax] / widths[ax][0] - 1.0
    out["lateral_strain"] = (out["lateral_strain_x"] + out["lateral_strain_y"]) / 2.0
    out["volumetric_strain"] = 1.0 - (1.0 - eps_a) * (1.0 + out["lateral_strain_x"]) * (1.0 + out["lateral_strain_y"])
    for c in ("n_bonds", "n_bonds_broken"):
        if c in th:
            out[c] = th[c].to_numpy()
    return out, {"L0_m": L0, "A0_m2": A0, "W_x0_m": float(widths["x"][0]), "W_y0_m": float(widths["y"][0]),
                 "loading_step": int(th["step"].iloc[0])}


def servo_hold(table: pd.DataFrame, sigma3: float, peak_row: int | None = None) -> dict | None:
    """How well the servo held sigma_3 after the consolidation: per side wall the largest |e_w| over the loading
    rows, the largest of them and its wall, and the mean lateral stress's largest error; with peak_row (a test run
    to failure) also the largest |e_w| up to the peak (`max_to_peak`; a failing body dilates faster than any servo
    follows). None at sigma_3 = 0."""
    if sigma3 <= 0:
        return None
    per_wall = {w: float(np.nanmax(np.abs(table[f"servo_error_{w}"]))) for w in SIDE_WALLS}
    worst = max(per_wall, key=per_wall.get)
    mean_err = float(np.nanmax(np.abs(table["lateral_stress_Pa"] / sigma3 - 1.0)))
    out = {"per_wall": per_wall, "max": per_wall[worst], "wall": worst, "mean_lateral_max": mean_err,
           "rows": int(len(table)), "goal": 0.02, "held": per_wall[worst] <= 0.02}
    if peak_row is not None:
        head = table.iloc[:peak_row + 1]
        out["max_to_peak"] = float(max(np.nanmax(np.abs(head[f"servo_error_{w}"])) for w in SIDE_WALLS))
    return out


def integral_time(deck) -> float | None:
    """T_i [s] of the side walls (Eq. S6) from the deck header (`#     xlo   K_v = ..., T_i = ... s, ...`)."""
    import re

    try:
        with open(deck) as f:
            text = f.read(20000)
    except OSError:
        return None
    found = [float(m) for m in re.findall(r"#\s+[xy](?:lo|hi)\s+K_v = \S+ m/\(s Pa\), T_i = (\S+) s", text)]
    return max(found) if found else None


def smoothed_hold(table: pd.DataFrame, sigma3: float, window_s: float | None, peak_row: int | None = None) -> dict | None:
    """The servo's hold on its own time scale: each side wall's error e_w averaged over a centred window of
    `window_s` [s] (the side walls' integral time T_i, the time in which the servo is made to remove an error), its
    largest |mean e_w| over the loading and up to the peak. The wall stress also rings at frequencies above the
    servo's band (bonds breaking, 1/tau_s and faster), which no servo removes; this separates the two. None at
    sigma_3 = 0 or without a window."""
    if sigma3 <= 0 or not window_s or len(table) < 2:
        return None
    t = table["time_s"].to_numpy(dtype=float)
    rows = max(1, int(round(window_s / float(np.median(np.diff(t))))))
    per_wall, to_peak = {}, {}
    for w in SIDE_WALLS:
        m = table[f"servo_error_{w}"].rolling(rows, center=True, min_periods=1).mean().abs()
        per_wall[w] = float(m.max())
        if peak_row is not None:
            to_peak[w] = float(m.iloc[:peak_row + 1].max())
    out = {"window_s": float(window_s), "window_rows": rows, "per_wall": per_wall, "max": max(per_wall.values())}
    if peak_row is not None:
        out["max_to_peak"] = max(to_peak.values())
    return out


def consolidation_summary(thermo: pd.DataFrame, sigma3: float) -> dict | None:
    """The consolidation: its steps and time, each wall's relative stress error at its end and its largest
    overshoot (sigma_w / sigma_3 - 1, the PI servo's step response; docs/confined.md). None at
    sigma_3 = 0 or without the phase column."""
    if sigma3 <= 0 or "phase" not in thermo:
        return None
    cons = thermo[thermo["phase"] < 0.5]
    if not len(cons):
        return None
    last = cons.iloc[-1]
    errors, overshoot = {}, {}
    for w in ("xlo", "xhi", "ylo", "yhi", "zlo", "zhi"):
        u, v = [a for a in "xyz" if a != w[0]]
        area = ((cons[f"wall_{u}hi_position_m"] - cons[f"wall_{u}lo_position_m"])
                * (cons[f"wall_{v}hi_position_m"] - cons[f"wall_{v}lo_position_m"]))
        rel = cons[f"wall_{w}_force_N"].abs() / area / sigma3 - 1.0
        errors[w] = float(rel.iloc[-1])
        overshoot[w] = float(rel.max())
    return {"steps": int(last["step"] - cons["step"].iloc[0]), "time_s": float(last["time_s"] - cons["time_s"].iloc[0]),
            "final_errors": errors, "overshoot": overshoot,
            "ke_final_J": float(last["ke_translational_J"] + last["ke_rotational_J"]),
            # bonds broken before the loading (breakage): counted apart, the post-peak stop ignores them
            "bonds_broken": int(last["n_bonds_broken"]) if "n_bonds_broken" in cons else None}


def loading_rate(thermo: pd.DataFrame) -> dict | None:
    """The servo-coupled loading rate (generator/servo.py, Eq. S9; LAMMPS): the axial walls' speed factor s over
    the loading rows, {mean, min, halted_fraction} (halted: s = 0). None without the thermo column."""
    if "axial_rate_factor" not in thermo or "phase" not in thermo:
        return None
    s = thermo.loc[thermo["phase"] > 0.5, "axial_rate_factor"].to_numpy(dtype=float)
    if not len(s):
        return None
    return {"mean": float(np.mean(s)), "min": float(np.min(s)), "halted_fraction": float(np.mean(s <= 0.0))}


def post_confined(run, d):
    """The post function of the `confined` stage (postprocess.pipeline.POST): metrics/confined.csv, E and nu under
    confinement, the servo's hold, the peak with breakage; returns {table, mod, nu, hold, ...} for the figures."""
    from .pipeline import _load_threshold, _stage_frames, _stage_thermo, write_csv

    summary, art, errors, why = run.summary, run.art, run.errors, run.why
    if d is None:
        return None
    e_window, r2_min, slope_tol = (run.options[k] for k in ("e_window", "r2_min", "slope_tol"))
    sigma3 = float(((run.scenario or {}).get("test") or {}).get("confining_stress", 0.0))
    summary["E_macro_Pa"] = summary["E_window_strain"] = summary["E_r2"] = summary["nu_macro"] = None
    summary["confining_stress_Pa"] = sigma3
    for k in SUMMARY_KEYS[1:]:
        summary[k] = None
    if not (d / "thermo.csv").exists():
        why["E_macro_Pa"] = f"{d / 'thermo.csv'} missing"
        return None
    result = None
    with errors.guard("confined metrics"):
        source = str(d / "thermo.csv")
        th = _stage_thermo(d / "thermo.csv")
        try:
            table, ref = confined_table(th, sigma3)
        except (KeyError, ValueError) as exc:
            warnings.warn(f"confined metrics skipped: {exc}")
            why["E_macro_Pa"] = f"confined metrics skipped: {exc}"
            return None
        loading = th[th["step"] >= ref["loading_step"]].reset_index(drop=True)
        to_failure = failure.enabled(run.scenario)
        peak = failure.peak_row(table, "deviator_Pa") if to_failure else None
        mod = metrics.compression_modulus(loading, ref["L0_m"], ref["A0_m2"], e_window=e_window, r2_min=r2_min,
                                          slope_tol=slope_tol, p_min_Pa=_load_threshold(run.scenario),
                                          source=source, table=table, stress="deviator_Pa", last_row=peak)
        table = mod["table"]
        hold = servo_hold(table, sigma3, peak)
        if hold is not None:
            hold["smoothed"] = smoothed_hold(table, sigma3, integral_time(d / "in.confined"), peak)
        result = {"table": table, "mod": mod, "nu": None, "hold": hold, "sigma3": sigma3, "reference": ref,
                  "consolidation": consolidation_summary(th, sigma3), "thermo": th}
        summary.update({"E_macro_Pa": mod["E_Pa"], "E_window_strain": mod["window_strain"], "E_r2": mod["r2"],
                        "E_rule": mod["rule"],
                        "servo_error_max": hold["max"] if hold else None,
                        "deviator_peak_Pa": float(np.nanmax(table["deviator_Pa"])),
                        "volumetric_strain_final": float(table["volumetric_strain"].iloc[-1])})
        if mod["E_Pa"] is None:
            why["E_macro_Pa"] = mod["reason"]
        cons = result["consolidation"]
        if cons and max(abs(e) for e in cons["final_errors"].values()) > 0.01:
            warnings.warn(f"{d}: the consolidation reached its cap before every wall held sigma_3 within 1 % "
                          f"(final errors {', '.join(f'{w} {e:+.2%}' for w, e in cons['final_errors'].items())})")
        nu_walls = None
        if mod["E_Pa"] is not None and sigma3 > 0:
            sel = table["in_fit"].to_numpy(bool)
            fit = metrics._line_fit(table["axial_strain"].to_numpy()[sel], table["lateral_strain"].to_numpy()[sel])
            nu_walls = fit["slope"]
        summary["confined"] = {
            "sigma3_Pa": sigma3, "reference": ref, "servo_hold": hold, "consolidation": result["consolidation"],
            "loading_rate": loading_rate(th),
            "E_Pa": mod["E_Pa"], "E_definition": "slope of q = sigma_1 - sigma_3 (measured) against eps_a",
            "nu_walls": nu_walls, "deviator_peak_Pa": summary["deviator_peak_Pa"],
            "volumetric_strain_final": summary["volumetric_strain_final"],
        }
        art["metrics"].append(write_csv(table, art["mdir"] / "confined.csv"))
        if to_failure:
            with errors.guard("confined breakage"):
                run.results["failure"] = failure.post_failure(run, run.run_dir, d, "confined", table,
                                                              "axial_stress_Pa", loading, mod)
    if result is None or result["mod"]["E_Pa"] is None:
        why.setdefault("nu_macro", "no E window (see E_macro_Pa)")
        return result
    with errors.guard("confined Poisson ratio"):
        mod = result["mod"]
        layers, info = metrics.layer_table(_stage_frames(d), result["thermo"])
        layers = layers[layers["step"] >= result["reference"]["loading_step"]].reset_index(drop=True)
        if len(layers) < 2:
            why["nu_macro"] = f"{d}: {len(layers)} particle dump frame(s) in the loading, at least 2 needed"
        else:
            steps = mod["table"]["step"].to_numpy()
            nu = metrics.poisson_ratio(metrics.lateral_strain_table(layers), mod["table"],
                                       (int(steps[mod["i0"]]), int(steps[mod["i1"]])))
            art["metrics"].append(write_csv(nu["table"], art["mdir"] / "confined_lateral.csv"))
            summary.update({"nu_macro": nu["nu"], "nu_r2": nu["r2"], "nu_frames": nu["n_frames"],
                            "nu_window_step": nu["window_step"], "nu_method": nu["method"], "nu_layers": info})
            if nu["nu"] is None:
                why["nu_macro"] = nu["reason"]
            result["nu"] = nu
    return result
