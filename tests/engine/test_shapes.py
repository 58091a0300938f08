"""Carved specimens and the Brazilian test in the real engines, on small bodies (one rank, one engine at a time).

- A cylinder (D 13 mm, H 28 mm) carved from a 402-sphere polydisperse compaction (radii 0.8-1.6 mm, box
  15 x 15 x 30 mm, LAMMPS) keeps, after the load-free stabilisation, the compacted packing's solid fraction in its
  interior (the centres deeper than 2 R_max inside the cut; a grid sampling of the spheres) within 1 %: carving
  removes nothing there and the carved body does not loosen (measured over seeds 10007, 10009, 10037: -0.02 %,
  +0.13 %, +0.004 %). Against the compacted box's own interior (inset 2 R_max from the walls, a region of other
  particles) it is within 3 %: the local solid fraction of a region of ~65 particles scatters by ~1.3 % between
  seeds (measured -2.3 %, -1.6 %, -0.3 %).
- Its uniaxial E and the prism's from the same compaction agree within 20 %: 2x the seed scatter of E of a body
  this small (8.8 % for 205 spheres, tests/engine/test_lammps.py; 2.8 % prism, 4.0 % cylinder over 3 seeds here).
  Measured E_cyl / E_prism 1.069, 1.169, 1.034 (seeds as above): the cylinder is the stiffer, as its cross-section is
  the denser (the prism's A0 includes the depleted layers against the compaction walls: the box holds 0.595 solid,
  its interior 0.65).
- Direct tension runs on a cylinder in LIGGGHTS (planar grips: the end layers) with the cylinder's own A0.
- A Brazilian disc (D 20 mm, t 5 mm, 270 touching spheres R = 1 mm of a triangular lattice, bonds that break,
  LAMMPS) splits: its first bonds break in tension across the loaded diameter at the centre (measured 0.06 R of
  the disc from it), sigma_t = 2 P / (pi D t) from the thermo's peak load, and the run stops past the peak.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from conftest import DECKS, demspec
from tests.support.lattice import R, disc_scenario

POLY = ("packing.kind=jiang", "packing.radius_min=0.0008", "packing.radius_max=0.0016",
        "packing.target_density=0.45", "packing.n_particles=0", "packing.n_layers=4", "box.x=0.015", "box.y=0.015",
        "box.z=0.03", "timestep.size_class_tolerance=0.1", "compaction.time=0.004", "compression.wall_velocity=0.1")
CYLINDER = ("specimen.shape=cylinder", "specimen.diameter=0.013", "specimen.height=0.028")
LAMMPS = ("engine.name=lammps", "engine.executable=lmp")
SPEC = {"shape": "cylinder", "diameter": 0.013, "height": 0.028, "thickness": 0.0}


def _sets(*groups):
    return [a for g in groups for kv in g for a in ("--set", kv)]


@pytest.fixture(scope="module")
def pair(tmp_path_factory, lammps):
    """The prism and the cylinder of the same compaction (same scenario and seed: the same packing)."""
    root = tmp_path_factory.mktemp("shapes")
    prism, cylinder = root / "prism", root / "cylinder"
    demspec("run", DECKS / "tiny.toml", *_sets(POLY, LAMMPS), "-o", prism, "--no-progress", check=True)
    demspec("run", DECKS / "tiny.toml", *_sets(POLY, LAMMPS, CYLINDER), "-o", cylinder, "--no-progress", check=True)
    return prism, cylinder


def summary(run):
    return json.loads((run / "summary.json").read_text())


def _solid_fraction(dump, region, spacing):
    from demspec.postprocess import shapes
    from demspec.runner.rundir import read_last_frame

    fr = read_last_frame(dump, required=("id", "x", "y", "z", "radius"))
    x, r = fr.positions(), fr["radius"]
    bounds = list(zip((x - r[:, None]).min(axis=0), (x + r[:, None]).max(axis=0)))
    return shapes.solid_fraction(x, r, region, bounds, spacing)


def test_cylinder_interior_keeps_the_compacted_density(pair):
    from demspec.postprocess import shapes

    prism, cylinder = pair
    s = summary(cylinder)
    assert s["specimen"]["n_kept"] < s["specimen"]["n_compacted"] == summary(prism)["n_particles"]
    centre, r_max, sp = np.array([0.0075, 0.0075, 0.015]), 0.0016, 0.25e-3
    interior = lambda g: shapes.surface_depth(g, SPEC, centre) > 2 * r_max           # noqa: E731
    compacted = _solid_fraction(cylinder / "compaction" / "final.dump", interior, sp)
    stabilised = _solid_fraction(cylinder / "stabilisation" / "final.dump", interior, sp)
    assert abs(stabilised / compacted - 1) < 0.01, (stabilised, compacted)
    th = pd.read_csv(prism / "compaction" / "thermo.csv").iloc[-1]
    lo = np.array([th[f"wall_{a}lo_position_m"] for a in "xyz"]) + 2 * r_max
    hi = np.array([th[f"wall_{a}hi_position_m"] for a in "xyz"]) - 2 * r_max
    box = _solid_fraction(prism / "compaction" / "final.dump", lambda g: np.all((g > lo) & (g < hi), axis=1), sp)
    assert abs(stabilised / box - 1) < 0.03, (stabilised, box)
    # the cut surface: a shell of lower solid fraction and fewer bonds per particle than the interior
    surface = s["specimen"]["surface"]
    assert surface["solid_fraction_shell"] < surface["solid_fraction_interior"]
    assert surface["Z_shell"] < 0.8 * surface["Z_interior"]


def test_cylinder_and_prism_E_agree_and_use_their_own_measures(pair):
    prism, cylinder = pair
    p, c = summary(prism), summary(cylinder)
    assert abs(c["E_macro_Pa"] / p["E_macro_Pa"] - 1) < 0.20, (c["E_macro_Pa"], p["E_macro_Pa"])
    assert math.isclose(c["compression"]["A0_m2"], math.pi * 0.013 ** 2 / 4, rel_tol=1e-12)
    assert p["compression"]["A0_m2"] > 0.013 ** 2                     # the prism keeps its bounding box
    assert "mantle" in c["nu_method"] and 0.1 < c["nu_macro"] < 0.4 and abs(c["nu_macro"] - p["nu_macro"]) < 0.05
    assert set(c["distortion_shape_faces_percent"]) == {"mantle_pa", "mantle_pb", "mantle_na", "mantle_nb", "zmin",
                                                        "zmax"}
    assert c["distortion_percent"] < 0.01 and "shape" in c["plots"]
    assert "specimen" not in p and "distortion_shape_faces_percent" not in p


def test_direct_tension_on_a_cylinder_in_liggghts(tmp_path, liggghts):
    run = tmp_path / "run"
    demspec("run", DECKS / "tiny.toml", *_sets(POLY, CYLINDER, ("test.kind=direct_tension",)), "-o", run,
            "--no-progress", check=True)
    s = summary(run)
    assert s["engine"] == "liggghts" and s["stage_status"]["tension"] == "complete"
    assert math.isclose(s["tension"]["A0_m2"], math.pi * 0.013 ** 2 / 4, rel_tol=1e-12)
    assert 1e9 < s["E_macro_Pa"] < 5e9 and s["E_r2"] > 0.99


def test_brazilian_lattice_disc_splits_across_the_loaded_diameter(tmp_path, lammps):
    scenario = disc_scenario(tmp_path, thermo_interval=10)
    run = tmp_path / "run"
    demspec("run", scenario, "-o", run, "--no-progress", check=True, timeout=300)
    s = summary(run)
    th = pd.read_csv(run / "brazilian" / "thermo.csv")
    peak = ((th["wall_zlo_force_N"].abs() + th["wall_zhi_force_N"].abs()) / 2).max()
    D, t = 20 * R, 5 * R
    assert math.isclose(s["tensile_strength_Pa"], 2 * peak / (math.pi * D * t), rel_tol=1e-9)
    assert s["strength_Pa"] == s["tensile_strength_Pa"] and s["n_bonds_broken"] > 0
    first = s["brazilian"]["first_breaks"]["first"]
    assert first["from_loaded_diameter_m"]["max"] < 2 * R               # within one particle of the line
    assert first["from_centre_over_radius"]["max"] < 0.3                # near the centre, not at a wall
    cat = pd.read_csv(run / "brazilian" / "broken_bonds.csv")
    opening = cat[cat["step"] == cat["step"].min()]
    assert (opening["mode"] == "tension").all() and (opening["angle_to_load_axis_deg"] > 80).all()
    stage = json.loads((run / "brazilian" / "stage.json").read_text())
    assert stage["steps"] < stage["steps_planned"]                       # stopped past the peak
    assert {"fig12", "fig13", "fig14", "fig15", "brazilian"} <= set(s["plots"])


def test_brazilian_lattice_disc_with_curved_jaws_splits_across_the_loaded_diameter(tmp_path, lammps):
    """Curved jaws (compression.jaw_angle = 45 deg: the rim particles under the arc, 6 per jaw on this lattice)
    move rigidly and load the disc; sigma_t carries Hondros's arc factor k = (sin 2a - a)/a = 0.8006, and the disc
    opens in tension along the loaded diameter."""
    import tomllib

    import tomli_w

    scenario = disc_scenario(tmp_path, thermo_interval=10)
    doc = tomllib.loads(scenario.read_text())
    doc["compression"]["jaw_angle"] = 45.0
    scenario.write_text(tomli_w.dumps(doc))
    run = tmp_path / "run"
    demspec("run", scenario, "-o", run, "--no-progress", check=True, timeout=300)
    s = summary(run)
    deck = (run / "brazilian" / "in.brazilian").read_text()
    assert "fix             move_zlo jaw_zlo move linear" in deck and "wall/gran/region" not in deck
    th = pd.read_csv(run / "brazilian" / "thermo.csv")
    peak = ((th["wall_zlo_force_N"].abs() + th["wall_zhi_force_N"].abs()) / 2).max()
    D, t, a = 20 * R, 5 * R, math.radians(22.5)
    k = (math.sin(2 * a) - a) / a
    assert s["brazilian"]["arc_factor"] == pytest.approx(k, rel=1e-12) and k == pytest.approx(0.8006, abs=1e-4)
    assert math.isclose(s["tensile_strength_Pa"], k * 2 * peak / (math.pi * D * t), rel_tol=1e-9)
    # a disc 10 particles across opens at the jaws' edges (0.26 R off the line, 0.74 R from the centre), and every
    # break lies along the loaded diameter: the split (the walls' test above opens it at the centre)
    where = s["brazilian"]["first_breaks"]
    assert where["first"]["from_loaded_diameter_over_radius"]["max"] < 0.3
    assert where["all"]["from_loaded_diameter_over_radius"]["max"] < 0.4 and where["all"]["n"] > 20
    cat = pd.read_csv(run / "brazilian" / "broken_bonds.csv")
    opening = cat[cat["step"] == cat["step"].min()]
    assert (opening["mode"] == "tension").all()
    stage = json.loads((run / "brazilian" / "stage.json").read_text())
    assert stage["steps"] < stage["steps_planned"]                       # stopped past the peak
