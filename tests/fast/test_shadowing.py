"""A script beside a folder named demspec/: what the user sees is what README.md says.

A clone's root named demspec/ (no __init__.py) is a namespace package to Python. The installed package is found by
setuptools' editable finder, which Python consults only after its path finder, so the folder wins and none of
demspec's code runs: the error is Python's own `module 'demspec' has no attribute 'sweep'`, the message the README's
shadowing note quotes. A folder that is a package (a stale copy of demspec/) runs demspec/__init__.py, whose
__getattr__ names the API and the shadowing folder."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = "import demspec\nprint(demspec.{name})\n"


def run_script(folder: Path, name: str) -> subprocess.CompletedProcess:
    (folder / "script.py").write_text(SCRIPT.format(name=name))
    return subprocess.run([sys.executable, "script.py"], cwd=folder, capture_output=True, text=True)


def test_a_clone_root_named_demspec_gives_the_message_the_readme_quotes(tmp_path):
    clone = tmp_path / "demspec"
    clone.mkdir()
    shutil.copy(ROOT / "README.md", clone / "README.md")
    proc = run_script(tmp_path, "sweep")
    assert proc.returncode == 1
    last = proc.stderr.strip().splitlines()[-1]
    assert last == "AttributeError: module 'demspec' has no attribute 'sweep'", proc.stderr
    readme = (ROOT / "README.md").read_text()
    assert "shadows the installed package" in readme and "module 'demspec' has no attribute" in readme


def test_a_package_folder_named_demspec_is_explained_by_getattr(tmp_path):
    copy = tmp_path / "demspec"
    copy.mkdir()
    shutil.copy(ROOT / "demspec" / "__init__.py", copy / "__init__.py")
    proc = run_script(tmp_path, "swep")
    assert proc.returncode == 1
    last = proc.stderr.strip().splitlines()[-1]
    assert "the API is calibrate, read_calibration, read_sweep, run, sweep" in last
    assert "shadows the installed package" in last and str(copy) in last, last
    assert run_script(tmp_path, "sweep").returncode == 0          # the API itself still resolves
