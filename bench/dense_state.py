"""Decks that restart the paper poly specimen from a finished run's states, for short timed windows (bench/ only).

    compaction_window(run_dir, out, steps)     the dense phase: compaction/final.restart continued (contact history
                                               and wall positions restored), the walls still moving inwards
    bonded_window(run_dir, out, steps)         the bonded body (fragmentation/bonded.data), stabilisation deck
    bare_deck(text)                            the same deck without computes, variables, dumps and writes

A window deck is rendered by generator/decks.py from the run's own scenario.toml, so it holds exactly the settings
of the templates (neighbour list, processor grid, outputs) that a run would use; only `run N` is shortened.
"""
from __future__ import annotations

import re
import shutil
import time
from pathlib import Path

import numpy as np
import pandas as pd

from demspec.generator import physics
from demspec.generator.decks import compaction_deck, stabilisation_deck
from demspec.generator.scenario import load_scenario
from demspec.runner.engine import run_engine

STRIP = re.compile(r"^(compute|variable|dump|dump_modify|write_dump|write_restart)\b")


def _classes(s, radii):
    return physics.classes_for_radii(radii, s["timestep"]["size_class_tolerance"])


def compaction_window(run_dir: Path, out: Path, steps: int, overrides=()) -> tuple[str, dict]:
    """(deck text, deck context) of `steps` steps of the dense compaction, continued from compaction/final.restart.

    The run's compaction deck, re-rendered with `overrides`, reads the restart instead of the data file: particles,
    contact history and the wall meshes' positions continue where the compaction ended (LIGGGHTS 3.8 restores the
    moved meshes from the restart: the wall forces continue within 0.3 %), the walls keep moving inwards."""
    run_dir, out = Path(run_dir), Path(out)
    s = load_scenario(run_dir / "scenario.toml", list(overrides))
    radii = pd.read_csv(run_dir / "packing.csv")["radius"].to_numpy()
    out.mkdir(parents=True, exist_ok=True)
    classes = _classes(s, radii)
    meshes = (run_dir / "inputs" / "meshes").resolve()
    ctx = compaction_deck(s, classes, radii, float(np.sum(physics.sphere_volume(radii))), out / "in.rendered",
                          data_file="unused.data", mesh_dir=str(meshes))
    restart = (run_dir / "compaction" / "final.restart").resolve()
    lines = []
    for line in (out / "in.rendered").read_text().splitlines():
        if line.startswith("read_data"):
            line = f"read_restart    {restart}"
        elif line.startswith(("atom_style", "write_")):
            continue
        elif line.startswith("run "):
            line = f"run             {steps}"
        lines.append(line)
    return "\n".join(lines) + "\n", dict(ctx, steps=steps, scenario=s, radii=radii)


def bonded_window(run_dir: Path, out: Path, steps: int, overrides=()) -> tuple[str, dict]:
    """(deck text, deck context) of `steps` steps of the stabilisation of the bonded body."""
    import json

    run_dir, out = Path(run_dir), Path(out)
    s = load_scenario(run_dir / "scenario.toml", list(overrides))
    radii = pd.read_csv(run_dir / "packing.csv")["radius"].to_numpy()
    report = json.loads((run_dir / "fragmentation" / "fragmentation.json").read_text())
    out.mkdir(parents=True, exist_ok=True)
    shutil.copy(run_dir / "fragmentation" / "bonded.data", out / "bonded.data")
    ctx = stabilisation_deck(s, _classes(s, radii), radii, out / "in.rendered", "bonded.data",
                             report["n_bonds"], report["longest_bond_m"])
    text = re.sub(r"^run\s+\d+", f"run             {steps}", (out / "in.rendered").read_text(), flags=re.M)
    text = "\n".join(line for line in text.splitlines() if not line.startswith("write_")) + "\n"
    return text, dict(ctx, steps=steps, scenario=s, radii=radii)


def bare_deck(text: str, steps: int) -> str:
    """The deck with every compute, variable, dump and write removed, `thermo_style custom step` every steps/10."""
    lines = []
    for line in text.splitlines():
        if STRIP.match(line) or line.startswith("group    sampled"):
            continue
        if line.startswith("thermo_style"):
            line = "thermo_style    custom step"
        elif line.startswith("thermo_modify"):
            line = "thermo_modify   lost error norm no"
        elif line.startswith("thermo "):
            line = f"thermo          {max(steps // 10, 1)}"
        lines.append(line)
    return "\n".join(lines) + "\n"


def timed_run(deck: str, workdir: Path, engine: dict, steps: int, label: str) -> dict:
    """Run `deck` in `workdir` (its files must be there); wall seconds, the engine's loop time and thermo lines."""
    workdir = Path(workdir)
    (workdir / f"in.{label}").write_text(deck)
    start = time.monotonic()
    result = run_engine(engine, f"in.{label}", workdir, label, steps, progress=False)
    wall = time.monotonic() - start
    text = result.stdout.read_text(errors="replace")
    m = re.findall(r"^Loop time of ([0-9.eE+-]+) on (\d+) procs", text, flags=re.M)
    loop = float(m[-1][0]) if m else wall
    shutil.copy(result.stdout, workdir / f"stdout.{label}.txt")
    return {"wall_s": wall, "loop_s": loop, "stdout": text}


def thermo_rows(stdout: str) -> np.ndarray:
    """The numeric thermo rows of an engine's screen output (step first), as an array."""
    rows = []
    for line in stdout.splitlines():
        words = line.split()
        if words and words[0].isdigit():
            try:
                rows.append([float(w) for w in words])
            except ValueError:
                continue
    width = max((len(r) for r in rows), default=0)
    return np.array([r for r in rows if len(r) == width])
