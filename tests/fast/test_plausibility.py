"""Unit slips and targets physics rules out: one line naming the key, the value, the unit and the likely slip, exit
2, nothing written; `plausibility = "off"` lets the rare real case through (generator/plausibility.py). Errors about
a derived quantity name the key that was set, with the quantity as the reason."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from demspec.errors import ScenarioError
from demspec.generator import plausibility
from demspec.generator.scenario import dumps_scenario, load_scenario, scenario_hash

ROOT = Path(__file__).resolve().parents[2]
TINY, MONO, POLY = (ROOT / "decks" / f"{n}.toml" for n in ("tiny", "mono", "poly"))

# (deck, --set, key named, words of the unit and slip): the classes are units off by 1e3, 1e6, 1e9
SLIPS = [
    (MONO, ["box.x=20"], "box.x = 20.0", ["m", "mm meant"]),                           # 20 mm typed as m: 1e3
    (MONO, ["box.z=160", "box.x=40", "box.y=40"], "box.x = 40.0", ["mm meant"]),
    (MONO, ["box.x=0.5", "box.y=0.5"], "box.y = 0.5", ["initial packing density", "below 0.05"]),
    (MONO, ["material.youngs_modulus=13"], "material.youngs_modulus = 13.0", ["Pa", "GPa meant"]),   # 1e9
    (MONO, ["material.youngs_modulus=13e12"], "material.youngs_modulus", ["Pa", "diamond"]),
    (MONO, ["material.density=2.3"], "material.density = 2.3", ["kg/m^3", "g/cm^3 meant"]),       # 1e3
    (TINY, ["compaction.wall_velocity=[10,10,10]"], "compaction.wall_velocity", ["m/s", "mm/s meant"]),
    (TINY, ["compression.wall_velocity=100"], "compression.wall_velocity = 100.0", ["m/s", "mm/s meant"]),
    (MONO, ["packing.radius=1.9"], "packing.radius = 1.9", ["metres", "mm meant"]),
    (POLY, ["packing.radius_min=0.918", "packing.radius_max=3.925"], "packing.radius_max", ["mm meant"]),
    (MONO, ["compaction.time=237"], "compaction.time = 237.0", ["s", "ms meant"]),
    (TINY, ["fragmentation.stabilisation_time=60"], "fragmentation.stabilisation_time", ["ms meant"]),
    (TINY, ["material.friction=30"], "material.friction = 30.0", ["degrees"]),
    (TINY, ["gravity.acceleration=[0,0,-9810]"], "gravity.acceleration", ["m/s^2", "mm/s^2"]),
    (TINY, ["timestep.dt=0.295e-12"], "timestep.dt", ["us meant"]),
    (TINY, ["compaction.stop='pressure'", "compaction.max_time=0.01", "compaction.target_pressure=5"],
     "compaction.target_pressure = 5.0", ["Pa", "MPa meant"]),
    (TINY, ["compaction.stop='pressure'", "compaction.max_time=0.01", "compaction.target_pressure=5e9"],
     "compaction.target_pressure", ["E/10"]),
]


@pytest.mark.parametrize("deck,sets,key,words", SLIPS, ids=[" ".join(c[1]) for c in SLIPS])
def test_unit_slip_is_refused_naming_key_value_unit_and_slip(deck, sets, key, words):
    with pytest.raises(ScenarioError) as err:
        load_scenario(deck, sets)
    text = str(err.value)
    assert text.startswith(key), text
    assert all(w in text for w in words), text
    assert 'plausibility = "off"' in text and "\n" not in text


@pytest.mark.parametrize("deck,sets", [(d, s) for d, s, _, _ in SLIPS if "E/10" not in _[-1] if "diamond" not in _],
                         ids=lambda x: x if isinstance(x, str) else None)
def test_the_override_lets_the_rare_real_case_through(deck, sets):
    """A slip passes with plausibility = "off" unless a resource limit or the physics still refuses it."""
    try:
        s = load_scenario(deck, sets + ["plausibility=off"])
    except ScenarioError as exc:
        assert 'plausibility = "off"' not in str(exc), exc      # refused by another rule, not by plausibility
    else:
        assert s["plausibility"] == "off"
        assert 'plausibility = "off"' in dumps_scenario(s)      # recorded, so the run directory reloads the same


def test_the_default_changes_no_scenario_text_nor_hash():
    s = load_scenario(TINY)
    assert s["plausibility"] == "check" and "plausibility" not in dumps_scenario(s)
    assert scenario_hash(s) == scenario_hash(load_scenario(TINY, ["plausibility='check'"]))
    with pytest.raises(ScenarioError, match=r"^plausibility = 'no': must be one of 'check', 'off'"):
        load_scenario(TINY, ["plausibility=no"])


@pytest.mark.parametrize("deck,target,limit", [(MONO, 0.75, "0.7405"), (TINY, 0.8, "0.7405"), (POLY, 0.95, "0.933")])
def test_a_compaction_target_density_spheres_cannot_reach_is_refused_even_with_the_override(deck, target, limit):
    sets = ["compaction.stop='density'", f"compaction.target_density={target}"]
    for extra in ([], ["plausibility=off"]):
        with pytest.raises(ScenarioError) as err:
            load_scenario(deck, sets + extra)
        assert str(err.value).startswith(f"compaction.target_density = {target}") and limit in str(err.value)


def test_a_compaction_target_density_met_at_the_start_is_refused():
    with pytest.raises(ScenarioError, match=r"^compaction\.target_density = 0\.3: is already met at the start"):
        load_scenario(MONO, ["compaction.stop='density'", "compaction.target_density=0.3", "plausibility=off"])


def test_reachable_compaction_targets_pass():
    assert load_scenario(MONO, ["compaction.stop='density'", "compaction.target_density=0.7"])
    assert plausibility.PACKING_LIMIT_MONO == pytest.approx(0.74048, abs=1e-5)
    assert plausibility.PACKING_LIMIT_POLY == pytest.approx(1 - (1 - 0.74048) ** 2, abs=1e-5)


def test_every_paper_deck_is_plausible():
    for deck in sorted((ROOT / "decks").glob("*.toml")):
        if deck.name.endswith(".sweep.toml") or deck.name.startswith("cluster-"):
            continue
        assert load_scenario(deck)["plausibility"] == "check"


# derived quantities name the key that was set (here with the override, so that the limit is what refuses)
@pytest.mark.parametrize("sets,key,reason", [
    (["box.x=160"], "box.x = 160.0", "particles (packing.target_density = 0.52"),
    (["box.z=160"], "box.z = 160.0", "GiB"),
    (["box.z=160"], "box.z = 160.0", "output.dump_interval = 50000"),
])
def test_a_derived_limit_names_the_key_that_was_set(sets, key, reason):
    with pytest.raises(ScenarioError) as err:
        load_scenario(POLY, sets + ["plausibility=off"])
    assert str(err.value).startswith(key) and reason in str(err.value), err.value


def test_a_derived_limit_names_the_last_key_set_among_its_inputs():
    with pytest.raises(ScenarioError, match=r"^output\.dump_interval = 1: the stabilisation would dump"):
        load_scenario(TINY, ["fragmentation.stabilisation_time=1", "output.dump_interval=1"])
    with pytest.raises(ScenarioError, match=r"^fragmentation\.stabilisation_time = 1\.0: the stabilisation would dump"):
        load_scenario(TINY, ["output.dump_interval=1", "fragmentation.stabilisation_time=1"])


@pytest.mark.slow
@pytest.mark.parametrize("command", ["info", "generate"])
def test_the_command_refuses_a_slip_in_one_line_exit_2_nothing_written(tmp_path, command):
    out = tmp_path / "run"
    args = [sys.executable, "-m", "demspec.cli", command, str(MONO), "--set", "material.youngs_modulus=13"]
    if command == "generate":
        args += ["-o", str(out)]
    proc = subprocess.run(args, capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "material.youngs_modulus = 13.0" in proc.stderr and "GPa" in proc.stderr
    assert not out.exists() and list(tmp_path.iterdir()) == []
