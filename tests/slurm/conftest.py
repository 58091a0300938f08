"""Every test under tests/slurm/ gets the `slurm` marker (it needs the one-node test Slurm; `make test-fast` leaves it
out). The tests that also run LIGGGHTS through it get `engine` from the `liggghts` fixture (tests/conftest.py)."""
from __future__ import annotations

from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent


def pytest_collection_modifyitems(items):
    for item in items:
        if HERE in item.path.parents:
            item.add_marker(pytest.mark.slurm)
