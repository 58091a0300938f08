"""Multi-target calibration (demspec.calibrate_multi) with LIGGGHTS on a small random packing (70 spheres, the
compaction and the fragmentation only: about two seconds of engine time per point): two keys to two targets,
verified on a new seed; a target outside what the interval gives, reported as unreachable with the key at its
bound. Tolerances: the targets are met within --tol (3 %); the verification on the new seed within 3 --tol (a
70-sphere packing's Z moves by a few per cent from one seed to the next)."""
from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from conftest import DECKS, demspec

RANDOM = ["box.x=0.012", "box.y=0.012", "box.z=0.024", "packing.kind=jiang", "packing.radius_min=0.0014",
          "packing.radius_max=0.0021", "packing.n_particles=0", "packing.target_density=0.45", "packing.n_layers=2"]
TOL = 0.03


@pytest.mark.slow
def test_two_keys_two_targets_verified_on_a_new_seed(tmp_path, liggghts):
    import demspec as api

    out = tmp_path / "cal"
    record = api.calibrate(DECKS / "tiny.toml",
                           vary={"fragmentation.overlap_factor_alpha": (1.0, 1.3), "compaction.time": (0.0015, 0.003)},
                           target={"Z_after_bonding": 6.0, "D_final": 0.56}, tol=TOL, out=out, set=RANDOM,
                           method="least-squares", budget=10, jobs=1, log=lambda m: None)
    assert record["converged"], record["reason"]
    assert record["evaluations"] <= 10 and record["runs"] == record["evaluations"] + 1   # + the verification
    for achieved, goal in zip(record["achieved"], (6.0, 0.56)):
        assert abs(achieved - goal) <= TOL * goal
    summary = json.loads((Path(record["run_dir"]) / "summary.json").read_text())
    assert [summary["Z_after_bonding"], summary["D_final"]] == record["achieved"]
    # the verification: the answer on a seed the search did not use, a run of its own
    v = record["verification"]
    assert v["seeds"] != record["seeds"] and not set(v["seeds"]) & set(record["seeds"])
    fresh = json.loads((Path(v["run_dir"]) / "summary.json").read_text())
    assert [fresh["Z_after_bonding"], fresh["D_final"]] == v["mean"]
    for got, goal in zip(v["mean"], (6.0, 0.56)):
        assert abs(got - goal) <= 3 * TOL * goal, v
    # sensitivities: Z moves with alpha (elasticity > 1), D_final with the compaction time, not with alpha
    e = record["sensitivities"]["elasticity"]
    assert e[0][0] > 1 and abs(e[1][1]) > 5 * abs(e[1][0]), e
    table = pd.read_csv(out / "calibration.csv")
    assert len(table) == record["evaluations"] and {"seeds", "Z_after_bonding_stderr", "phase"} <= set(table)
    for name in ("plots/calibration_metrics.png", "plots/calibration_residual.png", "report.html"):
        assert (out / name).is_file(), name
    assert not list(out.glob("*/stabilisation"))                 # only the stages the targets need
    # the same question again through the command: every evaluation from the run directories and the store
    sets = [a for s in RANDOM for a in ("--set", s)]
    same = ["--vary", "fragmentation.overlap_factor_alpha=1.0:1.3", "--vary", "compaction.time=0.0015:0.003",
            "--target", "Z_after_bonding=6.0", "--target", "D_final=0.56", "--tol", str(TOL),
            "--method", "least-squares", "--budget", "10", "--jobs", "1", "-o", out]
    answer = (out / "calibration.json").read_text()
    proc = demspec("calibrate", DECKS / "tiny.toml", *sets, *same, check=True)
    assert "need it" not in proc.stdout and "post:" not in proc.stdout, proc.stdout     # nothing ran
    assert json.loads((out / "calibration.json").read_text())["value"] == json.loads(answer)["value"]
    assert proc.stdout.strip().splitlines()[-1].endswith("within 3 %)")
    # another question into the directory: refused, the answer kept
    other = [a if a != "D_final=0.56" else "D_final=0.55" for a in same]
    proc = demspec("calibrate", DECKS / "tiny.toml", *sets, *other)
    assert proc.returncode == 2 and "holds another calibration" in proc.stderr, proc.stderr


@pytest.mark.slow
def test_an_unreachable_target_is_named_with_the_key_at_its_bound(tmp_path, liggghts):
    sets = [a for s in RANDOM + ["compaction.time=0.0025"] for a in ("--set", s)]
    proc = demspec("calibrate", DECKS / "tiny.toml", *sets, "--vary", "fragmentation.overlap_factor_alpha=1.0:1.3",
                   "--target", "Z_after_bonding=20", "--method", "least-squares", "--budget", "5", "--jobs", "1",
                   "--no-verify", "-o", tmp_path / "cal")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    last = proc.stdout.strip().splitlines()[-1]
    assert "NOT within 2 %" in last and "unreachable inside the bounds" in last, last
    assert "fragmentation.overlap_factor_alpha at its upper bound 1.3" in last, last
    record = json.loads((tmp_path / "cal" / "calibration.json").read_text())
    assert record["converged"] is False and record["at_bound"][0]["bound"] == "upper"
    assert record["value"][0] == pytest.approx(1.3, rel=0.02)


@pytest.mark.slow
def test_two_tests_of_one_point_share_the_specimen_stages(tmp_path, liggghts):
    """A point whose targets name the compression and the direct tension runs one compaction, one fragmentation
    and one stabilisation, then both loading stages (the tiny lattice, one seed)."""
    from demspec.calibrate_multi import Evaluator, plan

    keys = [("material.youngs_modulus", 8e9, 20e9), ("material.friction", 0.2, 0.4)]
    p = plan(DECKS / "tiny.toml", keys, ["E_macro_Pa=3e9", "direct_tension:E_macro_Pa=3e9"])
    out = tmp_path / "cal"
    ev = Evaluator(DECKS / "tiny.toml", p, [], out, out / ".stages", jobs=1, log=lambda m: None)
    (row,) = ev.run([(13e9, 0.3)], [10007], "design")
    assert not row["error"] and row["E_macro_Pa"] > 0 and row["direct_tension:E_macro_Pa"] > 0, row
    for stage, n in (("compaction", 1), ("fragmentation", 1), ("stabilisation", 1), ("compression", 1),
                     ("tension", 1)):
        assert len([e for e in (out / ".stages" / stage).iterdir() if e.is_dir()]) == n, stage
    assert sorted(d.name for d in out.iterdir() if not d.name.startswith(".")) == [
        "youngs_modulus=13000000000,friction=0.3", "youngs_modulus=13000000000,friction=0.3,test=direct_tension"]
