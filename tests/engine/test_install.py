"""A non-editable install: the wheel holds one top-level package (demspec) with the engine and report templates
inside, installs without a clash (no top-level generator/runner/postprocess), and runs decks/tiny.toml end to end
from outside the repository. Real pip (the venv's), real LIGGGHTS."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from conftest import DECKS, ROOT

SOURCES = ("pyproject.toml", "README.md", "demspec", "generator", "runner", "postprocess", "templates")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    """The wheel built from a copy of the sources (the build writes build/ and *.egg-info next to them, so it must
    not run in the repository)."""
    tmp = tmp_path_factory.mktemp("install")
    src = tmp / "src"
    src.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", "build")
    for name in SOURCES:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name, ignore=ignore)
        else:
            shutil.copy2(ROOT / name, src / name)
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-w", str(tmp / "dist"), str(src)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    wheels = list((tmp / "dist").glob("demspec-*.whl"))
    assert len(wheels) == 1
    return tmp, wheels[0], proc.stdout + proc.stderr


def test_wheel_has_one_top_level_package_and_the_templates(wheel):
    _, whl, build_log = wheel
    names = zipfile.ZipFile(whl).namelist()
    assert {n.split("/")[0] for n in names} == {"demspec", whl.name.split("-py3")[0] + ".dist-info"}
    assert "is absent from the `packages` configuration" not in build_log
    for folder, inside in ((ROOT / "templates", "demspec/templates"),
                           (ROOT / "postprocess" / "templates", "demspec/postprocess/templates")):
        expected = {f"{inside}/{p.relative_to(folder).as_posix()}" for p in folder.rglob("*.j2")}
        assert expected and expected <= set(names), sorted(expected - set(names))


@pytest.mark.slow
def test_installed_copy_runs_tiny_outside_the_repository(wheel, liggghts):
    tmp, whl, _ = wheel
    site = tmp / "site"
    proc = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "--target", str(site),
                           str(whl)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert not {"generator", "runner", "postprocess", "templates"} & {p.name for p in site.iterdir()}
    env = dict(os.environ, PYTHONPATH=str(site), PYTHONUNBUFFERED="1")    # the dependencies: the venv's
    work = tmp / "work"                                                  # cwd outside the repository
    work.mkdir()
    where = subprocess.run([sys.executable, "-c", "import demspec, demspec.generator.decks as d, "
                            "demspec.postprocess.report as r; print(demspec.__file__, d.__file__, r.__file__, "
                            "demspec.__version__)"], cwd=work, env=env, capture_output=True, text=True, check=True)
    files = where.stdout.split()
    assert all(Path(f).is_relative_to(site) for f in files[:3]), where.stdout   # not the editable checkout
    run_dir = work / "tiny"
    proc = subprocess.run([str(site / "bin" / "demspec"), "run", str(DECKS / "tiny.toml"), "-o", str(run_dir),
                           "--no-progress"], cwd=work, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = json.loads((run_dir / "summary.json").read_text())
    assert all(v == "complete" for v in summary["stage_status"].values())
    assert summary["E_macro_Pa"] > 0 and summary["Z_after_bonding"] > summary["Z_before_bonding"]
    assert (run_dir / "report.html").is_file() and str(run_dir / "report.html") in proc.stdout
    # the deck was rendered from the installed templates
    assert "compaction" in (run_dir / "compaction" / "in.compaction").read_text()
