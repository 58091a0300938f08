"""Shared fixtures: the repository paths, the real `demspec` command, a generated + compacted tiny run.

The tiers are folders: tests/fast/ (no engine, no Slurm: `make test-fast`), tests/engine/ (LIGGGHTS or LAMMPS) and
tests/slurm/ (the one-node test Slurm), whose conftest.py marks every test below it `engine` or `slurm`. Wherever a
test lives (a top-level file too), asking for an engine fixture marks it `engine` and asking for a Slurm fixture marks
it `slurm` (pytest_collection_modifyitems below), so `-m "not engine and not slurm"` never starts an engine. Code the
tests import: tests/support/ (as tests.support.*).
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DECKS = ROOT / "decks"
DEMSPEC = Path(sys.executable).parent / "demspec"

#: the fixtures that need an engine or the test Slurm (here and in the test modules): their tests get the marker
ENGINE_FIXTURES = {"liggghts", "lammps"}
SLURM_FIXTURES = {"slurm", "slurm_conf"}


def demspec(*args, cwd=None, check=False, timeout=600):
    """Run the installed `demspec` command; returns CompletedProcess (text)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.run([str(DEMSPEC), *map(str, args)], cwd=cwd or ROOT, capture_output=True, text=True,
                          timeout=timeout, env=env)
    if check and proc.returncode != 0:
        raise AssertionError(f"demspec {' '.join(map(str, args))} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return proc


def pytest_collection_modifyitems(items):
    """A test that asks (directly or through another fixture) for an engine or Slurm fixture gets that marker."""
    for item in items:
        names = set(getattr(item, "fixturenames", ()))
        if names & ENGINE_FIXTURES:
            item.add_marker(pytest.mark.engine)
        if names & SLURM_FIXTURES:
            item.add_marker(pytest.mark.slurm)


@pytest.fixture(scope="session")
def liggghts():
    """The LIGGGHTS binary. Tests that need it FAIL (not skip) when it is missing: `make install` provides it."""
    path = shutil.which("liggghts")
    assert path, "liggghts is not installed: run `make install` (apt-get install liggghts)"
    return path


@pytest.fixture(scope="session")
def lammps():
    """The LAMMPS binary of the `lammps[mpi]` wheel. FAILS (not skips) when missing, as for LIGGGHTS."""
    from demspec.runner.engine import resolve

    engine = resolve({"name": "lammps", "executable": "lmp", "mpi_launcher": "mpirun", "ranks": 1})
    assert shutil.which(engine["executable"]), "LAMMPS is not installed: run `make install` (pip lammps[mpi])"
    return engine["executable"]


@pytest.fixture(scope="session")
def tiny_compaction(tmp_path_factory, liggghts):
    """decks/tiny.toml generated and compacted in the real engine (shared by the compaction tests)."""
    run_dir = tmp_path_factory.mktemp("tiny") / "run"
    demspec("run", DECKS / "tiny.toml", "-o", run_dir, "--stages", "compaction", "--no-progress", "--no-post",
            check=True)
    return run_dir
