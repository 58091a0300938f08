"""The generator sits at the bottom of the import graph: importing any of its modules loads nothing of the runner or
the post-processing, and physics.py (the formulas) loads no packing builder. Checked in fresh interpreters, so that
no other test's imports hide a dependency. Pure Python, no engine."""
from __future__ import annotations

import json
import pkgutil
import subprocess
import sys

import demspec.generator


def _loaded_after(statement: str) -> list[str]:
    """The demspec modules in sys.modules after running `statement` in a fresh interpreter."""
    code = (f"import json, sys\n{statement}\n"
            "print(json.dumps(sorted(m for m in sys.modules if m == 'demspec' or m.startswith('demspec.'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    return json.loads(out.splitlines()[-1])


def _generator_modules() -> list[str]:
    return sorted(f"demspec.generator.{m.name}" for m in pkgutil.iter_modules(demspec.generator.__path__))


def test_every_generator_module_is_found():
    names = _generator_modules()
    for expected in ("generate", "decks", "packing", "physics", "scenario", "estimates", "speed", "limits"):
        assert f"demspec.generator.{expected}" in names


def test_generator_imports_nothing_of_runner_or_postprocess():
    modules = _generator_modules()
    loaded = _loaded_after("\n".join(f"import {m}" for m in modules))
    assert set(modules) <= set(loaded)
    above = [m for m in loaded if m.startswith(("demspec.runner", "demspec.postprocess"))]
    assert above == [], f"importing the generator loaded {above}"


def test_physics_loads_no_packing_module():
    """physics.py holds the formulas everything else uses: it imports only the limits (no cycle with the builders)."""
    loaded = _loaded_after("import demspec.generator.physics")
    generator = [m for m in loaded if m.startswith("demspec.generator.")]
    assert generator == ["demspec.generator.limits", "demspec.generator.physics"]
