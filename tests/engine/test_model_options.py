"""Model options of the reproduction (readings 2 and 3), in the real engines.

- material.tangential_model = "mindlin" (LAMMPS only): Eq. (8) with Eq. (10) exactly, LAMMPS `tangential mindlin`
  with k_m = 8/3 G/(2 - nu). Checked on two spheres in LAMMPS: the tangential force of a sheared contact is
  k_m sqrt(R_ij h) xi at two overlaps (so k_t follows sqrt(h)), and equals the linearised k_t sqrt(h_ref) xi at
  h = h_ref.
- fragmentation.bond_model = "rotational" (LAMMPS only): bpm/rotational bonds. On a small polydisperse specimen
  (whose compaction leaves the particles spinning) the rotational kinetic energy is constant during the
  stabilisation with central bonds (no torque acts: exactly, to round-off) and decays with rotational bonds (Fig. 7
  of the paper); E and nu are still measured.
- LIGGGHTS refuses both options with exit 2 and one line naming the key, and writes nothing.
"""
from __future__ import annotations

import json
import shutil

import numpy as np
import pandas as pd
import pytest

from conftest import DECKS, demspec
from demspec.generator import physics
from demspec.generator.decks import tangential_law
from demspec.generator.scenario import load_scenario

# a small polydisperse specimen (123 spheres of the paper's size law) whose compaction leaves the particles spinning
SMALL_POLY = ["name=poly-small", "box.x=0.02", "box.y=0.02", "box.z=0.04", "packing.n_layers=5",
              "compaction.wall_velocity=[0.2, 0.2, 0.2]",
              "compaction.time=0.003", "fragmentation.stabilisation_time=0.002",
              "fragmentation.bond_damping_rate=2000.0", "fragmentation.trajectory_particles=10",
              "compression.wall_velocity=0.5", "compression.final_strain=0.01", "output.thermo_interval=100",
              "output.dump_interval=200", "engine.name=lammps", "engine.executable=lmp", "engine.ranks=1"]


def _sets(*overrides):
    return [a for o in overrides for a in ("--set", o)]


# ---- bad input: LIGGGHTS has neither option ------------------------------------------------------------------------

@pytest.mark.parametrize("key,value", [("material.tangential_model", "mindlin"),
                                       ("fragmentation.bond_model", "rotational")])
def test_liggghts_refuses_the_lammps_only_options(tmp_path, key, value):
    out = tmp_path / "run"
    proc = demspec("generate", DECKS / "tiny.toml", "-o", out, "--set", f"{key}={value}")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and value in lines[0] and "lammps" in lines[0], proc.stderr
    assert not out.exists()


def test_unknown_values_are_refused(tmp_path):
    for key in ("material.tangential_model=hertz", "fragmentation.bond_model=beam"):
        proc = demspec("generate", DECKS / "tiny.toml", "-o", tmp_path / "run", "--set", key,
                       "--set", "engine.name=lammps")
        assert proc.returncode == 2 and key.split("=")[0] in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


# ---- Eq. (8) exactly: the mindlin coefficient ----------------------------------------------------------------------

def test_mindlin_coefficient_is_eq10_per_unit_contact_radius():
    """k_m a_ref = k_t sqrt(h_ref) for every pair: at h = h_ref the exact law equals the linearised one."""
    s = load_scenario(DECKS / "tiny.toml", ["engine.name=lammps", "material.tangential_model=mindlin"])
    m = s["material"]
    k_m = tangential_law(m)["mindlin_k"]
    g = m["youngs_modulus"] / (2 * (1 + m["poisson_ratio"]))
    assert k_m == pytest.approx(8.0 / 3.0 * g / (2 - m["poisson_ratio"]), rel=1e-12)
    r_ij = np.array([0.45e-3, 0.95e-3, 1.9e-3])
    a_ref = np.sqrt(r_ij * m["tangential_overlap_ratio"] * r_ij)
    linearised = physics.tangential_spring(m["youngs_modulus"], m["poisson_ratio"], r_ij, m["tangential_overlap_ratio"])
    np.testing.assert_allclose(k_m * a_ref, linearised, rtol=1e-12)


def test_mindlin_deck_uses_it_for_contacts_and_walls(tmp_path):
    demspec("generate", DECKS / "tiny.toml", "-o", tmp_path / "run", *_sets("engine.name=lammps",
            "material.tangential_model=mindlin"), check=True)
    deck = (tmp_path / "run" / "inputs" / "in.compaction").read_text()
    commands = [line for line in deck.splitlines() if not line.startswith("#")]
    pair = [c for c in commands if c.startswith("pair_coeff")]
    walls = [c for c in commands if "wall/gran/region" in c]
    assert pair and walls
    assert all("tangential mindlin 8024691358 " in c for c in pair + walls)
    assert not any("linear_history" in c for c in commands)


def _sheared_contact_force(lmp: str, workdir, pair_tangential: str, overlap: float, shear: float, radius: float):
    """Two equal spheres overlapping by `overlap`, sphere 2 moved tangentially (x) by `shear` in 100 steps (fix
    move; sphere 1 is not integrated): the tangential force on sphere 1 [N] (the part of its force perpendicular to
    the contact normal, which the shear tilts by shear/d), run in the real LAMMPS. Contact law: hooke normal (no
    damping), the given tangential sub-model."""
    import subprocess

    from demspec.runner.engine import engine_env

    d = 2 * radius - overlap
    steps, dt = 100, 1e-7
    deck = "\n".join([
        "units si", "atom_style sphere", "atom_modify map array", "boundary f f f", "comm_modify vel yes",
        "region box block -0.01 0.01 -0.01 0.01 -0.01 0.01", "create_box 1 box",
        "create_atoms 1 single 0 0 0", f"create_atoms 1 single 0 0 {d!r}",
        f"set atom * diameter {2 * radius!r} density 2300",
        "pair_style granular", f"pair_coeff * * hooke 1e6 0 tangential {pair_tangential} damping mass_velocity",
        f"timestep {dt!r}", "group second id 2", f"fix shear second move linear {shear / (steps * dt)!r} 0 0",
        f"run {steps}"] + [f"variable {q}{i} equal {q}[{i}]" for q in ("fx", "fz", "x", "z") for i in (1, 2)]
        + ['print "FORCE ${fx1} ${fz1} ${x1} ${z1} ${x2} ${z2}"']) + "\n"
    path = workdir / f"shear-{len(list(workdir.iterdir()))}.in"
    path.write_text(deck)
    proc = subprocess.run([lmp, "-in", path.name, "-log", "none", "-nocite"], cwd=workdir, capture_output=True,
                          text=True, timeout=120, env=engine_env({"name": "lammps"}))
    assert proc.returncode == 0, proc.stdout[-2000:]
    fx, fz, x1, z1, x2, z2 = (float(v) for v in
                              [l for l in proc.stdout.splitlines() if l.startswith("FORCE ")][-1].split()[1:])
    normal = np.array([x2 - x1, z2 - z1]) / np.hypot(x2 - x1, z2 - z1)
    force = np.array([fx, fz])
    return float(np.linalg.norm(force - force.dot(normal) * normal))   # the part perpendicular to the normal


def test_lammps_mindlin_force_is_eq8(lammps, tmp_path):
    """In LAMMPS, F_t = k_m sqrt(R_ij h) xi (Eq. 8 with Eq. 10) at two overlaps; equal to the linearised spring
    k_t sqrt(h_ref) xi at h = h_ref. Tolerance 1e-6: the shear is 1e-4 of the overlap, so the overlap changes by
    < 1e-12 of itself; the history is integrated in 100 equal steps (exact for a constant speed)."""
    m = load_scenario(DECKS / "tiny.toml", ["engine.name=lammps", "material.tangential_model=mindlin"])["material"]
    k_m = tangential_law(m)["mindlin_k"]
    radius = 1.9e-3
    r_ij = radius / 2
    shear = 1e-9
    forces = {}
    for ratio in (m["tangential_overlap_ratio"], 0.05):
        h = ratio * r_ij
        forces[ratio] = _sheared_contact_force(lammps, tmp_path, f"mindlin {k_m!r} 0 0.3", h, shear, radius)
        assert forces[ratio] == pytest.approx(k_m * np.sqrt(r_ij * h) * shear, rel=1e-6)
    # sqrt(h): 50x the overlap gives sqrt(50) x the force
    assert forces[0.05] / forces[m["tangential_overlap_ratio"]] == pytest.approx(np.sqrt(50.0), rel=1e-6)
    k_lin = float(physics.tangential_spring(m["youngs_modulus"], m["poisson_ratio"], r_ij, m["tangential_overlap_ratio"]))
    h_ref = m["tangential_overlap_ratio"] * r_ij
    linear = _sheared_contact_force(lammps, tmp_path, f"linear_history {k_lin!r} 0 0.3", h_ref, shear, radius)
    assert linear == pytest.approx(forces[m["tangential_overlap_ratio"]], rel=1e-6)


# ---- bonds with a tangential part ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def small_poly(tmp_path_factory, lammps):
    """The small poly specimen in LAMMPS with central bonds, then the same compaction with rotational bonds (the
    runner reruns only the stages whose inputs changed: fragmentation, stabilisation, compression)."""
    root = tmp_path_factory.mktemp("bond-model")
    central, rotational = root / "central", root / "rotational"
    demspec("run", DECKS / "poly.toml", "-o", central, *_sets(*SMALL_POLY), "--no-progress", check=True, timeout=900)
    shutil.copytree(central, rotational)
    proc = demspec("run", DECKS / "poly.toml", "-o", rotational, *_sets(*SMALL_POLY, "fragmentation.bond_model=rotational"),
                   "--force", "--no-progress", check=True, timeout=900)
    return central, rotational, proc.stdout + proc.stderr


def _thermo(run, stage):
    return pd.read_csv(run / stage / "thermo.csv")


@pytest.mark.slow
def test_rotational_shares_the_compaction(small_poly):
    central, rotational, out = small_poly
    assert "compaction: already complete" in out
    a, b = (json.loads((r / "summary.json").read_text()) for r in (central, rotational))
    assert a["Z_after_bonding"] == b["Z_after_bonding"]


@pytest.mark.slow
def test_central_bonds_leave_the_spins_alone(small_poly):
    """No torque acts on a particle held by central bonds alone (contacts excluded): its spin is constant."""
    rot = _thermo(small_poly[0], "stabilisation")["ke_rotational_J"]
    assert rot.iloc[0] > 0                        # the compaction left the particles spinning
    assert rot.iloc[-1] == pytest.approx(rot.iloc[0], rel=1e-9)


@pytest.mark.slow
def test_rotational_bonds_damp_the_spins(small_poly):
    """With bpm/rotational the spins couple to the bonds' shear, bending and twisting dashpots: the rotational
    kinetic energy decays (Fig. 7). Bound: below half its starting value (measured: see docs/lammps.md)."""
    rot = _thermo(small_poly[1], "stabilisation")["ke_rotational_J"]
    start = _thermo(small_poly[0], "stabilisation")["ke_rotational_J"].iloc[0]
    assert rot.iloc[0] == pytest.approx(start, rel=1e-9)   # same state released
    assert rot.iloc[-1] < 0.5 * start


@pytest.mark.slow
def test_rotational_compression_continues_the_stabilised_state(small_poly):
    """The rotational compression starts from the stabilisation's restart (bond reference state and particle
    orientations): its first row has the stabilisation's last kinetic energies."""
    stab, comp = _thermo(small_poly[1], "stabilisation"), _thermo(small_poly[1], "compression")
    for col in ("ke_translational_J", "ke_rotational_J"):
        assert comp[col].iloc[0] == pytest.approx(stab[col].iloc[-1], rel=1e-6, abs=1e-15)
    assert comp["step"].iloc[0] == 0


@pytest.mark.slow
def test_rotational_specimen_still_gives_e_and_nu(small_poly):
    central, rotational, _ = small_poly
    a, b = (json.loads((r / "summary.json").read_text()) for r in (central, rotational))
    assert b["E_macro_Pa"] and b["E_macro_Pa"] > 0.1e9
    assert b.get("nu_macro") is not None
    # the same bond network; its shear springs are weak (k_s = 0.028 k_n) but the stabilised states differ (the
    # particles turn) and the E fit of 123 spheres compressed at 0.5 m/s is partly dynamic: measured +19 %, -3 %,
    # +5 % on seeds 10007, 10009, 10037 of a slightly longer run (docs/reproduction.md); bound +-30 %
    assert b["E_macro_Pa"] == pytest.approx(a["E_macro_Pa"], rel=0.3)


@pytest.mark.slow
def test_rotational_bond_coefficients_follow_eq_9_10(small_poly):
    """bonded.data.coeff: 12 bpm/rotational numbers per type; k_r = bonds.csv's k_n (Eq. 9) and
    k_s / k_r = 2 (1 - nu)/(2 - nu) sqrt(h_ref / R_ij) (Eq. 8 linearised, Eq. 10)."""
    rotational = small_poly[1]
    s = load_scenario(rotational / "scenario.toml")
    nu, ratio = s["material"]["poisson_ratio"], s["material"]["tangential_overlap_ratio"]
    lines = [l.split() for l in (rotational / "fragmentation" / "bonded.data.coeff").read_text().splitlines()
             if l.startswith("bond_coeff")]
    rows = np.array([[float(v) for v in l[2:]] for l in lines])
    assert rows.shape[1] == 12
    k_n = pd.read_csv(rotational / "fragmentation" / "bonds.csv")["stiffness_N_per_m"]
    assert set(np.round(rows[:, 0], 6)) == set(np.round(k_n.unique(), 6))
    np.testing.assert_allclose(rows[:, 1] / rows[:, 0], 2 * (1 - nu) / (2 - nu) * np.sqrt(ratio), rtol=1e-12)
