"""Slurm behind the scheduler adapter: sbatch submits, `scontrol -o show job` is the one parser of job states (sacct
needs slurmdbd; a finished job vanishes from scontrol after MinJobAge), scancel cancels."""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

from demspec.errors import SchedulerError
from demspec.runner.scheduler.base import JobState, JobStatus, Scheduler

_FIELD = re.compile(r"(\w+)=(\S*)")


def run(command: list[str], timeout: float = 60) -> subprocess.CompletedProcess:
    """Run a Slurm client command; SchedulerError when it is not installed."""
    if shutil.which(command[0]) is None:
        raise SchedulerError(f"{command[0]} not found (is the Slurm client installed and on PATH?)")
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout)


def last_line(proc: subprocess.CompletedProcess) -> str:
    text = (proc.stderr or proc.stdout).strip()
    return text.splitlines()[-1] if text else ""


def task_indices(text: str) -> list[int]:
    """Slurm's ArrayTaskId ("3", "0-8", "[0-8%2]", "1,3,5-7") as task indices."""
    out: list[int] = []
    for part in text.split("%")[0].strip("[]").split(","):
        if "-" in part:
            lo, hi = part.split("-")
            out += range(int(lo), int(hi) + 1)
        elif part.isdigit():
            out.append(int(part))
    return out


def parse_show_job(text: str, job_ids) -> dict[str, JobStatus]:
    """The output of `scontrol -o show job` (one job or array task per line) as {wanted id: JobStatus}; an array
    job id gets its tasks (a pending range of tasks is one line)."""
    wanted = set(map(str, job_ids))
    out: dict[str, JobStatus] = {}
    for line in text.splitlines():
        fields = dict(m.groups() for m in _FIELD.finditer(line))
        state = JobState.parse(fields.get("JobState"))
        array = fields.get("ArrayJobId")
        if array in wanted and "ArrayTaskId" in fields:
            job = out.setdefault(array, JobStatus(array, state, fields))
            for i in task_indices(fields["ArrayTaskId"]):
                job.tasks[i] = JobStatus(fields.get("JobId", array), state, fields)
        elif fields.get("JobId") in wanted:
            out[fields["JobId"]] = JobStatus(fields["JobId"], state, fields)
    return out


class SlurmScheduler(Scheduler):
    name = "slurm"

    def can_submit(self) -> bool:
        return shutil.which("sbatch") is not None

    def can_query(self) -> bool:
        return shutil.which("scontrol") is not None

    def submit_command(self, script: Path, dependency: str | None = None, array: str | None = None) -> list[str]:
        command = ["sbatch", "--parsable"]
        if array is not None:
            command.append(f"--array={array}")
        if dependency:
            command += [f"--dependency={dependency}", "--kill-on-invalid-dep=yes"]
        return command + [str(script)]

    def submit(self, script: Path, dependency: str | None = None, array: str | None = None) -> str:
        proc = run(self.submit_command(script, dependency, array))
        if proc.returncode != 0:
            raise SchedulerError(f"sbatch {Path(script).name} failed (exit {proc.returncode}): {last_line(proc)}")
        return proc.stdout.strip().split(";")[0]

    def states(self, job_ids) -> dict[str, JobStatus] | None:
        if not self.can_query():
            return None
        try:
            proc = subprocess.run(["scontrol", "-o", "show", "job"], capture_output=True, text=True, timeout=60)
        except (OSError, subprocess.SubprocessError):
            return None
        if proc.returncode != 0:
            return None
        return parse_show_job(proc.stdout, job_ids)

    def cancel(self, job_ids) -> None:
        ids = [str(i) for i in job_ids]
        proc = run(["scancel", *ids])
        if proc.returncode != 0:
            raise SchedulerError(f"scancel {' '.join(ids)} failed: {proc.stderr.strip()}")
