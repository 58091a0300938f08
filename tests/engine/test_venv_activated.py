"""With the venv activated (its bin/ first on PATH, where lammps[mpi] puts MPICH's mpirun), tiny still runs on 2 MPI
ranks in both engines: each engine is started by the MPI it was built with (LIGGGHTS: OpenMPI; LAMMPS: the wheel's
MPICH), whatever PATH says."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import DECKS, DEMSPEC

VENV = Path(sys.prefix)


def activated_env() -> dict:
    """What `source .venv/bin/activate` does to the environment."""
    env = dict(os.environ, VIRTUAL_ENV=str(VENV), PATH=f"{VENV / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}",
               PYTHONUNBUFFERED="1")
    env.pop("PYTHONHOME", None)
    return env


@pytest.mark.parametrize("engine", ["liggghts", "lammps"])
def test_tiny_on_two_ranks_with_the_venv_activated(tmp_path, engine, liggghts):
    assert (VENV / "bin" / "mpirun").is_file(), "the venv has no MPICH mpirun: this test would prove nothing"
    run_dir = tmp_path / "run"
    proc = subprocess.run(["demspec", "run", str(DECKS / "tiny.toml"), "-o", str(run_dir), "--no-progress",
                           "--no-post", "--stages", "compaction", "--set", "engine.ranks=2",
                           "--set", f"engine.name='{engine}'"],
                          capture_output=True, text=True, timeout=600, env=activated_env(), cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    record = __import__("json").loads((run_dir / "compaction" / "stage.json").read_text())
    assert record["ranks"] == 2
    # one engine of 2 ranks, not two independent 1-rank copies: the log's processor grid has 2 processors
    log = (run_dir / "compaction" / ("log.liggghts" if engine == "liggghts" else "log.lammps")).read_text()
    grids = re.findall(r"(\d+) by (\d+) by (\d+) MPI processor grid", log)
    assert grids, log[:2000]
    assert all(int(a) * int(b) * int(c) == 2 for a, b, c in grids), grids
    assert DEMSPEC.is_file()
