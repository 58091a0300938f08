"""The Python API for notebooks: the same runs, sweeps and calibrations as the command, returning data.

    import demspec
    summary = demspec.run("decks/tiny.toml", out="runs/tiny", set={"fragmentation.overlap_factor_alpha": 1.2})
    table = demspec.sweep("decks/tiny.toml", vary={"fragmentation.overlap_factor_alpha": [1.2, 1.4, 1.6]})
    record = demspec.calibrate("decks/tiny.toml", vary={"fragmentation.overlap_factor_alpha": (1.0, 1.6)},
                               target={"Z_after_bonding": 8.0})

Values of `set` and `vary` are Python values (numbers, strings, lists) or the text the command takes
("1.0:1.5:6" for six evenly spaced values). Bad input raises demspec.errors.ScenarioError (an argument that is not
a scenario key: its subclass UsageError; one line, as the command prints it); an engine failure raises
demspec.errors.StageError (runner.engine.EngineError is one); a failed
variant of a sweep is a warning and its row's status reads "failed".
"""
from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

from demspec.errors import ScenarioError, StudyError, UsageError  # noqa: F401  (ScenarioError: catches them all)
from demspec.generator.scenario import load_scenario
from demspec.layout import CALIBRATION_JSON

if TYPE_CHECKING:                      # pandas is imported by the functions that return tables (a fast `demspec`)
    import pandas as pd


def _overrides(values: dict | list | None) -> list[str]:
    """{"section.key": value} (or a list of "section.key=value") as --set strings."""
    from demspec.runner.vary import value_text

    if values is None:
        return []
    if isinstance(values, (list, tuple)):
        return [str(v) for v in values]
    return [f"{key}={value_text(value)}" for key, value in values.items()]


def _varies(vary: dict) -> list:
    from demspec.runner.vary import parse_vary, value_text

    if not isinstance(vary, dict) or not vary:
        raise UsageError("vary", vary, 'a dict {"section.key": [values] or "LO:HI:N"}')
    out = []
    for key, spec in vary.items():
        if isinstance(spec, str):
            out.append(parse_vary(f"{key}={spec}", "vary"))
        elif isinstance(spec, (list, tuple)) and spec:
            out.append(parse_vary(f"{key}=" + ",".join(value_text(v) for v in spec), "vary"))
        else:
            raise UsageError(f"vary[{key!r}]", spec, 'a list of values or "LO:HI:N"')
    return out


def run(scenario: str | Path, out: str | Path | None = None, set: dict | list | None = None,
        stages: tuple | list | None = None, post: bool = True, force: bool = False,
        log: Callable[[str], None] = print, stage_store: str | Path | None = None) -> dict:
    """Generate (if needed) and run the stages of one scenario, then post-process; returns summary.json as a dict
    ({} with post=False). Completed stages with the same inputs are skipped, as in `demspec run`; stage_store:
    as `--stage-store` (shared with sweeps and calibrations given the same store)."""
    from demspec import postprocess
    from demspec.pipeline import STAGES
    from demspec.runner.current import ensure_generated, holds_other
    from demspec.runner.stages import RunContext, run_stages

    s = load_scenario(scenario, _overrides(set))
    run_dir = Path(out) if out is not None else Path("runs") / s["name"]
    if holds_other(run_dir, s) and not force:
        raise UsageError("out", str(run_dir), "holds a run of a different scenario; force=True to overwrite it")
    chosen = tuple(stages) if stages else STAGES
    ensure_generated(s, run_dir)
    run_stages(RunContext(run_dir=run_dir, scenario=s, progress=False, log=log,
                          stage_store=Path(stage_store) if stage_store is not None else None), chosen)
    if not post:
        return {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")            # listed in summary["warnings"]
        return postprocess.post(run_dir)


def sweep(scenario: str | Path, vary: dict, out: str | Path | None = None, set: dict | list | None = None,
          zip: bool = False, jobs: int | None = None, force: bool = False,
          log: Callable[[str], None] = print, stage_store: str | Path | None = None) -> pd.DataFrame:
    """Run (or resume) a sweep as `demspec sweep` does; returns the sweep table (the rows of SWEEP_DIR/sweep.csv:
    variant, the varied keys, status, every scalar of each summary.json)."""
    from demspec.local import run_sweep
    from demspec.postprocess.sweep_report import sweep_table
    from demspec.runner.sweep import make_study

    study = make_study(Path(scenario), _varies(vary), _overrides(set), zipped=zip,
                       out=Path(out) if out is not None else None, stage_store=stage_store)
    try:
        run_sweep(study, jobs=jobs, force=force, log=log)
    except StudyError as exc:
        warnings.warn(str(exc))
    return sweep_table(study.out)


def calibrate(scenario: str | Path, vary: dict, target: dict, tol: float = 0.02, out: str | Path | None = None,
              set: dict | list | None = None, max_evaluations: int = 12,
              log: Callable[[str], None] = print, stage_store: str | Path | None = None, force: bool = False,
              seeds: int = 1, budget: int | None = None, jobs: int | None = None, verify: bool = True,
              method: str = "auto") -> dict:
    """Calibrate as `demspec calibrate` does: vary = {key: (lo, hi)} (N keys), target = {metric: value} (M <= N;
    a metric of another test kind as "KIND:METRIC", e.g. {"E_macro_Pa": 3.7e9, "direct_tension:strength_Pa": 2e6}).
    One key, one target, one seed: brentq (demspec.calibration; max_evaluations runs); otherwise the least-squares
    response surface (demspec.calibrate_multi: seeds per point, a budget of evaluation points, jobs at a time, a
    verification on new seeds). Returns the calibration record (DIR/calibration.json: key, value, metric, target,
    achieved, evaluations, converged, ...; scalars for brentq, lists otherwise, with uncertainty, sensitivities,
    verification and seeds); raises demspec.errors.StudyError when brentq's interval does not bracket its target
    or an evaluation fails, UsageError for bad input or when `out` holds another calibration (force=True replaces
    it)."""
    from demspec.cli_calibrate import METHODS, calibrate as dispatch
    from demspec.runner.vary import check_range

    if not isinstance(vary, dict) or not vary:
        raise UsageError("vary", vary, "the keys and their intervals: {\"section.key\": (lo, hi)}")
    keys = []
    for key, interval in vary.items():
        if not isinstance(interval, (list, tuple)) or len(interval) != 2:
            raise UsageError(f"vary[{key!r}]", interval, "an interval (lo, hi) with lo < hi")
        keys.append((key, *check_range(f"vary[{key!r}]", *interval, text=str(interval))))
    if not isinstance(target, dict) or not target:
        raise UsageError("target", target, "the metrics and their values: {\"E_macro_Pa\": 3.7e9}")
    try:
        goals = [f"{m}={float(v)!r}" for m, v in target.items()]
    except (TypeError, ValueError):
        raise UsageError("target", target, "each value a number: {\"E_macro_Pa\": 3.7e9}") from None
    if method not in METHODS:
        raise UsageError("method", method, "one of " + ", ".join(METHODS))
    return dispatch(Path(scenario), keys, goals, method=method, tol=tol,
                    out=Path(out) if out is not None else None, base_overrides=_overrides(set), seeds=seeds,
                    budget=budget, max_evaluations=max_evaluations, jobs=jobs, verify=verify,
                    stage_store=Path(stage_store) if stage_store is not None else None, force=force, log=log)


def read_sweep(sweep_dir: str | Path) -> pd.DataFrame:
    """The sweep table of an existing sweep directory (as sweep.csv)."""
    from demspec.postprocess.sweep_report import sweep_table

    return sweep_table(Path(sweep_dir))


def read_calibration(out: str | Path) -> dict[str, Any]:
    """DIR/calibration.json of an earlier calibration."""
    return json.loads((Path(out) / CALIBRATION_JSON).read_text())
