"""Bonds that break, in the real LAMMPS, on lattice bars whose peak is known by hand (demspec's own decks: each bar
is a demspec scenario, a file packing of touching spheres run through every stage; tests/support/lattice.py).

- Direct tension of a 3 x 3 x 12 bar (R = 1 mm, nearest-neighbour bonds): the 9 axial bonds of any cross-section
  carry the whole pull, so the peak grip force is 9 f_rc = 9 sigma_t pi r_b^2. Tolerance 0.5 %: what separates the
  grip force from the force in the breaking cross-section is dynamic: the bond dashpots (gamma_n m_ij, set here to
  ~5 % of critical, times the stretching rate 2 v / 11 of each bond: 9e-4 N = 0.06 % of f_rc at 0.01 m/s) and the
  ringing of the bar, whose grips start at full speed (undamped, the peak came out 1.4 % low at 0.01 m/s).
  Measured: 0.99961 at 0.01 m/s, 1.00099 at 0.02 m/s (the LAMMPS prototype: 1.0003 and 1.0008 on a softer bar).
  The two speeds a factor 2 apart agree to 0.3 % (measured 0.14 %).
- The first bonds to break are axial ones (the midpoints of the broken bonds lie between two layers), and the run
  stops past the peak (compression.stop = "post_peak") long before the strain cap.
- Below the first break the force-strain curve is the unbreakable run's (breakage = "none", whole-body contact
  exclusion): the same E to 1 %.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from conftest import demspec
from tests.support.lattice import R, SPACING, bar_scenario

SIGMA_T, TAU_S, LAMBDA = 2e6, 4e6, 0.5
F_RC = SIGMA_T * math.pi * (LAMBDA * R) ** 2          # N, f_rc = sigma_t A


@pytest.fixture(scope="module")
def bars(tmp_path_factory, lammps):
    root = tmp_path_factory.mktemp("bars")
    out = {}
    for name, kwargs in (("v01", {"velocity": 0.01}), ("v02", {"velocity": 0.02}),
                         ("intact", {"velocity": 0.01, "breakage": "none", "final_strain": 3e-4})):
        scenario = bar_scenario(root / name, name=name, **kwargs)
        run = root / name / "run"
        demspec("run", scenario, "-o", run, "--no-progress", "--no-post", check=True, timeout=900)
        out[name] = run
    return out


def thermo(run):
    t = pd.read_csv(run / "tension" / "thermo.csv")
    t["pull_N"] = (t["wall_zlo_force_N"] - t["wall_zhi_force_N"]) / 2.0
    gap = t["wall_zhi_position_m"] - t["wall_zlo_position_m"]
    t["strain"] = gap / gap.iloc[0] - 1.0
    return t


def broken(run):
    rows = []
    text = (run / "tension" / "broken_bonds.dump").read_text().split("ITEM: NUMBER OF ENTRIES\n")
    for block in text[1:]:
        lines = block.splitlines()
        n = int(lines[0])
        head = next(i for i, line in enumerate(lines) if line.startswith("ITEM: ENTRIES"))
        columns = lines[head].split()[2:]
        rows += [dict(zip(columns, map(float, line.split()))) for line in lines[head + 1:head + 1 + n]]
    return pd.DataFrame(rows)


@pytest.mark.parametrize("name", ["v01", "v02"])
def test_peak_force_is_nine_tensile_limits(bars, name):
    t = thermo(bars[name])
    ratio = t["pull_N"].max() / (9 * F_RC)
    assert abs(ratio - 1.0) < 5e-3, ratio
    # both grips carry the same pull (the bar is in equilibrium at the peak)
    peak = t["pull_N"].idxmax()
    assert abs(t["wall_zlo_force_N"][peak] + t["wall_zhi_force_N"][peak]) < 1e-2 * t["pull_N"][peak]


def test_two_speeds_agree(bars):
    a, b = (thermo(bars[n])["pull_N"].max() for n in ("v01", "v02"))
    assert abs(b / a - 1.0) < 3e-3


def test_axial_bonds_break_first_and_the_run_stops_past_the_peak(bars):
    t = thermo(bars["v01"])
    cat = broken(bars["v01"])
    assert len(cat) >= 9 and list(cat.columns[:6]) == ["id1", "id2", "time", "x", "y", "z"]
    first = cat[cat["time"] == cat["time"].min()]
    layer = (first["zref"] - 4 * R) / SPACING                 # lattice layers at 4 mm + k x 2 mm
    assert np.allclose(layer % 1.0, 0.5, atol=1e-6)            # midpoints between two layers: axial bonds
    assert len(first) % 9 == 0
    assert t["n_bonds_broken"].iloc[-1] >= 9
    stage = pd.read_json(bars["v01"] / "tension" / "stage.json", typ="series")
    assert stage["steps"] < stage["steps_planned"] / 2          # fix halt: past the peak, far below the cap
    assert t["pull_N"].iloc[-1] < 0.7 * t["pull_N"].max()


def test_below_the_first_break_the_curve_is_the_unbreakable_one(bars):
    t, u = thermo(bars["v01"]), thermo(bars["intact"])
    first = t.index[t["n_bonds_broken"] > 0][0]
    window = slice(int(0.2 * first), int(0.8 * first))
    e_break = np.polyfit(t["strain"][window], t["pull_N"][window], 1)[0]
    e_intact = np.polyfit(u["strain"][window], u["pull_N"][window], 1)[0]
    assert abs(e_break / e_intact - 1.0) < 1e-2


# ---- shear governs --------------------------------------------------------------------------------------------
# Nine bonds side by side: two 3 x 3 layers 2.1 R apart (alpha 1.06 bonds the nine vertical pairs only; the layers'
# spheres are 2.2 R apart), each layer one grip (centres within 2 R_max of an end), sigma_t = 1e20 Pa (the tensile
# and bending limits out of reach), tau_s = 2 MPa. The deck is demspec's rendered tension deck with its load
# direction turned from z to x: the top grip moves along +x, the bottom one stays, the grip forces are summed along
# x. Neither end of a bond turns (fix move), so each bond carries V / 9 as shear (it tilts by ~6e-3 rad at the
# peak: cos = 0.99998; its stretch gives F_r ~ 2e-4 N): the peak is 9 f_sc within 0.5 % (the shear dashpots add
# gamma_s m_ij v = 0.15 % at 0.005 m/s; measured 1.0021). Columns with a free sphere between the grips do not work as a check: with
# the contact patch's soft bending springs the free sphere turns and the column sways without shearing its bonds.

def shear_run(root, lammps):
    from demspec.generator.scenario import load_scenario
    from demspec.runner.engine import resolve, run_engine
    from demspec.runner.stages import PREPARE, RunContext
    from demspec.runner.thermo import write_thermo_csv

    scenario = bar_scenario(root, name="columns", nx=3, ny=3, nz=2, spacing_xy=2.2 * R, spacing_z=2.1 * R,
                            alpha=1.06, tensile=1e20, shear=2e6, velocity=0.005, final_strain=0.45)
    run = root / "run"
    demspec("run", scenario, "-o", run, "--stages", "compaction,fragmentation,stabilisation", "--no-progress",
            "--no-post", check=True)
    s = load_scenario(scenario)
    work = run / "shear"
    work.mkdir()
    prep = PREPARE["tension"](RunContext(run, s, progress=False, log=lambda m: None), work)
    deck = (work / "in.tension").read_text()
    speed = f"{s['compression']['wall_velocity']:.10g}"
    for old, new in ((f"move linear 0 0 -{speed} units box", "move linear 0 0 0 units box"),
                     (f"move linear 0 0 {speed} units box", f"move linear {speed} 0 0 units box"),
                     ("reduce sum fz", "reduce sum fx")):
        assert old in deck, old
        deck = deck.replace(old, new)
    (work / "in.shear").write_text(deck)
    engine = resolve(dict(s["engine"], executable=lammps))
    result = run_engine(engine, "in.shear", work, "shear", prep.meta["steps"], progress=False)
    t = write_thermo_csv(result.stdout, prep.meta["thermo_columns"], work / "thermo.csv")
    return t, prep.meta["steps"]


def test_peak_shear_force_is_nine_shear_limits(tmp_path, lammps):
    t, planned = shear_run(tmp_path, lammps)
    f_sc = TAU_S / 2 * math.pi * (LAMBDA * R) ** 2            # tau_s = 2 MPa here
    shear = (t["wall_zlo_force_N"] - t["wall_zhi_force_N"]) / 2.0
    ratio = shear.max() / (9 * f_sc)
    assert abs(ratio - 1.0) < 5e-3, ratio
    assert t["n_bonds_broken"].iloc[-1] >= 9
    assert int(t["step"].iloc[-1]) < planned                   # stopped past the peak
