"""The compaction deck in the real LIGGGHTS on decks/tiny.toml: the physics of six walls closing in.

Tolerances: wall positions agree with v t to 1e-6 m (the engine writes mesh vertices with 6 significant digits,
i.e. ~2e-8 m on a 0.02 m box, and t is a whole number of steps); contacts counted by the engine and by geometry
agree exactly on the same frame (both use |x_ij| < R_i + R_j).
"""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from scipy.spatial import cKDTree

from demspec.generator.scenario import load_scenario
from demspec.generator.walls import read_stl_vertices
from demspec.runner.readers import iter_dump, read_last_frame

WALLS = ("xlo", "xhi", "ylo", "yhi", "zlo", "zhi")


@pytest.fixture(scope="module")
def run(tiny_compaction):
    s = load_scenario(tiny_compaction / "scenario.toml")
    thermo = pd.read_csv(tiny_compaction / "compaction" / "thermo.csv")
    packing = pd.read_csv(tiny_compaction / "packing.csv")
    return s, thermo, packing, tiny_compaction


def test_thermo_csv_has_every_column(run):
    _, thermo, _, _ = run
    expected = ["step", "time_s", "ke_translational_J", "ke_rotational_J", "n_contacts"]
    expected += [f"wall_{w}_{q}" for w in WALLS for q in ("position_m", "force_N")]
    assert list(thermo.columns) == expected
    assert thermo["step"].is_monotonic_increasing and thermo["step"].iloc[0] == 0
    assert np.allclose(thermo["time_s"], thermo["step"] * json.loads(
        (run[3] / "compaction" / "stage.json").read_text())["dt_s"], rtol=1e-9)


def test_walls_moved_by_v_t(run):
    s, thermo, _, run_dir = run
    v = s["compaction"]["wall_velocity"]
    t_end = thermo["time_s"].iloc[-1]
    (stl,) = (run_dir / "compaction").glob("final_walls_*.stl")
    vertices = read_stl_vertices(stl)
    box = [s["box"]["x"], s["box"]["y"], s["box"]["z"]]
    for axis in range(3):
        coords = np.unique(np.round(vertices[:, axis], 7))
        # the planes perpendicular to this axis are at v t and L - v t (the other walls' vertices span the box)
        lo, hi = v[axis] * t_end, box[axis] - v[axis] * t_end
        assert np.min(np.abs(coords - lo)) < 1e-6, (axis, coords, lo)
        assert np.min(np.abs(coords - hi)) < 1e-6, (axis, coords, hi)
    for w in WALLS:
        axis = "xyz".index(w[0])
        start = 0.0 if w.endswith("lo") else box[axis]
        sign = 1 if w.endswith("lo") else -1
        assert np.allclose(thermo[f"wall_{w}_position_m"], start + sign * v[axis] * thermo["time_s"], atol=1e-12)


def test_packing_density_rose(run):
    _, thermo, packing, _ = run
    solid = np.sum(4 / 3 * np.pi * packing["radius"] ** 3)
    volume = np.prod([thermo[f"wall_{a}hi_position_m"].to_numpy() - thermo[f"wall_{a}lo_position_m"].to_numpy()
                      for a in "xyz"], axis=0)
    density = solid / volume
    assert density[0] == pytest.approx(200 * 4 / 3 * np.pi * 0.0019 ** 3 / (0.02 * 0.02 * 0.04), rel=1e-9)
    assert np.all(np.diff(density) > 0)
    assert density[-1] > 1.1 * density[0]


def test_zero_force_before_contact_positive_after(run):
    s, thermo, _, _ = run
    # lattice: cell centres 2 mm from the side walls, radius 1.9 mm -> first touch after 0.1 mm of wall travel
    v = s["compaction"]["wall_velocity"][0]
    t_touch = (0.002 - 0.0019) / v
    before = thermo[thermo["time_s"] < 0.99 * t_touch]
    after = thermo[thermo["time_s"] > 0.8 * thermo["time_s"].iloc[-1]]
    assert len(before) >= 5
    for w in ("xlo", "xhi", "ylo", "yhi"):
        assert (before[f"wall_{w}_force_N"] == 0).all(), w
        # the particles push each wall outwards (-x on xlo, +x on xhi), never pull it; a lattice row may bounce
        # off a wall between two thermo rows, so most (not all) late rows carry a force
        sign = -1 if w.endswith("lo") else 1
        late = sign * after[f"wall_{w}_force_N"]
        assert (late >= 0).all(), w
        assert (late > 0).mean() > 0.5, w
        assert late.mean() > 0, w
    assert (before["n_contacts"] == 0).all()
    assert after["n_contacts"].iloc[-1] > 0


def test_no_particle_lost_or_outside_the_walls(run):
    s, thermo, packing, run_dir = run
    final = read_last_frame(run_dir / "compaction" / "final.dump")
    assert final.natoms == len(packing) == 200
    x, r = final.positions(), final["radius"]
    last = thermo.iloc[-1]
    for axis, a in enumerate("xyz"):
        lo, hi = last[f"wall_{a}lo_position_m"], last[f"wall_{a}hi_position_m"]
        # a particle may overlap a wall by a small fraction of its radius (Hooke contact), never cross it
        assert np.all(x[:, axis] - lo > 0.9 * r), a
        assert np.all(hi - x[:, axis] > 0.9 * r), a


def test_engine_contacts_match_geometry(run):
    _, _, _, run_dir = run
    frames = list(iter_dump(run_dir / "compaction" / "particles.dump"))
    assert len(frames) >= 3
    checked = 0
    for frame in frames:
        x, r = frame.positions(), frame["radius"]
        pairs = cKDTree(x).query_pairs(2 * r.max(), output_type="ndarray")
        d = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1)
        geometric = np.bincount(pairs[d < r[pairs[:, 0]] + r[pairs[:, 1]]].ravel(), minlength=len(r))
        assert np.array_equal(geometric, frame["c_contacts"].astype(int)), frame.timestep
        checked += int(geometric.sum() > 0)
    assert checked >= 1


def test_stage_marker_and_outputs(run):
    _, _, _, run_dir = run
    info = json.loads((run_dir / "compaction" / "stage.json").read_text())
    assert info["engine"] == "liggghts" and "LIGGGHTS" in info["engine_version"]
    assert info["steps"] == info["steps_planned"] > 1000
    assert info["particle_steps_per_s"] > 1e5
    for name in ("in.compaction", "log.liggghts", "stdout.txt", "particles.dump", "final.restart", "final.dump"):
        assert (run_dir / "compaction" / name).stat().st_size > 0, name
    assert not (run_dir / "compaction.partial").exists()
