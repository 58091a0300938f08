"""A scheduler that submits nothing: it records and prints what it would submit, hands out job ids (1001, 1002 ...)
and lets a test set each job's (or array task's) state. Most Slurm logic (chains, arrays, status, cancel, the lock
of a run directory held by a job) is tested with it, without a cluster; tests/slurm/test_slurm.py keeps the real one."""
from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

from demspec.errors import SchedulerError
from demspec.runner.scheduler.base import JobState, JobStatus
from demspec.runner.scheduler.slurm import SlurmScheduler, task_indices


@dataclass
class Submitted:
    job_id: str
    script: Path
    dependency: str | None
    array: str | None
    command: list[str]


@dataclass
class FakeScheduler(SlurmScheduler):
    """Slurm's command lines, nothing run. `set_state(id, state, task=None, **fields)` sets what `states` reports;
    a new job is PENDING (every task of an array). `fail_submit = n`: the n-th submission (1-based) is refused."""
    name: str = "fake"
    first_id: int = 1001
    submitted: list[Submitted] = field(default_factory=list)
    cancelled: list[str] = field(default_factory=list)
    jobs: dict[str, JobStatus] = field(default_factory=dict)
    fail_submit: int | None = None
    echo: bool = True
    queryable: bool = True

    def can_submit(self) -> bool:
        return True

    def can_query(self) -> bool:
        return self.queryable

    def submit(self, script: Path, dependency: str | None = None, array: str | None = None) -> str:
        command = self.submit_command(script, dependency, array)
        if self.fail_submit == len(self.submitted) + 1:
            raise SchedulerError(f"sbatch {Path(script).name} failed (exit 1): fake refusal")
        job_id = str(self.first_id + len(self.submitted))
        self.submitted.append(Submitted(job_id, Path(script), dependency, array, command))
        self.jobs[job_id] = JobStatus(job_id, JobState.PENDING, {"JobState": "PENDING", "Reason": "None"})
        if array is not None:
            self.jobs[job_id].tasks = {i: JobStatus(f"{job_id}_{i}", JobState.PENDING, {"JobState": "PENDING"})
                                       for i in task_indices(array)}
        if self.echo:
            print("fake scheduler: " + " ".join(command) + f" -> {job_id}", file=sys.stderr)
        return job_id

    def set_state(self, job_id: str, state: JobState | str, task: int | None = None, **fields) -> None:
        """Set a job's (or one array task's) state; fields: Reason, ExitCode, NodeList, RunTime ..."""
        state = state if isinstance(state, JobState) else JobState.parse(state)
        job = self.jobs.setdefault(str(job_id), JobStatus(str(job_id), state, {}))
        target = job if task is None else job.tasks.setdefault(task, JobStatus(f"{job_id}_{task}", state, {}))
        target.state = state
        target.fields = dict(target.fields, JobState=state.value, **fields)
        if task is None:
            for t in job.tasks.values():
                t.state, t.fields = state, dict(t.fields, JobState=state.value, **fields)

    def forget(self, job_id: str) -> None:
        """The controller no longer knows the job (it ended longer ago than MinJobAge)."""
        self.jobs.pop(str(job_id), None)

    def states(self, job_ids) -> dict[str, JobStatus] | None:
        if not self.queryable:
            return None
        return {str(i): self.jobs[str(i)] for i in job_ids if str(i) in self.jobs}

    def cancel(self, job_ids) -> None:
        for i in map(str, job_ids):
            self.cancelled.append(i)
            if i in self.jobs:
                self.set_state(i, JobState.CANCELLED)
        if self.echo:
            print("fake scheduler: scancel " + " ".join(map(str, job_ids)), file=sys.stderr)
