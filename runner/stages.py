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

import numpy as np
import pandas as pd

from demspec.runner.engine import EngineError, engine_version, run_engine
from demspec.runner.thermo import write_thermo_csv
from demspec.runner.engine import resolve_ranks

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


def read_json(path: Path) -> dict | None:
    """A JSON file as a dict, or None when it is missing or unreadable (a marker being written)."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError:
        return None


def read_stage_json(stage_dir: Path) -> dict | None:
    return read_json(Path(stage_dir) / "stage.json")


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


def engine_stage(ctx: RunContext, stage: str, render: Callable[[Path], dict], inputs_hash: str,
                 outputs=("final.dump", "final.restart", "particles.dump")) -> dict:
    """Render the deck into <stage>.partial/ (render(partial) -> deck context), run it, parse thermo.csv, check
    the outputs, commit."""
    engine = ctx.scenario["engine"]
    partial = begin(ctx, stage)
    deck_ctx = render(partial)
    steps, n_particles, dt, columns = deck_ctx["steps"], deck_ctx["n_particles"], deck_ctx["dt"], deck_ctx["thermo_columns"]
    ctx.log(f"{stage}: {steps} steps of {dt:.4g} s, {n_particles} particles, {engine['name']} on "
            f"{resolve_ranks(engine['ranks'])} rank(s) in {partial}")
    result = run_engine(engine, f"in.{stage}", partial, stage, steps, progress=ctx.progress)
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
        "ranks": resolve_ranks(engine["ranks"]),
        "speed_preset": ctx.scenario["speed"]["preset"],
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


def template_hash(engine: str, stage: str) -> str:
    """Hash of every template of the engine (a stage deck includes shared layers)."""
    from demspec.generator.render import TEMPLATES

    return file_hash(*sorted((TEMPLATES / engine).glob("*.j2")), extra=stage)


def scenario_part(ctx: RunContext, *sections: str) -> str:
    from demspec.generator.scenario import section_hash

    return section_hash(ctx.scenario, *sections) + ctx.scenario["engine"]["name"]


def final_state(stage_dir: Path):
    """The end state of an engine stage (its final.dump frame, sorted by id)."""
    from demspec.runner.readers import read_last_frame

    frame = read_last_frame(require(stage_dir / "final.dump", "final state (final.dump)"),
                            required=("id", "type", "x", "y", "z", "radius", "vx", "vy", "vz",
                                      "omegax", "omegay", "omegaz"))
    if frame is None:
        raise StageError(f"{stage_dir.name}: final.dump has no complete frame")
    return frame


def _classes(ctx: RunContext, radii):
    from demspec.generator import physics

    return physics.classes_for_radii(radii, ctx.scenario["timestep"]["size_class_tolerance"])


# ---- what each stage depends on: the hash that decides whether a completed stage can be reused ------------------

def compaction_inputs(ctx: RunContext) -> str:
    """The rendered deck (comments aside), the data file and the wall meshes."""
    inputs = ctx.run_dir / "inputs"
    deck = require(inputs / "in.compaction", "compaction deck (run `demspec generate` first)")
    meshes = sorted((inputs / "meshes").glob("*.stl"))
    return file_hash(deck, require(inputs / "packing.data", "data file"), *meshes, extra=ctx.scenario["engine"]["name"])


def fragmentation_inputs(ctx: RunContext) -> str:
    """The compacted state and the scenario sections that shape the bonds."""
    return file_hash(require(ctx.stage_dir("compaction") / "final.dump", "compacted state"),
                     extra=scenario_part(ctx, "fragmentation", "material", "timestep"))


def stabilisation_inputs(ctx: RunContext) -> str:
    """The bonded data file, the engine's templates and the sections the deck reads (seed: the sampled ids)."""
    return file_hash(require(ctx.stage_dir("fragmentation") / "bonded.data", "bonded data file"),
                     extra=template_hash(ctx.scenario["engine"]["name"], "stabilisation")
                     + scenario_part(ctx, "fragmentation", "material", "timestep", "output", "gravity", ""))


def compression_inputs(ctx: RunContext) -> str:
    """The stabilised state, the bonds, the engine's templates and the sections the deck reads."""
    return file_hash(require(ctx.stage_dir("stabilisation") / "final.dump", "stabilised state"),
                     require(ctx.stage_dir("fragmentation") / "bonds.csv", "bonds"),
                     extra=template_hash(ctx.scenario["engine"]["name"], "compression")
                     + scenario_part(ctx, "compression", "fragmentation", "material", "timestep", "output",
                                     "gravity"))


def inputs_hash(ctx: RunContext, stage: str) -> str | None:
    """The current inputs hash of `stage`, or None when its inputs do not exist yet."""
    try:
        return INPUT_HASHES[stage](ctx)
    except StageError:
        return None


INPUT_HASHES: dict[str, Callable[[RunContext], str]] = {
    "compaction": compaction_inputs, "fragmentation": fragmentation_inputs,
    "stabilisation": stabilisation_inputs, "compression": compression_inputs,
}


# ---- the stages ---------------------------------------------------------------------------------------------------

def compaction(ctx: RunContext) -> dict:
    """Triaxial compaction: the deck rendered by `demspec generate` (RUN_DIR/inputs/in.compaction)."""
    from demspec.generator.decks import BASE_COLUMNS, wall_columns
    from demspec.generator.walls import WALLS

    deck = ctx.run_dir / "inputs" / "in.compaction"
    inputs_hash = compaction_inputs(ctx)
    if is_done(ctx, "compaction", inputs_hash):
        return {"skipped": True}

    def render(partial: Path) -> dict:
        physics = json.loads((ctx.run_dir / "generate.json").read_text())["physics"]
        (partial / "in.compaction").write_text(deck.read_text())
        return {"steps": physics["stage_steps"]["compaction"], "n_particles": physics["n_particles"],
                "dt": physics["dt_s"], "thermo_columns": BASE_COLUMNS + wall_columns(WALLS)}

    return engine_stage(ctx, "compaction", render, inputs_hash)


def fragmentation(ctx: RunContext) -> dict:
    """Bond every pair closer than alpha (R_i + R_j) in the compacted state; write the bonded data file.

    Writes bonded.data (hybrid granular molecular, one harmonic bond type per bond), bonds.csv and
    fragmentation.json (coordination number before and after bonding, bonds per particle, longest bond).
    """
    from demspec.generator.bonds import bond_report, build_bonds, write_bonds_csv
    from demspec.generator.datafile import write_specimen_data
    from demspec.generator.generate import box_bounds

    compaction_dir = ctx.stage_dir("compaction")
    inputs_hash = fragmentation_inputs(ctx)
    if is_done(ctx, "fragmentation", inputs_hash):
        return {"skipped": True}
    start = time.monotonic()
    partial = begin(ctx, "fragmentation")
    frame = final_state(compaction_dir)
    positions, radii = frame.positions(), frame["radius"]
    f, m = ctx.scenario["fragmentation"], ctx.scenario["material"]
    bonds = build_bonds(positions, radii, f["overlap_factor_alpha"], m["youngs_modulus"], m["poisson_ratio"],
                        rest_length=f["rest_length"])
    thermo = pd.read_csv(compaction_dir / "thermo.csv")
    n_contacts_before = int(round(thermo["n_contacts"].iloc[-1]))
    report = bond_report(bonds, positions, radii, n_contacts_before)
    report.update({"overlap_factor_alpha": f["overlap_factor_alpha"], "rest_length": f["rest_length"],
                   "contacts": f["contacts"]})
    classes = _classes(ctx, radii)
    velocities = np.column_stack([frame[c] for c in ("vx", "vy", "vz", "omegax", "omegay", "omegaz")])
    lo, hi = box_bounds(ctx.scenario)
    write_specimen_data(ctx.scenario["engine"]["name"], partial / "bonded.data", positions, radii,
                        classes.assign(radii), m["density"], lo, hi, classes.count + 1, bonds.pairs, bonds.stiffness,
                        bonds.rest_length, velocities=velocities,
                        title=f"demspec {ctx.scenario['name']} bonded specimen (alpha {f['overlap_factor_alpha']})")
    write_bonds_csv(bonds, partial / "bonds.csv")
    (partial / "fragmentation.json").write_text(json.dumps(report, indent=2, sort_keys=True) + "\n")
    ctx.log(f"fragmentation: {report['n_bonds']} bonds, Z {report['z_before']:.3f} -> {report['z_after']:.3f}, "
            f"bonds per particle {report['bonds_per_particle']['min']}..{report['bonds_per_particle']['max']}, "
            f"longest bond {report['longest_bond_m']:.4g} m")
    info = {"inputs_hash": inputs_hash, "wall_time_s": round(time.monotonic() - start, 3),
            "n_particles": int(len(radii)), "n_bonds": report["n_bonds"], "engine": "python"}
    commit(ctx, "fragmentation", partial, info)
    return info


def _bonded_inputs(ctx: RunContext) -> tuple:
    report = json.loads((ctx.stage_dir("fragmentation") / "fragmentation.json").read_text())
    return report["n_bonds"], report["longest_bond_m"]


def stabilisation(ctx: RunContext) -> dict:
    """Load-free stabilisation of the bonded body (no walls) for fragmentation.stabilisation_time."""
    from demspec.generator.decks import stabilisation_deck

    inputs_hash = stabilisation_inputs(ctx)
    if is_done(ctx, "stabilisation", inputs_hash):
        return {"skipped": True}
    radii = packing_radii(ctx)

    def render(partial: Path) -> dict:
        n_bonds, longest = _bonded_inputs(ctx)
        return stabilisation_deck(ctx.scenario, _classes(ctx, radii), radii, partial / "in.stabilisation",
                                  "../fragmentation/bonded.data", n_bonds, longest)

    return engine_stage(ctx, "stabilisation", render, inputs_hash,
                        outputs=("final.dump", "final.restart", "particles.dump", "trajectories.dump"))


def compression(ctx: RunContext) -> dict:
    """Uniaxial compression of the stabilised body between two end walls (Section 4.3)."""
    from demspec.generator.datafile import write_specimen_data
    from demspec.generator.decks import compression_deck
    from demspec.generator.generate import box_bounds

    stab, frag = ctx.stage_dir("stabilisation"), ctx.stage_dir("fragmentation")
    inputs_hash = compression_inputs(ctx)
    if is_done(ctx, "compression", inputs_hash):
        return {"skipped": True}

    def render(partial: Path) -> dict:
        frame = final_state(stab)
        positions, radii = frame.positions(), frame["radius"]
        bonds = pd.read_csv(frag / "bonds.csv")
        m = ctx.scenario["material"]
        classes = _classes(ctx, radii)
        velocities = np.column_stack([frame[c] for c in ("vx", "vy", "vz", "omegax", "omegay", "omegaz")])
        lo, hi = box_bounds(ctx.scenario)
        pairs = bonds[["i_id", "j_id"]].to_numpy() - 1
        write_specimen_data(ctx.scenario["engine"]["name"], partial / "specimen.data", positions, radii,
                            classes.assign(radii), m["density"], lo, hi, classes.count + 1, pairs,
                            bonds["stiffness_N_per_m"].to_numpy(), bonds["rest_length_m"].to_numpy(),
                            velocities=velocities, title=f"demspec {ctx.scenario['name']} stabilised specimen")
        rest_state = None
        if ctx.scenario["engine"]["name"] == "lammps":
            # BPM takes r0 from the first force computation: the deck loads the bonding positions for it
            rest_state = {"dump": "../compaction/final.dump",
                          "step": int(final_state(ctx.stage_dir("compaction")).timestep)}
        body_lo = (positions - radii[:, None]).min(axis=0)
        body_hi = (positions + radii[:, None]).max(axis=0)
        n_bonds, longest = _bonded_inputs(ctx)
        return compression_deck(ctx.scenario, classes, radii, partial / "in.compression", "specimen.data",
                                n_bonds, longest, body_lo, body_hi, "meshes", rest_state=rest_state)

    return engine_stage(ctx, "compression", render, inputs_hash)


def packing_radii(ctx: RunContext) -> np.ndarray:
    """Radii of the generated packing (RUN_DIR/packing.csv), by atom id."""
    return pd.read_csv(ctx.run_dir / "packing.csv")["radius"].to_numpy()


STAGE_FUNCTIONS: dict[str, Callable[[RunContext], dict]] = {
    "compaction": compaction, "fragmentation": fragmentation,
    "stabilisation": stabilisation, "compression": compression,
}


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
