"""The bonds' own modulus (fragmentation.bond_youngs_modulus) in the real LAMMPS, on the lattice bar of the breakage
checks (tests/support/lattice.py: 3 x 3 x 12 touching spheres, nearest-neighbour bpm/rotational bonds, pulled
apart by its grips).

- The bar's axial stiffness is that of 9 chains of bond springs k_r in series, so E_b = 2 E doubles the slope of
  the grip force against strain (Eq. 9 is linear in E). Tolerance 2 %: the grips start at full speed and the bar
  rings about the quasi-static line; the stiffer bar's ringing is faster and less damped (gamma / sqrt(k)), which
  moves a least-squares slope over the same strain window by a fraction of a percent.
- The second run reuses the first's compaction ("compaction: already complete"): the key changes only the stages
  after bonding, so a calibration of it shares the compaction.
- The peak pull is 9 f_rc whatever the stiffness (breakage = "strength": f_rc = sigma_t pi r_b^2).
"""
from __future__ import annotations

import math
import shutil

import numpy as np
import pandas as pd
import pytest

from conftest import demspec
from tests.support.lattice import R, bar_scenario

SIGMA_T, LAMBDA = 2e6, 0.5
F_RC = SIGMA_T * math.pi * (LAMBDA * R) ** 2          # N


@pytest.fixture(scope="module")
def bars(tmp_path_factory, lammps):
    from demspec.generator.scenario import load_scenario

    root = tmp_path_factory.mktemp("bond-modulus")
    scenario = bar_scenario(root / "bar", name="bar", velocity=0.01, final_strain=2e-3)
    e = load_scenario(scenario)["material"]["youngs_modulus"]
    base, stiff = root / "base", root / "stiff"
    demspec("run", scenario, "-o", base, "--no-progress", "--no-post", check=True, timeout=900)
    shutil.copytree(base, stiff)
    proc = demspec("run", scenario, "-o", stiff, "--set", f"fragmentation.bond_youngs_modulus={2 * e!r}", "--force",
                   "--no-progress", "--no-post", check=True, timeout=900)
    return base, stiff, proc.stdout + proc.stderr


def _curve(run):
    t = pd.read_csv(run / "tension" / "thermo.csv")
    pull = (t["wall_zlo_force_N"] - t["wall_zhi_force_N"]) / 2.0
    gap = t["wall_zhi_position_m"] - t["wall_zlo_position_m"]
    return (gap / gap.iloc[0] - 1.0).to_numpy(), pull.to_numpy()


def _slope(run):
    """Least-squares slope of the grip force against strain [N] over 30-90 % of the strain at the peak (the same
    part of each curve: the stiffer bar peaks at half the strain)."""
    strain, pull = _curve(run)
    at_peak = strain[np.argmax(pull)]
    window = (strain > 0.3 * at_peak) & (strain < 0.9 * at_peak)
    assert window.sum() >= 20
    return np.polyfit(strain[window], pull[window], 1)[0]


def test_the_compaction_is_shared(bars):
    assert "compaction: already complete" in bars[2]


def test_twice_the_bond_modulus_doubles_the_stiffness(bars):
    base, stiff, _ = bars
    ratio = _slope(stiff) / _slope(base)
    assert abs(ratio - 2.0) < 0.04, ratio


def test_the_peak_stays_nine_tensile_limits(bars):
    for run in bars[:2]:
        peak = _curve(run)[1].max() / (9 * F_RC)
        assert abs(peak - 1.0) < 1e-2, (run, peak)
