"""The LAMMPS backend (engine.name = "lammps") against LIGGGHTS on decks/tiny.toml, and `demspec compare`.

Both engines run the whole specimen from the same packing (same scenario, same generated inputs). Tolerances,
measured on this deck (docs/lammps.md):
- gas phase (before any particle touches a wall or another particle) the two engines integrate the same free
  flight: kinetic energies agree to 1e-9 (measured: identical to the 12 printed digits);
- the first wall contact that a thermo row catches: same step, force within 1e-3 (measured 3.4e-5: mesh wall vs
  region plane);
- after that the compaction of the symmetric lattice is a knife edge: moving ONE particle by 1 nm changes the
  LIGGGHTS tail-mean side-wall force by 60-70 % (LIGGGHTS against itself, measured). So the side-wall forces are
  compared row by row, to 1e-3 of the largest force, over the predictability horizon that the test measures with a
  nudged LIGGGHTS run (see test_compaction_wall_forces_agree);
- E: 1 % (measured 5e-5). The bond networks differ (the compacted states differ); run from the SAME compacted
  state (LIGGGHTS's) the LAMMPS stabilisation reproduces LIGGGHTS to 1e-10 (round-off); the compression, which
  adds the mesh-wall vs region-plane contacts at the end particles, gives end-wall forces within 5 % of their
  largest value (measured 2.2 %) and E within 1 %.
"""
from __future__ import annotations

import json
import shutil

import numpy as np
import pandas as pd
import pytest

from conftest import DECKS, demspec

SIDE = ("xlo", "xhi", "ylo", "yhi")
WALLS = SIDE + ("zlo", "zhi")


@pytest.fixture(scope="module")
def runs(tmp_path_factory, liggghts, lammps):
    root = tmp_path_factory.mktemp("engines")
    a, b = root / "liggghts", root / "lammps"
    demspec("run", DECKS / "tiny.toml", "-o", a, "--no-progress", check=True)
    demspec("run", DECKS / "tiny.toml", "--set", "engine.name=lammps", "-o", b, "--no-progress", check=True)
    return a, b


def thermo(run, stage="compaction"):
    return pd.read_csv(run / stage / "thermo.csv")


def graft_compaction(src, dst, engine, *overrides):
    """A run directory `dst` of src's scenario in `engine` whose compaction IS src's (copied), so that the bonded
    stages of two engines start from the same compacted state.

    The runner keys a stage on everything it consumes, the engine included, so a compaction made by the other
    engine is never "done" for this scenario; the test grafts it on purpose by recording, in the copied
    stage.json, the identity the runner computes for dst's compaction (runner.stages.current_identity)."""
    from demspec.generator.scenario import dumps_scenario, load_scenario
    from demspec.runner import rundir, stages

    dst.mkdir(parents=True)
    for name in ("packing.csv", "generate.json", "inputs", "compaction"):
        (shutil.copytree if (src / name).is_dir() else shutil.copy)(src / name, dst / name)
    shutil.copy(src / "scenario.toml", dst / "source.toml")
    scenario = load_scenario(dst / "source.toml", [f"engine.name={engine}", *overrides])
    (dst / "scenario.toml").write_text(dumps_scenario(scenario))
    record = rundir.read_stage_record(dst, "compaction")
    record["identity"] = stages.current_identity(stages.RunContext(dst, scenario), "compaction")
    rundir.write_json(rundir.stage_json(dst, "compaction"), record)
    demspec("run", dst / "scenario.toml", "-o", dst, "--stages", "fragmentation,stabilisation,compression",
            "--no-progress", check=True)
    return dst


def test_same_packing_and_inputs(runs):
    a, b = runs
    assert (a / "packing.csv").read_bytes() == (b / "packing.csv").read_bytes()
    assert (a / "inputs" / "packing.data").read_bytes() == (b / "inputs" / "packing.data").read_bytes()
    deck = (b / "compaction" / "in.compaction").read_text()
    assert "pair_style      granular" in deck and "wall/gran/region granular hooke" in deck
    assert deck.count("region   wall_") == 6 and "contacts" in deck
    for stage in ("compaction", "stabilisation", "compression"):
        info = json.loads((b / stage / "stage.json").read_text())
        assert info["engine"] == "lammps" and info["engine_version"].startswith("LAMMPS")
        assert (b / stage / "log.lammps").stat().st_size > 0


def test_same_columns_in_both_engines(runs):
    a, b = runs
    for stage in ("compaction", "stabilisation", "compression"):
        assert list(thermo(a, stage).columns) == list(thermo(b, stage).columns), stage
        heads = [next(l for l in (r / stage / "particles.dump").open() if l.startswith("ITEM: ATOMS")).split()
                 for r in runs]
        assert heads[0] == heads[1], stage
        assert heads[1][2:] == "id type x y z radius vx vy vz omegax omegay omegaz c_contacts".split()
    assert len(thermo(a)) == len(thermo(b))
    assert np.allclose(thermo(a)["time_s"], thermo(b)["time_s"], rtol=1e-12)


def test_gas_phase_identical_and_first_wall_contact(runs):
    ta, tb = (thermo(r) for r in runs)
    touched = lambda t: (t[[f"wall_{w}_force_N" for w in WALLS]] != 0).any(axis=1).to_numpy()  # noqa: E731
    first = int(np.argmax(touched(ta) | touched(tb)))
    assert first > 10
    ke_a, ke_b = ta["ke_translational_J"][:first], tb["ke_translational_J"][:first]
    assert np.allclose(ke_a, ke_b, rtol=1e-9, atol=0)
    assert touched(ta)[first] and touched(tb)[first]           # the same row catches the first wall contact
    for w in WALLS:
        fa, fb = ta[f"wall_{w}_force_N"][first], tb[f"wall_{w}_force_N"][first]
        assert fb == pytest.approx(fa, rel=1e-3, abs=1e-9), w


@pytest.mark.slow
def test_compaction_wall_forces_agree(runs, tmp_path):
    """Side-wall forces agree over the compaction's predictability horizon, measured in the same test.

    The tiny lattice is symmetric, and a symmetric lattice under six closing walls is a knife edge: moving ONE
    particle by 1 nm changes the tail-mean side-wall force of LIGGGHTS itself by 60-70 % (measured). So the engines
    are compared where the dynamics is still predictable: up to the first thermo row at which a 1-nm-nudged LIGGGHTS
    run departs from the unperturbed one by more than 1e-3 of the stage's largest side-wall force. Inside that
    horizon (which covers the first wall contacts) LAMMPS must agree with LIGGGHTS to 1e-3 as well.
    """
    a, b = runs
    packing = pd.read_csv(a / "packing.csv")
    packing.loc[0, "x"] += 1e-9
    nudged = tmp_path / "nudged.csv"
    packing.to_csv(nudged, index=False, float_format="%.17g")
    c = tmp_path / "nudged"
    demspec("run", DECKS / "tiny.toml", "-o", c, "--stages", "compaction", "--no-progress", "--no-post",
            "--set", "packing.kind='file'", "--set", f"packing.path='{nudged}'", check=True)
    ta, tb, tc = (thermo(r) for r in (a, b, c))
    cols = [f"wall_{w}_force_N" for w in SIDE]
    scale = ta[cols].abs().to_numpy().max()
    assert scale > 1000.0                                           # a dense packing pushes the walls
    chaos = np.abs(tc[cols].to_numpy() - ta[cols].to_numpy()).max(axis=1) / scale
    horizon = int(np.argmax(chaos > 1e-3)) if (chaos > 1e-3).any() else len(ta)
    touched = np.flatnonzero((ta[cols] != 0).any(axis=1).to_numpy()[:horizon])
    assert len(touched) >= 1, "the horizon must include a wall contact"
    engines = np.abs(tb[cols].to_numpy() - ta[cols].to_numpy()).max(axis=1) / scale
    assert engines[:horizon].max() < 1e-3, (horizon, engines[:horizon].max())


def test_youngs_modulus_agrees(runs):
    ea, eb = (json.loads((r / "summary.json").read_text())["E_macro_Pa"] for r in runs)
    assert ea > 1e8
    assert eb == pytest.approx(ea, rel=0.01)


def test_lammps_walls_zero_before_touching_positive_after(runs):
    _, b = runs
    s = json.loads((b / "generate.json").read_text())
    t = thermo(b)
    # lattice: 2 mm from a cell centre to the wall, radius 1.9 mm -> the side walls touch after 0.1 mm of travel
    t_touch = (0.002 - 0.0019) / 0.2
    # the last 10 % is the dense phase (before it the walls still lose contact between rows: 82-88 % of the rows of
    # the last 20 % are non-zero, in both engines)
    before, after = t[t["time_s"] < 0.99 * t_touch], t[t["time_s"] > 0.9 * t["time_s"].iloc[-1]]
    assert len(before) >= 5 and len(after) >= 10 and s["physics"]["n_particles"] == 200
    for w in SIDE:
        assert (before[f"wall_{w}_force_N"] == 0).all(), w
        sign = -1 if w.endswith("lo") else 1                       # the particles push each wall outwards
        assert (sign * t[f"wall_{w}_force_N"] >= 0).all(), w      # never pulled
        assert (sign * after[f"wall_{w}_force_N"] > 0).all(), w
    # compression: the end walls start a gap off the body's ends; zero until they touch, then pushed outwards
    c = thermo(b, "compression")
    gap = c["zmin_m"].iloc[0] - c["wall_zlo_position_m"].iloc[0]
    assert gap > 0
    v = abs(c["wall_zlo_position_m"].iloc[-1] - c["wall_zlo_position_m"].iloc[0]) / c["time_s"].iloc[-1]
    early, late = c[c["time_s"] < 0.9 * gap / v], c[c["time_s"] > 0.5 * c["time_s"].iloc[-1]]
    assert len(early) >= 2
    assert (early["wall_zhi_force_N"] == 0).all() and (early["wall_zlo_force_N"] == 0).all()
    assert (late["wall_zhi_force_N"] > 0).all() and (late["wall_zlo_force_N"] < 0).all()


@pytest.mark.slow
def test_bonded_stages_match_from_the_same_compacted_state(runs, tmp_path):
    """LAMMPS fragmentation..compression from LIGGGHTS's compaction: same bonds, same rest lengths (BPM r0 from the
    bonding positions), so the bonded stages reproduce LIGGGHTS to round-off."""
    a, _ = runs
    c = graft_compaction(a, tmp_path / "same", "lammps")
    assert (c / "fragmentation" / "bonds.csv").read_text() == (a / "fragmentation" / "bonds.csv").read_text()
    assert "bpm/sphere" in (c / "fragmentation" / "bonded.data").read_text()
    # stabilisation has no walls: round-off only (1e-10), every column.
    ta, tc = thermo(a, "stabilisation"), thermo(c, "stabilisation")
    assert len(ta) == len(tc)
    for col in ta.columns[1:]:
        scale = np.abs(ta[col]).max() or 1.0
        assert np.abs(ta[col] - tc[col]).max() <= 1e-10 * scale, ("stabilisation", col)
    # compression adds the end-wall contacts, where a mesh wall and a region plane differ by ~3e-5 at first touch
    # (see the compaction test) and the end particles' impacts amplify that (kinetic energies part by ~50 % after
    # the first impact, measured): the end-wall forces must agree to 5 % of their largest value (measured 2.2 %),
    # E to 1 %.
    ta, tc = thermo(a, "compression"), thermo(c, "compression")
    assert len(ta) == len(tc)
    cols = ["wall_zlo_force_N", "wall_zhi_force_N"]
    scale = np.abs(ta[cols].to_numpy()).max()
    assert np.abs(ta[cols].to_numpy() - tc[cols].to_numpy()).max() <= 0.05 * scale
    ea, ec = (json.loads((r / "summary.json").read_text())["E_macro_Pa"] for r in (a, c))
    assert ec == pytest.approx(ea, rel=0.01)


@pytest.mark.slow
def test_lammps_two_ranks_same_compaction(runs, tmp_path):
    _, b = runs
    run = tmp_path / "mpi"
    demspec("run", DECKS / "tiny.toml", "--set", "engine.name=lammps", "--set", "engine.ranks=2", "-o", run,
            "--stages", "compaction", "--no-progress", "--no-post", check=True)
    info = json.loads((run / "compaction" / "stage.json").read_text())
    assert info["ranks"] == 2
    assert "2 by 1 by 1 MPI processor grid" in (run / "compaction" / "stdout.txt").read_text() or \
        "MPI processor grid" in (run / "compaction" / "stdout.txt").read_text()
    t1, t2 = thermo(b), thermo(run)
    assert np.allclose(t1["ke_translational_J"], t2["ke_translational_J"], rtol=1e-6, atol=1e-12)


def test_rest_length_contact_is_not_supported(tmp_path):
    proc = demspec("generate", DECKS / "tiny.toml", "--set", "engine.name=lammps", "--set",
                   "fragmentation.rest_length=contact", "-o", tmp_path / "x")
    assert proc.returncode == 2
    assert "fragmentation.rest_length" in proc.stderr + proc.stdout and "not supported" in proc.stderr + proc.stdout
    assert not (tmp_path / "x").exists()


def test_compare_writes_table_and_plots(runs, tmp_path):
    a, b = runs
    out = tmp_path / "cmp"
    proc = demspec("compare", a, b, "-o", out, check=True)
    assert proc.returncode == 0
    table = pd.read_csv(out / "compare.csv")
    for q in ("E_macro_Pa", "D(t) compaction", "side-wall p(t) compaction", "Z(t) compaction",
              "KE translational compaction", "KE translational stabilisation", "stress-strain compression",
              "contacts acting stabilisation", "contacts acting compression"):
        assert q in set(table["quantity"]), q
    acting = table.set_index("quantity").loc["contacts acting stabilisation"]
    assert acting["A"] == acting["B"] == 0                          # contacts = "exclude": none act in either engine
    e = table.set_index("quantity").loc["E_macro_Pa"]
    assert abs(e["relative"]) < 0.01 and e["B_minus_A"] == pytest.approx(e["B"] - e["A"])
    assert "| E_macro_Pa |" in (out / "compare.md").read_text()
    curves = pd.read_csv(out / "curves.csv")
    d = curves[curves["curve"] == "D(t) compaction"]
    assert np.allclose(d["B_minus_A"], 0, atol=1e-12)              # the walls move identically in both engines
    for name in ("density", "pressure", "coordination", "kinetic_energy", "stress_strain", "E"):
        png = out / f"compare_{name}.png"
        assert png.stat().st_size > 1000 and png.read_bytes()[:4] == b"\x89PNG", name


# ---- a small polydisperse specimen ---------------------------------------------------------------------
# decks/tiny.toml with a jiang packing: 205 spheres, radii 1-2 mm (normal law) in 4 size classes (atom types 1-4),
# a 15 x 15 x 30 mm box, compacted by the fast walls for 4 ms (D 0.45 -> 0.595, Z 5.4), compressed at 0.1 m/s
# (at tiny's 0.5 m/s the E fit of this specimen is dynamic: R^2 0.995 and twice the seed scatter).
POLY = ("packing.kind=jiang", "packing.radius_min=0.001", "packing.radius_max=0.002", "packing.target_density=0.45",
        "packing.n_particles=0", "packing.n_layers=4", "box.x=0.015", "box.y=0.015", "box.z=0.03",
        "timestep.size_class_tolerance=0.1", "compaction.time=0.004", "compression.wall_velocity=0.1")
POLY_SETS = [a for kv in POLY for a in ("--set", kv)]
# Seed scatter of this specimen in LIGGGHTS 3.8.0: sample standard deviation over the 10 seeds 10007 10009 10037
# 10039 10061 10067 10069 10079 10091 10093 (POLY as above, whole runs by hand in /tmp, 2026-12-14; docs/lammps.md).
SEED_STD_E_PA = 0.196e9         # E: mean 2.237 GPa, range 1.94-2.46 GPa
SEED_STD_Z_AFTER = 0.131        # Z after bonding: mean 9.648, range 9.45-9.87
SEED_STD_DISTORTION = 0.00084   # shape distortion [%]: mean 0.0013 %, range 0.0004-0.0029 %


@pytest.fixture(scope="module")
def poly(tmp_path_factory, liggghts, lammps):
    """(a) LIGGGHTS, (b) LAMMPS, both whole runs from the same packing; (c) LAMMPS's bonded stages from (a)'s
    compacted state."""
    root = tmp_path_factory.mktemp("poly")
    a, b = root / "liggghts", root / "lammps"
    demspec("run", DECKS / "tiny.toml", *POLY_SETS, "-o", a, "--no-progress", check=True)
    demspec("run", DECKS / "tiny.toml", *POLY_SETS, "--set", "engine.name=lammps", "-o", b, "--no-progress",
            check=True)
    return a, b, graft_compaction(a, root / "lammps-same-state", "lammps")


def final_types(run, stage):
    """Atom types of a stage's end state, by atom id."""
    from demspec.runner.readers import read_last_frame

    return read_last_frame(run / stage / "final.dump", required=("id", "type")).columns["type"]


@pytest.mark.slow
def test_poly_size_classes_reach_lammps(poly):
    """Every particle keeps its size class (atom type) in the LAMMPS bonded stages. The bpm/sphere data file was
    written `id type molecule` where LAMMPS reads `id molecule type`: all particles became type 1 (one viscous
    rate, one contact table for every class) and the class became the molecule id (contacts between classes not
    excluded). A one-class specimen (tiny) cannot show it."""
    a, b, c = poly
    types = final_types(a, "stabilisation")
    assert len(np.unique(types)) >= 3
    for run in (b, c):
        for stage in ("compaction", "stabilisation", "compression"):
            assert np.array_equal(final_types(run, stage), types), (run.name, stage)


@pytest.mark.slow
def test_poly_stabilisation_agrees_from_the_same_compacted_state(poly):
    """From the same compacted state the two engines integrate the same bonded body, damped by the same per-class
    `fix viscous`: every thermo column agrees to 1e-10 of its largest value (round-off: measured 1.5e-12; with the
    type bug the kinetic energy differed by 0.18 of its initial value). Equal masses (rho 4/3 pi r^3 in both
    engines) show in the first row's kinetic energy. The body is damped: the translational kinetic energy falls by
    more than 100x in 3 ms (measured 840x, c = 2000 1/s; with the bug 22x). Contacts act nowhere inside the body
    (contacts = "exclude"), and both engines count 0."""
    a, _, c = poly
    ta, tc = thermo(a, "stabilisation"), thermo(c, "stabilisation")
    assert len(ta) == len(tc) > 100
    for col in ta.columns[1:]:
        scale = np.abs(ta[col]).max() or 1.0
        assert np.abs(ta[col] - tc[col]).max() <= 1e-10 * scale, col
    for t in (ta, tc):
        ke = t["ke_translational_J"].to_numpy()
        assert ke[0] > 1e-3 and ke[-1] < ke[0] / 100.0
        assert (t["n_contacts"] == 0).all()


@pytest.mark.slow
def test_poly_compression_agrees_from_the_same_compacted_state(poly):
    """Same bonds, same stabilised body; the end walls are a mesh (LIGGGHTS) and a region plane (LAMMPS), which
    differ at first touch by ~3e-5 per contact (compaction test). Measured on this specimen: end-wall forces
    within 8e-4 of their largest value, E within 1e-5. Tolerances: 1 % and 1e-3. Z after bonding and the
    distortion come from identical states (the stabilisation test): equal to 1e-9."""
    a, _, c = poly
    ta, tc = thermo(a, "compression"), thermo(c, "compression")
    assert len(ta) == len(tc)
    cols = ["wall_zlo_force_N", "wall_zhi_force_N"]
    scale = np.abs(ta[cols].to_numpy()).max()
    assert scale > 100.0
    assert np.abs(ta[cols].to_numpy() - tc[cols].to_numpy()).max() <= 0.01 * scale
    assert (tc["n_contacts"] == 0).all() and (ta["n_contacts"] == 0).all()
    sa, sc = (json.loads((r / "summary.json").read_text()) for r in (a, c))
    assert sc["E_macro_Pa"] == pytest.approx(sa["E_macro_Pa"], rel=1e-3)
    for key in ("Z_after_bonding", "distortion_percent"):
        assert sc[key] == pytest.approx(sa[key], rel=1e-9, abs=1e-12), key


@pytest.mark.slow
def test_poly_same_packing_within_seed_scatter(poly):
    """Each engine compacts the same packing by itself: past the first wall impacts the two compactions part like
    any two chaotic runs, so the two specimens differ as two seeds do. E, Z after bonding and the shape distortion
    must agree within 3 seed standard deviations of this specimen (SEED_STD_*). Measured at the deck's seed
    10007: E 2.223 vs 1.938 GPa (1.5 sd), Z 9.502 vs 9.580 (0.6 sd), distortion 0.0002 vs 0.0023 % (2.4 sd).
    Over five seeds the engine pairs differed by at most 2.5 sd in E and 1.2 sd in Z; the distortion has a heavy
    tail (one LAMMPS seed: 0.72 %, a surface particle held by two central bonds swinging out 0.24 mm; LIGGGHTS
    gives the same 0.72 % from that compacted state). Before the fix the same-state LAMMPS body (tests above)
    gave E 12 % low and 6x the distortion; at paper scale E was 10 seed deviations off."""
    a, b, _ = poly
    sa, sb = (json.loads((r / "summary.json").read_text()) for r in (a, b))
    assert sa["D_final"] == pytest.approx(sb["D_final"], rel=1e-9)      # the walls move identically
    assert abs(sb["E_macro_Pa"] - sa["E_macro_Pa"]) <= 3 * SEED_STD_E_PA
    assert abs(sb["Z_after_bonding"] - sa["Z_after_bonding"]) <= 3 * SEED_STD_Z_AFTER
    assert abs(sb["distortion_percent"] - sa["distortion_percent"]) <= 3 * SEED_STD_DISTORTION
    for run in (a, b):
        for stage in ("stabilisation", "compression"):
            assert (thermo(run, stage)["n_contacts"] == 0).all(), (run.name, stage)
