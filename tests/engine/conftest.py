"""Every test under tests/engine/ gets the `engine` marker: it runs LIGGGHTS or LAMMPS (`make test-fast` leaves it
out)."""
from __future__ import annotations

from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent


def pytest_collection_modifyitems(items):
    for item in items:
        if HERE in item.path.parents:
            item.add_marker(pytest.mark.engine)
