"""The batch scheduler behind one small adapter: submit a script, read job states, cancel jobs.

    base.py    JobState (one list of which states are active and which failed), JobStatus, the Scheduler interface
    slurm.py   Slurm: sbatch, scontrol, scancel (the one parser of `scontrol -o show job`)
    fake.py    a scheduler that records and prints what it would submit and lets a test set job states

Chains (runner.chain), arrays (runner.arrays) and the run-directory lock (runner.rundir) ask `current()` for the
scheduler; `use(scheduler)` puts another one (the fake) in its place for the duration of a `with` block.
"""
from __future__ import annotations

import contextlib

from demspec.runner.scheduler.base import ACTIVE, FAILED, JobState, JobStatus, Scheduler  # noqa: F401
from demspec.runner.scheduler.slurm import SlurmScheduler

_CURRENT: list[Scheduler] = []


def current() -> Scheduler:
    """The scheduler in use: the innermost `use(...)`, else Slurm."""
    return _CURRENT[-1] if _CURRENT else SlurmScheduler()


@contextlib.contextmanager
def use(scheduler: Scheduler):
    """Put `scheduler` in place of Slurm inside the block (tests: the fake scheduler)."""
    _CURRENT.append(scheduler)
    try:
        yield scheduler
    finally:
        _CURRENT.remove(scheduler)
