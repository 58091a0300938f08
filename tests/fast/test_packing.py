"""generator/packing.py and its builders (lattice.py, jiang.py, packing_csv.py): lattice, jiang (layered
contact-free) and file packings; CSV round trip; errors."""
from __future__ import annotations

import math
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from demspec.generator.jiang import jiang_packing, layer_targets
from demspec.generator.lattice import lattice_packing
from demspec.generator.measures import min_gap
from demspec.generator.packing import Packing, PackingError, build_packing
from demspec.generator.packing_csv import file_packing, read_packing_csv, write_packing_csv
from demspec.generator.physics import packing_density

ROOT = Path(__file__).resolve().parents[2]
POLY = tomllib.loads((ROOT / "decks" / "poly.toml").read_text())
MONO = tomllib.loads((ROOT / "decks" / "mono.toml").read_text())
POLY_BOX = (POLY["box"]["x"], POLY["box"]["y"], POLY["box"]["z"])
MONO_BOX = (MONO["box"]["x"], MONO["box"]["y"], MONO["box"]["z"])
INSERT_PACK_DENSITY = 0.406  # best LIGGGHTS fix insert/pack reached for the poly law (docs/engines.md)


def sphere_volume(r):
    return 4.0 / 3.0 * math.pi * np.asarray(r) ** 3


def independent_gaps(p, r):
    """(d_ij - r_i - r_j) / min(r_i, r_j) for every pair closer than 2 r_max (a plain single cKDTree query)."""
    pr = cKDTree(p).query_pairs(2.0 * r.max() * 1.01, output_type="ndarray")
    i, j = pr[:, 0], pr[:, 1]
    d = np.linalg.norm(p[j] - p[i], axis=1)
    return (d - r[i] - r[j]) / np.minimum(r[i], r[j])


@pytest.fixture(scope="module")
def poly():
    return build_packing(POLY["packing"], POLY_BOX, POLY["seed"])


# ---------------------------------------------------------------------------------------------------------- lattice

def test_lattice_mono_bottom_up_exact_n_cell_centres_and_density():
    pk = build_packing({**MONO["packing"], "fill_order": "bottom-up"}, MONO_BOX, MONO["seed"])
    assert isinstance(pk, Packing)
    assert pk.positions.shape == (3500, 3) and pk.radii.shape == (3500,)
    assert np.all(pk.radii == 0.0019)
    cell = np.array(MONO_BOX) / np.array([10, 10, 40])
    idx = pk.positions / cell - 0.5  # integer cell indices if at centres
    assert np.allclose(idx, np.round(idx), atol=1e-9)
    idx = np.round(idx).astype(int)
    linear = idx[:, 0] + 10 * (idx[:, 1] + 10 * idx[:, 2])
    assert np.array_equal(linear, np.arange(3500))  # x fastest, then y, then z; the first 3500 cells
    assert idx[:, 2].max() == 34  # 35 full layers of 100, the top 5 layers empty
    # D0 = 3500 * 4/3 pi (1.9 mm)^3 / (40 x 40 x 160 mm) = 0.393 (docs/readings.md)
    assert pk.info["packing_density"] == pytest.approx(0.3929, abs=5e-4)
    assert pk.info["kind"] == "lattice" and pk.info["n_particles"] == 3500
    assert pk.info["min_gap"] == pytest.approx(0.004 - 0.0038)
    assert pk.info["size_ratio"] == 1.0


def test_lattice_mono_scenario_as_written():
    pk = build_packing(MONO["packing"], MONO_BOX, MONO["seed"])  # whatever fill order the deck chooses
    assert len(pk.radii) == 3500 and pk.info["fill_order"] == MONO["packing"]["fill_order"]
    assert len(np.unique(pk.positions, axis=0)) == 3500
    assert min_gap(pk.positions, pk.radii) >= 0.004 - 0.0038 - 1e-12


def test_lattice_random_order_is_seeded_distinct_cells():
    a = lattice_packing([10, 10, 40], 3500, 0.0019, MONO_BOX, fill_order="random", seed=10007)
    b = lattice_packing([10, 10, 40], 3500, 0.0019, MONO_BOX, fill_order="random", seed=10007)
    c = lattice_packing([10, 10, 40], 3500, 0.0019, MONO_BOX, fill_order="random", seed=10009)
    assert np.array_equal(a.positions, b.positions)
    assert not np.array_equal(a.positions, c.positions)
    assert len(np.unique(a.positions, axis=0)) == 3500
    assert a.positions[:, 2].max() > 0.150  # top layer cells occupied too (bottom-up would leave them empty)
    assert a.info["fill_order"] == "random"


def test_lattice_centred_takes_the_cells_closest_to_the_centre():
    cells, n = [5, 5, 10], 37
    box = (0.02, 0.02, 0.04)
    pk = lattice_packing(cells, n, 0.0019, box, fill_order="centred")
    all_cells = lattice_packing(cells, 250, 0.0019, box).positions
    centre = np.array(box) / 2
    d_chosen = np.linalg.norm(pk.positions - centre, axis=1)
    chosen = {tuple(p) for p in pk.positions.tolist()}
    d_rest = [np.linalg.norm(np.array(p) - centre) for p in all_cells.tolist() if tuple(p) not in chosen]
    assert len(pk.radii) == n
    assert d_chosen.max() <= min(d_rest) + 1e-15
    assert pk.positions.mean(axis=0) == pytest.approx(centre, abs=0.002)


def test_lattice_errors():
    with pytest.raises(PackingError, match=r"packing\.n_particles = 5000: more than the 4000 lattice cells"):
        lattice_packing([10, 10, 40], 5000, 0.0019, MONO_BOX)
    with pytest.raises(PackingError, match=r"packing\.radius = 0\.0021: larger than half"):
        lattice_packing([10, 10, 40], 3500, 0.0021, MONO_BOX)
    with pytest.raises(PackingError, match=r"packing\.fill_order"):
        lattice_packing([10, 10, 40], 3500, 0.0019, MONO_BOX, fill_order="spiral")
    # exactly half a cell: spheres touch, allowed
    assert len(lattice_packing([10, 10, 40], 10, 0.002, MONO_BOX).radii) == 10


# ---------------------------------------------------------------------------------------------------------- jiang

def test_jiang_poly_meets_target_density_contact_free(poly):
    info = poly.info
    box_volume = np.prod(POLY_BOX)
    # tolerance: the stream is cut at the sphere closest to the target, so |D - D_t| <= half the largest sphere
    tol = 0.5 * sphere_volume(POLY["packing"]["radius_max"]) / box_volume
    assert tol < 5e-4
    assert abs(info["packing_density"] - 0.52) <= tol
    assert info["packing_density"] == pytest.approx(packing_density(poly.radii, POLY_BOX[0] * POLY_BOX[1] * POLY_BOX[2]))
    assert info["packing_density"] > INSERT_PACK_DENSITY + 0.1  # clearly beats LIGGGHTS fix insert/pack
    assert info["honoured"] == ["target_density"]
    assert info["n_particles"] == len(poly.radii) > 1500
    gap = POLY["packing"]["gap"]
    assert independent_gaps(poly.positions, poly.radii).min() >= gap
    assert info["min_gap_relative"] >= gap
    wall = np.concatenate([poly.positions - poly.radii[:, None],
                           np.array(POLY_BOX) - poly.positions - poly.radii[:, None]], axis=1)
    assert np.all(wall >= gap * poly.radii[:, None])


def test_jiang_poly_size_law(poly):
    r, pk = poly.radii, POLY["packing"]
    assert r.min() >= pk["radius_min"] and r.max() <= pk["radius_max"]
    mid, sigma = 0.5 * (pk["radius_min"] + pk["radius_max"]), (pk["radius_max"] - pk["radius_min"]) / 6
    # truncated at +-3 sigma: mean = mid, sd = sigma sqrt(1 - 6 phi(3) / (Phi(3) - Phi(-3))) = 0.9866 sigma
    assert abs(r.mean() - mid) < 4 * sigma / math.sqrt(len(r))
    assert r.std() == pytest.approx(0.9866 * sigma, rel=0.05)
    assert poly.info["size_ratio"] == pytest.approx(r.max() / r.min())
    assert 3.5 < poly.info["size_ratio"] <= pk["radius_max"] / pk["radius_min"]
    assert poly.info["radius_mean"] == pytest.approx(r.mean())


def test_jiang_per_layer_report(poly):
    info, n_layers = poly.info, POLY["packing"]["n_layers"]
    layers = info["layers"]
    assert len(layers) == n_layers == len(info["layer_densities"]) == len(info["layer_targets"])
    u = [layer["undercompaction"] for layer in layers]
    # Ladd's linear rule U_i = U_1 - (U_1 - U_n)(i - 1)/(n - 1), 0.02 -> 0
    assert u == pytest.approx([0.02 - 0.02 * i / (n_layers - 1) for i in range(n_layers)])
    targets = info["layer_targets"]
    assert np.mean(targets) == pytest.approx(0.52)  # normalised: the layers average to the overall target
    assert targets[0] < targets[-1]
    assert targets[-1] / targets[0] == pytest.approx(1.0 / 0.98)
    assert sum(layer["n_particles"] for layer in layers) == info["n_particles"]
    # per-layer solid volume (exact slab intersection) sums to the total
    assert np.mean(info["layer_densities"]) == pytest.approx(info["packing_density"], rel=1e-9)
    for layer in layers:
        assert abs(layer["density"] - layer["target_density"]) < 0.03
    assert info["layer_density_spread"] == pytest.approx(max(info["layer_densities"]) - min(info["layer_densities"]))
    assert info["attempts"] > 0 and info["seconds"] >= 0


def test_layer_targets_uniform_profile():
    u, d = layer_targets(4, 0.5, 0.03, 0.0, "uniform")
    assert u == [0.03] * 4 and d == pytest.approx([0.5] * 4)


def test_jiang_exact_n_particles():
    pk = jiang_packing((0.02, 0.02, 0.04), 0.0008, 0.002, n_particles=700, n_layers=4, seed=10007)
    assert len(pk.radii) == 700 and pk.info["honoured"] == ["n_particles"]
    assert pk.info["target_density"] == pytest.approx(pk.info["packing_density"])
    assert independent_gaps(pk.positions, pk.radii).min() >= 0.001
    assert np.all(pk.positions - pk.radii[:, None] > 0)
    assert np.all(pk.positions + pk.radii[:, None] < np.array([0.02, 0.02, 0.04]))


def test_jiang_deterministic_csv_bytes(tmp_path):
    kw = dict(radius_min=0.0008, radius_max=0.002, target_density=0.5, n_layers=4)
    write_packing_csv(jiang_packing((0.02, 0.02, 0.04), seed=10007, **kw), tmp_path / "a.csv")
    write_packing_csv(jiang_packing((0.02, 0.02, 0.04), seed=10007, **kw), tmp_path / "b.csv")
    write_packing_csv(jiang_packing((0.02, 0.02, 0.04), seed=10009, **kw), tmp_path / "c.csv")
    a, b, c = ((tmp_path / f"{x}.csv").read_bytes() for x in "abc")
    assert a == b
    assert a != c


def test_relaxation_pair_lists_are_complete_after_far_moves():
    """The two-level Verlet lists of the relaxation (_PairLists) hold every pair with
    d_ij < r_i + r_j + push min(r_i, r_j) + s after a refresh (and no other beyond the float32 filter margin, no pair
    twice), both when a few spheres moved beyond the outer skin (ball queries) and when many did (outer rebuild),
    checked against a plain all-pairs cKDTree query in float64."""
    from demspec.generator.relaxation import _PairLists

    rng = np.random.default_rng(5)
    n, box = 3000, 0.05
    r = rng.uniform(0.0008, 0.0025, n)
    P = np.ascontiguousarray(rng.uniform(0.003, box - 0.003, (3, n)))
    gap, push = 0.001, 0.021
    lists = _PairLists(P, r, gap, push)

    def within(extra):
        pr = cKDTree(P.T).query_pairs(2 * r.max() * (1 + push) + lists.s + extra, output_type="ndarray")
        i, j = pr[:, 0], pr[:, 1]
        d = np.linalg.norm(P[:, j] - P[:, i], axis=0)
        k = d < r[i] + r[j] + push * np.minimum(r[i], r[j]) + lists.s + extra
        return set(zip(i[k].tolist(), j[k].tolist()))

    def complete():
        pairs = held()
        return within(0.0) <= pairs <= within(2.0 * lists.margin)

    def held():
        pairs = {(min(a, b), max(a, b)) for a, b in zip(lists.i.tolist(), lists.j.tolist())}
        assert len(pairs) == len(lists.i), "a pair is listed twice"
        return pairs

    assert complete() and len(held()) > 10 * n / 2
    far = rng.choice(n, 12, replace=False)  # fewer than the 30 movers (1 % of n) that force a rebuild
    P[:, far] += rng.normal(0.0, 2.0 * lists.S, (3, 12))
    P += rng.normal(0.0, 0.1 * lists.s, P.shape)
    np.clip(P, 0.0, box, out=P)
    lists.refresh()
    assert lists.builds == 1, "12 movers take the ball-query path, not an outer rebuild"
    assert complete()
    P += rng.normal(0.0, lists.S, P.shape)  # everything moves: the outer list is rebuilt
    lists.refresh()
    assert lists.builds == 2 and complete()


def test_jiang_speed_3500_spheres_under_a_second():
    # poly size law, box of the poly aspect ratio scaled so that 3500 spheres fill it to ~0.52
    a = 0.0483
    jiang_packing((0.02, 0.02, 0.04), 0.000918, 0.003925, target_density=0.3, seed=10007)  # warm up
    t0 = time.perf_counter()
    pk = jiang_packing((a, a, 4 * a), 0.000918, 0.003925, n_particles=3500, seed=10007)
    seconds = time.perf_counter() - t0
    assert len(pk.radii) == 3500 and pk.info["packing_density"] > 0.5
    assert seconds < 1.0, f"3500 spheres took {seconds:.2f} s"


def test_jiang_unreachable_target_says_what_was_reached():
    with pytest.raises(PackingError, match=r"packing\.target_density = 0\.66: not reachable contact-free.*"
                                           r"best contact-free density reached is 0\.\d+"):
        jiang_packing((0.016, 0.016, 0.032), 0.000918, 0.003925, target_density=0.66, n_layers=2, seed=10007)


def test_jiang_errors():
    with pytest.raises(PackingError, match=r"packing\.n_particles = 3499: these 3499 spheres would fill 0\.9\d+ of the box"):
        jiang_packing(POLY_BOX, 0.000918, 0.003925, n_particles=3499)  # the paper's N with radii: impossible
    # both given: the spread is solved for (tests/fast/test_size_basis.py); 100 spheres cannot fill half the box
    with pytest.raises(PackingError, match=r"packing\.n_particles = 100: .*no spread fits; N must lie between"):
        jiang_packing(POLY_BOX, 0.000918, 0.003925, n_particles=100, target_density=0.5)
    with pytest.raises(PackingError, match=r"one of them must be > 0"):
        jiang_packing(POLY_BOX, 0.000918, 0.003925)
    with pytest.raises(PackingError, match=r"packing\.radius_max = 0\.03: .*does not fit"):
        jiang_packing(POLY_BOX, 0.001, 0.03, target_density=0.3)
    with pytest.raises(PackingError, match=r"packing\.radius_max"):
        jiang_packing(POLY_BOX, 0.002, 0.001, target_density=0.3)


# ---------------------------------------------------------------------------------------------------------- file, CSV

def test_csv_round_trip_is_exact(tmp_path, poly):
    path = tmp_path / "packing.csv"
    write_packing_csv(poly, path)
    lines = path.read_text().splitlines()
    assert lines[0] == "id,x,y,z,radius"
    assert lines[1].startswith("1,") and lines[-1].startswith(f"{len(poly.radii)},")
    back = file_packing(path, POLY_BOX)
    assert np.array_equal(back.positions, poly.positions) and np.array_equal(back.radii, poly.radii)
    assert back.info["packing_density"] == pytest.approx(poly.info["packing_density"], rel=1e-15)
    write_packing_csv(back, tmp_path / "again.csv")
    assert (tmp_path / "again.csv").read_bytes() == path.read_bytes()
    assert np.array_equal(read_packing_csv(path).radii, poly.radii)


def test_file_without_ids_columns_by_name_and_via_build_packing(tmp_path):
    (tmp_path / "p.csv").write_text("radius,z,y,x\n0.001,0.002,0.002,0.002\n0.001,0.005,0.002,0.002\n")
    pk = build_packing({"kind": "file", "path": "p.csv"}, (0.01, 0.01, 0.01), 10007, base_dir=tmp_path)
    assert pk.positions.tolist() == [[0.002, 0.002, 0.002], [0.002, 0.002, 0.005]]
    assert pk.info["kind"] == "file" and pk.info["n_particles"] == 2
    assert pk.info["min_gap"] == pytest.approx(0.001)


def test_file_rejects_overlaps_and_out_of_box(tmp_path):
    (tmp_path / "ov.csv").write_text("id,x,y,z,radius\n7,0.002,0.002,0.002,0.001\n9,0.002,0.002,0.0035,0.001\n")
    with pytest.raises(PackingError, match=r"id 7 and id 9 overlap by 0\.0005"):
        file_packing(tmp_path / "ov.csv", (0.01, 0.01, 0.01))
    (tmp_path / "out.csv").write_text("id,x,y,z,radius\n1,0.002,0.002,0.002,0.001\n2,0.0095,0.005,0.005,0.001\n")
    with pytest.raises(PackingError, match=r"particle id 2 .* outside the box"):
        file_packing(tmp_path / "out.csv", (0.01, 0.01, 0.01))
    with pytest.raises(PackingError, match=r"packing\.path"):
        file_packing(tmp_path / "missing.csv", (0.01, 0.01, 0.01))


def test_min_gap_and_density():
    p = np.array([[0.0, 0.0, 0.0], [0.003, 0.0, 0.0], [0.0, 0.01, 0.0]])
    r = np.array([0.001, 0.0015, 0.001])
    assert min_gap(p, r) == pytest.approx(0.0005)
    assert min_gap(p[:1], r[:1]) == math.inf
    assert packing_density(r, 1.0) == pytest.approx(sphere_volume(r).sum())
    with pytest.raises(PackingError, match="packing.kind"):
        build_packing({"kind": "hexagonal"}, (1, 1, 1), 1)


# ---- touching is one definition (fault corpus class 4) -----------------------------------------------------------------

def _fcc_block(n: int, radius: float):
    """Centres of an n x n x n FCC block of touching spheres (lattice constant 2 sqrt(2) R, numpy-built) and the
    box that holds it with every outer sphere touching a wall."""
    import itertools

    a = 2 * math.sqrt(2) * radius
    basis = np.array([(0, 0, 0), (0.5, 0.5, 0), (0.5, 0, 0.5), (0, 0.5, 0.5)])
    cells = np.array(list(itertools.product(range(n), repeat=3)), float)
    pos = (cells[:, None, :] + basis[None]).reshape(-1, 3) * a + radius
    return pos, pos.max(axis=0) + radius, a


def test_touching_tolerance_accepts_round_off_and_refuses_overlap(tmp_path):
    from demspec.generator.physics import TOUCH_TOLERANCE, touching

    pos, box, _ = _fcc_block(3, 0.001)
    tree = cKDTree(pos)
    pairs = tree.query_pairs(0.0021, output_type="ndarray")
    d = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
    assert np.any(d < 0.002) and np.all(np.abs(d / 0.002 - 1) < 1e-14)   # round-off on both sides of contact
    assert touching(d, 0.001, 0.001).all()
    write_packing_csv(Packing(pos, np.full(len(pos), 0.001)), tmp_path / "fcc.csv")
    assert file_packing(tmp_path / "fcc.csv", box).info["n_particles"] == 108
    # an overlap of 10 tolerances is refused, and so is a sphere reaching 10 tolerances through a wall
    squeezed = pos.copy()
    squeezed[1] += (pos[0] - pos[1]) * 10 * TOUCH_TOLERANCE
    write_packing_csv(Packing(squeezed + 1e-4, np.full(len(pos), 0.001)), tmp_path / "over.csv")
    with pytest.raises(PackingError, match="overlap by"):
        file_packing(tmp_path / "over.csv", box + 2e-4)
    with pytest.raises(PackingError, match="outside the box"):
        file_packing(tmp_path / "fcc.csv", box * (1 - 10 * TOUCH_TOLERANCE))


@pytest.mark.engine
def test_touching_fcc_block_has_interior_z12_in_the_engine(tmp_path, liggghts):
    """The engine's own count (LIGGGHTS compute contact/atom with the shared skin) sees every touching pair of a
    numpy-built FCC block: interior Z = 12 at step 0, and every particle's count equals the geometric count of
    postprocess (the same tolerance). Without the skin the interior read 0-9 (2026-12-14)."""
    from conftest import DECKS, demspec
    from demspec.postprocess.metrics import geometric_contacts
    from demspec.runner.readers import iter_dump

    radius = 0.001
    pos, box, a = _fcc_block(4, radius)
    write_packing_csv(Packing(pos, np.full(len(pos), radius)), tmp_path / "fcc.csv")
    side = float(box.max()) * (1 + 1e-9)
    run = tmp_path / "run"
    demspec("run", DECKS / "tiny.toml", "-o", run, "--stages", "compaction", "--no-progress", "--no-post",
            "--set", "packing.kind='file'", "--set", f"packing.path='{tmp_path / 'fcc.csv'}'",
            *[arg for axis in "xyz" for arg in ("--set", f"box.{axis}={side!r}")],
            "--set", "compaction.wall_velocity=[0.001,0.001,0.001]", "--set", "compaction.time=1e-6",
            "--set", "output.dump_interval=1", check=True)
    frame = next(iter(iter_dump(run / "compaction" / "particles.dump")))
    assert frame.timestep == 0
    x, r, engine = frame.positions(), frame["radius"], frame["c_contacts"].astype(int)
    interior = np.all((x > radius + 0.99 * a) & (x < side - radius - 0.99 * a), axis=1)
    assert interior.sum() == 32
    assert np.all(engine[interior] == 12), np.unique(engine[interior], return_counts=True)
    _, geometric = geometric_contacts(x, r)
    assert np.array_equal(engine, geometric)
