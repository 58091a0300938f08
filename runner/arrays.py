"""A sweep on Slurm: one job array per stage, task i = variant i, chained task by task (aftercorr).

    SWEEP_DIR/jobs/NN-<stage>.sh     array of N tasks: `demspec sweep SWEEP_DIR --variant $SLURM_ARRAY_TASK_ID
                                     --stages <stage>` (the last stage also post-processes its variant)
    SWEEP_DIR/jobs/NN-collect.sh     one task, afterany: `demspec compare SWEEP_DIR` (sweep.csv, plots, report)
    SWEEP_DIR/jobs/jobs.json         the arrays (`demspec status/cancel SWEEP_DIR`)

A stage shared by several variants runs once: the first task takes the store entry's lock and runs it, the others
wait for it and link it. Submitted, read and cancelled through the scheduler adapter (runner.scheduler).
"""
from __future__ import annotations

from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

from demspec.errors import SchedulerError, UsageError
from demspec.layout import JOBS_JSON, scenario_path
from demspec.pipeline import ENGINE_STAGES, POST, stages_for
from demspec.runner import scheduler
from demspec.runner.chain import active_jobs, dry_run_commands, submit_chain
from demspec.runner.current import ensure_generated
from demspec.runner.jobs import (Job, allocation_context, demspec_command, dry_run_text, jobs_dir, last_error_line,
                                 physics_of, read_jobs, template_environment)
from demspec.runner.profile import apply_profile, format_walltime, load_profile, parse_walltime, walltimes
from demspec.runner.sweep import Study, check_study_dir, read_record, write_record

COLLECT = "collect"          # the last job of a sweep: sweep.csv, the plots and the report of every variant


def array_error(job: dict) -> str | None:
    """The last error line of an array's task outputs."""
    folder = Path(job["script"]).parent
    stem = Path(job["script"]).stem
    files = sorted(folder.glob(f"{stem}.{job['job_id']}_*.err")) + sorted(folder.glob(f"{stem}.{job['job_id']}_*.out"))
    return last_error_line(*files)


def array_rows(sweep_dir: Path) -> tuple[list[dict], list[str]]:
    """([{job_id, stage, counts {state: tasks}, line (error line or None), bad (failed task indices)}], failed
    names) of a submitted sweep's arrays."""
    record = read_jobs(sweep_dir)
    if not record:
        return [], []
    states = scheduler.current().states([j["job_id"] for j in record["jobs"]]) or {}
    rows, failed = [], []
    for j in record["jobs"]:
        status = states.get(j["job_id"])
        tasks = status.tasks if status is not None else {}
        counts: dict[str, int] = {}
        for task in tasks.values():
            name = task.fields.get("JobState", task.state.value).lower()
            counts[name] = counts.get(name, 0) + 1
        line = array_error(j)
        bad = [i for i, task in tasks.items() if task.state.failed]
        if bad or (not tasks and line):
            failed.append(f"{j['stage']} (array {j['job_id']}, task(s) {', '.join(map(str, bad)) or '?'})")
        rows.append({"job_id": j["job_id"], "stage": j["stage"], "counts": counts, "line": line, "bad": bad})
    return rows, failed


def submit_sweep(study: Study, profile: Path | None = None, jobs: int | None = None, dry_run: bool = False,
                 force: bool = False, log: Callable[[str], None] = print) -> int:
    """Submit a sweep to Slurm (the module docstring): one job array per stage, each `aftercorr` on the one before,
    so a variant's next stage starts as soon as its own previous stage is done; the last stage's tasks also
    post-process their variant; a last job (afterany) writes sweep.csv, the plots and the report."""
    from demspec.runner.engine import resolve_ranks

    prof = load_profile(profile)
    if prof["scheduler"] != "slurm":
        raise UsageError("scheduler", prof["scheduler"], "only 'slurm' has a template")
    for v in study.variants:
        v.scenario = apply_profile(v.scenario, prof)
    study.base = apply_profile(study.base, prof)
    study.out = Path(study.out).resolve()
    for v in study.variants:
        v.run_dir = study.out / v.name
    check_study_dir(study, force)
    if not dry_run and not scheduler.current().can_submit():
        raise SchedulerError("submit: sbatch not found (is the Slurm client installed and on PATH?)")
    active = active_jobs(read_jobs(study.out)) if not dry_run else []
    if active:
        raise SchedulerError(f"submit: {study.out} has jobs still in the queue ("
                             + ", ".join(j["job_id"] for j in active) + f"); `demspec cancel {study.out}` first")
    first, n = study.variants[0], len(study.variants)
    if not dry_run:
        write_record(study, {"profile": prof.get("path")})       # the study's variants first: task i = variant i
        for v in study.variants:
            ensure_generated(v.scenario, v.run_dir)
        physics = physics_of(first.scenario, first.run_dir, generated=True)
    else:
        physics = physics_of(first.scenario, first.run_dir, generated=False)
    ranks = resolve_ranks(first.scenario["engine"]["ranks"])
    generated_at = datetime.now(timezone.utc).isoformat(timespec="seconds")
    rendered = render_arrays(study, prof, physics, ranks, generated_at)
    kinds = (lambda job: "afterany" if job.stage == COLLECT else "aftercorr")
    tasks = (lambda job: f"0-{n - 1}" if job.stage != COLLECT else "0")
    if dry_run:
        log(dry_run_text(rendered, dry_run_commands(rendered, kinds, tasks)))
        return 0
    jobs_dir(study.out).mkdir(parents=True, exist_ok=True)
    for job in rendered:
        job.script.write_text(job.text)
        job.script.chmod(0o755)
    record = {"scheduler": "slurm", "kind": "sweep", "scenario": study.base["name"], "run_dir": str(study.out),
              "profile": prof.get("path"), "submitted_at": generated_at, "variants": n, "jobs": []}
    submit_chain(rendered, record, study.out, array=tasks, kind=kinds, log=log)
    log(f"job ids in {jobs_dir(study.out) / JOBS_JSON}; follow with `demspec status {study.out}`")
    return 0


def render_arrays(study: Study, prof: dict, physics: dict, ranks: int, generated_at: str) -> list[Job]:
    """The array scripts of a sweep: one per stage, then the collect job."""
    n = len(study.variants)
    times = walltimes(prof, physics, ranks, study.variants[0].run_dir)
    template = template_environment().get_template(f"{prof['scheduler']}.sh.j2")
    demspec = demspec_command(prof)
    folder = jobs_dir(study.out)
    own = stages_for(study.base)                    # the base scenario's test kind's stages
    last = own[-1]
    rendered = []
    for i, wave in enumerate(own + (COLLECT,)):
        name = f"{i + 1:02d}-{wave}.sh"
        engine = wave in ENGINE_STAGES
        if wave == COLLECT:
            command = f"{demspec} compare {study.out}"
            seconds, reason = parse_walltime(times[POST][0]), times[POST][1]
            what = "sweep.csv, plots and sweep report of every variant"
        else:
            post = "" if wave == last else " --no-post"
            command = f"{demspec} sweep {study.out} --variant $SLURM_ARRAY_TASK_ID --stages {wave}{post}"
            # a task may first wait for another variant running the same (shared) stage: twice the estimate
            seconds = 2 * parse_walltime(times[wave][0]) + (parse_walltime(times[POST][0]) if wave == last else 0)
            reason = f"2 x ({times[wave][1]})" + (" + post" if wave == last else "")
            what = (f"variant $SLURM_ARRAY_TASK_ID's {wave} (a stage another variant shares runs once, through "
                    "SWEEP_DIR/.stages)" + (", then its post" if wave == last else ""))
        output, error = str(folder / f"{name[:-3]}.%A_%a.out"), str(folder / f"{name[:-3]}.%A_%a.err")
        context = {
            "scenario_name": f"{study.base['name']} sweep ({n} variants)", "stage": wave,
            "index": i + 1, "count": len(own) + 1,
            "kind": f"array of {n if wave != COLLECT else 1}, " + (f"{ranks} MPI rank(s) each" if engine else "Python"),
            "description": what, "generated_at": generated_at, "profile_name": prof.get("path") or "(defaults)",
            "walltime": format_walltime(seconds), "walltime_reason": reason,
            "script": str(folder / name), "run_dir": str(study.out),
            "job_name": f"demspec-{study.base['name']}-sweep-{wave}", "output": output, "error": error,
            **allocation_context(prof, engine, ranks), "command": command,
        }
        rendered.append(Job(i + 1, wave, folder / name, template.render(**context), output, error))
    return rendered


def sweep_status(sweep_dir: Path) -> dict:
    """A sweep directory's state (data; the CLI prints it): the record, each variant's state and stages done, the
    arrays, and the names of what failed."""
    from demspec.runner.sweep import stage_done, study_from_dir, variant_status

    sweep_dir = Path(sweep_dir)
    study = study_from_dir(sweep_dir)
    record = read_record(sweep_dir)
    errors = record.get("last_run", {}).get("errors", {})
    variants, failed = [], []
    for v in study.variants:
        state = variant_status(v.run_dir, v.scenario, errors.get(v.name, ""))
        done = [s for s in stages_for(v.scenario) if scenario_path(v.run_dir).is_file()
                and stage_done(v.run_dir, v.scenario, s)]
        variants.append({"name": v.name, "state": state, "done": done, "error": errors.get(v.name, "")})
        if state == "failed":
            failed.append(v.name)
    arrays, failed_arrays = array_rows(sweep_dir)
    return {"sweep_dir": sweep_dir, "study": study, "record": record, "jobs": read_jobs(sweep_dir),
            "variants": variants, "arrays": arrays, "failed": failed + failed_arrays}
