"""Specimen shapes and the Brazilian test without an engine: the [specimen] keys and their bad input (one line, exit 2,
nothing written), the carving rule, the shape-aware measures on synthetic bodies whose answer is known, and the
splitting stress."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import DECKS
from demspec.errors import ScenarioError
from demspec.generator import shapes as gshapes
from demspec.generator.scenario import load_scenario
from demspec.pipeline import stages_for
from demspec.postprocess import brazilian, metrics, shapes
from tests.support.refusal import assert_generate_refused

CYL = ["specimen.shape='cylinder'", "specimen.diameter=0.016", "specimen.height=0.03"]
DISC = ["specimen.shape='disc'", "specimen.diameter=0.016", "specimen.thickness=0.01"]
BREAK = ["engine.name='lammps'", "engine.executable='lmp'", "fragmentation.bond_model='rotational'",
         "fragmentation.breakage='strength'", "fragmentation.bond_tensile_strength=2e6",
         "fragmentation.bond_shear_strength=4e6", "fragmentation.bond_radius_ratio=0.5"]

BAD = [
    # tiny's box 20 x 20 x 40 mm, each wall 0.6 mm in: the compacted box is 18.8 x 18.8 x 38.8 mm
    (["specimen.shape='cylinder'", "specimen.diameter=0.019", "specimen.height=0.03"],
     "specimen.diameter = 0.019: the cylinder (diameter 0.019 m, height 0.03 m) must fit in the compacted box "
     "0.0188 x 0.0188 x 0.0388 m (box minus the walls' travel 2 v t): diameter must be <= 0.0188 m along x"),
    (["specimen.shape='cylinder'", "specimen.diameter=0.016", "specimen.height=0.039"],
     "specimen.height = 0.039: the cylinder"),
    (["specimen.shape='disc'", "specimen.diameter=0.016", "specimen.thickness=0.02", "test.kind='brazilian'"]
     + BREAK, "specimen.thickness = 0.02: the disc"),
    (["specimen.shape='cylinder'", "specimen.diameter=0.016"],
     "specimen.height = 0.0: must be > 0 (m) when specimen.shape = 'cylinder'"),
    (["specimen.diameter=0.01"], "specimen.diameter = 0.01: is a length of specimen.shape = 'cylinder' or 'disc'"),
    (CYL + ["specimen.thickness=0.01"], "specimen.thickness = 0.01: is a length of specimen.shape = 'disc'"),
    (["specimen.shape='sphere'"], "specimen.shape = 'sphere': must be one of 'prism', 'cylinder', 'disc'"),
    (DISC, "test.kind = 'uniaxial_compression': is not supported on a disc (its axis is y and the load is along z"),
    (DISC + ["test.kind='direct_tension'"], "test.kind = 'direct_tension': is not supported on a disc"),
    (DISC + ["test.kind='brazilian'"],
     "test.kind = 'brazilian': needs engine.name = 'lammps' (not 'liggghts'): the disc must crack, and LIGGGHTS 3.8 "
     "has no breakable bond style"),
    (DISC + ["test.kind='brazilian'", "engine.name='lammps'", "engine.executable='lmp'"],
     "test.kind = 'brazilian': needs fragmentation.breakage = 'strength': its result is the peak load at which the "
     "disc splits, and unbreakable bonds have none"),
    (CYL + BREAK + ["test.kind='brazilian'"], "test.kind = 'brazilian': needs specimen.shape = 'disc' (not 'cylinder')"),
]


@pytest.mark.parametrize("overrides,message", BAD, ids=[b[1][:48] for b in BAD])
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, overrides, message):
    assert_generate_refused(tmp_path, overrides, message)



def _scenario(*overrides):
    return load_scenario(DECKS / "tiny.toml", [o.replace("'", '"') for o in overrides])


def test_confined_compression_refuses_round_shapes():
    """Keyed on test.kind's value: a confined cylinder needs a membrane."""
    s = _scenario(*CYL)
    s["test"]["kind"] = "confined_compression"
    with pytest.raises(ScenarioError, match="specimen.shape = 'cylinder': must be 'prism' with test.kind = "
                                            "'confined_compression': a confined cylinder needs a membrane"):
        gshapes.check(s)
    s["specimen"]["shape"], s["specimen"]["diameter"], s["specimen"]["height"] = "prism", 0.0, 0.0
    gshapes.check(s)


def test_prism_is_the_default_and_brazilian_runs_its_own_stage():
    s = _scenario()
    assert gshapes.specimen(s) == {"shape": "prism", "diameter": 0.0, "height": 0.0, "thickness": 0.0}
    assert not gshapes.is_carved(s) and gshapes.specimen({}) == gshapes.specimen(s)   # an old scenario.toml
    b = _scenario(*DISC, *BREAK, "test.kind='brazilian'")
    assert stages_for(b)[-1] == "brazilian"


def _frame(x, r, ids=None, step=0):
    from demspec.runner.readers import Frame

    x = np.asarray(x, float)
    ids = np.arange(1, len(x) + 1) if ids is None else np.asarray(ids)
    cols = {"id": ids, "x": x[:, 0], "y": x[:, 1], "z": x[:, 2], "radius": np.full(len(x), r)}
    return Frame(timestep=step, natoms=len(x), box=np.zeros((3, 2)), columns=cols, source=Path("synthetic"), index=0)


def _cubic(n, spacing, offset=0.0):
    g = (np.arange(n) + 0.5) * spacing + offset
    return np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)


def test_carving_keeps_the_centres_inside_the_shape():
    """A 40^3 grid of 0.5 mm cells in a 20 mm box: the cylinder D 16 mm, H 12 mm centred on the box keeps the
    points whose centre is inside it; their count is the nominal volume over the cell volume within 1 %."""
    x = _cubic(40, 0.5e-3)
    box = {"x": 0.02, "y": 0.02, "z": 0.02}
    spec = {"shape": "cylinder", "diameter": 0.016, "height": 0.012, "thickness": 0.0}
    kept, report = gshapes.carve(_frame(x, 0.25e-3), box, spec)
    rho = np.hypot(kept["x"] - 0.01, kept["y"] - 0.01)
    assert rho.max() <= 0.008 and np.abs(kept["z"] - 0.01).max() <= 0.006
    assert report["n_kept"] == len(kept["x"]) and len(report["carved_ids"]) == len(x) - report["n_kept"]
    assert abs(report["n_kept"] * 0.5e-3 ** 3 / gshapes.volume(spec) - 1) < 0.01
    disc = {"shape": "disc", "diameter": 0.016, "height": 0.0, "thickness": 0.004}
    kept, _ = gshapes.carve(_frame(x, 0.25e-3), box, disc)
    assert np.hypot(kept["x"] - 0.01, kept["z"] - 0.01).max() <= 0.008 and np.abs(kept["y"] - 0.01).max() <= 0.002
    with pytest.raises(ValueError, match="sticks out of the compacted body along x"):
        gshapes.carve(_frame(x, 0.25e-3), box, dict(spec, diameter=0.021))


def _cylinder_points(radius, height, spacing):
    g = _cubic(int(2 * max(radius, height / 2) / spacing) + 2, spacing, -max(radius, height / 2) - spacing)
    return g[(np.hypot(g[:, 0], g[:, 1]) <= radius) & (np.abs(g[:, 2]) <= height / 2)]


CYLINDER = {"shape": "cylinder", "diameter": 0.016, "height": 0.03, "thickness": 0.0}


def test_cylinder_lateral_strain_is_the_radial_strain_of_its_mantle():
    """A body stretched by (1 + e_r) across the axis and (1 - e_a) along it, about its centroid, frame by frame:
    the lateral strain is e_r and the axial strain of the layers e_a, exactly; nu = e_r / e_a."""
    x0 = _cylinder_points(8e-3, 30e-3, 1e-3) + [0.01, 0.01, 0.02]
    c = x0.mean(axis=0)
    frames = []
    for k, e in enumerate(np.linspace(0, 1e-3, 6)):
        x = c + (x0 - c) * [1 + 0.25 * e, 1 + 0.25 * e, 1 - e]
        frames.append(_frame(x, 0.5e-3, step=100 * k))
    lateral, info, method = shapes.lateral_table(frames, None, {"specimen": CYLINDER})
    e = np.linspace(0, 1e-3, 6)
    assert np.allclose(lateral["lateral_strain"], 0.25 * e, rtol=1e-9, atol=1e-12)
    assert np.allclose(lateral["lateral_strain_x"], 0.25 * e, rtol=1e-9, atol=1e-12)
    assert np.allclose(lateral["axial_strain_layers"], e, rtol=1e-9, atol=1e-12)
    assert "radial" in method and info["n_mantle"] > 0
    table = pd.DataFrame({"step": lateral["step"], "axial_strain": e})
    nu = metrics.poisson_ratio(lateral, table, (0, 500))
    assert math.isclose(nu["nu"], 0.25, rel_tol=1e-9)


def test_prism_lateral_table_is_todays():
    x0 = _cubic(8, 2e-3)
    frames = [_frame(x0 * [1 + 0.2 * e, 1 + 0.2 * e, 1 - e], 1e-3, step=k) for k, e in enumerate([0, 1e-3, 2e-3])]
    lateral, info, method = shapes.lateral_table(frames, None, {})
    layers, info0 = metrics.layer_table(frames)
    pd.testing.assert_frame_equal(lateral, metrics.lateral_strain_table(layers))
    assert method == metrics.NU_METHOD and info == info0


def test_distortion_against_the_shape():
    """A cylinder whose +x half stretches along x, its surface moving out by up to 0.1 mm (an oval): the +x mantle
    quadrant shows it (the largest face), the -x one and the flat faces much less."""
    x0 = _cylinder_points(8e-3, 30e-3, 1e-3) + [0.01, 0.01, 0.02]
    x1 = x0.copy()
    x1[:, 0] += np.where(x0[:, 0] > 0.01, 1e-4 * (x0[:, 0] - 0.01) / 8e-3, 0.0)
    table, info = shapes.round_layer_table([_frame(x0, 0.5e-3), _frame(x1, 0.5e-3, step=1)], None, CYLINDER)
    dist = shapes.shape_distortion_table(table, info).iloc[-1]
    assert dist["distortion_shape_percent"] == dist["distortion_mantle_pa_percent"]
    # the +x quadrant's layer particles moved out radially by 0.1 mm cos^2(angle) (0.082 mm on average over +-45
    # degrees), less the centroid's shift along x (~0.02 mm) times cos(angle): ~0.063 mm
    assert 0.055e-3 < dist["expansion_mantle_pa_m"] < 0.07e-3
    assert abs(dist["expansion_mantle_na_m"]) < 0.5 * dist["expansion_mantle_pa_m"]
    assert dist["distortion_zmax_percent"] < 1e-9


def test_surface_and_interior_of_a_simple_cubic_body():
    """Touching spheres on a simple cubic lattice fill pi/6 of space. A cylinder carved from it has, in its interior,
    exactly the solid fraction the uncarved lattice has there (carving by centre removes nothing within 2 R_max of
    the interior), about pi/6 (3 %: the lattice is commensurate with the sampling grid and the region's edges), six
    bonds per particle, and fewer in the surface shell, whose solid fraction is lower."""
    from demspec.generator.bonds import find_bond_pairs

    spec, centre = CYLINDER | {"height": 0.016, "diameter": 0.036}, [0.02, 0.02, 0.02]
    x = _cubic(20, 2e-3)
    r = np.full(len(x), 1e-3)
    keep = gshapes.inside(x, spec, centre)
    pairs, _ = find_bond_pairs(x[keep], r[keep], 1.05)
    sv = shapes.surface_vs_interior(x[keep], r[keep], pairs, spec, centre, spacing=0.2313e-3)
    bounds = list(zip(x[keep].min(axis=0) - 1e-3, x[keep].max(axis=0) + 1e-3))
    whole = shapes.solid_fraction(x, r, lambda g: shapes.surface_depth(g, spec, centre) > 2e-3, bounds, 0.2313e-3)
    assert sv["solid_fraction_interior"] == whole
    assert abs(sv["solid_fraction_interior"] / (math.pi / 6) - 1) < 0.03
    assert sv["Z_interior"] == 6.0 and sv["Z_shell"] < 5.0
    assert sv["solid_fraction_shell"] < 0.99 * sv["solid_fraction_interior"]


def test_splitting_stress_and_first_breaks():
    """sigma = 2 P / (pi D t): 1 kN on a 50 mm x 25 mm disc is 0.509 MPa; the table's peak gives sigma_t."""
    assert math.isclose(float(brazilian.splitting_stress(1000.0, 0.05, 0.025)), 2000 / (math.pi * 0.05 * 0.025))
    th = pd.DataFrame({"step": [0, 10, 20, 30], "time_s": [0, 1e-6, 2e-6, 3e-6],
                       "wall_zlo_position_m": [0.0, 1e-5, 2e-5, 3e-5], "wall_zhi_position_m": [0.05, 0.04999,
                                                                                              0.04998, 0.04997],
                       "wall_zlo_force_N": [0, -400, -1000, -100], "wall_zhi_force_N": [0, 600, 1000, 100]})
    t = brazilian.brazilian_table(th, 0.05, 0.025)
    assert np.allclose(t["displacement_m"], [0, 2e-5, 4e-5, 6e-5]) and np.allclose(t["load_N"], [0, 500, 1000, 100])
    assert math.isclose(t["splitting_stress_Pa"].max(), 2000 / (math.pi * 0.05 * 0.025))
    cat = pd.DataFrame({"step": [5, 5, 9], "x_m": [0.0251, 0.0249, 0.04], "z_m": [0.025, 0.026, 0.025]})
    where = brazilian.first_breaks(cat, (0.025, 0.025), 0.025, 1)
    assert where["first"]["n"] == 2 and math.isclose(where["first"]["from_loaded_diameter_m"]["max"], 1e-4,
                                                     rel_tol=1e-6)
    assert where["all"]["from_loaded_diameter_m"]["max"] == pytest.approx(0.015)


def test_shapes_share_the_compaction_and_the_prism_keeps_its_parameters(tmp_path):
    """The compaction deck of a cylinder is the prism's (comments aside: the same stage identity, so a sweep over
    shapes compacts once); the prism's fragmentation parameters have no specimen entry (its identity as before)."""
    from demspec.generator.generate import generate
    from demspec.runner import rundir
    from demspec.runner.stages import fragmentation_parameters

    prism, cylinder = _scenario(), _scenario(*CYL)
    digests = []
    for name, s in (("prism", prism), ("cylinder", cylinder)):
        generate(s, tmp_path / name)
        digests.append(rundir.deck_digest((tmp_path / name / rundir.COMPACTION_DECK).read_text()))
    assert digests[0] == digests[1]
    assert "specimen" not in fragmentation_parameters(prism)
    assert fragmentation_parameters(cylinder)["specimen"]["shape"] == "cylinder"


def test_brazilian_stop_waits_for_bonds_across_the_loaded_diameter():
    """The bonds across the plane x = x_c are counted (two centres on either side; a bond in the plane or beside it
    is not), and the stop is armed after more than half of them broke (0 crossing: after the first break)."""
    from demspec.generator.brazilian import SPLIT_ARM_FRACTION, crossing_bonds, split_arm

    x = np.array([[-1.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0], [-0.5, 0, 1], [0.0, 0, 2]]) * 1e-3 + [0.05, 0, 0]
    pairs = [(0, 1), (1, 2), (3, 2), (0, 3), (4, 1)]
    assert crossing_bonds(x, pairs, 0.05) == 2
    assert SPLIT_ARM_FRACTION == 0.5 and split_arm(2) == 1 and split_arm(301) == 150 and split_arm(0) == 0


def test_curved_jaws_grip_the_rim_under_their_arc_and_scale_sigma_t():
    """Hondros's centre stress under a uniform radial pressure over 2 alpha: k = (sin 2a - a)/a, 1 for a line load,
    0.960 at 20 deg and 0.910 at 30 deg; a jaw holds the rim particles (centres within R_max of D/2) within alpha of
    its end of the loaded diameter, the loose ones excluded; a jaw angle with another test kind is refused."""
    from demspec.generator.brazilian import arc_factor, jaw_ids

    assert arc_factor(0.0) == 1.0
    assert arc_factor(20.0) == pytest.approx(0.9596, abs=1e-4) and arc_factor(30.0) == pytest.approx(0.9099, abs=1e-4)
    c = np.array([0.05, 0.01, 0.05])
    x = c + np.array([[0, 0, -0.048], [0.012, 0, -0.047], [0, 0, 0.0485], [0, 0, 0.040], [0.048, 0, 0.0],
                      [0.003, 0, 0.0475]])
    jaws = jaw_ids([1, 2, 3, 4, 5, 6], x, np.full(6, 0.003), c, 0.1, 20.0, exclude=[6])
    # 2: 14 deg off the axis (> 10); 4: 10 mm inside the rim; 5: on the x axis; 6: loose
    assert jaws["zlo"] == [1] and jaws["zhi"] == [3] and jaws["depth"] == 0.003
    assert math.isclose(float(brazilian.splitting_stress(1000.0, 0.05, 0.025, arc_factor(30.0))),
                        0.9099 * 2000 / (math.pi * 0.05 * 0.025), rel_tol=1e-4)
    with pytest.raises(ScenarioError, match="compression.jaw_angle"):
        _scenario(*CYL, "compression.jaw_angle=20")
