"""The stabilisation's stop rule (fragmentation.stabilisation_stop) and the held body's bounding box in its deck."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from demspec.generator import physics
from demspec.generator.decks import HELD_BBOX_COLUMNS, stabilisation_deck
from demspec.generator.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]


def _render(tmp_path, engine, overrides=(), **kw):
    s = load_scenario(ROOT / "decks" / "tiny.toml", [f"engine.name='{engine}'", *overrides])
    radii = np.full(64, 0.001)
    classes = physics.classes_for_radii(radii, s["timestep"]["size_class_tolerance"])
    deck = tmp_path / f"in.{engine}"
    ctx = stabilisation_deck(s, classes, radii, deck, "bonded.data", 150, 0.0022, **kw)
    return s, ctx, deck.read_text()


def test_the_bond_energy_scale_is_half_k_times_the_final_strain_stretch_squared():
    assert physics.bond_energy_scale([2e6, 4e6], [0.002, 0.001], 0.01) == pytest.approx(
        0.5 * (2e6 * (2e-5) ** 2 + 4e6 * (1e-5) ** 2))


@pytest.mark.parametrize("engine", ["liggghts", "lammps"])
def test_time_runs_the_whole_stage_and_settled_loops_until_the_kinetic_energy_is_low(tmp_path, engine):
    _, ctx, text = _render(tmp_path, engine)
    assert f"run             {ctx['steps']}\n" in text and "stabilisation_loop" not in text
    s, ctx, text = _render(tmp_path, engine, ["fragmentation.stabilisation_stop='settled'",
                                              "fragmentation.settled_fraction=0.01"], bond_energy_scale=2.5e-3)
    assert ctx["settled"]["threshold_J"] == pytest.approx(2.5e-5)
    assert 'if "${vibration_J} < 2.5e-05 || ${step_now} >= %d"' % ctx["steps"] in text
    assert f"run             {s['output']['thermo_interval']}\n" in text and "label stabilisation_done" in text
    with pytest.raises(ValueError):
        _render(tmp_path, engine, ["fragmentation.stabilisation_stop='settled'"])


@pytest.mark.parametrize("engine", ["liggghts", "lammps"])
def test_a_body_with_loose_particles_reports_the_held_bounding_box(tmp_path, engine):
    _, ctx, text = _render(tmp_path, engine)
    assert "group    loose" not in text and not set(HELD_BBOX_COLUMNS) & set(ctx["thermo_columns"])
    _, ctx, text = _render(tmp_path, engine, loose_ids=[3, 17])
    assert "group    loose id 3 17\ngroup    held subtract all loose" in text
    assert set(HELD_BBOX_COLUMNS) <= set(ctx["thermo_columns"])
    assert all(f"v_{c}" in text for c in HELD_BBOX_COLUMNS)


@pytest.mark.parametrize("engine", ["liggghts", "lammps"])
def test_the_compression_walls_load_the_held_body_and_its_box_is_reported(tmp_path, engine):
    from demspec.generator.decks import compression_deck

    s = load_scenario(ROOT / "decks" / "tiny.toml", [f"engine.name='{engine}'"])
    radii = np.full(64, 0.001)
    classes = physics.classes_for_radii(radii, s["timestep"]["size_class_tolerance"])
    rest = {"dump": "../compaction/final.dump", "step": 1} if engine == "lammps" else None
    texts = {}
    for loose in ((), (3, 17)):
        deck = tmp_path / f"in.{engine}.{len(loose)}"
        ctx = compression_deck(s, classes, radii, deck, "specimen.data", 150, 0.0022, [0, 0, 0], [0.01, 0.01, 0.02],
                               "meshes", rest_state=rest, loose_ids=loose)
        texts[len(loose)] = (ctx, deck.read_text())
    ctx, text = texts[0]
    assert "loose" not in text and not set(HELD_BBOX_COLUMNS) & set(ctx["thermo_columns"])
    ctx, text = texts[2]
    assert "group    loose id 3 17" in text and set(HELD_BBOX_COLUMNS) <= set(ctx["thermo_columns"])
    wall = "fix walls held wall/gran" if engine == "liggghts" else "wall_zlo_1 heldclass1 wall/gran/region"
    assert wall in text
