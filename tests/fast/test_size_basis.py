"""packing.size_basis = "mass" (grading curves are by mass) and N + D0 honoured together (reading 1 of the reproduction)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from demspec.generator import jiang, measures, physics, sizes
from demspec.generator.packing_types import PackingError
from demspec.generator.scenario import ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parents[2]
DEMSPEC = Path(sys.executable).parent / "demspec"
R_MIN, R_MAX = 0.000918, 0.003925
BOX = (0.04, 0.04, 0.16)
V_BOX = 0.04 * 0.04 * 0.16


def test_mass_basis_draws_have_the_law_as_their_mass_distribution():
    """By mass, a law centred mid-range is symmetric in MASS: the mass-weighted mean radius is the centre, and the
    mass-weighted sd is sigma (truncation at +-2.5 sigma shrinks it by ~8 %, computed below on the law itself)."""
    sigma = 0.6e-3
    r = sizes.draw_radii(np.random.default_rng(10007), 400_000, "normal", R_MIN, R_MAX, sigma, "mass")
    w = r ** 3
    mean_by_mass = float(np.sum(w * r) / np.sum(w))
    assert mean_by_mass == pytest.approx(0.5 * (R_MIN + R_MAX), rel=2e-3)
    grid = np.linspace(R_MIN, R_MAX, 20001)
    g = np.exp(-0.5 * ((grid - 0.5 * (R_MIN + R_MAX)) / sigma) ** 2)
    sd_law = np.sqrt(np.sum(g * (grid - 0.5 * (R_MIN + R_MAX)) ** 2) / np.sum(g))
    sd_by_mass = np.sqrt(np.sum(w * (r - mean_by_mass) ** 2) / np.sum(w))
    assert sd_by_mass == pytest.approx(sd_law, rel=5e-3)
    # by number the small particles dominate: the number mean lies well below the centre
    assert r.mean() < 0.9 * 0.5 * (R_MIN + R_MAX)


@pytest.mark.parametrize("basis", ["number", "mass"])
def test_mean_sphere_volume_matches_the_drawn_radii(basis):
    r = sizes.draw_radii(np.random.default_rng(10009), 400_000, "normal", R_MIN, R_MAX, 0.0, basis)
    assert physics.sphere_volume(r).mean() == pytest.approx(sizes.mean_sphere_volume("normal", basis, R_MIN, R_MAX, 0.0),
                                                       rel=5e-3)


def test_the_papers_n_and_density_hold_together_on_a_mass_basis():
    """N = 3499 at D0 = 0.52 in the paper's box: a spread of ~0.612 mm (mass basis); ~1990 on a number basis."""
    sigma = sizes.size_std_for_count(3499, 0.52, V_BOX, "normal", "mass", R_MIN, R_MAX)
    assert sigma == pytest.approx(0.612e-3, rel=5e-3)
    n_number = 0.52 * V_BOX / sizes.mean_sphere_volume("normal", "number", R_MIN, R_MAX, 0.0)
    assert 1980 < n_number < 2000
    pk = jiang.jiang_packing(BOX, R_MIN, R_MAX, n_particles=3499, target_density=0.52, size_basis="mass")
    assert pk.info["n_particles"] == 3499
    assert pk.info["packing_density"] == pytest.approx(0.52, abs=5e-4)  # stratified draws
    assert pk.info["honoured"] == ["n_particles", "target_density"]
    assert pk.info["size_std_law"] == pytest.approx(sigma)
    assert measures.min_gap(pk.positions, pk.radii) > 0


def test_no_spread_fits_is_refused_with_the_range_of_n():
    with pytest.raises(PackingError, match=r"packing.n_particles = 500: .* N must lie between \d+ and \d+"):
        jiang.jiang_packing(BOX, R_MIN, R_MAX, n_particles=500, target_density=0.52, size_basis="mass")


def test_scenario_refuses_a_fixed_spread_with_both_keys(tmp_path):
    with pytest.raises(ScenarioError, match="packing.size_std"):
        load_scenario(ROOT / "decks" / "poly-mass.toml", ["packing.size_std=0.0005"])
    with pytest.raises(ScenarioError, match="packing.size_basis"):
        load_scenario(ROOT / "decks" / "poly-mass.toml", ["packing.size_basis='volume'"])


@pytest.mark.slow
def test_generate_reports_both_keys_honoured(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run([str(DEMSPEC), "generate", str(ROOT / "decks" / "poly-mass.toml"), "-o", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    info = json.loads((out / "generate.json").read_text())["packing"]
    assert info["n_particles"] == 3499 and info["size_basis"] == "mass"
    assert info["honoured"] == ["n_particles", "target_density"]


@pytest.mark.engine
def test_mass_basis_packing_compacts_in_the_engine(tmp_path, liggghts):
    """A small mass-basis packing (both N and D0 honoured) goes through the real engine's compaction: the walls
    load it (side-wall force > 0 at the end) and no particle is lost."""
    import pandas as pd

    out = tmp_path / "run"
    sets = ["packing.n_particles=150", "packing.target_density=0.45", "box.x=0.02", "box.y=0.02", "box.z=0.04",
            "compaction.wall_velocity=[0.5, 0.5, 0.5]", "compaction.time=0.004", "output.thermo_interval=200",
            "output.dump_interval=5000", "engine.ranks=1"]
    cmd = [str(DEMSPEC), "run", str(ROOT / "decks" / "poly-mass.toml"), "-o", str(out), "--stages", "compaction",
           "--no-progress", "--no-post"]
    for s in sets:
        cmd += ["--set", s]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    info = json.loads((out / "generate.json").read_text())["packing"]
    assert info["n_particles"] == 150 and info["packing_density"] == pytest.approx(0.45, abs=0.01)
    from demspec.runner.readers import read_last_frame

    thermo = pd.read_csv(out / "compaction" / "thermo.csv")
    assert thermo["n_contacts"].iloc[-1] > 0  # the walls closed the gaps: a loaded packing
    frame = read_last_frame(out / "compaction" / "final.dump", required=("id", "radius"))
    assert frame.natoms == 150  # none lost
    # the engine kept the generated radii (the mass-basis law reached the data file unchanged)
    radii = pd.read_csv(out / "packing.csv")["radius"].to_numpy()
    assert np.allclose(np.sort(frame["radius"]), np.sort(radii), rtol=1e-12)
