"""Speed: the preset's formula helpers against hand values, its resolution on the paper decks, engine.ranks = "auto",
and one real-engine run of decks/tiny.toml with speed.preset = "fast" against the scenario's own rates."""
from __future__ import annotations

import json
import math
import tomllib

import numpy as np
import pandas as pd
import pytest

from conftest import DECKS, demspec
from demspec.generator import estimates, physics, speed
from demspec.generator.scenario import ScenarioError, dumps_scenario, load_scenario, validate
from demspec.runner.engine import engine_command, resolve_ranks


# ---- formula helpers ------------------------------------------------------------------------------------------------

def test_inertial_number_hand_value_and_inverse():
    # I = eps_dot d sqrt(rho/p): 0.5 1/s, d = 4.8 mm, rho 2300, p = 2.3 MPa -> 0.5 * 4.8e-3 * sqrt(1e-3)
    assert physics.inertial_number(0.5, 4.8e-3, 2300.0, 2.3e6) == pytest.approx(0.5 * 4.8e-3 * math.sqrt(1e-3), rel=1e-12)
    rate = physics.strain_rate_for_inertial_number(1e-3, 4.8e-3, 2300.0, 2.3e6)
    assert physics.inertial_number(rate, 4.8e-3, 2300.0, 2.3e6) == pytest.approx(1e-3, rel=1e-12)


def test_stiffness_level_pressure_hand_value():
    # kappa = k_n / (d p): k_n = 1e7 N/m, d = 5 mm, kappa = 1000 -> p = 2 MPa
    assert physics.stiffness_level_pressure(1e7, 5e-3, 1e3) == pytest.approx(2e6, rel=1e-12)


def test_wall_strain_rate_both_walls():
    # two walls 40 mm apart, each at 0.01 m/s inwards: 0.5 1/s
    assert physics.wall_strain_rate(0.01, 0.04) == pytest.approx(0.5, rel=1e-12)


def test_mean_radius_of_each_packing_kind():
    poly = load_scenario(DECKS / "poly.toml")
    assert estimates.mean_radius(poly) == pytest.approx((0.918e-3 + 3.925e-3) / 2, rel=1e-12)
    assert estimates.mean_radius(load_scenario(DECKS / "tiny.toml")) == pytest.approx(1.9e-3, rel=1e-12)


# ---- the preset on the paper decks ----------------------------------------------------------------------------------

@pytest.mark.parametrize("deck", ["poly.toml", "mono.toml", "tiny.toml"])
def test_fast_preset_meets_its_criteria_and_keeps_the_loading_path(deck):
    paper = load_scenario(DECKS / deck)
    fast = load_scenario(DECKS / deck, ["speed.preset=fast"])
    res = fast["speed_resolution"]["fast"]
    sp, m, box = fast["speed"], fast["material"], fast["box"]
    d, p_ref = 2 * estimates.mean_radius(fast), speed.reference_pressure(fast)
    # the fastest axis moves at the inertial-number bound
    rate = max(physics.wall_strain_rate(v, box[a]) for a, v in zip("xyz", fast["compaction"]["wall_velocity"]))
    assert physics.inertial_number(rate, d, m["density"], p_ref) == pytest.approx(sp["inertial_number_max"], rel=1e-9)
    # one factor for all axes, and the same wall travel as the scenario's own rates
    ratio = np.array(fast["compaction"]["wall_velocity"]) / np.array(paper["compaction"]["wall_velocity"])
    assert np.allclose(ratio, res["compaction_speed_factor"], rtol=1e-12)
    travel_paper = np.array(paper["compaction"]["wall_velocity"]) * paper["compaction"]["time"]
    travel_fast = np.array(fast["compaction"]["wall_velocity"]) * fast["compaction"]["time"]
    assert np.allclose(travel_fast, travel_paper, rtol=1e-12)
    # dt is the chosen fraction of the critical step, and below it
    crit = physics.scenario_critical_time_step(fast, estimates.smallest_radius(fast))
    assert estimates.stage_time_step(fast) == pytest.approx(sp["dt_fraction"] * crit, rel=1e-12)
    assert estimates.stage_time_step(fast) < crit
    # the paper preset changes nothing
    assert paper["speed_resolution"] == {"preset": "paper"}
    assert paper["timestep"]["dt"] == 0.0


def test_fast_dt_halves_its_bound_when_contacts_are_kept():
    # bonds and contacts in parallel: twice the spring on a pair, critical step / sqrt(2)
    exclude = load_scenario(DECKS / "poly.toml", ["speed.preset=fast"])
    keep = load_scenario(DECKS / "poly.toml", ["speed.preset=fast", "fragmentation.contacts='keep'"])
    assert estimates.stage_time_step(keep) == pytest.approx(estimates.stage_time_step(exclude) / math.sqrt(2), rel=1e-12)


def test_fast_preset_on_poly_is_what_the_convergence_study_verified():
    """The criteria resolve on the paper's poly deck to walls ~x10 and beta ~5 (dt 0.3 of the critical step): the
    fast rows of bench/studies/convergence-*.sweep.toml that met the preset's bounds
    (docs/results/2026-12-15-convergence.md)."""
    fast = load_scenario(DECKS / "poly.toml", ["speed.preset=fast"])
    res = fast["speed_resolution"]["fast"]
    assert 8 < res["compaction_speed_factor"] < 13
    paper_dt = estimates.stage_time_step(load_scenario(DECKS / "poly.toml"))
    beta_equivalent = 20 * paper_dt / res["dt_s"]
    assert 4.5 < beta_equivalent < 6


def test_resolved_scenario_file_resolves_to_the_same_numbers(tmp_path):
    """scenario.toml keeps the scenario's own values: reading it back gives the same text and the same numbers."""
    fast = load_scenario(DECKS / "poly.toml", ["speed.preset=fast"])
    text = dumps_scenario(fast)
    again = validate(tomllib.loads(text))
    assert dumps_scenario(again) == text
    assert again["compaction"] == fast["compaction"] and again["timestep"] == fast["timestep"]
    assert tomllib.loads(text)["compaction"]["wall_velocity"] == [0.01, 0.01, 0.01]


@pytest.mark.parametrize("override, key", [("speed.preset=turbo", "speed.preset"),
                                           ("speed.dt_fraction=0.9", "speed.dt_fraction"),
                                           ("speed.inertial_number_max=0", "speed.inertial_number_max"),
                                           ("engine.ranks=0", "engine.ranks"),
                                           ("engine.ranks=many", "engine.ranks")])
def test_bad_speed_and_ranks_values_name_the_key(override, key):
    with pytest.raises(ScenarioError) as err:
        load_scenario(DECKS / "poly.toml", [override])
    assert str(err.value).startswith(key)


def test_bad_preset_on_the_command_line_exits_2_and_writes_nothing(tmp_path):
    proc = demspec("generate", DECKS / "tiny.toml", "--set", "speed.preset=turbo", "-o", tmp_path / "run")
    assert proc.returncode == 2
    assert "speed.preset" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


# ---- engine.ranks = "auto" ------------------------------------------------------------------------------------------

def test_ranks_auto_reads_slurm_then_the_cores():
    assert resolve_ranks(3) == 3
    assert resolve_ranks("auto", {"SLURM_NTASKS": "8", "SLURM_CPUS_ON_NODE": "32"}) == 8
    assert resolve_ranks("auto", {"SLURM_CPUS_ON_NODE": "4(x2)"}) == 4
    import os
    assert resolve_ranks("auto", {}) == len(os.sched_getaffinity(0))
    assert load_scenario(DECKS / "poly.toml", ["engine.ranks=auto"])["engine"]["ranks"] == "auto"


def test_ranks_auto_command_line():
    engine = {"name": "liggghts", "executable": "liggghts", "mpi_launcher": "mpirun", "ranks": "auto"}
    command = engine_command(engine, "in.x")
    import os
    n = len(os.sched_getaffinity(0))
    if n > 1:
        assert command[command.index("-n") + 1] == str(n)
    else:
        assert "-n" not in command


# ---- the preset in the real engine -----------------------------------------------------------------------------------

@pytest.mark.engine
@pytest.mark.slow
def test_fast_preset_on_tiny_in_liggghts(liggghts, tmp_path):
    """decks/tiny.toml with speed.preset = fast, all stages in LIGGGHTS, against the scenario's own rates.

    tiny's own walls (0.2 m/s, I = 2.4e-3) are above the bound, so fast moves them at 0.41x, with dt 1.9x Eq. (14)'s.
    The walls end where the scenario's own run ends them (same travel), the deck and stage.json name the preset,
    and E stays within 2 % of the scenario's own rates (measured 2026-12-14: 2.351 vs 2.344 GPa, 0.3 %)."""
    runs = {}
    for preset in ("paper", "fast"):
        run = tmp_path / preset
        demspec("run", DECKS / "tiny.toml", "--set", f"speed.preset={preset}", "--set", "engine.ranks=1", "-o", run,
                "--no-progress", check=True)
        runs[preset] = run
    fast, paper = runs["fast"], runs["paper"]
    deck = (fast / "compaction" / "in.compaction").read_text()
    assert "#   speed preset        fast" in deck
    info = json.loads((fast / "compaction" / "stage.json").read_text())
    assert info["speed_preset"] == "fast" and info["ranks"] == 1
    s = load_scenario(fast / "scenario.toml")
    assert info["dt_s"] == pytest.approx(s["speed_resolution"]["fast"]["dt_s"], rel=1e-12)
    tf = pd.read_csv(fast / "compaction" / "thermo.csv")
    tp = pd.read_csv(paper / "compaction" / "thermo.csv")
    for w in ("xlo", "xhi", "zlo", "zhi"):
        col = f"wall_{w}_position_m"
        assert tf[col].iloc[-1] == pytest.approx(tp[col].iloc[-1], abs=1e-3 * 1.9e-3)  # within 0.1 % of a radius
    e_fast = json.loads((fast / "summary.json").read_text())["E_macro_Pa"]
    e_paper = json.loads((paper / "summary.json").read_text())["E_macro_Pa"]
    assert e_fast == pytest.approx(e_paper, rel=0.02)
    assert "speed preset: fast" in (fast / "report.md").read_text()


def test_auto_ranks_pay_for_the_stage_size_and_keep_an_explicit_count_and_the_slurm_allocation():
    from demspec.runner.engine import RANK_CROSSOVER, stage_ranks

    per = RANK_CROSSOVER[("liggghts", "granular")]
    auto = {"name": "liggghts", "ranks": "auto", "ranks_cap": 2}
    assert stage_ranks(auto, "compaction", 200, environ={})[0] == 1                 # tiny: one rank
    assert stage_ranks(auto, "compaction", per - 1, environ={})[0] == 1
    assert stage_ranks(auto, "compaction", 2 * per, environ={}, busy=0)[0] == 2
    assert stage_ranks(auto, "compaction", 100 * per, environ={}, busy=0)[0] == 2   # never more than the cores
    assert stage_ranks(auto, "compaction", 100 * per, environ={}, busy=1)[0] == 1   # a core another process uses
    assert stage_ranks(dict(auto, ranks_cap=1), "compaction", 100 * per, environ={}, busy=0)[0] == 1  # sweep share
    assert stage_ranks({"name": "lammps", "ranks": 3}, "compression", 10, environ={}) == (3, "engine.ranks")
    assert stage_ranks(auto, "stabilisation", 10, environ={"SLURM_NTASKS": "8"})[0] == 8
