"""The Slurm chain of one run (`demspec submit / status / cancel`): one job per stage, chained with afterok.

    RUN_DIR/jobs/01-compaction.sh      engine, `tasks` MPI ranks     demspec run ... --stages compaction
    RUN_DIR/jobs/02-fragmentation.sh   Python, 1 task                demspec run ... --stages fragmentation
    RUN_DIR/jobs/03-stabilisation.sh   engine                        demspec run ... --stages stabilisation
    RUN_DIR/jobs/04-compression.sh     engine                        demspec run ... --stages compression
    RUN_DIR/jobs/05-post.sh            Python, 1 task                demspec post RUN_DIR
    RUN_DIR/jobs/jobs.json             the submitted chain: stage, script, job id, dependency, output files
    RUN_DIR/jobs/NN-<stage>.<jobid>.out / .err    each job's output

The job steps are demspec.pipeline.job_steps(scenario) (the stages of its test kind, then post). The scripts are rendered from
templates/hpc/slurm.sh.j2, which extends templates/hpc/base.sh.j2 (pysqa style: the base holds the shell part, the
scheduler child only its directives). Every job runs `demspec run` on the run directory's own resolved
scenario.toml, so a job does exactly what `demspec run --stages <stage>` does locally, with the same completion
markers (RUN_DIR/<stage>/stage.json): a resubmission submits only the stages not yet done, and a job whose stage is
already done finishes at once. Jobs are submitted, read and cancelled through the scheduler adapter
(runner.scheduler; tests use its fake).

The cluster profile's engine settings (tasks -> engine.ranks, launcher -> engine.mpi_launcher, executable ->
engine.executable) are written into the scenario BEFORE the run directory is generated, so RUN_DIR/scenario.toml
carries them and the jobs need no --set overrides (runner.profile).
"""
from __future__ import annotations

import os
import shlex
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

from demspec.errors import LockError, SchedulerError, UsageError
from demspec.layout import JOBS_JSON, deck_name, partial_dir, scenario_path, summary_path
from demspec.pipeline import DESCRIPTIONS, ENGINE_STAGES, JOB_STEPS, POST, POST_DESCRIPTION, job_steps
from demspec.runner import rundir, scheduler
from demspec.runner.current import is_current, recorded_same
from demspec.runner.jobs import (Job, allocation_context, demspec_command, dry_run_text, jobs_dir, last_error_line,
                                 physics_of, placeholder, read_jobs, template_environment, write_jobs)
from demspec.runner.profile import apply_profile, load_profile, walltimes

STEP_DESCRIPTIONS = dict(DESCRIPTIONS, **{POST: POST_DESCRIPTION})


# ---- which steps are done (the same identities as runner.stages) -------------------------------------------------

def done_stages(run_dir: Path, scenario: dict | None = None, states: dict | None = None) -> dict[str, bool]:
    """{step: done} for every stage and post, from the run directory's own records.

    A stage is done when RUN_DIR/<stage>/stage.json holds the identity of its current inputs and its upstream
    stages are done (runner.stages.stage_states: what `demspec run` checks before skipping it); post is done when
    summary.json is newer than the last stage's record.
    """
    from demspec.runner.stages import stage_states

    run_dir = Path(run_dir)
    states = states or stage_states(run_dir, scenario)
    own = tuple(s for s in states)           # the scenario's stages (runner.stages.stage_states)
    done = {stage: states[stage]["state"] == "done" for stage in own}
    summary, marker = summary_path(run_dir), rundir.stage_json(run_dir, own[-1])
    done[POST] = (done[own[-1]] and summary.is_file() and summary.stat().st_mtime >= marker.stat().st_mtime)
    return done


# ---- the job scripts -----------------------------------------------------------------------------------------------

def script_name(stage: str, scenario: dict | None = None) -> str:
    """NN-<stage>.sh, NN its place among the scenario's job steps (demspec.pipeline.job_steps)."""
    steps = job_steps(scenario or {})        # no scenario: the default test kind's steps
    return f"{steps.index(stage) + 1:02d}-{stage}.sh"


def render_jobs(scenario: dict, run_dir: Path, profile: dict, physics: dict) -> list[Job]:
    """The job scripts (text) of every job step, in order."""
    run_dir = Path(run_dir).resolve()
    folder = jobs_dir(run_dir)
    template = template_environment().get_template(f"{profile['scheduler']}.sh.j2")
    # engine.ranks = "auto" without profile tasks asks for 1 task; inside the job "auto" reads SLURM_NTASKS
    ranks = 1 if scenario["engine"]["ranks"] == "auto" else scenario["engine"]["ranks"]
    times = walltimes(profile, physics, ranks, run_dir)
    demspec = demspec_command(profile)
    scenario_toml = shlex.quote(str(scenario_path(run_dir)))
    generated_at = datetime.now(timezone.utc).isoformat(timespec="seconds")
    jobs = []
    steps = job_steps(scenario)
    for i, stage in enumerate(steps):
        name = script_name(stage, scenario)
        stem = name[:-3]
        if stage == POST:
            command = f"{demspec} post {shlex.quote(str(run_dir))}"
        else:
            command = (f"{demspec} run {scenario_toml} -o {shlex.quote(str(run_dir))} --stages {stage} "
                       f"--no-progress --no-post --wait-lock")       # submit may still hold the lock as the first job starts
        engine = stage in ENGINE_STAGES
        output, error = str(folder / f"{stem}.%j.out"), str(folder / f"{stem}.%j.err")
        context = {
            "scenario_name": scenario["name"], "stage": stage, "index": i + 1, "count": len(steps),
            "kind": (f"engine {scenario['engine']['name']}, {ranks} MPI rank(s): "
                     + " ".join(_engine_preview(dict(scenario["engine"], ranks=ranks), stage))) if engine else "Python, 1 task",
            "description": STEP_DESCRIPTIONS[stage], "generated_at": generated_at,
            "profile_name": profile.get("path") or "(defaults)",
            "walltime": times[stage][0], "walltime_reason": times[stage][1],
            "script": str(folder / name), "run_dir": str(run_dir),
            "job_name": f"demspec-{scenario['name']}-{stage}", "output": output, "error": error,
            **allocation_context(profile, engine, ranks), "command": command,
        }
        jobs.append(Job(i + 1, stage, folder / name, template.render(**context), output, error))
    return jobs


def _engine_preview(engine: dict, stage: str) -> list[str]:
    from demspec.runner.engine import engine_command

    command = engine_command(engine, deck_name(stage))
    return command[3:] if command[0] == "stdbuf" else command


# ---- the chain in the queue ----------------------------------------------------------------------------------------

def active_jobs(record: dict | None) -> list[dict]:
    """The jobs of a jobs.json record (a chain or a sweep's arrays) that are pending or running."""
    if not record or not record.get("jobs"):
        return []
    states = scheduler.current().states([j["job_id"] for j in record["jobs"]]) or {}
    return [j for j in record["jobs"] if j["job_id"] in states and states[j["job_id"]].active]


def foreign_chain(run_dir: Path) -> list[dict]:
    """The jobs of RUN_DIR's submitted chain that are pending or running, unless this process is one of them
    (SLURM_JOB_ID): a local `demspec run` beside them would be a second writer between two of their jobs."""
    record = read_jobs(run_dir)
    if not record:
        return []
    mine = os.environ.get("SLURM_JOB_ID")
    ids = {j["job_id"] for j in record.get("jobs", [])}
    if mine and mine in ids:
        return []
    return active_jobs(record)


def refuse_foreign_chain(run_dir: Path) -> None:
    active = foreign_chain(run_dir)
    if active:
        raise LockError(f"run directory {run_dir} belongs to a Slurm chain still in the queue (jobs "
                        + ", ".join(f"{j['job_id']} {j['stage']}" for j in active)
                        + f"); wait for it or `demspec cancel {run_dir}` first")


def submit_chain(jobs: list[Job], record: dict, run_dir: Path, dependency_kind: str = "afterok",
                 array: Callable[[Job], str | None] = lambda job: None,
                 kind: Callable[[Job], str] | None = None, log: Callable[[str], None] = print) -> dict:
    """Submit `jobs` in order, each depending on the one before (`dependency_kind(job)` or the same kind for all);
    record each in `record["jobs"]` and write RUN_DIR/jobs/jobs.json. When a submission fails, the jobs already
    submitted are cancelled and SchedulerError names the script. Shared by the chain and the sweep's arrays."""
    sched = scheduler.current()
    previous = None
    for job in jobs:
        dependency = f"{kind(job) if kind else dependency_kind}:{previous}" if previous else None
        command = sched.submit_command(job.script, dependency, array(job))
        try:
            job_id = sched.submit(job.script, dependency, array(job))
        except SchedulerError as exc:
            submitted = [j["job_id"] for j in record["jobs"]]
            if submitted:
                try:
                    sched.cancel(submitted)
                except SchedulerError:
                    pass
            write_jobs(run_dir, record)
            raise SchedulerError(f"submit: {exc}" + (f"; cancelled the jobs already submitted ({', '.join(submitted)})"
                                                     if submitted else "")) from None
        entry = {"stage": job.stage, "script": str(job.script), "job_id": job_id, "dependency": previous,
                 "command": command}
        if array(job) is not None:
            entry["array"] = True
            entry.update(output=job.output.replace("%A", job_id), error=job.error.replace("%A", job_id))
        else:
            entry.update(output=job.output.replace("%j", job_id), error=job.error.replace("%j", job_id))
        record["jobs"].append(entry)
        if array(job) is not None:
            log(f"submitted {job.script.name}: array job {job_id}" + (f" ({dependency})" if previous else ""))
        else:
            log(f"submitted {job.script.name}: job {job_id}" + (f" ({dependency})" if previous else ""))
        previous = job_id
    write_jobs(run_dir, record)
    return record


def dry_run_commands(jobs: list[Job], dependency_kind: Callable[[Job], str],
                     array: Callable[[Job], str | None] = lambda job: None) -> list[list[str]]:
    """The submit command of each job, with a placeholder for the id of the job before it."""
    sched = scheduler.current()
    out, previous = [], None
    for job in jobs:
        out.append(sched.submit_command(job.script, f"{dependency_kind(job)}:{previous}" if previous else None,
                                        array(job)))
        previous = placeholder(job)
    return out


def submit(scenario: dict, run_dir: Path, profile: Path | None = None, dry_run: bool = False,
           scenario_path: Path | None = None, overrides: list[str] = (), force: bool = False,
           wait_lock: bool = False, log: Callable[[str], None] = print) -> int:
    """Generate the run directory (unless it already holds this scenario), write the job scripts of the stages not
    yet done and submit them as an afterok chain (dry run: the scripts and sbatch commands, nothing written).
    Holds the run directory's lock while it writes (runner.rundir.run_lock)."""
    if dry_run:
        return _submit(scenario, run_dir, profile, dry_run, scenario_path, overrides, force, log)
    with rundir.run_lock(Path(run_dir).resolve(), wait=wait_lock):
        return _submit(scenario, run_dir, profile, dry_run, scenario_path, overrides, force, log)


def _submit(scenario: dict, run_dir: Path, profile: Path | None, dry_run: bool, scenario_file: Path | None,
            overrides: list[str], force: bool, log: Callable[[str], None]) -> int:
    from demspec.generator.generate import generate

    prof = load_profile(profile)
    s = apply_profile(scenario, prof)
    run_dir = Path(run_dir).resolve()
    if prof["scheduler"] != "slurm":
        raise UsageError("scheduler", prof["scheduler"], "only 'slurm' has a template")
    if not dry_run and not scheduler.current().can_submit():
        raise SchedulerError("submit: sbatch not found (is the Slurm client installed and on PATH?)")
    existing = scenario_path(run_dir)
    same = recorded_same(run_dir, s)
    current = is_current(run_dir, s)
    if existing.is_file() and not same and not force:
        raise UsageError("-o", str(run_dir), "holds a run of a different scenario (or engine settings of another "
                                             "profile); use --force to overwrite it or -o another directory")
    previous = read_jobs(run_dir)
    active = active_jobs(previous) if not dry_run else []
    if active:
        raise SchedulerError(f"submit: {run_dir} has a chain still in the queue (jobs "
                             + ", ".join(f"{j['job_id']} {j['stage']}" for j in active)
                             + f"); wait for it or `demspec cancel {run_dir}` first")
    if not dry_run and not current:
        generate(s, run_dir)
    physics = physics_of(s, run_dir, generated=(current or not dry_run))
    done = (done_stages(run_dir, s) if (current or not dry_run) and existing.is_file()
            else {k: False for k in job_steps(s)})
    first = next((i for i, stage in enumerate(job_steps(s)) if not done[stage]), None)
    if first is None:
        log(f"{run_dir}: every stage is done (and post); nothing to submit")
        return 0
    every = render_jobs(s, run_dir, prof, physics)
    jobs = every[first:]
    skipped = job_steps(s)[:first]
    if skipped:
        log(f"{run_dir}: already done: {', '.join(skipped)}; submitting {', '.join(j.stage for j in jobs)}")
    if dry_run:
        log(dry_run_text(jobs, dry_run_commands(jobs, lambda job: "afterok")))
        return 0
    jobs_dir(run_dir).mkdir(parents=True, exist_ok=True)
    for job in every:          # all five scripts, so any can be run by hand
        job.script.write_text(job.text)
        job.script.chmod(0o755)
    record = {"scheduler": "slurm", "scenario": s["name"], "run_dir": str(run_dir), "profile": prof["path"],
              "submitted_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
              "scenario_path": str(scenario_file) if scenario_file else None, "overrides": list(overrides),
              "skipped_done": list(skipped), "jobs": []}
    if previous:
        record["previous"] = [dict((k, v) for k, v in previous.items() if k != "previous")] + previous.get("previous", [])
    submit_chain(jobs, record, run_dir, "afterok", log=log)
    log(f"job ids in {jobs_dir(run_dir) / JOBS_JSON}; follow with `demspec status {run_dir}`")
    return 0


# ---- status and cancel (data; the CLI prints) ----------------------------------------------------------------------

def status_rows(run_dir: Path) -> list[dict]:
    """[{stage, state, job_id, detail}] for every job step, state in done / failed / running / pending / cancelled /
    not submitted / unknown."""
    from demspec.generator.scenario import load_scenario
    from demspec.runner.stages import stage_states as runner_states

    run_dir = Path(run_dir)
    if not scenario_path(run_dir).is_file():
        raise UsageError("RUN_DIR", str(run_dir), "is not a demspec run directory (no scenario.toml)")
    s = load_scenario(scenario_path(run_dir))
    runner = runner_states(run_dir, s)
    done = done_stages(run_dir, s, runner)
    record = read_jobs(run_dir) or {"jobs": []}
    by_stage = {j["stage"]: j for j in record["jobs"]}
    states = scheduler.current().states([j["job_id"] for j in record["jobs"]]) or {}
    rows = []
    for stage in job_steps(s):
        job = by_stage.get(stage)
        row = {"stage": stage, "job_id": job["job_id"] if job else "", "state": "", "detail": ""}
        if done[stage]:
            info = rundir.read_stage_record(run_dir, stage) or {}
            row["state"] = "done"
            row["detail"] = (f"finished {info['finished_at']}, {info.get('wall_time_s', 0):.1f} s"
                             if "finished_at" in info else "summary.json written")
        elif job is None:
            row["state"] = "not submitted"
            if stage in runner and runner[stage]["state"] == "changed":
                row["detail"] = runner[stage]["detail"]       # e.g. "inputs changed: deck:in.compression"
        else:
            row["state"], row["detail"] = _job_row(states.get(job["job_id"]), job,
                                                   partial_dir(run_dir, stage) / "stdout.txt")
        rows.append(row)
    return rows


def _job_row(status, job: dict, partial_log: Path) -> tuple[str, str]:
    """(state, detail) of a submitted job step that is not done."""
    err, out = Path(job["error"]), Path(job["output"])
    if status is None:
        # not known to the controller (finished longer ago than MinJobAge, or no scheduler here): files only
        line = last_error_line(err, out, partial_log)
        if line:
            return "failed", line
        if out.exists() or err.exists():
            return "unknown", f"job ended without a completion marker (see {out})"
        return "unknown", "not in the queue and no output: never ran"
    state, reason, fields = status.state, status.reason, status.fields
    name = fields.get("JobState", state.value)
    if state is scheduler.JobState.PENDING:
        return "pending", f"waiting: {reason}"
    if state.active:
        return "running", f"{name.lower()} on {fields.get('NodeList', '?')} for {fields.get('RunTime', '?')}"
    if state is scheduler.JobState.CANCELLED and not out.exists() and not err.exists():
        return "cancelled", ("never ran: an earlier stage failed" if reason == "DependencyNeverSatisfied"
                             else f"never ran ({reason or 'cancelled'})")
    detail = (last_error_line(err, out, partial_log)
              or f"job {name} (exit code {fields.get('ExitCode', '?')}, {reason})")
    if state is scheduler.JobState.COMPLETED:
        detail = "job completed but the stage has no completion marker: " + detail
    return ("failed" if state is not scheduler.JobState.CANCELLED else "cancelled"), detail


def status(run_dir: Path) -> dict:
    """The chain's state: {"run_dir", "record" (jobs.json or None), "rows" (status_rows), "failed" (rows that
    failed), "queryable" (the scheduler answers)}."""
    run_dir = Path(run_dir)
    rows = status_rows(run_dir)
    return {"run_dir": run_dir, "record": read_jobs(run_dir), "rows": rows,
            "failed": [r for r in rows if r["state"] == "failed"], "queryable": scheduler.current().can_query()}


def cancel(run_dir: Path, key: str = "RUN_DIR") -> list[dict]:
    """Cancel every job of the recorded chain (or a sweep's arrays: key "SWEEP_DIR") that is still pending or
    running; the jobs cancelled ([] when none was active)."""
    run_dir = Path(run_dir)
    record = read_jobs(run_dir)
    if not record or not record.get("jobs"):
        raise UsageError(key, str(run_dir), "has no submitted jobs (no jobs/jobs.json)")
    if scheduler.current().states([]) is None:
        raise SchedulerError("cancel: scontrol not found or not answering (is the Slurm client installed?)")
    active = active_jobs(record)
    if not active:
        return []
    ids = [j["job_id"] for j in active]
    try:
        scheduler.current().cancel(ids)
    except SchedulerError as exc:
        raise SchedulerError(f"cancel: {exc}") from None
    record["cancelled_at"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
    record["cancelled"] = ids
    write_jobs(run_dir, record)
    return active
