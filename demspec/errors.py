"""The kinds of error demspec raises, and the exit code each maps to. Imports nothing of demspec.

    BadInput (exit 2)         the user's input is wrong: a scenario key, a flag, a file; nothing was written
      ScenarioError           a scenario key's value ('<key> = <value>: <what is allowed>')
        UsageError            a flag or API argument that is not a scenario key (--jobs, --vary, --tol, RUN_B);
                              a ScenarioError so that API callers' `except ScenarioError` keeps catching it
    Failure (exit 1)          something that ran failed; completed stages are kept
      StudyError              a sweep or calibration could not finish (a variant failed, no bracket)
      StageError              a stage could not run or its outputs are incomplete
        EngineError           the engine failed (its own ERROR line and the log's path): runner.engine
        SchedulerError        sbatch / squeue / scontrol / scancel failed or is missing
        RunDirBusy            another writer holds the run directory's lock (LockError is its older name)

The CLI prints `demspec: error: <message>` and exits with `exit_code(error)`; never a traceback.
"""
from __future__ import annotations

from typing import Any


class DemspecError(Exception):
    """Every error demspec raises on purpose; `exit_code` is what the CLI exits with."""
    exit_code = 1


class BadInput(DemspecError, ValueError):
    """Wrong input from the user: nothing was written (exit 2)."""
    exit_code = 2


class ScenarioError(BadInput):
    """One-line validation error: '<key> = <value>: <what is allowed>'."""

    def __init__(self, key: str, value: Any, allowed: str):
        self.key, self.value, self.allowed = key, value, allowed
        super().__init__(f"{key} = {value!r}: {allowed}")


class UsageError(ScenarioError):
    """A command-line flag or API argument that is not a scenario key, e.g. UsageError("--jobs", 0, "a whole
    number >= 1"). A ScenarioError subclass: callers that catch ScenarioError still catch it."""


class Failure(DemspecError, RuntimeError):
    """Something that ran failed (exit 1); completed stages are kept."""
    exit_code = 1


class StudyError(Failure):
    """A study could not finish (a variant failed, the interval does not bracket the target): one line."""


class StageError(Failure):
    """A stage could not run or its outputs are incomplete (one line, names the stage and the file)."""


class SchedulerError(StageError):
    """sbatch / squeue / scontrol / scancel failed or is missing (one line)."""


class RunDirBusy(StageError):
    """Another writer holds the lock (the message names it: pid or Slurm job, host, start time)."""


LockError = RunDirBusy


def exit_code(error: BaseException) -> int:
    """The CLI's exit code for `error`: 2 for bad input, 1 for everything else."""
    return getattr(error, "exit_code", 1)
