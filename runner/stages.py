"""The stages of a run, in order, each one function, and the bookkeeping that makes a run resumable.

    compaction     (engine)  six walls move inwards                         Section 4.1
    fragmentation  (Python)  bonds between pairs closer than alpha(Ri+Rj)   Section 4.2, Eqs. (5), (19), (20)
    stabilisation  (engine)  the bonded body relaxes with no walls          Section 4.2
    compression    (engine)  two end walls move towards each other          Section 4.3

A stage works in RUN_DIR/<stage>.partial/ and is renamed to RUN_DIR/<stage>/ only when all its outputs are written
and checked, with RUN_DIR/<stage>/stage.json (its inputs' hash, steps, timing) last. A stage counts as done when
that folder exists with the hash of its current inputs; killing a run at any moment loses no completed stage, and
a rerun redoes only the unfinished or changed stages.
"""
from __future__ import annotations

import hashlib
import json
import shutil
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

from runner.engine import EngineError, engine_version, run_engine
from runner.thermo import write_thermo_csv

STAGES = ("compaction", "fragmentation", "stabilisation", "compression")


class StageError(RuntimeError):
    """A stage could not run or its outputs are incomplete (one line, names the stage and the file)."""


@dataclass
class RunContext:
    run_dir: Path
    scenario: dict
    progress: bool = True
    log: Callable[[str], None] = print
    timings: dict = field(default_factory=dict)

    def stage_dir(self, stage: str) -> Path:
        return self.run_dir / stage


def file_hash(*paths: Path, extra: str = "") -> str:
    h = hashlib.sha256(extra.encode())
    for path in paths:
        path = Path(path)
        h.update(path.name.encode())
        if path.suffix in (".in", ".j2") or path.name.startswith("in."):
            # decks: comments (the header with the scenario hash and dates) do not change the physics
            text = "\n".join(line for line in path.read_text().splitlines() if not line.lstrip().startswith("#"))
            h.update(text.encode())
        else:
            h.update(path.read_bytes())
    return h.hexdigest()


def read_stage_json(stage_dir: Path) -> dict | None:
    marker = stage_dir / "stage.json"
    if not marker.is_file():
        return None
    try:
        return json.loads(marker.read_text())
    except json.JSONDecodeError:
        return None


def is_done(ctx: RunContext, stage: str, inputs_hash: str) -> bool:
    info = read_stage_json(ctx.stage_dir(stage))
    return info is not None and info.get("inputs_hash") == inputs_hash


def begin(ctx: RunContext, stage: str) -> Path:
    partial = ctx.run_dir / f"{stage}.partial"
    if partial.exists():
        shutil.rmtree(partial)
    partial.mkdir(parents=True)
    return partial


def commit(ctx: RunContext, stage: str, partial: Path, info: dict) -> Path:
    """Write stage.json into the partial folder, then swap it in place of the stage folder."""
    info = dict(info, stage=stage, finished_at=datetime.now(timezone.utc).isoformat(timespec="seconds"))
    tmp = partial / "stage.json.tmp"
    tmp.write_text(json.dumps(info, indent=2, sort_keys=True) + "\n")
    tmp.rename(partial / "stage.json")
    final = ctx.stage_dir(stage)
    if final.exists():
        stale = ctx.run_dir / f".{stage}.stale"
        if stale.exists():
            shutil.rmtree(stale)
        final.rename(stale)
        partial.rename(final)
        shutil.rmtree(stale)
    else:
        partial.rename(final)
    return final


def require(path: Path, what: str) -> Path:
    if not path.is_file() or path.stat().st_size == 0:
        raise StageError(f"{path.parent.name}: missing or empty {what}: {path}")
    return path


def engine_stage(ctx: RunContext, stage: str, deck_text: str, inputs_hash: str, columns: list[str], steps: int,
                 n_particles: int, dt: float, outputs=("final.dump", "final.restart", "particles.dump")) -> dict:
    """Run one engine deck in <stage>.partial/, parse thermo.csv, check outputs, commit."""
    engine = ctx.scenario["engine"]
    partial = begin(ctx, stage)
    deck = partial / f"in.{stage}"
    deck.write_text(deck_text)
    ctx.log(f"{stage}: {steps} steps of {dt:.4g} s, {n_particles} particles, {engine['name']} on "
            f"{engine['ranks']} rank(s) in {partial}")
    try:
        result = run_engine(engine, deck.name, partial, stage, steps, progress=ctx.progress)
    except EngineError:
        raise
    thermo = write_thermo_csv(result.stdout, columns, partial / "thermo.csv")
    if thermo.empty:
        raise StageError(f"{stage}: no thermo rows in {result.stdout}")
    for name in outputs:
        require(partial / name, name)
    steps_done = int(thermo["step"].iloc[-1])
    info = {
        "inputs_hash": inputs_hash,
        "engine": engine["name"],
        "engine_version": engine_version(engine, partial),
        "ranks": engine["ranks"],
        "steps": steps_done,
        "steps_planned": steps,
        "dt_s": dt,
        "n_particles": n_particles,
        "wall_time_s": round(result.wall_time_s, 3),
        "particle_steps_per_s": n_particles * steps_done / max(result.wall_time_s, 1e-9),
        "thermo_columns": columns,
    }
    commit(ctx, stage, partial, info)
    ctx.log(f"{stage}: done in {result.wall_time_s:.1f} s ({info['particle_steps_per_s']:.3g} particle-steps/s)")
    return info


# ---- the stages ---------------------------------------------------------------------------------------------------

def compaction(ctx: RunContext) -> dict:
    """Triaxial compaction: the deck rendered by `demspec generate` (RUN_DIR/inputs/in.compaction)."""
    from generator.decks import BASE_COLUMNS, WALL_COLUMNS
    from generator.walls import WALLS

    inputs = ctx.run_dir / "inputs"
    deck = require(inputs / "in.compaction", "compaction deck (run `demspec generate` first)")
    meshes = sorted((inputs / "meshes").glob("*.stl"))
    inputs_hash = file_hash(deck, require(inputs / "packing.data", "data file"), *meshes,
                            extra=ctx.scenario["engine"]["name"])
    if is_done(ctx, "compaction", inputs_hash):
        return {"skipped": True}
    generated = json.loads((ctx.run_dir / "generate.json").read_text())
    physics = generated["physics"]
    steps = physics["stage_steps"]["compaction"]
    return engine_stage(ctx, "compaction", deck.read_text(), inputs_hash, BASE_COLUMNS + WALL_COLUMNS(WALLS),
                        steps, physics["n_particles"], physics["dt_s"])


STAGE_FUNCTIONS: dict[str, Callable[[RunContext], dict]] = {"compaction": compaction}


def run_stages(ctx: RunContext, stages=STAGES) -> dict:
    """Run the chosen stages in order; completed stages with unchanged inputs are skipped."""
    results = {}
    for stage in STAGES:
        if stage not in stages:
            continue
        if stage not in STAGE_FUNCTIONS:
            raise StageError(f"{stage}: not implemented yet")
        start = time.monotonic()
        results[stage] = STAGE_FUNCTIONS[stage](ctx)
        if results[stage].get("skipped"):
            ctx.log(f"{stage}: already complete with the same inputs, skipped")
        ctx.timings[stage] = time.monotonic() - start
    return results
