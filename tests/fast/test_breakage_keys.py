"""Breakage, direct tension and the post-peak stop: the scenario keys and their bad input (one line, exit 2, nothing
written), the strength mapping, and the decks they render (no engine)."""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from conftest import DECKS
from demspec.generator.bonds import bond_strength_limits
from demspec.generator.datafile import ROTATIONAL_COEFFICIENTS, rotational_bond_coefficients
from demspec.generator.scenario import load_scenario
from tests.support.refusal import assert_generate_refused

ROT = ["engine.name='lammps'", "fragmentation.bond_model='rotational'"]
STRENGTH = ROT + ["fragmentation.breakage='strength'", "fragmentation.bond_tensile_strength=2e6",
                  "fragmentation.bond_shear_strength=4e6", "fragmentation.bond_radius_ratio=0.5"]


def _without(overrides, key):
    return [o for o in overrides if not o.startswith(key)]


BAD = [
    (_without(STRENGTH, "fragmentation.bond_tensile") + ["fragmentation.bond_tensile_strength=0"],
     "fragmentation.bond_tensile_strength = 0.0: must be > 0 when fragmentation.breakage = 'strength'"),
    (_without(STRENGTH, "fragmentation.bond_shear") + ["fragmentation.bond_shear_strength=-1e6"],
     "fragmentation.bond_shear_strength = -1000000.0: must be >= 0"),
    (_without(STRENGTH, "fragmentation.bond_radius") + ["fragmentation.bond_radius_ratio=1.5"],
     "fragmentation.bond_radius_ratio = 1.5: must be in (0, 1]"),
    (_without(STRENGTH, "fragmentation.bond_radius") + ["fragmentation.bond_radius_ratio=0"],
     "fragmentation.bond_radius_ratio = 0.0: must be in (0, 1]"),
    (["fragmentation.breakage='strength'", "fragmentation.bond_tensile_strength=2e6",
      "fragmentation.bond_shear_strength=4e6"],
     "fragmentation.breakage = 'strength': needs engine.name = 'lammps'"),
    (_without(STRENGTH, "fragmentation.bond_model"),
     "fragmentation.breakage = 'strength': needs fragmentation.bond_model = 'rotational': LAMMPS bpm/spring breaks "
     "central bonds on |strain|, in compression too"),
    (STRENGTH + ["compression.stop='post_peak'", "compression.post_peak_ratio=1"],
     "compression.post_peak_ratio = 1.0: must be in (0, 1)"),
    (STRENGTH + ["compression.stop='post_peak'", "compression.post_peak_ratio=0"],
     "compression.post_peak_ratio = 0.0: must be in (0, 1)"),
    (["compression.stop='post_peak'"], "compression.stop = 'post_peak': needs engine.name = 'lammps'"),
    (ROT + ["compression.stop='post_peak'"], "compression.stop = 'post_peak': needs fragmentation.breakage = 'strength'"),
    (["fragmentation.breakage='brittle'"], "fragmentation.breakage = 'brittle': must be one of 'none', 'strength'"),
    (["test.kind='shear'"], "test.kind = 'shear': must be one of 'uniaxial_compression', 'direct_tension'"),
    (["fragmentation.release_velocities='zero'"], "fragmentation.release_velocities = 'zero': needs engine.name = 'lammps'"),
]


@pytest.mark.parametrize("overrides,message", BAD, ids=[b[1][:50] for b in BAD])
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, overrides, message):
    assert_generate_refused(tmp_path, overrides, message)



def test_defaults_keep_todays_scenarios():
    s = load_scenario(DECKS / "tiny.toml")
    assert s["fragmentation"]["breakage"] == "none"
    assert s["test"]["kind"] == "uniaxial_compression"
    assert s["compression"]["stop"] == "strain" and s["compression"]["post_peak_ratio"] == 0.7


def test_strength_mapping_equations():
    """r_b = lambda min(R_i, R_j); f_rc = sigma_t pi r_b^2, f_sc = tau_s pi r_b^2, tau_bc = sigma_t (pi r_b^4/4)/r_b,
    tau_tc = tau_s (pi r_b^4/2)/r_b; the example of the LAMMPS prototype (R = 1 mm, lambda 0.5, 2 / 4 MPa)."""
    lim = bond_strength_limits([1e-3, 2e-3], [1e-3, 1e-3], 2e6, 4e6, 0.5)
    assert np.allclose(lim["r_b"], [5e-4, 5e-4])
    assert math.isclose(lim["f_rc"][0], 1.5707963267948966, rel_tol=1e-12)
    assert math.isclose(lim["f_sc"][0], 3.141592653589793, rel_tol=1e-12)
    assert math.isclose(lim["tau_bc"][0], 1.9634954084936207e-4, rel_tol=1e-12)
    assert math.isclose(lim["tau_tc"][0], 7.853981633974483e-4, rel_tol=1e-12)


def test_rotational_coefficients_in_lammps_order():
    """bond_coeff of bpm/rotational: k_r k_s k_t k_b f_rc f_sc tau_tc tau_bc gamma_n gamma_s gamma_r gamma_t."""
    assert ROTATIONAL_COEFFICIENTS[:8] == ("k_r", "k_s", "k_t", "k_b", "f_rc", "f_sc", "tau_tc", "tau_bc")
    material = {"youngs_modulus": 13e9, "poisson_ratio": 0.2, "density": 2300.0, "tangential_overlap_ratio": 1e-3,
                "damping_normal": 150.0, "damping_tangential": 100.0}
    plain = rotational_bond_coefficients([1e-3], [1e-3], material)
    assert np.all(plain[:, 4:8] == 1e30)
    strong = rotational_bond_coefficients([1e-3], [1e-3], dict(material, bond_tensile_strength=2e6,
                                                               bond_shear_strength=4e6, bond_radius_ratio=0.5))
    row = dict(zip(ROTATIONAL_COEFFICIENTS, strong[0]))
    lim = bond_strength_limits([1e-3], [1e-3], 2e6, 4e6, 0.5)
    assert [row[k] for k in ("f_rc", "f_sc", "tau_tc", "tau_bc")] == [lim[k][0] for k in ("f_rc", "f_sc", "tau_tc",
                                                                                            "tau_bc")]
    assert np.array_equal(np.delete(strong, [4, 5, 6, 7], axis=1), np.delete(plain, [4, 5, 6, 7], axis=1))


def _render(overrides, tmp_path: Path, stage: str) -> str:
    """The deck of a loading stage rendered from decks/tiny.toml's generated packing (stand-in bonds)."""
    from demspec.generator import physics
    from demspec.generator.decks import compression_deck, tension_deck
    from demspec.generator.generate import generate
    from demspec.runner import rundir

    s = load_scenario(DECKS / "tiny.toml", overrides)
    generate(s, tmp_path / "run")
    packing = rundir.read_packing(tmp_path / "run")
    radii, x = packing["radius"].to_numpy(), packing[["x", "y", "z"]].to_numpy()
    classes = physics.classes_for_radii(radii, 0.05)
    lo, hi = (x - radii[:, None]).min(axis=0), (x + radii[:, None]).max(axis=0)
    if stage == "tension":
        tension_deck(s, classes, radii, tmp_path / "deck", "specimen.data", 600, 0.0042, lo, hi)
    else:
        compression_deck(s, classes, radii, tmp_path / "deck", "specimen.data", 600, 0.0042, lo, hi, "meshes")
    return (tmp_path / "deck").read_text()


def test_breakage_deck_lines(tmp_path):
    from demspec.generator.decks import FAILURE_ROW_STRAIN

    text = _render(STRENGTH + ["compression.stop='post_peak'"], tmp_path, "compression")
    # one interval for thermo rows, broken-bond records and the post-peak check: at most output.thermo_interval
    # (50 in tiny) and at most FAILURE_ROW_STRAIN of axial strain (both end walls at v over L)
    n = int(next(line.split()[1] for line in text.splitlines() if line.startswith("thermo ")))
    s = load_scenario(DECKS / "tiny.toml", STRENGTH)
    dt = float(next(line.split()[1] for line in text.splitlines() if line.startswith("timestep ")))
    length = float(re.search(r"of the initial length (\S+) m", text).group(1))
    assert n == min(50, int(FAILURE_ROW_STRAIN * length / (2 * s["compression"]["wall_velocity"] * dt)))
    assert f"bond_style      bpm/rotational break yes smooth no store/local bond_store {n} id1 id2 time x y z" in text
    assert "exclude molecule/intra" not in text          # contacts excluded by bond: broken pairs touch again
    assert f"dump            broken_bonds all local {n} broken_bonds.dump" in text
    assert f"fix      post_peak all halt {n} v_past_peak > 0.5 error continue" in text
    assert "colname c_quat[1] quatw" in text
    assert "v_n_bonds v_n_bonds_broken" in text
    steps = int(next(line.split()[1] for line in text.splitlines() if line.startswith("run ")))
    assert steps % n == 0                                # the run ends on a broken-bond dump step
    assert f"f_rc = {2e6 * math.pi * (0.5 * 1.9e-3) ** 2:.10g} / " in text   # sigma_t pi (0.5 x 1.9 mm)^2, header


def test_tension_deck_both_engines(tmp_path):
    for engine, overrides in (("lammps", ROT), ("liggghts", [])):
        text = _render(overrides + ["test.kind='direct_tension'"], tmp_path / engine, "tension")
        assert "fix             move_zhi grip_zhi move linear 0 0 0.5 units box" in text
        assert "variable wall_zhi_force_N equal c_grip_zhi_fz" in text
        assert "break yes" not in text


def test_a_run_has_the_stages_of_its_test_kind(tmp_path):
    """A direct-tension scenario runs compaction, fragmentation, stabilisation, tension: naming compression is
    refused, and its Slurm chain is those four stages then post."""
    from demspec.errors import StageError
    from demspec.runner.chain import render_jobs, script_name
    from demspec.runner.jobs import physics_of
    from demspec.runner.profile import load_profile
    from demspec.runner.stages import RunContext, run_stages

    s = load_scenario(DECKS / "tiny.toml", ["test.kind='direct_tension'"])
    with pytest.raises(StageError, match="compression: not a stage of test.kind = 'direct_tension'"):
        run_stages(RunContext(tmp_path / "run", s, progress=False, log=lambda m: None), ("compression",))
    from demspec.generator.generate import generate

    generate(s, tmp_path / "run")
    jobs = render_jobs(s, tmp_path / "run", load_profile(None), physics_of(s, tmp_path / "run", generated=True))
    assert [j.stage for j in jobs] == ["compaction", "fragmentation", "stabilisation", "tension", "post"]
    assert script_name("post", s) == "05-post.sh"
