"""``post(run_dir)``: read a run directory, write metrics/*.csv, plots/*.png, vtk/ (ParaView), summary.json,
report.md and report.html. Works on whatever stages exist.

Size: ~790 lines, over the project's ~500: post() and one post function per stage (POST, keyed by the stage table),
which share the _PostRun state and the error guard; splitting the stage functions into a module per stage is the
next clean-up.
"""
from __future__ import annotations

import contextlib
import datetime as _dt
import hashlib
import json
import math
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.csv as pa_csv

from . import brazilian, confined, failure, fits, marks, metrics, shapes, speed_verdict, strength
from demspec.generator.physics import TOUCH_TOLERANCE
from demspec.layout import GENERATE_JSON, METRICS, PACKING_CSV, PLOTS, STAGE_JSON, VTK, scenario_path, summary_path
from demspec.pipeline import ENGINE_STAGES, HEADLINES, STAGES as ALL_STAGES, stages_for  # noqa: F401  (HEADLINES: read here)
from demspec.runner.rundir import (MissingColumnsError, generate_summary, iter_dump, read_json, read_last_frame,
                                   ThermoError, read_packing, read_thermo, stage_folder)
from .vtk import stage_wall_meshes, write_stage_series, write_vtk_points
#: what a damaged run directory raises while it is read: DumpFormatError, ThermoError (ValueError subclasses),
#: MissingColumnsError (a KeyError), pandas' parser errors (ValueError), UnicodeDecodeError (ValueError),
#: unreadable files (OSError), non-numeric columns (TypeError). Caught per section: the section is skipped, the
#: message (file and line) goes to summary["errors"] and post() carries on with what can still be computed.
READ_ERRORS = (ValueError, KeyError, OSError, TypeError)

#: HEADLINES (demspec.pipeline): the headline results and the stage each comes from; one missing from a COMPLETE
#: stage -> summary["missing_headlines"]

#: end-wall pressure below LOAD_THRESHOLD x material.youngs_modulus does not count as loading the specimen
LOAD_THRESHOLD = 1e-6

STAGE_KEYS = ("engine", "engine_version", "ranks", "speed_preset", "wall_time_s", "steps", "n_particles", "particle_steps_per_s")


stage_dir = stage_folder     # (folder, "complete" | "partial") or (None, None): runner.rundir.stage_folder


def material_kind(scenario: dict) -> str | None:
    """"mono" or "poly" from the scenario name, else from packing.kind (lattice -> mono, jiang -> poly)."""
    name = str(scenario.get("name", "")).lower()
    if "mono" in name:
        return "mono"
    if "poly" in name:
        return "poly"
    kind = str(scenario.get("packing", {}).get("kind", "")).lower()
    if kind == "lattice":
        return "mono"
    if kind in ("jiang", "file"):
        return "poly" if kind == "jiang" else None
    return None


def _clean(obj):
    """JSON-ready: numpy scalars -> Python, nan/inf -> None."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_csv(df: pd.DataFrame, path: Path) -> Path:
    """df as CSV: pyarrow's writer (C++; floats in their shortest round-trip form, ~10x pandas' to_csv with a
    float_format on the 57 000-row trajectories table), the header unquoted; pandas for what arrow cannot type."""
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        body = pa.BufferOutputStream()
        pa_csv.write_csv(pa.Table.from_pandas(df, preserve_index=False), body,
                         pa_csv.WriteOptions(include_header=False, quoting_style="needed"))
    except (pa.ArrowException, TypeError, ValueError):
        df.to_csv(path, index=False, float_format="%.17g")
        return path
    with open(path, "wb") as fh:
        fh.write((",".join(map(str, df.columns)) + "\n").encode())
        fh.write(body.getvalue())
    return path


class _Errors:
    """The reader errors of one post() call; ``guard(what)`` skips a section on a damaged file. A file that
    several sections read is reported once, with the sections it cost (:meth:`lines`)."""

    def __init__(self):
        self.skipped: dict[str, list[str]] = {}   # message (file and line) -> what was skipped

    @contextlib.contextmanager
    def guard(self, what: str):
        try:
            yield
        except READ_ERRORS as exc:
            msg = str(exc).strip("'\"") if isinstance(exc, KeyError) else str(exc)
            self.skipped.setdefault(msg, []).append(what)

    def lines(self) -> list[str]:
        return [f"{msg} ({', '.join(whats)} skipped)" for msg, whats in self.skipped.items()]


def post(run_dir: str | Path, e_window: tuple[float, float] | None = None, *, vtk: bool = True,
         report: bool = True, plots: bool = True, transition_fraction: float = 0.01, transition_rows: int = 10,
         contact_rel_tol: float = TOUCH_TOLERANCE, e_r2_min: float = 0.995, e_slope_tol: float = 0.05) -> dict:
    """Post-process RUN_DIR and return the summary dict (also written to RUN_DIR/summary.json).

    Parameters
    ----------
    run_dir : the run directory (its files: docs/run-directory.md).
    e_window : (strain_lo, strain_hi) to fit E on that axial-strain range instead of the automatic rule
        (``demspec post RUN_DIR --e-window 0.001 0.003``).
    plots : draw plots/*.png (off for quick checks of many runs; the report then has no figures).
    vtk, report : write RUN_DIR/vtk/ (<stage>.pvd time series, <stage>_last.vtk) and report.md/.html.
    transition_fraction, transition_rows : gas->solid rule, see :func:`postprocess.metrics.detect_transition`.
    contact_rel_tol : tolerance of the geometric contact test |x_ij| <= (R_i + R_j)(1 + tol).
    e_r2_min, e_slope_tol : E window rule, see :func:`postprocess.metrics.linear_segment`.

    Stages: only those present are processed; ``<stage>.partial/`` folders are used with a warning.
    Columns a metric needs but a thermo.csv lacks -> that metric is skipped with a warning (listed in
    summary["warnings"]). A damaged file (:data:`READ_ERRORS`: corrupt dump, thermo.csv or packing.csv) skips
    the part that reads it; its message (file and line) is listed in summary["errors"] and everything else is
    still computed and written. summary["missing_headlines"] = {key: why} for each headline result
    (:data:`HEADLINES`) that a complete stage did not give; `demspec post` exits 1 when either is non-empty.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"run directory {run_dir} does not exist")
    if e_window is not None:
        check_e_window(run_dir, e_window)   # a window that cannot be met: refused before anything is written
    errors = _Errors()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        summary, artefacts = _post(run_dir, e_window, vtk, transition_fraction, transition_rows,
                                   contact_rel_tol, e_r2_min, e_slope_tol, errors, plots)
    msgs = []
    for w in caught:
        msg = str(w.message)
        if msg not in msgs:
            msgs.append(msg)
        if not issubclass(w.category, DeprecationWarning):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    summary["warnings"] = msgs
    summary["errors"] = errors.lines()
    summary = _clean(summary)
    summary_path(run_dir).write_text(json.dumps(summary, indent=2) + "\n")
    if report:
        from .report import write_report
        write_report(run_dir, summary, artefacts)
    return summary


def check_e_window(run_dir: Path, e_window) -> tuple[float, float]:
    """A requested E window (strain_lo, strain_hi), checked before post writes anything, so that a request that
    cannot be met keeps the previous summary.json, report and figures: two finite strains, 0 <= lo < hi (the one
    rule of ranges: runner.vary.check_range), and, once the compression has a thermo.csv, a window that holds
    enough loaded rows to fit (metrics.compression_modulus's own rule). UsageError (exit 2) otherwise."""
    from demspec.errors import UsageError
    from demspec.runner.vary import check_range

    lo, hi = check_range("--e-window", *e_window, low=0.0)
    d, _ = stage_folder(run_dir, "compression")
    if d is None or not (d / "thermo.csv").is_file():
        return lo, hi
    kept = "; the previous summary.json and report are kept" if summary_path(run_dir).is_file() else ""
    try:
        th = _stage_thermo(d / "thermo.csv")
        scenario = tomllib.loads(scenario_path(run_dir).read_text())
        youngs = (scenario.get("material") or {}).get("youngs_modulus")
        p_min = LOAD_THRESHOLD * float(youngs) if isinstance(youngs, (int, float)) and youngs > 0 else 0.0
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            mod = metrics.compression_modulus(th, e_window=(lo, hi), p_min_Pa=p_min, source=str(d / "thermo.csv"))
    except READ_ERRORS + (MissingColumnsError, ThermoError, tomllib.TOMLDecodeError):
        return lo, hi                      # a damaged file: post itself reports it
    if mod["E_Pa"] is None:
        eps = mod["table"]["axial_strain"]
        span = f" (the compression's axial strain reaches {float(eps.max()):.4g})" if len(eps) else ""
        raise UsageError("--e-window", f"{lo:g} {hi:g}", f"cannot be met: {mod['reason']}{span}{kept}")
    return lo, hi


def missing_headlines(summary: dict, why: dict[str, str], errors: _Errors) -> dict[str, str]:
    """{headline key: why it is missing} for each :data:`HEADLINES` result a complete stage did not give."""
    out = {}
    for key, stage in HEADLINES.items():
        if summary["stage_status"].get(stage) != "complete" or summary.get(key) is not None:
            continue
        errs = [msg for msg, whats in errors.skipped.items() if any(w.startswith(stage) for w in whats)]
        damaged = f"not computed: {errs[0].split(': ')[0]} is damaged" if errs else None
        out[key] = why.get(key) or damaged or f"not computed from {stage}/ (see the warnings)"
    return out


def _stage_thermo(path: Path) -> pd.DataFrame:
    """A stage's thermo.csv (runner.readers.read_thermo); one without a data row is damaged (ThermoError)."""
    th = read_thermo(path)
    if not len(th):
        raise ThermoError(f"{path}: no data rows (header only)")
    return th


def _stage_frames(d: Path, required=("id", "x", "y", "z", "radius")):
    """The frames of d/particles.dump, then d/final.dump (the stage's end state) when it is later."""
    last = None
    if (d / "particles.dump").exists():
        for fr in iter_dump(d / "particles.dump", required=required):
            last = fr.timestep
            yield fr
    if (d / "final.dump").exists():
        fr = read_last_frame(d / "final.dump", required=required)
        if fr is not None and (last is None or fr.timestep > last):
            yield fr


def _post(run_dir: Path, e_window, vtk, tr_frac, tr_rows, rel_tol, r2_min, slope_tol, errors: _Errors,
          draw: bool = True):
    mdir, pdir, vdir = run_dir / METRICS, run_dir / PLOTS, run_dir / VTK
    art: dict = {"metrics": [], "plots": {}, "vtk": [], "mdir": mdir}
    summary: dict = {"run_dir": str(run_dir.resolve()), "post_date_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
    why: dict[str, str] = {}   # headline key -> why it is missing

    scen_path = scenario_path(run_dir)
    scenario = {}
    if scen_path.exists():
        summary["scenario_sha256"] = hashlib.sha256(scen_path.read_bytes()).hexdigest()
        with errors.guard("scenario details"):
            try:
                scenario = tomllib.loads(scen_path.read_text())
            except tomllib.TOMLDecodeError as exc:
                warnings.warn(f"{scen_path}: not valid TOML ({exc}); scenario details skipped")
    else:
        summary["scenario_sha256"] = None
        warnings.warn(f"{scen_path} missing: no scenario name, provenance hash or [reading]")
    summary["scenario_name"] = scenario.get("name")
    summary["material"] = material_kind(scenario)
    summary["stage_status"] = {}

    packing = None
    radii = None
    if (run_dir / PACKING_CSV).exists():
        with errors.guard("packing density"):
            packing = read_packing(run_dir)
            radii = packing["radius"].to_numpy(dtype=float)
            summary["n_particles"] = int(len(packing))
            summary["solid_volume_m3"] = metrics.solid_volume(radii)
    if radii is None:
        summary["n_particles"] = None
        if not (run_dir / PACKING_CSV).exists():
            warnings.warn(f"{run_dir / PACKING_CSV} missing: no packing density")
    gen = run_dir / GENERATE_JSON
    if gen.exists():
        summary["generate"] = generate_summary(run_dir)     # achieved density, N, kind, honoured keys (under "packing")
        if not summary["generate"]:
            warnings.warn(f"{gen}: unreadable")

    # ---------------------------------------------------------------- stage.json
    stages = {}
    dirs = {}
    try:                                          # the specimen stages and the scenario's test kind's loading stage
        wanted = stages_for(scenario or {})
    except (KeyError, TypeError, AttributeError):  # a scenario.toml of an unknown test kind: every stage
        wanted = ALL_STAGES
    for st in ALL_STAGES:
        d, status = stage_dir(run_dir, st)
        dirs[st] = d
        if st in wanted or d is not None:        # a loading stage of another test kind is not "missing"
            summary["stage_status"][st] = status
        if d is None:
            continue
        if status == "partial":
            warnings.warn(f"{d}: stage not complete; using what it holds")
        js = read_json(d / STAGE_JSON) or {}
        if not js and (d / STAGE_JSON).exists():
            warnings.warn(f"{d / 'stage.json'}: unreadable stage record")
        info = {k: js.get(k) for k in STAGE_KEYS}
        if info["engine_version"] is None:
            info["engine_version"] = js.get("version")
        for k in ("started", "finished", "started_utc", "finished_utc", "date"):
            if k in js:
                info[k] = js[k]
        if (d / STAGE_JSON).exists():
            info["stage_json_mtime_utc"] = _dt.datetime.fromtimestamp((d / STAGE_JSON).stat().st_mtime,
                                                                      _dt.timezone.utc).isoformat(timespec="seconds")
        stages[st] = info
    summary["stages"] = stages
    engines = [v for v in (stages.get(st, {}).get("engine") for st in ENGINE_STAGES) if v]
    summary["engine"] = engines[0] if engines else None
    versions = [v for v in (stages.get(st, {}).get("engine_version") for st in ENGINE_STAGES) if v]
    summary["engine_version"] = versions[0] if versions else None
    ranks = [v for v in (stages.get(st, {}).get("ranks") for st in ENGINE_STAGES) if v is not None]
    summary["ranks"] = ranks[0] if ranks else None
    presets = [v for v in (stages.get(st, {}).get("speed_preset") for st in ENGINE_STAGES) if v]
    summary["speed_preset"] = presets[0] if presets else None   # speed.preset (docs/speed.md holds its verification)
    if summary["speed_preset"] == "fast":       # the verify-speed verdict that applies to this run, if any
        summary["speed_verdict"] = speed_verdict.for_run(run_dir)

    run = _PostRun(summary, art, errors, why, scenario, packing, radii,
                   {"tr_frac": tr_frac, "tr_rows": tr_rows, "rel_tol": rel_tol, "e_window": e_window,
                    "r2_min": r2_min, "slope_tol": slope_tol}, run_dir=run_dir)
    for st in ALL_STAGES:                     # each stage's post function, in pipeline order (POST)
        run.results[st] = POST[st](run, dirs[st])
    with errors.guard("specimen shape"):
        shapes.post_specimen(run, dirs)               # a carved specimen: its shape, cut surface and interior
    comp, frames, fit15, fit16, fit16_mask, comp_thermo = run.results["compaction"]
    stab, robust, traj = run.results["stabilisation"]
    mod, nu = run.results["compression"]
    tension_mod = (run.results.get("tension") or (None, None))[0]
    fail = run.results.get("failure") or run.results.get("brazilian")   # a test run to failure (postprocess.failure)

    # ---------------------------------------------------------------- VTK: final.dump, else the last frame of particles.dump
    if vtk:
        for st in ENGINE_STAGES:
            d = dirs[st]
            if d is None:
                continue
            fr = None
            with errors.guard(f"{st} VTK"):
                for name in ("final.dump", "particles.dump"):  # the stage's end state, else its last dump frame
                    if (d / name).exists():
                        fr = read_last_frame(d / name, required=("id", "x", "y", "z"))
                        if fr is not None:
                            break
                if fr is not None:
                    art["vtk"].append(write_vtk_points(fr, vdir / f"{st}_last.vtk",
                                                       f"demspec {summary['scenario_name']} {st} timestep {fr.timestep}"))
            # ParaView time series: vtk/<stage>.pvd over every frame (the frames themselves in vtk/<stage>/)
            with errors.guard(f"{st} VTK time series"):
                th = read_thermo(d / "thermo.csv") if (d / "thermo.csv").exists() else None
                broken = fail["catalogue"] if fail and fail["stage"] == st else None
                series = write_stage_series(_stage_frames(d, required=("id", "x", "y", "z")), th,
                                            stage_wall_meshes(run_dir, d, th), vdir, st, broken)
                art["vtk"] += series[:1]

    # ---------------------------------------------------------------- what the figures and report say beside the paper
    summary["compaction_wall_speed_factor"] = marks.wall_speed_factor(run_dir) if scenario else 1.0
    summary["T_transition_paper_speed"] = marks.t1_at_paper_speed(summary.get("T_transition"),
                                                                  summary["compaction_wall_speed_factor"])
    summary["ke_rotational_inert"] = marks.ke_rotational_inert(stab, scenario)
    paper = marks.paper_for(summary["material"])

    # ---------------------------------------------------------------- plots
    if draw:
        from . import plots                              # matplotlib only when drawing
    P = art["plots"]
    figures = {
        "fig4": lambda: plots.fig4_compaction(comp, summary, pdir / "fig4_compaction.png", paper)
        if comp is not None else None,
        "fig5": lambda: plots.fig5_coordination(comp, frames, fit15, summary, pdir / "fig5_coordination.png", paper)
        if comp is not None else None,
        "fig6": lambda: plots.fig6_pressure_density(comp, fit16, fit16_mask, pdir / "fig6_pressure_density.png",
                                                    paper) if comp is not None else None,
        "fig7": lambda: plots.fig7_kinetic_energy(stab, pdir / "fig7_kinetic_energy.png", summary["ke_rotational_inert"]),
        "fig8": lambda: plots.fig8_distortion(run.results.get("stabilisation_body", stab), pdir / "fig8_distortion.png",
                                              robust, summary.get("distortion_statistic"), paper),
        "fig9": lambda: plots.fig9_trajectories(traj, pdir / "fig9_trajectories.png"),
        "fig9b": lambda: plots.fig9_displacements(traj, pdir / "fig9b_displacements.png"),
        "fig10": lambda: plots.fig10_compression(mod["table"], mod, pdir / "fig10_compression.png", paper)
        if mod else None,
        "fig11": lambda: plots.fig11_poisson(nu["table"], nu, pdir / "fig11_poisson.png") if nu else None,
        "fig10t": lambda: plots.fig10_compression(tension_mod["table"], tension_mod, pdir / "fig10_tension.png",
                                                  paper, kind="direct_tension") if tension_mod else None,
    }
    if fail and draw:
        from . import plots_failure
        figures.update(plots_failure.figures(fail, pdir))
    if run.results.get("confined") and draw:
        from . import plots_confined
        figures.update(plots_confined.figures(run.results["confined"], pdir))
    if draw:
        from . import plots_shapes                       # a carved specimen's shape, the Brazilian load curve
        figures.update(plots_shapes.figures(run, pdir))
    for key, figure in figures.items() if draw else ():
        with errors.guard(f"plot {key}"):
            P[key] = figure()
    summary["plots"] = {k: str(v.relative_to(run_dir)) for k, v in P.items() if v is not None}
    summary["metrics_files"] = [str(p.relative_to(run_dir)) for p in art["metrics"]]
    summary["vtk_files"] = [str(p.relative_to(run_dir)) for p in art["vtk"]]
    summary["missing_headlines"] = missing_headlines(summary, why, errors)
    art["scenario"] = scenario
    art["scenario_text"] = None
    with errors.guard("scenario [reading]"):
        art["scenario_text"] = scen_path.read_text() if scen_path.exists() else None
    return summary, art


@dataclass
class _PostRun:
    """What the post functions of the stages (POST) share: the summary they fill, the artefacts they write, the
    reader errors, why a headline is missing, the run's scenario and packing, post()'s options and each stage's
    results (a later stage may read an earlier one's, e.g. stabilisation the compaction's thermo)."""
    summary: dict
    art: dict
    errors: "_Errors"
    why: dict
    scenario: dict
    packing: pd.DataFrame | None
    radii: np.ndarray | None
    options: dict
    results: dict = field(default_factory=dict)
    run_dir: Path | None = None


def _post_compaction(run: _PostRun, d):
    """Compaction: metrics/compaction.csv, compaction_frames.csv, table2.csv, the transition and the fits."""
    summary, art, errors, why, packing, radii = run.summary, run.art, run.errors, run.why, run.packing, run.radii
    tr_frac, tr_rows, rel_tol = (run.options[k] for k in ("tr_frac", "tr_rows", "rel_tol"))
    mdir = art["mdir"]
    comp = frames = comp_thermo = None
    fit15 = fit16 = None
    fit16_mask = None
    summary["compaction"] = None
    if d is not None and (d / "thermo.csv").exists():
        with errors.guard("compaction metrics"):
            comp_thermo = _stage_thermo(d / "thermo.csv")
            if radii is not None:
                try:
                    comp = metrics.compaction_table(comp_thermo, radii, len(radii), source=str(d / "thermo.csv"))
                except MissingColumnsError as exc:
                    warnings.warn(f"compaction metrics skipped: {exc}")
                    why["D_transition"] = f"compaction metrics skipped: {exc}"
            else:
                why["D_transition"] = "no packing radii (packing.csv missing or unreadable): no packing density"
            if comp is not None:
                art["metrics"].append(write_csv(comp, mdir / "compaction.csv"))
    if d is not None and (d / "particles.dump").exists():
        with errors.guard("compaction frames"):
            radii_by_id = packing.set_index("id")["radius"] if packing is not None else None
            frames = metrics.frames_table(d / "particles.dump", comp_thermo, radii_by_id, comp, rel_tol)
            art["metrics"].append(write_csv(frames, mdir / "compaction_frames.csv"))
    if comp is not None:
        loading = comp
        unloads = bool(run.scenario) and (run.scenario.get("compaction") or {}).get("unload", "none") != "none"
        if unloads:
            # compaction.unload: the walls turn back at the densest row; the paper's measures (T_1, D_1, Z, Eq. 16)
            # are those of the loading branch, the unloaded state is what the fragmentation bonds
            turn = int(np.argmax(comp["packing_density"].to_numpy()))
            loading = comp.iloc[: turn + 1]
        cs = metrics.compaction_summary(loading, frames, threshold_fraction=tr_frac, k=tr_rows)
        if unloads:
            cs["unloading_from_s"] = float(comp["time_s"].iloc[turn])
            cs["D_unloaded"] = float(comp["packing_density"].iloc[-1])
            summary["D_unloaded"] = cs["D_unloaded"]
        summary["compaction"] = cs
        summary.update({k: cs[k] for k in ("D_initial", "D_transition", "T_transition", "Z_min", "Z_max")})
        summary["D_final"] = cs["D_final"]
        if cs["D_transition"] is None:
            why["D_transition"] = ("no sustained rise of the side-wall pressure: the compaction did not reach the "
                                   "solid phase" if "side_wall_pressure_Pa" in comp else
                                   "no side-wall forces in compaction/thermo.csv")
        # fits on the solid phase (t >= T_1); without a transition, Eq. 16 uses rows with p > 0
        T1 = cs["T_transition"]
        if "side_wall_pressure_Pa" in comp:
            p = comp["side_wall_pressure_Pa"]
            fit16_mask = ((comp["time_s"] >= T1) if T1 is not None else (p > 0)) & (p > 0)
            fit16_mask &= comp.index.isin(loading.index)
            try:
                fit16 = fits.fit_pressure(comp["packing_density"][fit16_mask], p[fit16_mask])
                fit16["fit_rows"] = "t >= T_1 and p > 0" if T1 is not None else "p > 0 (no transition found)"
            except ValueError as exc:
                warnings.warn(f"Eq. (16) fit skipped: {exc}")
        zcol = "coordination_number_thermo"
        if T1 is not None and cs["D_transition"]:
            if zcol in comp:
                m = comp["time_s"] >= T1
                Dz, Zz, src = comp["packing_density"][m], comp[zcol][m], "thermo"
            elif frames is not None and len(frames) and "packing_density" in frames:
                m = frames["time_s"] >= T1
                col = "coordination_number_dump" if frames["coordination_number_dump"].notna().any() \
                    else "coordination_number_geometric"
                Dz, Zz, src = frames["packing_density"][m], frames[col][m], col
            else:
                Dz = None
            if Dz is not None:
                try:
                    fit15 = fits.fit_coordination(Dz, Zz, cs["D_transition"])
                    fit15["fit_rows"] = f"t >= T_1 ({src}); D_i fixed at D_1"
                except ValueError as exc:
                    warnings.warn(f"Eq. (15) fit skipped: {exc}")
    summary["fit_eq15"] = fit15
    summary["fit_eq16"] = fit16
    label = f"DEM {summary['material'] or summary['scenario_name'] or 'run'} (ours, p_c in Pa)"
    t2 = pd.DataFrame(fits.table2_rows(label, fit16))
    art["metrics"].append(write_csv(t2, mdir / "table2.csv"))
    art["table2"] = t2
    return comp, frames, fit15, fit16, fit16_mask, comp_thermo


def _post_fragmentation(run: _PostRun, d):
    """Fragmentation: Z before and after bonding from fragmentation.json."""
    summary, why = run.summary, run.why
    summary["Z_before_bonding"] = summary["Z_after_bonding"] = None
    if d is not None and (d / "fragmentation.json").exists():
        try:
            fj = json.loads((d / "fragmentation.json").read_text())
            summary["Z_before_bonding"] = fj.get("z_before")
            summary["Z_after_bonding"] = fj.get("z_after")
            summary["fragmentation"] = {k: v for k, v in fj.items() if not isinstance(v, (list, dict))}
            if summary["Z_after_bonding"] is None:
                why["Z_after_bonding"] = f"{d / 'fragmentation.json'} has no z_after"
        except (json.JSONDecodeError, OSError, UnicodeDecodeError, AttributeError) as exc:
            warnings.warn(f"{d / 'fragmentation.json'}: unreadable ({exc})")
            why["Z_after_bonding"] = f"{d / 'fragmentation.json'}: unreadable ({exc})"
    elif d is not None:
        why["Z_after_bonding"] = f"{d / 'fragmentation.json'} missing"


def _post_stabilisation(run: _PostRun, d):
    """Stabilisation: kinetic energies, bounding-box distortion (thermo), robust distortion (outer layers of the
    particle dumps), trajectories. metrics/stabilisation.csv, stabilisation_layers.csv, trajectories.csv."""
    summary, art, errors, why = run.summary, run.art, run.errors, run.why
    comp_thermo = run.results["compaction"][5]
    mdir = art["mdir"]
    stab = robust = traj = th = None
    summary["distortion_percent"] = summary["ke_translational_final_J"] = summary["ke_rotational_final_J"] = None
    summary["distortion_robust_percent"] = None
    if d is None:
        return stab, robust, traj
    if (d / "thermo.csv").exists():
        with errors.guard("stabilisation metrics"):
            th = _stage_thermo(d / "thermo.csv")
            # the reference shape is the compacted body as it is released (its bounding box at the first row):
            # the final wall positions would add the particle-wall overlaps of the compaction (0.2 mm at
            # 100 MPa) to it
            stab = metrics.stabilisation_table(th, None, source=str(d / "thermo.csv"))
            summary["distortion_reference"] = "body bounding box at the start of stabilisation (the compacted body)"
            if comp_thermo is not None and len(metrics.compacted_box(comp_thermo)) == 6:
                walls = metrics.stabilisation_table(th, metrics.compacted_box(comp_thermo),
                                                    source=str(d / "thermo.csv"))
                if "distortion_percent" in walls:
                    summary["distortion_vs_compaction_walls_percent"] = float(walls["distortion_percent"].iloc[-1])
            art["metrics"].append(write_csv(stab, mdir / "stabilisation.csv"))
            for c, k in (("ke_translational_J", "ke_translational_final_J"),
                         ("ke_rotational_J", "ke_rotational_final_J")):
                if c in stab:
                    summary[k] = float(stab[c].iloc[-1])
            if "distortion_percent" in stab:
                # the headline is the HELD body's (the bounding box without the loose particles, when the deck
                # reports it: held_xmin_m..); the all-particle bounding box stays as the secondary number
                every = metrics.distortion_statistic(stab)
                held = metrics.held_body_thermo(th)
                body = stab if held is None else metrics.stabilisation_table(held, None, source=str(d / "thermo.csv"))
                run.results["stabilisation_body"] = body          # Fig. 8 draws the held body's box
                stat = metrics.distortion_statistic(body)          # the headline: mean over the last tenth
                summary["distortion_percent"] = stat["mean_percent"]
                summary["distortion_statistic"] = stat
                summary["distortion_body"] = ("held particles (the loose ones excluded, generator.loose)"
                                              if held is not None else "all particles (none loose)")
                summary["distortion_all_particles_percent"] = every["mean_percent"]
                summary["distortion_max_during_percent"] = float(body["distortion_percent"].max())
                last = body.iloc[-1]
                summary["distortion_faces_percent"] = {f: float(last[f"distortion_{f}_percent"]) for f in metrics.FACES}
            else:
                msg = f"{d / 'thermo.csv'}: no bounding-box columns (xmin_m..zmax_m): no distortion"
                warnings.warn(msg)
                why["distortion_percent"] = msg
    else:
        why["distortion_percent"] = f"{d / 'thermo.csv'} missing"
    if (d / "particles.dump").exists() or (d / "final.dump").exists():
        with errors.guard("stabilisation robust distortion"):
            layers, info = metrics.layer_table(_stage_frames(d), th)
            if len(layers) >= 2:
                robust = metrics.robust_distortion_table(layers, info)
                if "time_s" in robust and stab is not None:
                    robust.insert(2, "stage_time_s", robust["time_s"] - stab["time_s"].iloc[0])
                art["metrics"].append(write_csv(layers.merge(robust, on=[c for c in ("step", "time_s")
                                                                          if c in robust]),
                                                 mdir / "stabilisation_layers.csv"))
                last = robust.iloc[-1]
                summary["distortion_robust_percent"] = float(last["distortion_robust_percent"])
                summary["distortion_robust_max_during_percent"] = float(robust["distortion_robust_percent"].max())
                summary["distortion_robust_faces_percent"] = {f: float(last[f"distortion_robust_{f}_percent"])
                                                        for f in metrics.FACES}
                summary["distortion_robust_layers"] = info
                if not shapes.is_carved(run.scenario) and summary.get("distortion_percent") is not None:
                    # the headline is the outer layers' (as a carved specimen's, postprocess.shapes): a bounding box
                    # is an extreme of single particles (decks/check-1111.toml, seed 10037: its largest face moved
                    # 0.037 % with its outermost particle, 0.025 % with the next, 0.0096 % as a layer); the held
                    # body's bounding box stays as the secondary number
                    summary["distortion_bounding_box_percent"] = summary["distortion_percent"]
                    summary["distortion_percent"] = summary["distortion_robust_percent"]
                    summary["distortion_headline"] = "outer particle layers at the end of the stabilisation"
                summary["distortion_robust_method"] = (
                    "largest displacement of a face's outer particle layer (10 %-trimmed mean of its particles' "
                    "displacements; layers chosen in the first stabilisation frame, followed by atom id) from that "
                    "frame, in % of the body length between the opposite layers; dump frames steps "
                    f"{int(layers['step'].iloc[0])}-{int(layers['step'].iloc[-1])} ({len(layers)} frames)")
            else:
                warnings.warn(f"{d}: {len(layers)} particle dump frame(s): no robust distortion")
    if shapes.is_carved(run.scenario):
        with errors.guard("stabilisation shape distortion"):    # a carved specimen: against its shape
            shapes.post_stabilisation(run, _stage_frames(d), th)
    if (d / "trajectories.dump").exists():
        with errors.guard("stabilisation trajectories"):
            traj = metrics.trajectories_long(d / "trajectories.dump", th)
            cols = ["id", "time_s", "x_m", "y_m", "z_m", "step"]
            art["metrics"].append(write_csv(traj[cols], mdir / "trajectories.csv"))
            summary["trajectory_particles"] = int(traj["id"].nunique()) if len(traj) else 0
    return stab, robust, traj


def _post_compression(run: _PostRun, d):
    """Compression: E from the end-wall pressure (metrics/compression.csv) and nu from the outer layers of the
    particle dumps over the same window (metrics/compression_lateral.csv)."""
    summary, art, errors, why = run.summary, run.art, run.errors, run.why
    e_window, r2_min, slope_tol = (run.options[k] for k in ("e_window", "r2_min", "slope_tol"))
    p_min = _load_threshold(run.scenario)
    mdir = art["mdir"]
    mod = nu = None
    summary["E_macro_Pa"] = summary["E_window_strain"] = summary["E_r2"] = None
    summary["nu_macro"] = None
    if d is None:
        return mod, nu
    th = None
    to_failure = failure.enabled(run.scenario)      # bonds break: E over the pre-peak rows, the strength metrics
    if (d / "thermo.csv").exists():
        with errors.guard("compression metrics"):
            th = _stage_thermo(d / "thermo.csv")
            held = metrics.held_body_thermo(th)      # L0 and A0 of the held body when the deck reports it
            if held is not None:
                th = held
                summary["compression_body"] = "held particles (the loose ones excluded, generator.loose)"
            try:
                last = (failure.peak_row(metrics.compression_table(th, source=str(d / "thermo.csv"))[0],
                                         "end_wall_pressure_Pa") if to_failure else None)
                mod = metrics.compression_modulus(th, A0=shapes.loading_area(run.scenario), e_window=e_window,
                                                  r2_min=r2_min, slope_tol=slope_tol, p_min_Pa=p_min,
                                                  source=str(d / "thermo.csv"), last_row=last)
            except (MissingColumnsError, ValueError) as exc:
                warnings.warn(f"compression metrics skipped: {exc}")
                why["E_macro_Pa"] = f"compression metrics skipped: {exc}"
            if mod is not None:
                art["metrics"].append(write_csv(mod["table"], mdir / "compression.csv"))
                summary["compression"] = {k: v for k, v in mod.items() if k != "table"}
                summary["E_macro_Pa"] = mod["E_Pa"]
                summary["E_window_strain"] = mod["window_strain"]
                summary["E_r2"] = mod["r2"]
                summary["E_rule"] = mod["rule"]
                if mod["E_Pa"] is None:
                    why["E_macro_Pa"] = mod["reason"]
                else:
                    trust = (metrics.modulus_trust(mod, slope_tol, last_row=last,
                                                   cap_fraction=metrics.PRE_CRACK_FRACTION) if to_failure
                             else metrics.modulus_trust(mod, slope_tol))
                    final = (run.scenario.get("compression") or {}).get("final_strain")
                    if isinstance(final, (int, float)):
                        trust["final_strain"] = float(final)
                        trust["final_strain_needed"] = float(final) + trust["more_strain"]
                    summary["E_trust"] = trust
                    if not trust["trusted"]:
                        need = (f"compression.final_strain >= {trust['final_strain_needed']:.3g}"
                                if "final_strain_needed" in trust else "a longer compression")
                        warnings.warn(f"{d}: E cannot be trusted: {'; '.join(trust['reasons'])}; about "
                                      f"{trust['more_strain']:.3g} more axial strain is needed ({need})")
        if to_failure and mod is not None:
            with errors.guard("compression breakage"):
                run.results["failure"] = failure.post_failure(run, run.run_dir, d, "compression", mod["table"],
                                                              "end_wall_pressure_Pa", th, mod)
    else:
        why["E_macro_Pa"] = f"{d / 'thermo.csv'} missing"
    if mod is None:
        why["nu_macro"] = "no compression table (see E_macro_Pa)"
        return mod, nu
    window = None
    if mod["E_Pa"] is not None:
        steps = mod["table"]["step"].to_numpy()
        window = (int(steps[mod["i0"]]), int(steps[mod["i1"]]))
    with errors.guard("compression Poisson ratio"):
        lateral, info, method = shapes.lateral_table(_stage_frames(d), th, run.scenario)   # the shape's own
        if len(lateral) < 2:
            why["nu_macro"] = f"{d}: {len(lateral)} particle dump frame(s), at least 2 needed"
        else:
            nu = metrics.poisson_ratio(lateral, mod["table"], window)
            nu["method"], nu["layers"] = method, info
            nu["bounding_box"] = metrics.poisson_ratio_bounding_box(mod["table"], th)
            art["metrics"].append(write_csv(nu["table"], mdir / "compression_lateral.csv"))
            summary["nu_macro"] = nu["nu"]
            summary["nu_r2"] = nu["r2"]
            summary["nu_frames"] = nu["n_frames"]
            summary["nu_window_step"] = nu["window_step"]
            summary["nu_method"] = nu["method"]
            summary["nu_bounding_box"] = nu["bounding_box"]
            summary["nu_layers"] = info
            if nu["nu"] is None:
                why["nu_macro"] = nu["reason"]
                warnings.warn(f"{d}: no nu: {nu['reason']}")
            elif nu["n_frames"] < 3:
                warnings.warn(f"{d}: nu from {nu['n_frames']} dump frames only (lower compression.strain_per_dump for "
                              f"a fit)")
    return mod, nu


def _load_threshold(scenario: dict) -> float:
    """LOAD_THRESHOLD x material.youngs_modulus [Pa] (0 without a modulus)."""
    youngs = ((scenario.get("material") or {}).get("youngs_modulus"))
    return LOAD_THRESHOLD * float(youngs) if isinstance(youngs, (int, float)) and youngs > 0 else 0.0


def _post_tension(run: _PostRun, d):
    """Direct tension (test.kind = "direct_tension"): E from the grips' stress (tensile positive) against the
    elongation (postprocess.strength.tension_table), metrics/tension.csv; with breakage, over the rows up to the
    peak, and the strength metrics and the catalogue of broken bonds (postprocess.failure). The summary's E keys
    are the loading test's: a scenario has one test kind."""
    summary, art, errors, why = run.summary, run.art, run.errors, run.why
    e_window, r2_min, slope_tol = (run.options[k] for k in ("e_window", "r2_min", "slope_tol"))
    mod = None
    if d is None:
        return mod, None
    summary["E_macro_Pa"] = summary["E_window_strain"] = summary["E_r2"] = None
    if not (d / "thermo.csv").exists():
        why["E_macro_Pa"] = f"{d / 'thermo.csv'} missing"
        return mod, None
    to_failure = failure.enabled(run.scenario)
    with errors.guard("tension metrics"):
        source = str(d / "thermo.csv")
        th = _stage_thermo(d / "thermo.csv")
        try:
            table, L0, A0 = strength.tension_table(th, source, A0=shapes.loading_area(run.scenario))
            mod = metrics.compression_modulus(th, L0, A0, e_window=e_window, r2_min=r2_min, slope_tol=slope_tol,
                                              p_min_Pa=_load_threshold(run.scenario), source=source, table=table,
                                              stress="axial_stress_Pa",
                                              last_row=failure.peak_row(table, "axial_stress_Pa") if to_failure
                                              else None)
        except (MissingColumnsError, ValueError) as exc:
            warnings.warn(f"tension metrics skipped: {exc}")
            why["E_macro_Pa"] = f"tension metrics skipped: {exc}"
        if mod is not None:
            art["metrics"].append(write_csv(mod["table"], art["mdir"] / "tension.csv"))
            summary["tension"] = {k: v for k, v in mod.items() if k != "table"}
            summary["E_macro_Pa"], summary["E_window_strain"] = mod["E_Pa"], mod["window_strain"]
            summary["E_r2"], summary["E_rule"] = mod["r2"], mod["rule"]
            if mod["E_Pa"] is None:
                why["E_macro_Pa"] = mod["reason"]
    if to_failure and mod is not None:
        with errors.guard("tension breakage"):
            run.results["failure"] = failure.post_failure(run, run.run_dir, d, "tension", mod["table"],
                                                          "axial_stress_Pa", th, mod)
    nu = None
    summary["nu_macro"] = None
    if mod is not None and mod["E_Pa"] is not None:
        with errors.guard("tension Poisson ratio"):
            lateral, info, method = shapes.lateral_table(_stage_frames(d), th, run.scenario)  # the shape's own
            if len(lateral) < 2:
                why["nu_macro"] = f"{d}: {len(lateral)} particle dump frame(s), at least 2 needed"
            else:
                # the grips do not stretch: the axial strain is the grips' elongation (shortening < 0), not the
                # outer layers' (the grip layers themselves)
                lateral["axial_strain_layers"] = -np.interp(lateral["step"], mod["table"]["step"],
                                                            mod["table"]["axial_strain"])
                steps = mod["table"]["step"].to_numpy()
                nu = metrics.poisson_ratio(lateral, mod["table"], (int(steps[mod["i0"]]), int(steps[mod["i1"]])))
                art["metrics"].append(write_csv(nu["table"], art["mdir"] / "tension_lateral.csv"))
                summary.update({"nu_macro": nu["nu"], "nu_r2": nu["r2"], "nu_frames": nu["n_frames"],
                                "nu_window_step": nu["window_step"], "nu_layers": info,
                                "nu_method": method + ("; direct tension: lateral contraction of the outer x "
                                                       "and y layers against the grips' elongation"
                                                       if not shapes.is_carved(run.scenario) else
                                                       "; direct tension: radial contraction of the mantle "
                                                       "layer against the grips' elongation")})
                if nu["nu"] is None:
                    why["nu_macro"] = nu["reason"]
    return mod, nu


#: the post function of each stage, keyed by the stage table's names (demspec.pipeline.STAGES): post(run, folder)
#: fills the summary from RUN_DIR/<stage>/ (None when the stage has not started) and returns what the plots need.
#: "tension" (direct tension) is registered once the stage table has it.
POST = {"compaction": _post_compaction, "fragmentation": _post_fragmentation,
        "stabilisation": _post_stabilisation, "compression": _post_compression,
        "tension": _post_tension, "confined": confined.post_confined, "brazilian": brazilian.post_brazilian}
if set(POST) != set(ALL_STAGES):
    raise ImportError(f"postprocess.pipeline.POST: its stages {sorted(POST)} differ from demspec.pipeline.STAGES")
