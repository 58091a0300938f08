"""Shared fixtures: the repository paths, the real `demspec` command, a generated + compacted tiny run."""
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


def demspec(*args, cwd=None, check=False, timeout=600):
    """Run the installed `demspec` command; returns CompletedProcess (text)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.run([str(DEMSPEC), *map(str, args)], cwd=cwd or ROOT, capture_output=True, text=True,
                          timeout=timeout, env=env)
    if check and proc.returncode != 0:
        raise AssertionError(f"demspec {' '.join(map(str, args))} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return proc


@pytest.fixture(scope="session")
def liggghts():
    """The LIGGGHTS binary. Tests that need it FAIL (not skip) when it is missing: `make install` provides it."""
    path = shutil.which("liggghts")
    assert path, "liggghts is not installed: run `make install` (apt-get install liggghts)"
    return path


@pytest.fixture(scope="session")
def tiny_compaction(tmp_path_factory, liggghts):
    """decks/tiny.toml generated and compacted in the real engine (shared by the compaction tests)."""
    run_dir = tmp_path_factory.mktemp("tiny") / "run"
    demspec("run", DECKS / "tiny.toml", "-o", run_dir, "--stages", "compaction", "--no-progress", "--no-post",
            check=True)
    return run_dir
