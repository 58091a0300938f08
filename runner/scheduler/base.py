"""The scheduler interface and the one job-state enum (which states are active, which failed: defined once).

A Scheduler submits a job script (with an optional dependency on another job and an optional array of tasks),
reads the states of jobs it knows and cancels jobs. The states are Slurm's names; another scheduler maps its own
onto them.
"""
from __future__ import annotations

import abc
import enum
from dataclasses import dataclass, field
from pathlib import Path


class JobState(enum.Enum):
    PENDING = "PENDING"
    CONFIGURING = "CONFIGURING"
    RUNNING = "RUNNING"
    COMPLETING = "COMPLETING"
    SUSPENDED = "SUSPENDED"
    REQUEUED = "REQUEUED"
    REQUEUE_HOLD = "REQUEUE_HOLD"
    REQUEUE_FED = "REQUEUE_FED"
    RESIZING = "RESIZING"
    SIGNALING = "SIGNALING"
    STAGE_OUT = "STAGE_OUT"
    STOPPED = "STOPPED"
    COMPLETED = "COMPLETED"
    CANCELLED = "CANCELLED"
    FAILED = "FAILED"
    TIMEOUT = "TIMEOUT"
    NODE_FAIL = "NODE_FAIL"
    OUT_OF_MEMORY = "OUT_OF_MEMORY"
    BOOT_FAIL = "BOOT_FAIL"
    DEADLINE = "DEADLINE"
    PREEMPTED = "PREEMPTED"
    UNKNOWN = "UNKNOWN"

    @classmethod
    def parse(cls, text: str | None) -> "JobState":
        """A state as the scheduler writes it ("CANCELLED+" and "CANCELLED by 0" read as CANCELLED)."""
        word = (text or "").split()[0].rstrip("+") if (text or "").split() else ""
        try:
            return cls(word)
        except ValueError:
            return cls.UNKNOWN

    @property
    def active(self) -> bool:
        """The job may still run (pending, running, held for a requeue ...): it still writes."""
        return self in ACTIVE

    @property
    def failed(self) -> bool:
        """The job ended without completing (not cancelled)."""
        return self in FAILED


#: a job in one of these may still run: status shows it as pending/running, cancel cancels it, the lock of a run
#: directory held by it is not stale
ACTIVE = frozenset({JobState.PENDING, JobState.CONFIGURING, JobState.RUNNING, JobState.COMPLETING,
                    JobState.SUSPENDED, JobState.REQUEUED, JobState.REQUEUE_HOLD, JobState.REQUEUE_FED,
                    JobState.RESIZING, JobState.SIGNALING, JobState.STAGE_OUT, JobState.STOPPED})
#: a job that ended in one of these failed
FAILED = frozenset({JobState.FAILED, JobState.TIMEOUT, JobState.NODE_FAIL, JobState.OUT_OF_MEMORY,
                    JobState.BOOT_FAIL, JobState.DEADLINE, JobState.PREEMPTED})


@dataclass
class JobStatus:
    """One job as the scheduler knows it: its state, the scheduler's own fields (Slurm: Reason, NodeList, RunTime,
    ExitCode ...) and, for an array job, the status of each task by index."""
    job_id: str
    state: JobState
    fields: dict = field(default_factory=dict)
    tasks: dict[int, "JobStatus"] = field(default_factory=dict)

    @property
    def active(self) -> bool:
        return self.state.active or any(t.state.active for t in self.tasks.values())

    @property
    def reason(self) -> str:
        return self.fields.get("Reason", "")


class Scheduler(abc.ABC):
    """submit / states / cancel. Errors: demspec.errors.SchedulerError (one line)."""

    name = "scheduler"

    @abc.abstractmethod
    def submit_command(self, script: Path, dependency: str | None = None, array: str | None = None) -> list[str]:
        """The command line that submits `script` (also what a dry run prints and jobs.json records).
        dependency: "afterok:<id>" (Slurm's kinds: afterok, aftercorr, afterany); array: "0-8"."""

    @abc.abstractmethod
    def submit(self, script: Path, dependency: str | None = None, array: str | None = None) -> str:
        """Submit `script`; its job id. SchedulerError naming the script and the scheduler's last line."""

    @abc.abstractmethod
    def states(self, job_ids) -> dict[str, JobStatus] | None:
        """{job id: JobStatus} of the ids the scheduler still knows (an array job with its tasks); None when the
        scheduler cannot be asked (not installed, not answering)."""

    @abc.abstractmethod
    def cancel(self, job_ids) -> None:
        """Cancel the jobs; SchedulerError when the scheduler refuses."""

    def can_submit(self) -> bool:
        return True

    def can_query(self) -> bool:
        return True

    def is_active(self, job_id: str) -> bool | None:
        """True/False for one job (a job the scheduler no longer knows has ended), None when it cannot tell."""
        states = self.states([job_id])
        if states is None:
            return None
        status = states.get(str(job_id))
        return status is not None and status.active
