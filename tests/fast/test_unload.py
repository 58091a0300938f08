"""Unloading the compacted packing before bonding (compaction.unload): keys, bad input, the deck lines in both
engines, and the overlap diagnostic of the bonds (no engine)."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import DECKS
from demspec.generator.bonds import BondSet, overlap_at_bonding, stored_force_over_strength
from demspec.generator.generate import generate
from demspec.generator.scenario import load_scenario
from tests.support.refusal import assert_generate_refused

UNLOAD = ["compaction.unload='pressure'", "compaction.unload_pressure=1e5"]

BAD = [
    (["compaction.unload='pressure'"],
     "compaction.unload_pressure = 0.0: must be > 0 Pa when compaction.unload = 'pressure'"),
    (["compaction.unload='pressure'", "compaction.unload_pressure=-5"], "compaction.unload_pressure = -5.0: must be >= 0"),
    (["compaction.unload='servo'"], "compaction.unload = 'servo': must be one of 'none', 'pressure'"),
    (["compaction.unload='pressure'", "compaction.unload_pressure=1e12"], "compaction.unload_pressure = 1000000000000.0: above E/10"),
    (["compaction.stop='pressure'", "compaction.target_pressure=1e6", "compaction.max_time=0.1",
      "compaction.unload='pressure'", "compaction.unload_pressure=2e6"],
     "compaction.unload_pressure = 2000000.0: must be below compaction.target_pressure = 1e+06 Pa"),
]


@pytest.mark.parametrize("overrides,message", BAD, ids=[b[1][:45] for b in BAD])
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, overrides, message):
    assert_generate_refused(tmp_path, overrides, message)



def test_default_is_none():
    s = load_scenario(DECKS / "tiny.toml")
    assert s["compaction"]["unload"] == "none" and s["compaction"]["unload_pressure"] == 0.0


def _deck(overrides, engine, tmp_path):
    s = load_scenario(DECKS / "tiny.toml", [f"engine.name='{engine}'"] + overrides)
    out = tmp_path / f"{engine}-{len(overrides)}"
    generate(s, out)
    return next(out.rglob("in.compaction")).read_text()


@pytest.mark.parametrize("engine", ["lammps", "liggghts"])
def test_unload_block_in_both_engines(tmp_path, engine):
    plain = _deck([], engine, tmp_path)
    assert "unload_loop" not in plain
    text = _deck(UNLOAD, engine, tmp_path)
    assert 'if "${wall_pressure_Pa} <= 100000 || ${step_now} >= ${unload_cap}" then "jump SELF unload_done"' in text
    # the mean over the six walls, each |F| / its current area
    line = next(l for l in text.splitlines() if l.startswith("variable wall_pressure_Pa"))
    assert line.count("abs(v_wall_") == 6 and line.endswith("/6")
    # the walls retrace their paths: position p0 + v (2 t_c - t), then stop at t_u
    assert "*(2*v_t_compacted_s-time)" in text and "*(2*v_t_compacted_s-v_t_unloaded_s)" in text
    if engine == "liggghts":
        assert "unfix           move_zhi" in text and "fix unload_zhi all move/mesh mesh wall_zhi linear" in text
    # unloading comes after the compaction and before the state the fragmentation bonds
    assert text.index("label unload_done") < text.index("write_dump")


def test_overlap_at_bonding_two_pairs():
    r = np.array([1e-3, 1e-3, 2e-3])
    # pair 0-1 overlaps by 0.1 mm, pair 1-2 has a gap
    bonds = BondSet(pairs=np.array([[0, 1], [1, 2]]), distance=np.array([1.9e-3, 3.2e-3]),
                    rest_length=np.array([1.9e-3, 3.2e-3]), stiffness=np.array([1e7, 2e7]))
    ov = overlap_at_bonding(bonds, r)
    assert ov["n"] == 1
    assert ov["max_fraction"] == pytest.approx(0.1e-3 / 2e-3)
    assert ov["max_force_N"] == pytest.approx(1e7 * 0.1e-3)       # F_0 = k_n delta_0 = 1000 N
    q = stored_force_over_strength(bonds, r, 1e6, 2e6, 0.5)
    f_rc = 1e6 * np.pi * (0.5e-3) ** 2                             # sigma_t pi (lambda min R)^2
    assert q["max"] == pytest.approx(1000.0 / f_rc) and q["n_above_1"] == 1
