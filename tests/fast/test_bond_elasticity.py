"""The bonds' own elasticity (fragmentation.bond_youngs_modulus E_b, fragmentation.bond_stiffness_ratio k_n / k_s):
bad input, the coefficients they give, the smaller step of bonds stiffer than the contacts, the failure speed, and
that neither touches the compaction (so a calibration of them shares it). No engine."""
from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import DECKS, demspec
from demspec.generator import physics, speed
from demspec.generator.datafile import ROTATIONAL_COEFFICIENTS, rotational_bond_coefficients
from demspec.generator.scenario import load_scenario
from demspec.runner.stages import bond_material, fragmentation_parameters
from tests.support.refusal import assert_generate_refused

ROT = ["engine.name='lammps'", "fragmentation.bond_model='rotational'"]
STRENGTH = ROT + ["fragmentation.breakage='strength'", "fragmentation.bond_tensile_strength=2e6",
                  "fragmentation.bond_shear_strength=4e6", "fragmentation.bond_radius_ratio=0.5"]

BAD = [
    (["fragmentation.bond_stiffness_ratio=4"],
     "fragmentation.bond_stiffness_ratio = 4.0: needs fragmentation.bond_model = 'rotational'"),
    (ROT + ["fragmentation.bond_stiffness_ratio=0.5"],
     "fragmentation.bond_stiffness_ratio = 0.5: must be 0 (from Eq. 8-10) or >= 1"),
    (["fragmentation.bond_youngs_modulus=-1e9"], "fragmentation.bond_youngs_modulus = -1000000000.0: must be >= 0"),
    (["fragmentation.bond_youngs_modulus=13"],
     "fragmentation.bond_youngs_modulus = 13.0: 13 Pa is outside [1e+06, 2e+12] Pa: the bond modulus is in Pa "
     "(likely GPa meant: 13 GPa = 1.3e+10 Pa)"),
]


@pytest.mark.parametrize("overrides,message", BAD, ids=[b[1][:45] for b in BAD])
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, overrides, message):
    assert_generate_refused(tmp_path, overrides, message)


def _coefficients(overrides):
    s = load_scenario(DECKS / "tiny.toml", overrides)
    ri, rj = np.array([0.9e-3, 1.9e-3, 3.0e-3]), np.array([1.9e-3, 1.9e-3, 1.2e-3])
    return s, dict(zip(ROTATIONAL_COEFFICIENTS, rotational_bond_coefficients(ri, rj, bond_material(s)).T)), ri, rj


def test_defaults_are_the_material_law():
    s, c, ri, rj = _coefficients(ROT)
    assert physics.bond_youngs_modulus(s) == s["material"]["youngs_modulus"]
    assert bond_material(s)["youngs_modulus"] == s["material"]["youngs_modulus"]
    assert "bond_stiffness_ratio" not in bond_material(s)
    assert "bond_youngs_modulus" not in fragmentation_parameters(s)      # the paper's identity is unchanged
    m = s["material"]
    np.testing.assert_allclose(c["k_r"], physics.normal_stiffness(m["youngs_modulus"], m["poisson_ratio"],
                                                                  physics.reduced_radius(ri, rj)), rtol=1e-12)


def test_bond_modulus_scales_every_spring_and_nothing_else():
    """Eq. (9)-(10) are linear in E at one nu: E_b = 2.5 E multiplies k_r, k_s, k_t, k_b by 2.5; dashpots and
    strengths stay."""
    s0, base, _, _ = _coefficients(STRENGTH)
    e_b = 2.5 * s0["material"]["youngs_modulus"]
    _, stiff, _, _ = _coefficients(STRENGTH + [f"fragmentation.bond_youngs_modulus={e_b}"])
    for k in ROTATIONAL_COEFFICIENTS:
        ratio = 2.5 if k in ("k_r", "k_s", "k_t", "k_b") else 1.0
        np.testing.assert_allclose(stiff[k], ratio * base[k], rtol=1e-12, err_msg=k)


def test_stiffness_ratio_sets_the_shear_spring():
    """k_s = k_n / kappa; the twisting spring follows k_s (k_t = k_s a^2 / 2) and bending k_n (k_b = k_n a^2 / 4)."""
    _, base, _, _ = _coefficients(ROT)
    kappa_default = base["k_r"] / base["k_s"]
    _, same, _, _ = _coefficients(ROT + [f"fragmentation.bond_stiffness_ratio={float(kappa_default[0])!r}"])
    np.testing.assert_allclose(same["k_s"][0], base["k_s"][0], rtol=1e-12)   # the default's own ratio gives it back
    _, two, _, _ = _coefficients(ROT + ["fragmentation.bond_stiffness_ratio=2"])
    np.testing.assert_allclose(two["k_s"], base["k_r"] / 2.0, rtol=1e-12)
    np.testing.assert_allclose(two["k_t"] / two["k_s"], base["k_t"] / base["k_s"], rtol=1e-12)
    np.testing.assert_allclose(two["k_b"], base["k_b"], rtol=1e-12)


def _decks(tmp_path, name, overrides):
    """The compaction deck of `demspec generate`, and the stabilisation and compression decks rendered from its
    packing with stand-in bond numbers (as tests/gold/decks/regenerate.py renders them)."""
    from demspec.generator.decks import compression_deck, stabilisation_deck
    from demspec.generator.generate import generate
    from demspec.runner import rundir

    s = load_scenario(DECKS / "tiny.toml", overrides)
    out = tmp_path / name
    generate(s, out / "run")
    packing = rundir.read_packing(out / "run")
    radii, positions = packing["radius"].to_numpy(), packing[["x", "y", "z"]].to_numpy()
    classes = physics.classes_for_radii(radii, s["timestep"]["size_class_tolerance"])
    n_bonds, longest = 3 * len(radii), 2.2 * float(radii.max())
    stabilisation_deck(s, classes, radii, out / "in.stabilisation", "bonded.data", n_bonds, longest)
    lo, hi = (positions - radii[:, None]).min(axis=0), (positions + radii[:, None]).max(axis=0)
    compression_deck(s, classes, radii, out / "in.compression", "specimen.data", n_bonds, longest, lo, hi, "meshes")
    decks = {"in.compaction": out / "run" / rundir.COMPACTION_DECK, "in.stabilisation": out / "in.stabilisation",
             "in.compression": out / "in.compression"}
    return {k: [line for line in p.read_text().splitlines() if not line.startswith("#")] for k, p in decks.items()}


def _timestep(lines):
    return float(next(line.split()[1] for line in lines if line.startswith("timestep")))


@pytest.mark.parametrize("preset", ["paper", "fast"])
def test_stiffer_bonds_take_a_smaller_step_and_leave_the_compaction(tmp_path, preset):
    """E_b = 4 E: the bonded stages step at dt / 2 (sqrt(E / E_b)); the compaction deck is the same command for
    command, so its stage (and a calibration's) is shared."""
    base = _decks(tmp_path, "base", [f"speed.preset={preset}"])
    e_b = 4 * load_scenario(DECKS / "tiny.toml")["material"]["youngs_modulus"]
    stiff = _decks(tmp_path, "stiff", [f"speed.preset={preset}", f"fragmentation.bond_youngs_modulus={e_b}"])
    assert stiff["in.compaction"] == base["in.compaction"]
    for deck in ("in.stabilisation", "in.compression"):
        assert _timestep(stiff[deck]) == pytest.approx(_timestep(base[deck]) / 2.0, rel=1e-3), deck
    soft = _decks(tmp_path, "soft", [f"speed.preset={preset}", f"fragmentation.bond_youngs_modulus={e_b / 16}"])
    assert _timestep(soft["in.compression"]) == _timestep(base["in.compression"])    # softer bonds: the same step


def test_failure_speed_reads_the_bond_modulus():
    """v = eps_b c / (4 N) with eps_b ~ 1/E_b and c ~ sqrt(E_b): E_b x 4 halves v."""
    s = load_scenario(DECKS / "tiny.toml", STRENGTH)
    s4 = load_scenario(DECKS / "tiny.toml", STRENGTH + [f"fragmentation.bond_youngs_modulus="
                                                        f"{4 * s['material']['youngs_modulus']}"])
    v, v4 = speed.failure_speed(s)["wall_velocity"], speed.failure_speed(s4)["wall_velocity"]
    assert v4 == pytest.approx(v / 2.0, rel=1e-12)
    assert speed.failure_speed(s4)["wave_speed_m_per_s"] == pytest.approx(
        math.sqrt(4 * s["material"]["youngs_modulus"] / s["material"]["density"]), rel=1e-12)
