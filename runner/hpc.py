"""`demspec submit / status / cancel`: one Slurm job per stage, chained with afterok dependencies.

    RUN_DIR/jobs/01-compaction.sh      engine, `tasks` MPI ranks     demspec run ... --stages compaction
    RUN_DIR/jobs/02-fragmentation.sh   Python, 1 task                demspec run ... --stages fragmentation
    RUN_DIR/jobs/03-stabilisation.sh   engine                        demspec run ... --stages stabilisation
    RUN_DIR/jobs/04-compression.sh     engine                        demspec run ... --stages compression
    RUN_DIR/jobs/05-post.sh            Python, 1 task                demspec post RUN_DIR
    RUN_DIR/jobs/jobs.json             the submitted chain: stage, script, job id, dependency, output files
    RUN_DIR/jobs/NN-<stage>.<jobid>.out / .err    each job's output

The scripts are rendered from templates/hpc/slurm.sh.j2, which extends templates/hpc/base.sh.j2 (pysqa style: the
base holds the shell part, the scheduler child only its directives). Every job runs `demspec run` on the run
directory's own resolved scenario.toml, so a job does exactly what `demspec run --stages <stage>` does locally, with
the same completion markers (RUN_DIR/<stage>/stage.json): a resubmission submits only the stages not yet done, and a
job whose stage is already done finishes at once.

The cluster profile's engine settings (tasks -> engine.ranks, launcher -> engine.mpi_launcher, executable ->
engine.executable) are written into the scenario BEFORE the run directory is generated, so RUN_DIR/scenario.toml
carries them and the jobs need no --set overrides.
"""
from __future__ import annotations

import copy
import difflib
import math
import re
import shlex
import shutil
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from demspec.generator.scenario import ScenarioError, dumps_scenario, read_toml, same_scenario, validate
from demspec.runner import rundir
from demspec.runner.rundir import ENGINE_STAGES, StageError

JOB_STAGES = rundir.STAGES + ("post",)
PYTHON_STAGES = rundir.PYTHON_STAGES + ("post",)
DESCRIPTIONS = dict(rundir.DESCRIPTIONS, post="metrics, fits, plots, summary.json and report (demspec post)")
DEFAULT_RATE_PER_TASK = 4.0e6   # particle-steps/s of one LIGGGHTS rank (measured 4.8e6, dense, 1 rank: docs/engines.md)
ACTIVE_STATES = ("PENDING", "CONFIGURING", "RUNNING", "COMPLETING", "SUSPENDED", "REQUEUED", "REQUEUE_HOLD",
                 "REQUEUE_FED", "RESIZING", "SIGNALING", "STAGE_OUT", "STOPPED")
FAILED_STATES = ("FAILED", "TIMEOUT", "NODE_FAIL", "OUT_OF_MEMORY", "BOOT_FAIL", "DEADLINE", "PREEMPTED")
ERROR_LINE = re.compile(r"(demspec: error:.*|^\s*ERROR.*|.*Lost atoms.*|.*MPI_ABORT.*|.*slurmstepd: error:.*"
                        r"|.*(?:Segmentation fault|Killed|DUE TO TIME LIMIT|CANCELLED AT).*)")


class SchedulerError(StageError):
    """sbatch / scontrol / scancel failed or is missing (one line; the CLI exits 1)."""


# ---- the cluster profile -------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class PKey:
    kind: str               # "str", "int", "float", "strlist", "walltime"
    default: Any
    allowed: str = ""
    choices: tuple[str, ...] = ()
    minimum: float | None = None


PROFILE_SCHEMA: dict[str, dict[str, PKey]] = {
    "": {
        "name": PKey("str", ""),
        "description": PKey("str", ""),
        "scheduler": PKey("str", "slurm", choices=("slurm",)),
        "partition": PKey("str", ""),
        "account": PKey("str", ""),
        "qos": PKey("str", ""),
        "nodes": PKey("int", 1, minimum=1),
        "tasks": PKey("int", 0, minimum=0),              # MPI ranks of the engine stages; 0 = scenario engine.ranks
        "cpus_per_task": PKey("int", 1, minimum=1),
        "launcher": PKey("str", "", choices=("", "srun", "mpirun")),   # "" = scenario engine.mpi_launcher
        "launcher_args": PKey("str", ""),                # e.g. "--mpi=pmix" (srun) or "--bind-to core" (mpirun)
        "executable": PKey("str", ""),                   # "" = scenario engine.executable
        "demspec": PKey("str", ""),                      # how a job calls demspec; "" = this installation's path
        "modules": PKey("strlist", []),                  # `module load <m>` lines
        "preamble": PKey("strlist", []),                 # shell lines after the modules (venv activation, exports)
        "sbatch": PKey("strlist", []),                   # extra #SBATCH options, e.g. "--mem=8G"
    },
    "walltime": {stage: PKey("walltime", "") for stage in JOB_STAGES},   # "" = estimated
    "estimate": {
        "rate_per_task": PKey("float", 0.0, minimum=0.0),  # particle-steps/s of one rank; 0 = measured or 4e6
        "measured_runs": PKey("strlist", []),             # earlier run dirs whose stage.json give measured rates
        "safety_factor": PKey("float", 3.0, minimum=1.0),
        "overhead_s": PKey("float", 300.0, minimum=0.0),   # start-up, reading, writing
        "min_walltime": PKey("walltime", "00:10:00"),
        "python_walltime": PKey("walltime", "00:30:00"),   # fragmentation and post when not given in [walltime]
    },
}


def parse_walltime(value) -> int:
    """Seconds of a Slurm time: minutes (int), "MM", "MM:SS", "HH:MM:SS", "D-HH", "D-HH:MM", "D-HH:MM:SS"."""
    if isinstance(value, bool):
        raise ValueError(value)
    if isinstance(value, int):
        if value <= 0:
            raise ValueError(value)
        return value * 60
    text = str(value).strip()
    m = re.fullmatch(r"(?:(\d+)-)?(\d+)(?::(\d+))?(?::(\d+))?", text)
    if not m:
        raise ValueError(value)
    days, a, b, c = m.groups()
    if days is not None:
        h, mi, s = int(a), int(b or 0), int(c or 0)
        seconds = int(days) * 86400 + h * 3600 + mi * 60 + s
    elif c is not None:
        seconds = int(a) * 3600 + int(b) * 60 + int(c)
    elif b is not None:
        seconds = int(a) * 60 + int(b)
    else:
        seconds = int(a) * 60
    if seconds <= 0:
        raise ValueError(value)
    return seconds


def format_walltime(seconds: float) -> str:
    seconds = int(math.ceil(seconds / 60.0)) * 60          # whole minutes
    days, rest = divmod(seconds, 86400)
    h, rest = divmod(rest, 3600)
    mi, s = divmod(rest, 60)
    hms = f"{h:02d}:{mi:02d}:{s:02d}"
    return f"{days}-{hms}" if days else hms


def _profile_key(section: str, key: str) -> str:
    return f"{section}.{key}" if section else key


def _coerce_profile(section: str, key: str, spec: PKey, value: Any) -> Any:
    name = _profile_key(section, key)
    if spec.kind == "str":
        if not isinstance(value, str):
            raise ScenarioError(name, value, "must be a string")
        if spec.choices and value not in spec.choices:
            raise ScenarioError(name, value, "must be one of " + ", ".join(repr(c) for c in spec.choices))
        if "\n" in value:
            raise ScenarioError(name, value, "must be one line")
    elif spec.kind in ("int", "float"):
        ok = (not isinstance(value, bool)) and isinstance(value, int if spec.kind == "int" else (int, float))
        if not ok or (spec.kind == "float" and not math.isfinite(value)):
            raise ScenarioError(name, value, "must be an integer" if spec.kind == "int" else "must be a finite number")
        value = float(value) if spec.kind == "float" else value
        if spec.minimum is not None and value < spec.minimum:
            raise ScenarioError(name, value, f"must be >= {spec.minimum:g}")
    elif spec.kind == "strlist":
        if not isinstance(value, list) or not all(isinstance(v, str) and "\n" not in v for v in value):
            raise ScenarioError(name, value, "must be a list of one-line strings")
    elif spec.kind == "walltime":
        if value == "":
            return ""
        try:
            parse_walltime(value)
        except ValueError:
            raise ScenarioError(name, value, 'must be a wall time: minutes (integer) or "HH:MM:SS" or '
                                             '"D-HH:MM:SS" (or "" to estimate)') from None
    return value


def validate_profile(raw: dict, source: str = "profile") -> dict:
    """Check every key of a raw profile dict; return it with all keys present (defaults filled in)."""
    resolved: dict[str, Any] = {}
    sections = [s for s in PROFILE_SCHEMA if s]
    for key, value in raw.items():
        if isinstance(value, dict):
            if key not in sections:
                close = difflib.get_close_matches(key, sections, n=1, cutoff=0.6)
                hint = f" (did you mean '{close[0]}'?)" if close else ""
                raise ScenarioError(key, "[section]", f"unknown section of the cluster profile {source}{hint}; "
                                                      "sections: " + ", ".join(sections))
    for section, keys in PROFILE_SCHEMA.items():
        given = {k: v for k, v in raw.items() if not isinstance(v, dict)} if section == "" else raw.get(section, {})
        out = resolved if section == "" else resolved.setdefault(section, {})
        for key, value in given.items():
            if key not in keys:
                close = difflib.get_close_matches(key, list(keys), n=1, cutoff=0.6)
                hint = f" (did you mean '{close[0]}'?)" if close else ""
                where = f"[{section}]" if section else "the top level"
                raise ScenarioError(_profile_key(section, key), value,
                                    f"unknown key at {where} of the cluster profile {source}{hint}")
            out[key] = _coerce_profile(section, key, keys[key], value)
        for key, spec in keys.items():
            out.setdefault(key, copy.deepcopy(spec.default))
    if resolved["launcher"] == "srun" and "--allow-run-as-root" in resolved["launcher_args"]:
        raise ScenarioError("launcher_args", resolved["launcher_args"], "--allow-run-as-root is an mpirun option")
    return resolved


def load_profile(path: Path | None) -> dict:
    """Read and validate a cluster profile (TOML); None gives the defaults (no partition, account or QoS)."""
    if path is None:
        profile = validate_profile({}, "(defaults)")
        profile["path"] = None
        return profile
    path = Path(path)
    profile = validate_profile(read_toml(path, "--profile"), str(path))
    profile["path"] = str(path.resolve())
    profile["estimate"]["measured_runs"] = [str((path.parent / p).resolve()) if not Path(p).is_absolute() else p
                                            for p in profile["estimate"]["measured_runs"]]
    return profile


def apply_profile(scenario: dict, profile: dict) -> dict:
    """The scenario with the profile's engine settings (tasks, launcher, executable), validated again."""
    raw = tomllib.loads(dumps_scenario(scenario))
    engine = raw["engine"]
    if profile["tasks"]:
        engine["ranks"] = profile["tasks"]
    if profile["executable"]:
        engine["executable"] = profile["executable"]
    launcher = profile["launcher"] or Path(shlex.split(engine["mpi_launcher"])[0]).name
    if profile["launcher"] or profile["launcher_args"]:
        engine["mpi_launcher"] = launcher_command(launcher, profile["launcher_args"])
    return validate(raw)


def launcher_command(launcher: str, args: str = "") -> str:
    """engine.mpi_launcher for a profile launcher (runner.engine.engine_command appends `-n <ranks>`, which
    mpirun, mpiexec and srun all take)."""
    extra = f" {args.strip()}" if args.strip() else ""
    return f"{launcher}{extra}"


# ---- which stages are done (the same identities as runner.stages) -------------------------------------------------

def done_stages(run_dir: Path, scenario: dict | None = None, states: dict | None = None) -> dict[str, bool]:
    """{stage: done} for compaction .. compression and post, from the run directory's own records.

    A stage is done when RUN_DIR/<stage>/stage.json holds the identity of its current inputs and its upstream
    stages are done (runner.stages.stage_states: what `demspec run` checks before skipping it); post is done when
    summary.json is newer than the compression record.
    """
    from demspec.runner.stages import stage_states

    run_dir = Path(run_dir)
    states = states or stage_states(run_dir, scenario)
    done = {stage: states[stage]["state"] == "done" for stage in rundir.STAGES}
    summary, marker = run_dir / rundir.SUMMARY_JSON, rundir.stage_json(run_dir, "compression")
    done["post"] = (done["compression"] and summary.is_file()
                    and summary.stat().st_mtime >= marker.stat().st_mtime)
    return done


# ---- wall times ----------------------------------------------------------------------------------------------------

def _measured_rates(run_dirs: list[Path]) -> dict[str, float]:
    """Measured particle-steps/s per rank, by stage, from stage.json files (the slowest seen for each stage)."""
    rates: dict[str, float] = {}
    for run_dir in run_dirs:
        for stage in ENGINE_STAGES:
            info = rundir.read_stage_record(Path(run_dir), stage)
            if info and info.get("particle_steps_per_s") and info.get("ranks"):
                per_rank = float(info["particle_steps_per_s"]) / int(info["ranks"])
                rates[stage] = min(rates.get(stage, per_rank), per_rank)
    return rates


def walltimes(profile: dict, physics: dict, ranks: int, run_dir: Path) -> dict[str, tuple[str, str]]:
    """{stage: (Slurm time, how it was chosen)}: the profile's [walltime] value, else the estimate
    steps x particles / (rate per rank x ranks) x safety factor + overhead, at least min_walltime."""
    est = profile["estimate"]
    measured = _measured_rates([run_dir, *map(Path, est["measured_runs"])])
    minimum = parse_walltime(est["min_walltime"])
    out = {}
    for stage in JOB_STAGES:
        given = profile["walltime"][stage]
        if given != "":
            out[stage] = (format_walltime(parse_walltime(given)), "from the profile's [walltime]")
            continue
        if stage in PYTHON_STAGES:
            out[stage] = (format_walltime(parse_walltime(est["python_walltime"])), "estimate.python_walltime")
            continue
        steps, n = int(physics["stage_steps"][stage]), int(physics["n_particles"])
        if est["rate_per_task"] > 0:
            rate, source = est["rate_per_task"], "estimate.rate_per_task"
        elif stage in measured:
            rate, source = measured[stage], "measured (stage.json)"
        elif measured:
            rate, source = min(measured.values()), "measured in another stage (stage.json)"
        else:
            rate, source = DEFAULT_RATE_PER_TASK, "default"
        seconds = steps * n / (rate * ranks) * est["safety_factor"] + est["overhead_s"]
        chosen = max(seconds, minimum)
        out[stage] = (format_walltime(chosen),
                      f"estimated {steps} steps x {n} particles / ({rate:.3g} particle-steps/s per rank, {source}, "
                      f"x {ranks} rank(s)) x safety {est['safety_factor']:g} + {est['overhead_s']:g} s"
                      + (f" = {seconds:.0f} s, raised to min_walltime" if chosen > seconds else f" = {seconds:.0f} s"))
    return out


# ---- the job scripts -----------------------------------------------------------------------------------------------

@dataclass
class Job:
    index: int
    stage: str
    script: Path
    text: str
    output: str
    error: str


def script_name(stage: str) -> str:
    return f"{JOB_STAGES.index(stage) + 1:02d}-{stage}.sh"


def demspec_command(profile: dict) -> str:
    if profile["demspec"]:
        return profile["demspec"]
    here = Path(sys.executable).parent / "demspec"
    return str(here) if here.is_file() else "demspec"


def _environment():
    import jinja2
    from demspec.generator.render import TEMPLATES

    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES / "hpc")), undefined=jinja2.StrictUndefined,
                             trim_blocks=True, lstrip_blocks=True, keep_trailing_newline=True)
    env.filters["q"] = lambda v: shlex.quote(str(v))
    return env


def render_jobs(scenario: dict, run_dir: Path, profile: dict, physics: dict) -> list[Job]:
    """The five job scripts (text), in order."""
    run_dir = Path(run_dir).resolve()
    jobs_dir = run_dir / "jobs"
    template = _environment().get_template(f"{profile['scheduler']}.sh.j2")
    # engine.ranks = "auto" without profile tasks asks for 1 task; inside the job "auto" reads SLURM_NTASKS
    ranks = 1 if scenario["engine"]["ranks"] == "auto" else scenario["engine"]["ranks"]
    times = walltimes(profile, physics, ranks, run_dir)
    demspec = demspec_command(profile)
    scenario_toml = shlex.quote(str(run_dir / "scenario.toml"))
    generated_at = datetime.now(timezone.utc).isoformat(timespec="seconds")
    jobs = []
    for i, stage in enumerate(JOB_STAGES):
        name = script_name(stage)
        stem = name[:-3]
        if stage == "post":
            command = f"{demspec} post {shlex.quote(str(run_dir))}"
        else:
            command = (f"{demspec} run {scenario_toml} -o {shlex.quote(str(run_dir))} --stages {stage} "
                       f"--no-progress --no-post --wait-lock")       # submit may still hold the lock as the first job starts
        engine = stage in ENGINE_STAGES
        output, error = str(jobs_dir / f"{stem}.%j.out"), str(jobs_dir / f"{stem}.%j.err")
        context = {
            "scenario_name": scenario["name"], "stage": stage, "index": i + 1, "count": len(JOB_STAGES),
            "kind": (f"engine {scenario['engine']['name']}, {ranks} MPI rank(s): "
                     + " ".join(_engine_preview(dict(scenario["engine"], ranks=ranks), stage))) if engine else "Python, 1 task",
            "description": DESCRIPTIONS[stage], "generated_at": generated_at,
            "profile_name": profile.get("path") or "(defaults)",
            "walltime": times[stage][0], "walltime_reason": times[stage][1],
            "script": str(jobs_dir / name), "run_dir": str(run_dir),
            "job_name": f"demspec-{scenario['name']}-{stage}", "output": output, "error": error,
            **allocation_context(profile, engine, ranks), "command": command,
        }
        jobs.append(Job(i + 1, stage, jobs_dir / name, template.render(**context), output, error))
    return jobs


def _engine_preview(engine: dict, stage: str) -> list[str]:
    from demspec.runner.engine import engine_command

    command = engine_command(engine, f"in.{stage}")
    return command[3:] if command[0] == "stdbuf" else command


# ---- Slurm ---------------------------------------------------------------------------------------------------------

def _run(command: list[str], what: str) -> subprocess.CompletedProcess:
    if shutil.which(command[0]) is None:
        raise SchedulerError(f"{what}: {command[0]} not found (is the Slurm client installed and on PATH?)")
    proc = subprocess.run(command, capture_output=True, text=True, timeout=60)
    return proc


def job_states(job_ids: list[str]) -> dict[str, dict[str, str]] | None:
    """{job id: scontrol fields (JobState, Reason, ExitCode, ...)} for the ids the controller still knows;
    None when scontrol is not available. (sacct needs slurmdbd; finished jobs vanish after MinJobAge.)"""
    if shutil.which("scontrol") is None:
        return None
    proc = subprocess.run(["scontrol", "-o", "show", "job"], capture_output=True, text=True, timeout=60)
    if proc.returncode != 0:
        return None
    wanted, out = set(map(str, job_ids)), {}
    for line in proc.stdout.splitlines():
        fields = dict(m.groups() for m in re.finditer(r"(\w+)=(\S*)", line))
        if fields.get("JobId") in wanted:
            out[fields["JobId"]] = fields
    return out


def read_jobs(run_dir: Path) -> dict | None:
    return rundir.read_json(Path(run_dir) / rundir.JOBS / "jobs.json")


def _active_jobs(record: dict | None) -> list[dict]:
    if not record:
        return []
    states = job_states([j["job_id"] for j in record["jobs"]]) or {}
    return [j for j in record["jobs"] if states.get(j["job_id"], {}).get("JobState") in ACTIVE_STATES]


def _physics(scenario: dict, run_dir: Path, generated: bool) -> dict:
    """physics of generate.json (after generating), or computed in memory (dry run of a new run dir)."""
    if generated:
        return rundir.read_generate(run_dir)["physics"]
    from demspec.generator.generate import derived_physics
    from demspec.generator.packing import build_packing

    box = (scenario["box"]["x"], scenario["box"]["y"], scenario["box"]["z"])
    packing = build_packing(scenario["packing"], box, scenario["seed"])
    return derived_physics(scenario, packing.radii, packing.positions)


def foreign_chain(run_dir: Path) -> list[dict]:
    """The jobs of RUN_DIR's submitted chain that are pending or running, unless this process is one of them
    (SLURM_JOB_ID): a local `demspec run` beside them would be a second writer between two of their jobs."""
    import os

    record = read_jobs(run_dir)
    if not record:
        return []
    mine = os.environ.get("SLURM_JOB_ID")
    ids = {j["job_id"] for j in record.get("jobs", [])}
    if mine and mine in ids:
        return []
    return _active_jobs(record)


def refuse_foreign_chain(run_dir: Path) -> None:
    active = foreign_chain(run_dir)
    if active:
        raise rundir.LockError(f"run directory {run_dir} belongs to a Slurm chain still in the queue (jobs "
                               + ", ".join(f"{j['job_id']} {j['stage']}" for j in active)
                               + f"); wait for it or `demspec cancel {run_dir}` first")




def allocation_context(profile: dict, engine: bool, ranks: int) -> dict:
    """The job template's allocation values from a cluster profile: an engine job gets the profile's nodes and
    cpus per task and `ranks` tasks; a Python job one task on one node."""
    return {"nodes": profile["nodes"] if engine else 1, "ntasks": ranks if engine else 1,
            "cpus_per_task": profile["cpus_per_task"] if engine else 1,
            "partition": profile["partition"], "account": profile["account"], "qos": profile["qos"],
            "sbatch_extra": profile["sbatch"], "modules": profile["modules"], "preamble": profile["preamble"]}

def print_dry_run(jobs, sbatch_command) -> int:
    """A dry run: each job script, then the sbatch commands that would chain them (nothing written or submitted).
    sbatch_command(job, previous_job_id) gives one job's command line."""
    for job in jobs:
        print(f"# ---- {job.script} " + "-" * max(0, 90 - len(str(job.script))))
        print(job.text)
    print("# ---- sbatch commands (dry run: nothing written, nothing submitted)")
    previous = None
    for job in jobs:
        print(" ".join(sbatch_command(job, previous)))
        previous = f"<job id of {job.script.name}>"
    return 0

def submit(scenario: dict, run_dir: Path, profile: Path | None = None, dry_run: bool = False,
           scenario_path: Path | None = None, overrides: list[str] = (), force: bool = False,
           wait_lock: bool = False) -> int:
    """Generate the run directory (unless it already holds this scenario), write the job scripts of the stages not
    yet done and submit them as an afterok chain (dry run: print scripts and sbatch commands, write nothing).
    Holds the run directory's lock while it writes (runner.rundir.run_lock)."""
    if dry_run:
        return _submit(scenario, run_dir, profile, dry_run, scenario_path, overrides, force)
    with rundir.run_lock(Path(run_dir).resolve(), wait=wait_lock):
        return _submit(scenario, run_dir, profile, dry_run, scenario_path, overrides, force)


def _submit(scenario: dict, run_dir: Path, profile: Path | None, dry_run: bool, scenario_path: Path | None,
            overrides: list[str], force: bool) -> int:
    from demspec.generator.generate import generate

    prof = load_profile(profile)
    s = apply_profile(scenario, prof)
    run_dir = Path(run_dir).resolve()
    if prof["scheduler"] != "slurm":
        raise ScenarioError("scheduler", prof["scheduler"], "only 'slurm' has a template")
    if not dry_run and shutil.which("sbatch") is None:
        raise SchedulerError("submit: sbatch not found (is the Slurm client installed and on PATH?)")
    existing = run_dir / "scenario.toml"
    same = existing.is_file() and same_scenario(existing, s)
    current = same and (run_dir / "inputs" / "in.compaction").is_file() and (run_dir / "generate.json").is_file()
    if existing.is_file() and not same and not force:
        raise ScenarioError("-o", str(run_dir), "holds a run of a different scenario (or engine settings of another "
                                                "profile); use --force to overwrite it or -o another directory")
    previous = read_jobs(run_dir)
    active = _active_jobs(previous) if not dry_run else []
    if active:
        raise SchedulerError(f"submit: {run_dir} has a chain still in the queue (jobs "
                             + ", ".join(f"{j['job_id']} {j['stage']}" for j in active)
                             + f"); wait for it or `demspec cancel {run_dir}` first")
    if not dry_run and not current:
        generate(s, run_dir)
    physics = _physics(s, run_dir, generated=(current or not dry_run))
    done = done_stages(run_dir, s) if (current or not dry_run) and existing.is_file() else {k: False for k in JOB_STAGES}
    first = next((i for i, stage in enumerate(JOB_STAGES) if not done[stage]), None)
    if first is None:
        print(f"{run_dir}: every stage is done (and post); nothing to submit")
        return 0
    jobs = render_jobs(s, run_dir, prof, physics)[first:]
    skipped = JOB_STAGES[:first]
    if skipped:
        print(f"{run_dir}: already done: {', '.join(skipped)}; submitting {', '.join(j.stage for j in jobs)}")
    if dry_run:
        return print_dry_run(jobs, _sbatch_command)
    jobs_dir = run_dir / "jobs"
    jobs_dir.mkdir(parents=True, exist_ok=True)
    for job in render_jobs(s, run_dir, prof, physics):          # all five scripts, so any can be run by hand
        job.script.write_text(job.text)
        job.script.chmod(0o755)
    record = {"scheduler": "slurm", "scenario": s["name"], "run_dir": str(run_dir), "profile": prof["path"],
              "submitted_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
              "scenario_path": str(scenario_path) if scenario_path else None, "overrides": list(overrides),
              "skipped_done": list(skipped), "jobs": []}
    if previous:
        record["previous"] = [dict((k, v) for k, v in previous.items() if k != "previous")] + previous.get("previous", [])
    previous_id = None
    for job in jobs:
        command = _sbatch_command(job, previous_id)
        proc = _run(command, "submit")
        if proc.returncode != 0:
            submitted = [j["job_id"] for j in record["jobs"]]
            if submitted:
                subprocess.run(["scancel", *submitted], capture_output=True, text=True, timeout=60)
            _write_record(run_dir, record)
            raise SchedulerError(f"submit: sbatch {job.script.name} failed (exit {proc.returncode}): "
                                 f"{(proc.stderr or proc.stdout).strip().splitlines()[-1] if (proc.stderr or proc.stdout).strip() else ''}"
                                 + (f"; cancelled the jobs already submitted ({', '.join(submitted)})" if submitted else ""))
        job_id = proc.stdout.strip().split(";")[0]
        record["jobs"].append({"stage": job.stage, "script": str(job.script), "job_id": job_id,
                               "dependency": previous_id, "command": command,
                               "output": job.output.replace("%j", job_id), "error": job.error.replace("%j", job_id)})
        print(f"submitted {job.script.name}: job {job_id}" + (f" (afterok:{previous_id})" if previous_id else ""))
        previous_id = job_id
    _write_record(run_dir, record)
    print(f"job ids in {run_dir / 'jobs' / 'jobs.json'}; follow with `demspec status {run_dir}`")
    return 0


def _sbatch_command(job: Job, previous_id: str | None) -> list[str]:
    command = ["sbatch", "--parsable"]
    if previous_id:
        command += [f"--dependency=afterok:{previous_id}", "--kill-on-invalid-dep=yes"]
    return command + [str(job.script)]


def _write_record(run_dir: Path, record: dict) -> None:
    rundir.write_json(run_dir / rundir.JOBS / "jobs.json", record)


# ---- status and cancel ---------------------------------------------------------------------------------------------

def last_error_line(*paths: Path) -> str | None:
    """The last error line (demspec: error:, the engine's ERROR, slurmstepd's time limit ...) of the first file that
    has one."""
    for path in paths:
        path = Path(path)
        if not path.is_file():
            continue
        hits = [line.strip() for line in path.read_text(errors="replace").splitlines() if ERROR_LINE.match(line)]
        if hits:
            demspec_hits = [h for h in hits if h.startswith("demspec: error:")]
            return (demspec_hits or hits)[-1]
    return None


def stage_states(run_dir: Path) -> list[dict]:
    """[{stage, state, job_id, detail}] with state in done / failed / running / pending / cancelled /
    not submitted / unknown."""
    from demspec.generator.scenario import load_scenario

    run_dir = Path(run_dir)
    if not (run_dir / "scenario.toml").is_file():
        raise ScenarioError("RUN_DIR", str(run_dir), "is not a demspec run directory (no scenario.toml)")
    s = load_scenario(run_dir / "scenario.toml")
    from demspec.runner.stages import stage_states as runner_states

    runner = runner_states(run_dir, s)
    done = done_stages(run_dir, s, runner)
    record = read_jobs(run_dir) or {"jobs": []}
    by_stage = {j["stage"]: j for j in record["jobs"]}
    states = job_states([j["job_id"] for j in record["jobs"]])
    rows = []
    for stage in JOB_STAGES:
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
            fields = (states or {}).get(job["job_id"])
            err, out = Path(job["error"]), Path(job["output"])
            partial_log = run_dir / f"{stage}.partial" / "stdout.txt"
            if fields is not None:
                state, reason = fields.get("JobState", "?"), fields.get("Reason", "")
                if state == "PENDING":
                    row["state"], row["detail"] = "pending", f"waiting: {reason}"
                elif state in ACTIVE_STATES:
                    row["state"] = "running"
                    row["detail"] = f"{state.lower()} on {fields.get('NodeList', '?')} for {fields.get('RunTime', '?')}"
                elif state == "CANCELLED" and not out.exists() and not err.exists():
                    row["state"] = "cancelled"
                    row["detail"] = ("never ran: an earlier stage failed" if reason == "DependencyNeverSatisfied"
                                     else f"never ran ({reason or 'cancelled'})")
                else:
                    row["state"] = "failed" if state != "CANCELLED" else "cancelled"
                    row["detail"] = (last_error_line(err, out, partial_log)
                                     or f"job {state} (exit code {fields.get('ExitCode', '?')}, {reason})")
                    if state == "COMPLETED":
                        row["detail"] = "job completed but the stage has no completion marker: " + row["detail"]
            else:
                # not known to the controller (finished longer ago than MinJobAge, or no scheduler here): files only
                line = last_error_line(err, out, partial_log)
                if line:
                    row["state"], row["detail"] = "failed", line
                elif out.exists() or err.exists():
                    row["state"], row["detail"] = "unknown", f"job ended without a completion marker (see {out})"
                else:
                    row["state"], row["detail"] = "unknown", "not in the queue and no output: never ran"
        rows.append(row)
    return rows


def status(run_dir: Path) -> int:
    """Print each stage's state; exit code 1 when a stage failed, else 0."""
    run_dir = Path(run_dir)
    rows = stage_states(run_dir)
    record = read_jobs(run_dir)
    head = f"{run_dir}"
    if record:
        head += f": chain submitted {record['submitted_at']} (jobs {', '.join(j['job_id'] for j in record['jobs'])})"
    else:
        head += ": no jobs submitted (markers only)"
    print(head)
    print(f"  {'stage':<14} {'state':<14} {'job':<8} detail")
    for r in rows:
        print(f"  {r['stage']:<14} {r['state']:<14} {r['job_id']:<8} {r['detail']}")
    failed = [r for r in rows if r["state"] == "failed"]
    for r in failed:
        print(f"failed: {r['stage']} (job {r['job_id']}): {r['detail']}")
    if shutil.which("scontrol") is None:
        print("(scontrol not found: states of jobs come from the output files only)")
    return 1 if failed else 0


def cancel(run_dir: Path) -> int:
    """scancel every job of the recorded chain that is still pending or running."""
    run_dir = Path(run_dir)
    record = read_jobs(run_dir)
    if not record or not record.get("jobs"):
        raise ScenarioError("RUN_DIR", str(run_dir), "has no submitted jobs (no jobs/jobs.json)")
    if job_states([]) is None:
        raise SchedulerError("cancel: scontrol not found or not answering (is the Slurm client installed?)")
    active = _active_jobs(record)
    if not active:
        print(f"{run_dir}: no job of the chain is pending or running; nothing to cancel")
        return 0
    ids = [j["job_id"] for j in active]
    proc = _run(["scancel", *ids], "cancel")
    if proc.returncode != 0:
        raise SchedulerError(f"cancel: scancel {' '.join(ids)} failed: {proc.stderr.strip()}")
    record["cancelled_at"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
    record["cancelled"] = ids
    _write_record(run_dir, record)
    print("cancelled " + ", ".join(f"{j['job_id']} ({j['stage']})" for j in active))
    return 0
