"""The local executor of a study: the variants of a sweep (or a calibration's evaluations) run here, stage by stage.

Variants run in "waves": for each stage the variants that still need it are grouped by the stage's identity; one
variant per group runs it (up to --jobs groups at a time, in separate processes), then the others of its group take
it from the shared store (SWEEP_DIR/.stages, or the --stage-store given). An alpha sweep therefore runs one
compaction; a compression-speed sweep one compaction, one fragmentation and one stabilisation. A killed sweep
resumes where it stopped (completed stages are kept by their markers); an unchanged rerun runs nothing. Each variant
is then post-processed.

It sits above runner/ and postprocess/ (it runs the stages and the post-processing); the model of a study is
runner.sweep, the Slurm arrays runner.arrays.
"""
from __future__ import annotations

import os
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Callable

from demspec.errors import ScenarioError, StageError, StudyError, UsageError
from demspec.layout import REPORT_HTML, SWEEP_CSV
from demspec.pipeline import STAGES, stages_for
from demspec.runner.current import ensure_generated
from demspec.runner.stages import RunContext, run_stages
from demspec.runner.sweep import (Study, Variant, _context, check_study_dir, is_done, post_done, read_record,
                                  stage_identity, study_from_dir, variant_status, write_record)


def run_variant_stages(run_dir: Path, scenario: dict, stages: tuple, store: Path,
                       log: Callable[[str], None] = print) -> dict:
    """Run `stages` of one variant with the shared stage store (runner.stages: a stage whose identity is in `store`
    is linked from there, one that runs is kept there). THE seam between studies and the stage runner."""
    ctx = RunContext(run_dir=Path(run_dir), scenario=scenario, progress=False, log=log, stage_store=Path(store),
                     wait_lock=True)
    return run_stages(ctx, stages)


def cores() -> int:
    return max(1, len(os.sched_getaffinity(0)))


def default_jobs(ranks) -> int:
    """As many variant stages at a time as the machine has cores for (jobs x ranks <= cores); engine.ranks = "auto"
    counts as 1 rank per variant stage (the cores are shared out, see run_scenario)."""
    return max(1, cores() // (1 if ranks == "auto" else max(1, int(ranks))))


def run_scenario(scenario: dict, jobs: int) -> dict:
    """The scenario a variant stage runs with: the cores go to parallel variants first (default_jobs), so
    engine.ranks = "auto" gets at most (the cores, or the Slurm allocation) // jobs ranks (engine["ranks_cap"]),
    of which runner.engine.stage_ranks takes those that pay for the stage's size; not written to the run
    directory's scenario.toml, so another --jobs is not another scenario."""
    from demspec.runner.engine import resolve_ranks

    if scenario["engine"]["ranks"] != "auto":
        return scenario
    cap = max(1, resolve_ranks("auto") // max(1, jobs))
    if os.environ.get("SLURM_NTASKS") or os.environ.get("SLURM_CPUS_ON_NODE"):
        engine = dict(scenario["engine"], ranks=cap)     # inside a job: its allocation shared out, as before
    else:
        engine = dict(scenario["engine"], ranks_cap=cap)
    return dict(scenario, engine=engine)


def _print_flushed(message: str) -> None:
    print(message, flush=True)


def _stage_task(run_dir: str, scenario: dict, stage: str, store: str, prefix: str,
                log: Callable[[str], None] = _print_flushed) -> tuple[str, str]:
    """Run one stage of one variant: ('ok', '') or ('failed', the one-line error). Its messages go to `log`,
    prefixed with the variant's name (in a worker process: printed, the parent's log cannot cross over)."""
    from demspec.runner.engine import EngineError

    try:
        run_variant_stages(Path(run_dir), scenario, (stage,), Path(store), log=lambda m: log(f"[{prefix}] {m}"))
        return "ok", ""
    except (EngineError, StageError, ScenarioError) as exc:
        message = str(exc)
        return "failed", message if message.startswith(f"{stage}:") else f"{stage}: {message}"


def _post_task(run_dir: str, report: bool) -> tuple[str, str]:
    from demspec import postprocess

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")      # post lists its warnings in summary.json["warnings"]
            postprocess.post(Path(run_dir), vtk=False, report=report)    # VTK: `demspec post <variant>`
        return "ok", ""
    except Exception as exc:    # noqa: BLE001 -- one line per variant, the sweep goes on
        return "failed", f"post: {type(exc).__name__}: {exc}"


def _map(tasks: list[tuple], function: Callable, jobs: int) -> list[tuple[str, str]]:
    if jobs <= 1 or len(tasks) <= 1:
        return [function(*t) for t in tasks]
    with ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), mp_context=get_context("fork")) as pool:
        return list(pool.map(function, *zip(*tasks)))


def run_variants(variants: list[Variant], store: Path, stages: tuple = STAGES, jobs: int = 1, post: bool = True,
                 report: bool = True, log: Callable[[str], None] = print) -> dict[str, str]:
    """Run the stages of every variant wave by wave (shared stages once); {name: '' or the error that stopped it}."""
    errors: dict[str, str] = {v.name: "" for v in variants}
    for v in variants:
        ensure_generated(v.scenario, v.run_dir)
    for stage in STAGES:
        if stage not in stages:
            continue
        groups: dict[str, list[Variant]] = {}
        for v in variants:
            if errors[v.name] or stage not in stages_for(v.scenario):   # not a stage of its test kind
                continue
            identity = stage_identity(v.run_dir, v.scenario, stage)
            if identity is not None and is_done(_context(v.run_dir, v.scenario), stage, identity):
                continue
            groups.setdefault(identity or v.name, []).append(v)
        alive = [v for g in groups.values() for v in g]
        if not groups:
            continue
        log(f"{stage}: {len(alive)} variant(s) need it, {len(groups)} distinct (run once each, {min(jobs, len(groups))} "
            f"at a time)")
        leaders = [g[0] for g in groups.values()]
        tasks = [(str(v.run_dir), run_scenario(v.scenario, jobs), stage, str(store), v.name) for v in leaders]
        if jobs <= 1 or len(tasks) <= 1:          # in this process: the caller's log gets the messages
            results = [_stage_task(*task, log=log) for task in tasks]
        else:
            results = _map(tasks, _stage_task, jobs)
        followers = []
        for (state, message), group in zip(results, groups.values()):
            if state != "ok":
                for v in group:
                    errors[v.name] = message if v is group[0] else f"{message} (shared with {group[0].name})"
                log(f"{group[0].name}: failed: {message}")
            else:
                followers += group[1:]
        for v in followers:                      # from the store: quick, in this process
            state, message = _stage_task(str(v.run_dir), run_scenario(v.scenario, jobs), stage, str(store), v.name,
                                         log=log)
            if state != "ok":
                errors[v.name] = message
    def last(v: Variant) -> str:
        return [s for s in stages_for(v.scenario) if s in stages][-1]

    if post:
        todo = [v for v in variants if not errors[v.name] and not post_done(v.run_dir, last(v))]
        if todo:
            log(f"post: {len(todo)} variant(s)")
        for v, (state, message) in zip(todo, _map([(str(v.run_dir), report) for v in todo], _post_task, jobs)):
            if state != "ok":
                errors[v.name] = message
    return errors


def run_sweep(study: Study, jobs: int | None = None, force: bool = False, log: Callable[[str], None] = print,
              report: bool = True, stages: tuple = STAGES, post: bool = True) -> dict:
    """Run (or resume) a sweep, then write sweep.csv, the plots and the sweep report. Returns the sweep's record.
    `stages`/`post` limit what runs (a Slurm wave job runs one stage of every variant)."""
    from demspec.postprocess.sweep_report import write_sweep_outputs

    check_study_dir(study, force)
    jobs = jobs or min(default_jobs(study.base["engine"]["ranks"]), len(study.variants))
    write_record(study)
    log(f"sweep {study.out}: {len(study.variants)} variant(s) of {study.scenario_path} "
        f"({', '.join(study.keys)}), {jobs} at a time")
    start = time.monotonic()
    errors = run_variants(study.variants, study.store, stages=stages, jobs=jobs, post=post, report=report, log=log)
    wall = time.monotonic() - start
    statuses = {v.name: variant_status(v.run_dir, v.scenario, errors[v.name]) for v in study.variants}
    write_record(study, {"last_run": {"wall_time_s": round(wall, 3), "jobs": jobs, "errors": errors,
                                      "status": statuses}})
    table = write_sweep_outputs(study.out)
    log(f"sweep {study.out}: {sum(s == 'done' for s in statuses.values())}/{len(statuses)} variant(s) done in "
        f"{wall:.1f} s; {study.out / SWEEP_CSV} ({len(table)} rows)")
    if (study.out / REPORT_HTML).is_file():
        log(f"report: {study.out / REPORT_HTML}")
    failed = {n: e for n, e in errors.items() if e}
    if failed:
        raise StudyError(f"{len(failed)} variant(s) failed: " + "; ".join(f"{n}: {e}" for n, e in failed.items()))
    return read_record(study.out)


def run_variant_task(out: Path, index: int, stages: tuple = STAGES, post: bool = True,
                     log: Callable[[str], None] = print) -> int:
    """One variant of a recorded sweep (`demspec sweep SWEEP_DIR --variant I`, a Slurm array task): its stages with
    the shared store (a stage another variant is running is waited for, then linked), then post. Writes nothing
    outside the variant's run directory and the store."""
    study = study_from_dir(out)
    if not 0 <= index < len(study.variants):
        raise UsageError("--variant", index, f"must be an index of SWEEP_DIR/sweep.json's variants, "
                                                f"0..{len(study.variants) - 1}")
    v = study.variants[index]
    failed = run_variants([v], study.store, stages=stages, jobs=1, post=post, report=True, log=log)[v.name]
    if failed:
        raise StudyError(f"{v.name}: {failed}")
    return 0
