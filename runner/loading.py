"""The loading stages' preparers (compression, tension, confined, brazilian): each renders what its stage consumes
into the stage's partial folder (specimen.data from the stabilised state with its bonds, the wall meshes, the deck)
and returns the stage's Prepared record. The registry of every stage's preparer is runner.stages.PREPARE; the shared
bookkeeping (identity parts, the fragmentation's reports) is runner.stages', imported when a preparer runs (so
that importing either module never needs the other half-initialised).
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from demspec.errors import StageError
from demspec.runner import rundir

if TYPE_CHECKING:
    from demspec.runner.stages import Prepared, RunContext


def _loading_inputs(ctx: RunContext, stage: str, workdir: Path, walls_push: bool = True) -> dict:
    """What a loading stage reads, written into workdir: specimen.data (the stabilised state with the bonds), and
    the arguments of its deck function (classes, radii, body extent, rest state).

    The end walls (or grips) start from the HELD body's ends: a loose particle sticking out (generator.loose) would
    take the walls' first strain and leave the body unloaded. With walls that push (walls_push: compression,
    confined, brazilian; not the grips of the tension) a loose particle reaching beyond the held body where a wall
    starts is left out of the stage with its bonds (generator.loose.protruding; stage.json "left_out_ids"): the
    wall would start inside it. The others keep their ids (atom_modify map array)."""
    from demspec.runner import stages as s
    from demspec.generator.datafile import write_specimen_data
    from demspec.generator.generate import box_bounds
    from demspec.generator.loose import protruding

    s._upstream_parts(ctx, stage)
    frame = s.final_state(ctx.stage_dir("stabilisation"))
    positions, radii = frame.positions(), np.asarray(frame["radius"], float)
    bonds = pd.read_csv(s.require(ctx.stage_dir("fragmentation") / "bonds.csv", "bonds"))
    m = ctx.scenario["material"]
    classes = s._classes(ctx.scenario["timestep"]["size_class_tolerance"], radii)
    velocities = np.column_stack([frame[c] for c in ("vx", "vy", "vz", "omegax", "omegay", "omegaz")])
    lo, hi = box_bounds(ctx.scenario)
    pairs = bonds[["i_id", "j_id"]].to_numpy() - 1
    ids = np.asarray(frame.ids, dtype=np.int64)
    loose = s.loose_ids(ctx)
    body = ~np.isin(ids, np.asarray(loose, dtype=np.int64))
    r_body = radii[body]
    body_lo, body_hi = (positions[body] - r_body[:, None]).min(axis=0), (positions[body] + r_body[:, None]).max(axis=0)
    axes = "".join(sorted({w[0] for w in rundir.STAGE_WALLS[stage]})) if walls_push else ""
    out = protruding(positions, radii, np.flatnonzero(~body), body_lo, body_hi, axes) if axes else np.empty(0, int)
    keep = np.ones(len(radii), bool)
    keep[out] = False
    row = np.cumsum(keep) - 1                                   # old row -> new row
    kept_bonds = keep[pairs[:, 0]] & keep[pairs[:, 1]]
    write_specimen_data(ctx.scenario["engine"]["name"], workdir / "specimen.data", positions[keep], radii[keep],
                        classes.assign(radii)[keep], m["density"], lo, hi, classes.count + 1,
                        row[pairs[kept_bonds]], bonds["stiffness_N_per_m"].to_numpy()[kept_bonds],
                        bonds["rest_length_m"].to_numpy()[kept_bonds], velocities=velocities[keep],
                        title="demspec stabilised specimen", bond_model=ctx.scenario["fragmentation"]["bond_model"],
                        material=s.bond_material(ctx.scenario), ids=ids[keep] if out.size else None)
    rest_state = None
    if ctx.scenario["engine"]["name"] == "lammps":
        # BPM takes r0 from the first force computation: the deck loads the bonding positions for it
        rest_state = {"dump": "../fragmentation/rest.dump" if s.removed_ids(ctx) else "../compaction/final.dump",
                      "step": int(s.final_state(ctx.stage_dir("compaction")).timestep)}
    left_out = [int(i) for i in ids[out]]
    n_bonds, longest = s._bonded_inputs(ctx)
    return {"classes": classes, "radii": radii[keep], "n_bonds": n_bonds - int(np.count_nonzero(~kept_bonds)),
            "longest": longest, "rest_state": rest_state, "body_lo": body_lo, "body_hi": body_hi,
            "loose_ids": [i for i in loose if i not in set(left_out)], "left_out_ids": left_out}


def prepare_compression(ctx: RunContext, workdir: Path) -> Prepared:
    """specimen.data (the stabilised state with the bonds), the two end-wall meshes and in.compression."""
    from demspec.runner import stages as s
    from demspec.generator.decks import compression_deck

    a = _loading_inputs(ctx, "compression", workdir)
    deck_ctx = compression_deck(ctx.scenario, a["classes"], a["radii"], workdir / "in.compression", "specimen.data",
                                a["n_bonds"], a["longest"], a["body_lo"], a["body_hi"], "meshes",
                                rest_state=a["rest_state"], loose_ids=a["loose_ids"])
    return s.Prepared("compression", workdir, s._engine_parts(ctx, "compression", workdir),
                      s._meta(deck_ctx, a["left_out_ids"]))


def prepare_tension(ctx: RunContext, workdir: Path) -> Prepared:
    """specimen.data (the stabilised state with the bonds) and in.tension (grips: the end layers)."""
    from demspec.runner import stages as s
    from demspec.generator.decks import tension_deck

    a = _loading_inputs(ctx, "tension", workdir, walls_push=False)
    try:
        deck_ctx = tension_deck(ctx.scenario, a["classes"], a["radii"], workdir / "in.tension", "specimen.data",
                                a["n_bonds"], a["longest"], a["body_lo"], a["body_hi"], rest_state=a["rest_state"])
    except ValueError as exc:
        raise StageError(f"tension: {exc}") from None
    return s.Prepared("tension", workdir, s._engine_parts(ctx, "tension", workdir), s._meta(deck_ctx))


def prepare_confined(ctx: RunContext, workdir: Path) -> Prepared:
    """specimen.data, the six wall meshes and in.confined (generator/confined.py: servo-held side walls)."""
    from demspec.runner import stages as s
    from demspec.generator.confined import confined_deck

    from demspec.generator.servo import network_modulus

    a = _loading_inputs(ctx, "confined", workdir)
    frame = s.final_state(ctx.stage_dir("stabilisation"))
    position = dict(zip(np.asarray(frame.ids, dtype=np.int64).tolist(), frame.positions()))
    bonds = pd.read_csv(ctx.stage_dir("fragmentation") / "bonds.csv")
    held = [n for n, (i, j) in enumerate(zip(bonds["i_id"], bonds["j_id"])) if i in position and j in position]
    delta = np.array([position[bonds["i_id"][n]] - position[bonds["j_id"][n]] for n in held]).reshape(-1, 3)
    volume = float(np.prod(np.asarray(a["body_hi"]) - np.asarray(a["body_lo"])))
    try:
        deck_ctx = confined_deck(ctx.scenario, a["classes"], a["radii"], workdir / "in.confined", "specimen.data",
                                 a["n_bonds"], a["longest"], a["body_lo"], a["body_hi"], "meshes",
                                 rest_state=a["rest_state"], loose_ids=a["loose_ids"],
                                 network_moduli=network_modulus(delta, bonds["stiffness_N_per_m"].to_numpy()[held],
                                                                volume))
    except ValueError as exc:
        raise StageError(f"confined: {exc}") from None
    return s.Prepared("confined", workdir, s._engine_parts(ctx, "confined", workdir),
                      s._meta(deck_ctx, a["left_out_ids"]))


def prepare_brazilian(ctx: RunContext, workdir: Path) -> Prepared:
    """specimen.data (the stabilised disc with its bonds), the two end-wall meshes and in.brazilian (the walls
    load the disc across its diameter along z: generator.brazilian)."""
    from demspec.runner import stages as s
    from demspec.generator import shapes
    from demspec.generator.brazilian import brazilian_deck, crossing_bonds, jaw_ids

    a = _loading_inputs(ctx, "brazilian", workdir)
    # the bonds that cross the loaded diameter (the plane x = the disc's centre) arm the post-peak stop
    frame = s.final_state(ctx.stage_dir("stabilisation"))
    row = {int(i): n for n, i in enumerate(np.asarray(frame.ids, dtype=np.int64))}
    bonds = pd.read_csv(ctx.stage_dir("fragmentation") / "bonds.csv")
    pairs = [(row[int(i)], row[int(j)]) for i, j in zip(bonds["i_id"], bonds["j_id"]) if int(i) in row and int(j) in row]
    centre = shapes.box_centre(ctx.scenario["box"])
    n_crossing = crossing_bonds(frame.positions(), pairs, centre[0])
    jaws = jaw_ids(frame.ids, frame.positions(), frame["radius"], centre, shapes.specimen(ctx.scenario)["diameter"],
                   float(ctx.scenario["compression"]["jaw_angle"]), exclude=a["loose_ids"])
    try:
        deck_ctx = brazilian_deck(ctx.scenario, a["classes"], a["radii"], workdir / "in.brazilian", "specimen.data",
                                  a["n_bonds"], a["longest"], a["body_lo"], a["body_hi"], "meshes",
                                  rest_state=a["rest_state"], loose_ids=a["loose_ids"], n_crossing=n_crossing,
                                  jaws=jaws)
    except ValueError as exc:
        raise StageError(f"brazilian: {exc}") from None
    return s.Prepared("brazilian", workdir, s._engine_parts(ctx, "brazilian", workdir),
                      s._meta(deck_ctx, a["left_out_ids"]))
