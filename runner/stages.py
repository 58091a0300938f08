"""The stages of a run, in order, and the bookkeeping that makes a run resumable and its stages shareable.

    compaction     (engine)  six walls move inwards                         Section 4.1
    fragmentation  (Python)  bonds between pairs closer than alpha(Ri+Rj)   Section 4.2, Eqs. (5), (19), (20)
    stabilisation  (engine)  the bonded body relaxes with no walls          Section 4.2
    compression    (engine)  two end walls move towards each other          Section 4.3
    tension        (engine)  direct tension: the end layers pulled apart    (test.kind = "direct_tension")
    confined       (engine)  side walls servo-held at sigma_3, end walls load (test.kind = "confined_compression")
    brazilian      (engine)  a disc split across its diameter               (test.kind = "brazilian")

A scenario runs the stages of its test kind (demspec.pipeline.stages_for): one loading stage after the three
specimen stages.

The loading stages' preparers (compression, tension, confined, brazilian) live in runner/loading.py.

A stage is what it really consumes. Each stage first PREPARES: it renders its deck (and the files the deck reads
that the stage makes itself, e.g. compression's specimen.data and end-wall meshes) into RUN_DIR/<stage>.partial/,
or, for the Python stage, writes the parameters it computes from (parameters.json). Its identity is then the hash
of (runner.rundir.identity): the deck without comments, every existing file the deck names, the code version of a
Python stage, and the identities of its upstream stages. A stage whose RUN_DIR/<stage>/stage.json holds that
identity is skipped; otherwise it runs in the partial folder, which is renamed to RUN_DIR/<stage>/ only when its
outputs are complete, with stage.json (identity, the parts hashed, steps, timing) last. Killing a run at any moment
loses no completed stage.

API (used by `demspec run`, `demspec status/submit` and the sweeps):

    ctx = RunContext(run_dir, scenario, stage_store=None, wait_lock=False)
    run_stages(ctx, stages=STAGES) -> {stage: info}
        Runs the chosen stages in order under the run directory's lock (runner.rundir.run_lock; LockError names
        the holder unless ctx.wait_lock). Stages not chosen but upstream of a chosen one must be done with their
        current inputs, else StageError. info has "skipped": True when the stage was already done (or taken from
        the store: then also "reused": STORE/<stage>/<identity>), else the new stage.json record.
        With ctx.stage_store = STORE (e.g. SWEEP_DIR/.stages), a finished stage is kept in
        STORE/<stage>/<identity>/ and RUN_DIR/<stage> is a relative symbolic link to it; a stage whose identity is
        already in the store is linked, not rerun. One writer per store entry (STORE/<stage>/<identity>.lock;
        others wait for it, then reuse the entry).
    stage_states(run_dir, scenario=None, stage_store=None) -> {stage: {...}}
        Read-only (renders into a temporary folder): for each stage "state" (done / changed / ready / waiting),
        "identity" (of its current inputs; None while an upstream stage is not done), "recorded" (identity in its
        stage.json), "source" (local / store / None), "in_store" (the store holds the current identity), "detail".

Size: ~620 lines, over the project's ~500: the specimen stages' preparers, the fragmentation itself and the
bookkeeping that makes every stage resumable (identities, the partial folder, the store) are kept together; the
loading stages' preparers are runner/loading.py.
"""
from __future__ import annotations

import json
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from demspec.errors import StageError  # noqa: F401  (part of this API)
from demspec.pipeline import SPECIMEN_STAGES, STAGE, STAGES, TABLE, UPSTREAM, stages_for, test_kind
from demspec.runner import loading, rundir
from demspec.runner.engine import engine_version, failure_facts, run_engine, stage_ranks
from demspec.runner.thermo import write_thermo_csv


@dataclass
class RunContext:
    run_dir: Path
    scenario: dict
    progress: bool = True
    log: Callable[[str], None] = print
    timings: dict = field(default_factory=dict)
    stage_store: Path | None = None       # STORE: finished stages kept in STORE/<stage>/<identity>/ (sweeps)
    wait_lock: bool = False               # wait for another writer of the run directory instead of refusing

    def __post_init__(self):
        self.run_dir = Path(self.run_dir)
        self.stage_store = Path(self.stage_store) if self.stage_store is not None else None

    def stage_dir(self, stage: str) -> Path:
        return rundir.stage_dir(self.run_dir, stage)


@dataclass
class Prepared:
    """A stage rendered into `workdir`: what it consumes ({what: digest}) and what its run needs (`meta`)."""
    stage: str
    workdir: Path
    parts: dict[str, str]
    meta: dict = field(default_factory=dict)

    @property
    def identity(self) -> str:
        return rundir.identity(self.parts)


def require(path: Path, what: str) -> Path:
    if not path.is_file() or path.stat().st_size == 0:
        raise StageError(f"{path.parent.name}: missing or empty {what}: {path}")
    return path


def final_state(stage_dir: Path):
    """The end state of an engine stage (its final.dump frame, sorted by id)."""
    frame = rundir.read_last_frame(require(stage_dir / "final.dump", "final state (final.dump)"),
                                   required=("id", "type", "x", "y", "z", "radius", "vx", "vy", "vz",
                                             "omegax", "omegay", "omegaz"))
    if frame is None:
        raise StageError(f"{stage_dir.name}: final.dump has no complete frame")
    return frame


def _classes(tolerance: float, radii):
    from demspec.generator import physics

    return physics.classes_for_radii(radii, tolerance)


def _upstream_parts(ctx: RunContext, stage: str) -> dict[str, str]:
    parts = {}
    for up in UPSTREAM[stage]:
        record = rundir.read_stage_record(ctx.run_dir, up)
        if record is None or "identity" not in record:
            raise StageError(f"{stage}: needs the completed {up} stage ({rundir.stage_json(ctx.run_dir, up)} "
                             f"missing); run it first (--stages {up},{stage})")
        parts[f"upstream:{up}"] = record["identity"]
    return parts


def _engine_parts(ctx: RunContext, stage: str, workdir: Path) -> dict[str, str]:
    """The rendered deck (comments aside), every existing file it names, the engine, the upstream identities."""
    deck = workdir / rundir.deck_name(stage)
    text = deck.read_text()
    parts = {f"deck:{deck.name}": rundir.deck_digest(text), "engine": ctx.scenario["engine"]["name"]}
    for name, path in rundir.deck_files(text, ctx.run_dir, stage, workdir).items():
        parts[f"file:{name}"] = rundir.file_digest(path)
    parts.update(_upstream_parts(ctx, stage))
    return parts


# ---- prepare: render what a stage consumes into workdir ------------------------------------------------------------

def prepare_compaction(ctx: RunContext, workdir: Path) -> Prepared:
    """The deck rendered by `demspec generate` (RUN_DIR/inputs/in.compaction), copied into workdir."""
    deck = require(ctx.run_dir / rundir.COMPACTION_DECK, "compaction deck (run `demspec generate` first)")
    generated = rundir.read_generate(ctx.run_dir)
    if not generated or "physics" not in generated:
        raise StageError(f"compaction: missing or unreadable {ctx.run_dir / rundir.GENERATE_JSON} "
                         "(run `demspec generate` first)")
    (workdir / deck.name).write_text(deck.read_text())
    physics = generated["physics"]
    from demspec.generator.decks import BASE_COLUMNS, wall_columns

    meta = {"steps": physics["stage_steps"]["compaction"], "n_particles": physics["n_particles"],
            "dt": physics["dt_s"], "thermo_columns": BASE_COLUMNS + wall_columns(rundir.STAGE_WALLS["compaction"])}
    return Prepared("compaction", workdir, _engine_parts(ctx, "compaction", workdir), meta)


def fragmentation_parameters(scenario: dict) -> dict:
    """Every scenario value the fragmentation reads (run_fragmentation gets only these)."""
    f, m = scenario["fragmentation"], scenario["material"]
    return {"overlap_factor_alpha": f["overlap_factor_alpha"], "rest_length": f["rest_length"],
            "youngs_modulus": m["youngs_modulus"], "poisson_ratio": m["poisson_ratio"], "density": m["density"],
            "size_class_tolerance": scenario["timestep"]["size_class_tolerance"],
            "box": {k: scenario["box"][k] for k in ("x", "y", "z")}, "engine": scenario["engine"]["name"],
            "bond_model": f["bond_model"], "bond_material": bond_material(scenario),
            "loose_particles": f["loose_particles"], **_specimen_parameters(scenario),
            # the bonds' own E (written only when set apart, so the paper's fragmentation keeps its identity)
            **({"bond_youngs_modulus": f["bond_youngs_modulus"]} if f["bond_youngs_modulus"] else {})}


def _specimen_parameters(scenario: dict) -> dict:
    """{"specimen": the [specimen] table} when the specimen is carved (generator.shapes), else {} (a prism's
    parameters, and so its fragmentation's identity, are those of the box)."""
    from demspec.generator import shapes

    return {"specimen": shapes.specimen(scenario)} if shapes.is_carved(scenario) else {}


def bond_material(scenario: dict) -> dict | None:
    """The [material] values the bonds read: those of Eq. (7)-(10) for bond_model = "rotational" (LAMMPS
    bpm/rotational, generator.datafile.rotational_bond_coefficients), none for central springs."""
    if scenario["fragmentation"]["bond_model"] != "rotational":
        return None
    keys = ("youngs_modulus", "poisson_ratio", "density", "tangential_overlap_ratio", "damping_normal",
            "damping_tangential")
    material = {k: scenario["material"][k] for k in keys}
    from demspec.generator.physics import bond_youngs_modulus

    material["youngs_modulus"] = bond_youngs_modulus(scenario)     # E_b: the bonds' E (fragmentation keys)
    if scenario["fragmentation"]["bond_stiffness_ratio"] > 0:
        material["bond_stiffness_ratio"] = scenario["fragmentation"]["bond_stiffness_ratio"]
    if scenario["fragmentation"]["breakage"] == "strength":
        # the breaking limits (generator.bonds.bond_strength_limits) join the coefficient rows
        from demspec.generator.datafile import STRENGTH_KEYS

        material.update({k: scenario["fragmentation"][k] for k in STRENGTH_KEYS})
    return material


def fragmentation_code() -> str:
    """Code version of the fragmentation: the source of the modules and functions that compute it (the bond and
    data-file modules whole; of physics the stiffness of Eq. (9) and the size classes it uses)."""
    from demspec.generator import bonds, datafile, loose, physics, shapes

    return rundir.code_digest(bonds, datafile, loose, physics.normal_stiffness, physics.reduced_radius,
                              physics.shear_modulus, physics.SizeClasses, physics.size_class_count,
                              physics.size_classes, physics.classes_for_radii, fragmentation_parameters, bond_material,
                              physics.tangential_spring, physics.tangential_stiffness, physics.particle_mass,
                              physics.bond_youngs_modulus,
                              run_fragmentation, _without_loose, _write_rest_dump, final_state, shapes.carve,
                              shapes.inside)


def prepare_fragmentation(ctx: RunContext, workdir: Path) -> Prepared:
    """parameters.json (the values it computes from) and the compacted state it bonds."""
    params = fragmentation_parameters(ctx.scenario)
    code = fragmentation_code()
    rundir.write_json(workdir / "parameters.json", {"parameters": params, "code": code})
    compaction = ctx.stage_dir("compaction")
    parts = {"parameters": rundir.identity({k: json.dumps(v, sort_keys=True) for k, v in params.items()}),
             "code": code}
    parts.update(_upstream_parts(ctx, "fragmentation"))
    for name in ("final.dump", "thermo.csv"):
        parts[f"file:../compaction/{name}"] = rundir.file_digest(require(compaction / name, f"compaction {name}"))
    return Prepared("fragmentation", workdir, parts, {"parameters": params})


def _fragmentation_report(ctx: RunContext) -> dict:
    report = rundir.read_json(ctx.stage_dir("fragmentation") / "fragmentation.json")
    if report is None:
        raise StageError(f"fragmentation: missing or unreadable {ctx.stage_dir('fragmentation') / 'fragmentation.json'}")
    return report


def _bonded_inputs(ctx: RunContext) -> tuple:
    report = _fragmentation_report(ctx)
    return report["n_bonds"], report["longest_bond_m"]


def removed_ids(ctx: RunContext) -> list[int]:
    """The compaction ids the fragmentation removed: carved away ([specimen] shape, generator.shapes) and loose
    (fragmentation.loose_particles = "remove"), else []."""
    report = _fragmentation_report(ctx)
    carved = (report.get("specimen") or {}).get("carved_ids") or []
    return sorted(list(carved) + list((report.get("loose") or {}).get("removed_ids") or []))


def loose_ids(ctx: RunContext) -> list[int]:
    """The ids, in the bonded body's numbering, of the loose particles it still holds ("keep"), else []."""
    loose = _fragmentation_report(ctx).get("loose") or {}
    return [] if loose.get("removed_ids") else list(loose.get("ids") or [])


def prepare_stabilisation(ctx: RunContext, workdir: Path) -> Prepared:
    """in.stabilisation: the bonded body of ../fragmentation/bonded.data, no walls."""
    from demspec.generator.decks import stabilisation_deck

    _upstream_parts(ctx, "stabilisation")
    radii = rundir.packing_radii(ctx.run_dir)
    classes = _classes(ctx.scenario["timestep"]["size_class_tolerance"], radii)   # the types of bonded.data
    removed = removed_ids(ctx)
    if removed:
        radii = np.delete(np.asarray(radii, float), np.asarray(removed, dtype=np.int64) - 1)
    n_bonds, longest = _bonded_inputs(ctx)
    scale = None
    if ctx.scenario["fragmentation"]["stabilisation_stop"] == "settled":
        from demspec.generator.physics import bond_energy_scale

        bonds = pd.read_csv(require(ctx.stage_dir("fragmentation") / "bonds.csv", "bonds"))
        scale = bond_energy_scale(bonds["stiffness_N_per_m"], bonds["rest_length_m"],
                                  ctx.scenario["compression"]["final_strain"])
    deck_ctx = stabilisation_deck(ctx.scenario, classes, radii, workdir / "in.stabilisation",
                                  "../fragmentation/bonded.data", n_bonds, longest, loose_ids=loose_ids(ctx),
                                  bond_energy_scale=scale)
    return Prepared("stabilisation", workdir, _engine_parts(ctx, "stabilisation", workdir), _meta(deck_ctx))


def _meta(deck_ctx: dict, left_out: list | None = None) -> dict:
    meta = {k: deck_ctx[k] for k in ("steps", "n_particles", "dt", "thermo_columns")}
    if left_out:
        meta["left_out_ids"] = list(left_out)
    return meta


def _by_stage(registry: dict, what: str) -> dict:
    """`registry` keyed by the stage table's names, in table order: a stage of demspec.pipeline.TABLE without an
    entry (or an entry for a stage the table does not have) fails at import, not at run time."""
    if set(registry) != set(STAGES):
        raise ImportError(f"{what}: its stages {sorted(registry)} differ from demspec.pipeline.STAGES {list(STAGES)}")
    return {stage: registry[stage] for stage in STAGES}


#: how each stage renders what it consumes (the stage table names the stages; this layer owns the code)
PREPARE: dict[str, Callable[[RunContext, Path], Prepared]] = _by_stage({
    "compaction": prepare_compaction, "fragmentation": prepare_fragmentation,
    "stabilisation": prepare_stabilisation, "compression": loading.prepare_compression,
    "tension": loading.prepare_tension, "confined": loading.prepare_confined, "brazilian": loading.prepare_brazilian,
}, "runner.stages.PREPARE")
#: the files that make an engine stage complete (the table's Stage.outputs)
ENGINE_OUTPUTS: dict[str, tuple[str, ...]] = {s.name: s.outputs for s in TABLE if s.is_engine}


# ---- execute: run a prepared stage in its partial folder ---------------------------------------------------------

def _stored_overlaps(ctx: RunContext, stage: str) -> str:
    """For a loading stage with breakage: the fragmentation's count of bonds whose compaction overlap carried more
    contact force than their tensile limit ("N of M bonds, F_0 / f_rc up to X"), or ""."""
    if stage in SPECIMEN_STAGES or ctx.scenario["fragmentation"]["breakage"] != "strength":
        return ""
    report = rundir.read_json(ctx.stage_dir("fragmentation") / "fragmentation.json") or {}
    stored = report.get("stored_force_over_f_rc") or {}
    if not stored.get("n_above_1"):
        return ""
    return f"{stored['n_above_1']} of {report.get('n_bonds')} bonds, F_0 / f_rc up to {stored['max']:.3g}"


def run_engine_stage(ctx: RunContext, prep: Prepared) -> dict:
    """Run the deck of `prep` in its folder, parse thermo.csv, check the outputs; the stage.json record."""
    engine, stage, partial = ctx.scenario["engine"], prep.stage, prep.workdir
    steps, n_particles, dt, columns = (prep.meta[k] for k in ("steps", "n_particles", "dt", "thermo_columns"))
    ranks, rule = stage_ranks(engine, stage, n_particles)
    engine = dict(engine, ranks=ranks)
    ctx.log(f"{stage}: {steps} steps of {dt:.4g} s, {n_particles} particles, {engine['name']} on "
            f"{ranks} rank(s) ({rule}) in {partial}")
    left_out = prep.meta.get("left_out_ids") or []
    if left_out:
        ctx.log(f"{stage}: {len(left_out)} loose particle(s) reaching beyond the held body where the walls start "
                f"left out with their bonds (ids {', '.join(map(str, left_out))}; generator.loose.protruding)")
    facts = failure_facts(ctx.scenario, stage, dt)
    stored = _stored_overlaps(ctx, stage)
    if stored:
        facts["stored_overlaps"] = stored
    result = run_engine(engine, rundir.deck_name(stage), partial, stage, steps, progress=ctx.progress, facts=facts)
    thermo = write_thermo_csv(result.stdout, columns, partial / "thermo.csv")
    if thermo.empty:
        raise StageError(f"{stage}: no thermo rows in {result.stdout}")
    for name in ENGINE_OUTPUTS[stage]:
        require(partial / name, name)
    steps_done = int(thermo["step"].iloc[-1])
    info = {
        "engine": engine["name"],
        "engine_version": engine_version(engine, partial),
        "ranks": ranks,
        "ranks_rule": rule,
        "speed_preset": ctx.scenario["speed"]["preset"],
        "steps": steps_done,
        "steps_planned": steps,
        "dt_s": dt,
        "n_particles": n_particles,
        "wall_time_s": round(result.wall_time_s, 3),
        "particle_steps_per_s": n_particles * steps_done / max(result.wall_time_s, 1e-9),
        "thermo_columns": columns,
    }
    if left_out:
        info["left_out_ids"] = list(left_out)
    info["particle_steps_per_s_per_rank"] = info["particle_steps_per_s"] / ranks
    ctx.log(f"{stage}: done in {result.wall_time_s:.1f} s ({info['particle_steps_per_s']:.3g} particle-steps/s, "
            f"{info['particle_steps_per_s_per_rank']:.3g} per rank)")
    return info


def run_fragmentation(p: dict, compaction_dir: Path, out: Path) -> dict:
    """Bond every pair closer than alpha (R_i + R_j) in the compacted state (Eqs. 5, 19, 20); write bonded.data
    (one harmonic bond type per bond), bonds.csv and fragmentation.json (Z before and after, bonds per particle,
    longest bond, and under "loose" the particles the bonds do not hold rigidly: generator.loose). With
    loose_particles = "remove" the loose particles leave the body: bonded.data and bonds.csv hold the held ones,
    renumbered 1..n_held in id order (fragmentation.json "loose"."removed_ids" names the compaction ids removed;
    LAMMPS also gets rest.dump, the bonding positions in the new numbering). A carved specimen ([specimen] shape,
    p["specimen"]) first keeps the compacted particles whose centre lies inside the shape (generator.shapes.carve;
    fragmentation.json "specimen" names the ids carved away), numbered and written as the loose removal's.
    Reads only the parameters `p`
    (fragmentation_parameters) and the compaction's outputs."""
    from demspec.generator.bonds import bond_report, build_bonds, write_bonds_csv
    from demspec.generator.datafile import write_specimen_data
    from demspec.generator.generate import box_bounds
    from demspec.generator.loose import held_particles, loose_report

    frame = final_state(compaction_dir)
    packing_radii, carved = frame["radius"], None
    if p.get("specimen"):            # [specimen] shape: the particles whose centre lies inside it (generator.shapes)
        from demspec.generator.shapes import carve

        try:
            frame, carved = carve(frame, p["box"], p["specimen"])
        except ValueError as exc:
            raise StageError(f"fragmentation: {exc}") from None
    positions, radii = frame.positions(), frame["radius"]
    # k_n of Eq. (9) with the bonds' E (fragmentation.bond_youngs_modulus); the contact a broken bond hands back has
    # material.youngs_modulus: its stiffness (k_n scales with E at one nu) gives the stored force of the reports
    e_b = p.get("bond_youngs_modulus") or p["youngs_modulus"]
    bonds = build_bonds(positions, radii, p["overlap_factor_alpha"], e_b, p["poisson_ratio"],
                        rest_length=p["rest_length"])
    contact_scale = p["youngs_modulus"] / e_b
    loose = loose_report(positions, radii, bonds.pairs, p["bond_model"])
    classes = _classes(p["size_class_tolerance"], packing_radii)   # of the whole packing: the types stay those of
                                                                   # "keep" (and of the compaction before carving)
    types = classes.assign(radii)
    velocities = np.column_stack([frame[c] for c in ("vx", "vy", "vz", "omegax", "omegay", "omegaz")])
    remove = p.get("loose_particles", "keep") == "remove" and loose["n_loose"] > 0
    if remove:
        held = held_particles(positions, bonds.pairs, p["bond_model"])
        loose["removed_ids"] = [int(i) for i in np.asarray(frame.ids)[~held]]     # compaction ids
        positions, radii = positions[held], np.asarray(radii, float)[held]
        types, velocities = np.asarray(types)[held], velocities[held]
        bonds = _without_loose(bonds, held)
    loose["action"] = "removed before stabilisation" if remove else "kept (fragmentation.loose_particles = keep)"
    thermo = rundir.read_thermo(compaction_dir / "thermo.csv", required=("step", "n_contacts"))
    n_contacts_before = int(round(thermo["n_contacts"].iloc[-1]))
    if carved is not None:           # the carved body's own contacts, not the whole packing's
        n_contacts_before = carved["n_contacts_kept"]
    report = bond_report(bonds, positions, radii, n_contacts_before, contact_scale=contact_scale)
    report.update({"overlap_factor_alpha": p["overlap_factor_alpha"], "rest_length": p["rest_length"]})
    strength = p.get("bond_material") or {}
    if "bond_tensile_strength" in strength:
        from demspec.generator.bonds import stored_force_over_strength

        report["stored_force_over_f_rc"] = stored_force_over_strength(
            bonds, radii, strength["bond_tensile_strength"], strength["bond_shear_strength"],
            strength["bond_radius_ratio"], contact_scale=contact_scale)
    report["n_loose"] = loose["n_loose"]
    report["loose"] = loose
    if carved is not None:
        report["specimen"] = carved
    lo, hi = box_bounds({"box": p["box"]})
    write_specimen_data(p["engine"], out / "bonded.data", positions, radii, types, p["density"],
                        lo, hi, classes.count + 1, bonds.pairs, bonds.stiffness, bonds.rest_length,
                        velocities=velocities, title=f"demspec bonded specimen (alpha {p['overlap_factor_alpha']})",
                        bond_model=p["bond_model"], material=p["bond_material"])
    write_bonds_csv(bonds, out / "bonds.csv")
    if (remove or carved is not None) and p["engine"] == "lammps":
        _write_rest_dump(out / "rest.dump", int(frame.timestep), positions, lo, hi)
    rundir.write_json(out / "fragmentation.json", report)
    return report


def _without_loose(bonds, held: np.ndarray):
    """The bonds between held particles, renumbered to the held particles' order (0-based)."""
    from demspec.generator.bonds import BondSet

    keep = held[bonds.pairs[:, 0]] & held[bonds.pairs[:, 1]]
    new_index = np.cumsum(held) - 1
    return BondSet(pairs=new_index[bonds.pairs[keep]], distance=bonds.distance[keep],
                   rest_length=bonds.rest_length[keep], stiffness=bonds.stiffness[keep])


def _write_rest_dump(path: Path, step: int, positions, lo, hi) -> None:
    """A LAMMPS dump of the bonding positions (ids 1..N): the rest state BPM reads in the compression deck."""
    lines = ["ITEM: TIMESTEP", str(step), "ITEM: NUMBER OF ATOMS", str(len(positions)), "ITEM: BOX BOUNDS ff ff ff"]
    lines += [f"{lo[k]!r} {hi[k]!r}" for k in range(3)] + ["ITEM: ATOMS id x y z"]
    lines += [f"{i + 1} {x!r} {y!r} {z!r}" for i, (x, y, z) in enumerate(np.asarray(positions, float).tolist())]
    path.write_text("\n".join(lines) + "\n")


def run_python_stage(ctx: RunContext, prep: Prepared) -> dict:
    start = time.monotonic()
    report = run_fragmentation(prep.meta["parameters"], ctx.stage_dir("compaction"), prep.workdir)
    ctx.log(f"fragmentation: {report['n_bonds']} bonds, Z {report['z_before']:.3f} -> {report['z_after']:.3f}, "
            f"bonds per particle {report['bonds_per_particle']['min']}..{report['bonds_per_particle']['max']}, "
            f"longest bond {report['longest_bond_m']:.4g} m")
    stored = report.get("stored_force_over_f_rc")
    if stored and stored["n_above_1"]:
        ov = report["overlap_at_bonding"]
        ctx.log(f"fragmentation: WARNING {stored['n_above_1']} of {report['n_bonds']} bonds hold compaction overlaps "
                f"whose contact force exceeds their tensile limit (F_0 / f_rc median {stored['median']:.3g}, max "
                f"{stored['max']:.3g}; overlap median {100 * ov['median_fraction']:.2g} % of R_i + R_j): a break "
                "releases it at once; compaction.unload = \"pressure\" lowers it (docs/breakage.md)")
    loose = report.get("loose") or {}
    if loose.get("n_loose"):
        where = ", ".join(f"{k} {v}" for k, v in (loose.get("where") or {}).items())
        ctx.log(f"fragmentation: {loose['n_loose']} loose particle(s) the bonds do not hold rigidly ({where}); "
                f"{loose['action']}")
    return {"wall_time_s": round(time.monotonic() - start, 3), "n_particles": int(report["n_particles"]),
            "n_bonds": report["n_bonds"], "engine": "python"}


def execute(ctx: RunContext, prep: Prepared) -> dict:
    """Run a prepared stage and write its stage.json into its folder (last); the record."""
    info = run_engine_stage(ctx, prep) if STAGE[prep.stage].is_engine else run_python_stage(ctx, prep)
    info = dict(info, stage=prep.stage, identity=prep.identity, inputs=prep.parts,
                made_in=str(ctx.run_dir.resolve()),
                finished_at=datetime.now(timezone.utc).isoformat(timespec="seconds"))
    rundir.write_json(prep.workdir / rundir.STAGE_JSON, info)
    return info


# ---- one stage, the whole run, the states ---------------------------------------------------------------------------

def begin(ctx: RunContext, stage: str) -> Path:
    partial = rundir.partial_dir(ctx.run_dir, stage)
    rundir.remove_path(partial)
    partial.mkdir(parents=True)
    return partial


def run_stage(ctx: RunContext, stage: str) -> dict:
    """Prepare `stage` in RUN_DIR/<stage>.partial/, then skip it (same identity done), link it from the store
    (ctx.stage_store holds that identity) or run it and put it in place."""
    partial = begin(ctx, stage)
    prep = PREPARE[stage](ctx, partial)
    ident = prep.identity
    record = rundir.read_stage_record(ctx.run_dir, stage)
    if record is not None and record.get("identity") == ident:
        rundir.remove_path(partial)
        ctx.log(f"{stage}: already complete with the same inputs, skipped")
        return {"skipped": True, "identity": ident}
    if record is not None:
        ctx.log(f"{stage}: inputs changed ({', '.join(rundir.changed_parts(record.get('inputs'), prep.parts))}), "
                "running it again")
    if ctx.stage_store is None:
        info = execute(ctx, prep)
        rundir.place(ctx.run_dir, stage, partial, link=False)
        return info
    store = ctx.stage_store
    entry = rundir.store_entry(store, stage, ident)
    with rundir.Lock(rundir.store_lock(store, stage, ident), f"stage {stage} {ident[:12]} of the store {store}",
                     wait=True, log=ctx.log):
        if rundir.entry_complete(entry, ident):
            rundir.remove_path(partial)
            rundir.place(ctx.run_dir, stage, entry, link=True)
            ctx.log(f"{stage}: reused from the stage store ({entry}), skipped")
            return {"skipped": True, "identity": ident, "reused": str(entry)}
        info = execute(ctx, prep)
        rundir.remove_path(entry)                 # an incomplete entry of a killed writer
        entry.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(partial), str(entry))
        rundir.place(ctx.run_dir, stage, entry, link=True)
        return info


def run_stages(ctx: RunContext, stages=STAGES) -> dict:
    """Run the chosen stages in order (see the module docstring); completed stages with unchanged inputs are
    skipped. Holds the run directory's lock throughout."""
    unknown = [s for s in stages if s not in STAGES]
    if unknown:
        raise StageError(f"{unknown[0]}: not a stage (stages: {', '.join(STAGES)})")
    own = stages_for(ctx.scenario)                   # the specimen stages and the test kind's loading stage(s)
    if tuple(stages) != STAGES:                      # "all" runs the scenario's own; a named one must be of them
        other = [s for s in stages if s not in own]
        if other:
            raise StageError(f"{other[0]}: not a stage of test.kind = {test_kind(ctx.scenario).name!r} "
                             f"(its stages: {', '.join(own)})")
    stages = [s for s in stages if s in own]
    results = {}
    with rundir.run_lock(ctx.run_dir, wait=ctx.wait_lock, log=ctx.log):
        last = max(own.index(s) for s in stages)
        states = None
        for stage in own[:last + 1]:
            if stage not in stages:
                states = states or stage_states(ctx.run_dir, ctx.scenario)
                if states[stage]["state"] != "done":
                    raise StageError(f"{stage}: not done with its current inputs ({states[stage]['detail']}); "
                                     f"run it first (--stages {stage},...)")
                continue
            states = None
            start = time.monotonic()
            results[stage] = run_stage(ctx, stage)
            ctx.timings[stage] = time.monotonic() - start
    return results


def current_identity(ctx: RunContext, stage: str) -> str | None:
    """The identity of `stage`'s current inputs (rendered into a temporary folder), or None while they do not exist
    (an upstream stage not complete, nothing generated)."""
    with tempfile.TemporaryDirectory(prefix=f"demspec-{stage}-") as scratch:
        try:
            return PREPARE[stage](ctx, Path(scratch)).identity
        except StageError:
            return None


def is_done(ctx: RunContext, stage: str, identity: str) -> bool:
    """RUN_DIR/<stage>/stage.json records `identity`."""
    record = rundir.read_stage_record(ctx.run_dir, stage)
    return record is not None and record.get("identity") == identity


inputs_hash = current_identity          # the former name


def stage_states(run_dir: Path, scenario: dict | None = None, stage_store: Path | None = None) -> dict[str, dict]:
    """{stage: {stage, kind, state, identity, recorded, source, in_store, partial, detail}} (module docstring).
    Read-only: each stage is rendered into a temporary folder to compute the identity of its current inputs."""
    run_dir = Path(run_dir)
    if scenario is None:
        from demspec.generator.scenario import load_scenario

        scenario = load_scenario(run_dir / rundir.SCENARIO)
    ctx = RunContext(run_dir=run_dir, scenario=scenario, progress=False, log=lambda _: None, stage_store=stage_store)
    states: dict[str, dict] = {}
    for stage in stages_for(scenario):               # the scenario's test kind's stages (demspec.pipeline)
        record = rundir.read_stage_record(run_dir, stage)
        row = {"stage": stage, "kind": STAGE[stage].kind, "identity": None,
               "recorded": record.get("identity") if record else None, "source": rundir.stage_source(run_dir, stage),
               "in_store": False, "partial": rundir.partial_dir(run_dir, stage).is_dir(), "detail": ""}
        blocked = [up for up in UPSTREAM[stage] if states[up]["state"] != "done"]
        if blocked:
            row["state"] = "changed" if record else "waiting"
            row["detail"] = f"waits for {', '.join(blocked)}"
        else:
            with tempfile.TemporaryDirectory(prefix=f"demspec-{stage}-") as scratch:
                try:
                    prep = PREPARE[stage](ctx, Path(scratch))
                except StageError as exc:
                    prep, row["detail"] = None, str(exc)
            if prep is None:
                row["state"] = "changed" if record else "waiting"
            else:
                row["identity"] = prep.identity
                if stage_store is not None:
                    row["in_store"] = rundir.entry_complete(rundir.store_entry(stage_store, stage, prep.identity),
                                                            prep.identity)
                if record is None:
                    row["state"] = "ready"
                    row["detail"] = "in the store" if row["in_store"] else "not run"
                elif record.get("identity") == prep.identity:
                    row["state"] = "done"
                    row["detail"] = f"finished {record.get('finished_at', '?')}"
                else:
                    row["state"] = "changed"
                    row["detail"] = "inputs changed: " + ", ".join(rundir.changed_parts(record.get("inputs"),
                                                                                        prep.parts))
        states[stage] = row
    return states
