"""What a Slurm chain (runner.chain) and a sweep's job arrays (runner.arrays) share: the job scripts' template
environment and allocation, the record of the submitted jobs (RUN_DIR/jobs/jobs.json), the physics a job script
needs before anything is generated, the dry-run text and the error line of a job's output."""
from __future__ import annotations

import re
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path

from demspec.layout import JOBS, JOBS_JSON
from demspec.runner import rundir

ERROR_LINE = re.compile(r"(demspec: error:.*|^\s*ERROR.*|.*Lost atoms.*|.*MPI_ABORT.*|.*slurmstepd: error:.*"
                        r"|.*(?:Segmentation fault|Killed|DUE TO TIME LIMIT|CANCELLED AT).*)")


@dataclass
class Job:
    index: int
    stage: str
    script: Path
    text: str
    output: str
    error: str


def jobs_dir(run_dir: Path) -> Path:
    return Path(run_dir) / JOBS


def read_jobs(run_dir: Path) -> dict | None:
    """RUN_DIR/jobs/jobs.json (or SWEEP_DIR/jobs/jobs.json): the submitted jobs, None when nothing was submitted."""
    return rundir.read_json(jobs_dir(run_dir) / JOBS_JSON)


def write_jobs(run_dir: Path, record: dict) -> None:
    rundir.write_json(jobs_dir(run_dir) / JOBS_JSON, record)


def demspec_command(profile: dict) -> str:
    """How a job calls demspec: the profile's `demspec`, else this installation's script."""
    if profile["demspec"]:
        return profile["demspec"]
    here = Path(sys.executable).parent / "demspec"
    return str(here) if here.is_file() else "demspec"


def template_environment():
    """The jinja2 environment of templates/hpc/ (the job scripts)."""
    import jinja2
    from demspec.generator.render import TEMPLATES

    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES / "hpc")), undefined=jinja2.StrictUndefined,
                             trim_blocks=True, lstrip_blocks=True, keep_trailing_newline=True)
    env.filters["q"] = lambda v: shlex.quote(str(v))
    return env


def allocation_context(profile: dict, engine: bool, ranks: int) -> dict:
    """The job template's allocation values from a cluster profile: an engine job gets the profile's nodes and
    cpus per task and `ranks` tasks; a Python job one task on one node."""
    return {"nodes": profile["nodes"] if engine else 1, "ntasks": ranks if engine else 1,
            "cpus_per_task": profile["cpus_per_task"] if engine else 1,
            "partition": profile["partition"], "account": profile["account"], "qos": profile["qos"],
            "sbatch_extra": profile["sbatch"], "modules": profile["modules"], "preamble": profile["preamble"]}


def physics_of(scenario: dict, run_dir: Path, generated: bool) -> dict:
    """physics of generate.json (after generating), or computed in memory (dry run of a new run dir)."""
    if generated:
        return rundir.read_generate(run_dir)["physics"]
    from demspec.generator.generate import derived_physics
    from demspec.generator.packing import build_packing

    box = (scenario["box"]["x"], scenario["box"]["y"], scenario["box"]["z"])
    packing = build_packing(scenario["packing"], box, scenario["seed"])
    return derived_physics(scenario, packing.radii, packing.positions)


def dry_run_text(jobs: list[Job], commands: list[list[str]]) -> str:
    """A dry run: each job script, then the submit commands that would chain them (nothing written or submitted).
    commands[i] is job i's command line with `<job id of ...>` standing for the ids not yet known."""
    lines = []
    for job in jobs:
        lines.append(f"# ---- {job.script} " + "-" * max(0, 90 - len(str(job.script))))
        lines.append(job.text)
    lines.append("# ---- sbatch commands (dry run: nothing written, nothing submitted)")
    lines += [" ".join(c) for c in commands]
    return "\n".join(lines)


def placeholder(job: Job) -> str:
    return f"<job id of {job.script.name}>"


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
