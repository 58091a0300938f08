"""Loose particles: central bonds hold a particle with >= 3 bonds spanning 3D; rotational bonds with one."""
from __future__ import annotations

import itertools

import numpy as np

from demspec.generator.bonds import find_bond_pairs
from demspec.generator.loose import held_particles, largest_component, loose_report


def cubic(n: int, spacing: float = 1.0):
    return np.array(list(itertools.product(range(n), repeat=3)), dtype=float) * spacing


def test_a_simple_cubic_lattice_has_no_loose_particle():
    x = cubic(4)
    pairs, _ = find_bond_pairs(x, np.full(len(x), 0.5), 1.01)
    assert held_particles(x, pairs).all()


def test_a_particle_on_two_bonds_is_loose_with_central_bonds_and_held_with_rotational():
    x = cubic(3)
    pairs, _ = find_bond_pairs(x, np.full(len(x), 0.5), 1.01)
    extra = np.array([[3.0, 0.0, 0.0]])          # sticks out of the x face, bonded to (2,0,0) only ...
    x2 = np.vstack([x, extra + [0.0, 0.5, 0.0]])  # ... and to (2,1,0): two bonds
    new = len(x)
    near = [i for i in range(len(x)) if np.linalg.norm(x[i] - x2[new]) < 1.2]
    pairs2 = np.vstack([pairs, [[i, new] for i in near]])
    assert len(near) == 2
    held = held_particles(x2, pairs2, "central")
    assert not held[new] and held[:new].all()
    assert held_particles(x2, pairs2, "rotational").all()
    report = loose_report(x2, np.full(len(x2), 0.5), pairs2)
    assert report["n_loose"] == 1 and report["ids"] == [new + 1] and "xhi" in report["where"]


def test_three_coplanar_bonds_do_not_hold_a_particle():
    # a particle in the plane z = 0 of a square sheet, bonded to three sheet particles: coplanar bars
    body = cubic(3)
    pairs, _ = find_bond_pairs(body, np.full(len(body), 0.5), 1.01)
    p = np.array([[1.0, 1.0, -0.9]])              # below the z = 0 layer's middle particle: 1 bond out of plane
    x = np.vstack([body, p])
    flat = np.array([[1.0, 1.0, 0.0], [0.0, 1.0, 0.0], [2.0, 1.0, 0.0]])
    ids = [int(np.flatnonzero((body == f).all(axis=1))[0]) for f in flat]
    pairs2 = np.vstack([pairs, [[i, len(body)] for i in ids]])
    held = held_particles(x, pairs2)
    # the three bond directions from p: (0,0,.9), (-1,0,.9), (1,0,.9): they lie in the plane y = const
    assert not held[len(body)]


def test_pruning_propagates_and_fragments_are_loose():
    x = cubic(3)
    pairs, _ = find_bond_pairs(x, np.full(len(x), 0.5), 1.01)
    chain = np.array([[3.0, 1.0, 1.0], [4.0, 1.0, 1.0]])
    far = np.array([[10.0, 10.0, 10.0], [11.0, 10.0, 10.0]])
    x2 = np.vstack([x, chain, far])
    n = len(x)
    centre_face = int(np.flatnonzero((x == [2.0, 1.0, 1.0]).all(axis=1))[0])
    pairs2 = np.vstack([pairs, [[centre_face, n], [n, n + 1], [n + 2, n + 3]]])
    held = held_particles(x2, pairs2)
    assert held[:n].all() and not held[n:].any()
    assert largest_component(len(x2), pairs2)[:n + 2].all()
    assert not largest_component(len(x2), pairs2)[n + 2:].any()


def _compaction_dir(tmp_path, x, r):
    """A compaction stage folder holding the state `x`, `r` (final.dump) and one thermo row."""
    d = tmp_path / "compaction"
    d.mkdir()
    lines = ["ITEM: TIMESTEP", "1000", "ITEM: NUMBER OF ATOMS", str(len(x)), "ITEM: BOX BOUNDS ff ff ff",
             "-0.01 0.01", "-0.01 0.01", "-0.01 0.01",
             "ITEM: ATOMS id type x y z radius vx vy vz omegax omegay omegaz"]
    lines += [f"{i + 1} 1 {p[0]!r} {p[1]!r} {p[2]!r} {float(r[i])!r} 0 0 0 0 0 0" for i, p in enumerate(np.asarray(x).tolist())]
    (d / "final.dump").write_text("\n".join(lines) + "\n")
    (d / "thermo.csv").write_text("step,n_contacts\n1000,60\n")
    return d


def _protruding_body():
    x = cubic(3, 0.002)
    x = np.vstack([x, [0.006, 0.001, 0.0]])        # out of the x face, on two bonds
    return x - 0.002, np.full(len(x), 0.001)


def _fragment(tmp_path, how, engine="liggghts"):
    from demspec.runner.stages import run_fragmentation

    x, r = _protruding_body()
    out = tmp_path / how
    out.mkdir()
    p = {"overlap_factor_alpha": 1.2, "rest_length": "current", "youngs_modulus": 1e9, "poisson_ratio": 0.2,
         "density": 2500.0, "size_class_tolerance": 0.05, "box": {"x": 0.02, "y": 0.02, "z": 0.02},
         "engine": engine, "bond_model": "central", "bond_material": None, "loose_particles": how}
    comp = tmp_path / "compaction"
    if not comp.exists():
        _compaction_dir(tmp_path, x, r)
    return run_fragmentation(p, comp, out), out


def test_fragmentation_reports_the_loose_particle_and_keep_leaves_the_body_whole(tmp_path):
    report, out = _fragment(tmp_path, "keep")
    assert report["n_loose"] == 1 and report["loose"]["ids"] == [28] and "xhi" in report["loose"]["where"]
    assert report["n_particles"] == 28 and "removed_ids" not in report["loose"]
    assert "28 atoms" in (out / "bonded.data").read_text()


def test_remove_drops_the_loose_particle_and_renumbers_the_bonds(tmp_path):
    kept, _ = _fragment(tmp_path, "keep")
    report, out = _fragment(tmp_path, "remove", engine="lammps")
    assert report["loose"]["removed_ids"] == [28] and report["n_particles"] == 27
    assert report["n_bonds"] == kept["n_bonds"] - 2          # its two bonds went with it
    ids = np.loadtxt(out / "bonds.csv", delimiter=",", skiprows=1)[:, :2]
    assert ids.max() <= 27
    assert "27 atoms" in (out / "bonded.data").read_text()
    rest = (out / "rest.dump").read_text().splitlines()
    assert rest[1] == "1000" and rest[3] == "27"


def test_two_minimal_supports_do_not_hold_each_other():
    # two particles outside the x face, each bonded to two body particles and to the other: 3 bonds each, spanning
    # 3D, so each passes the per-particle count; the pair (6 degrees of freedom, 5 bars) is a mechanism
    body = cubic(3)
    pairs, _ = find_bond_pairs(body, np.full(len(body), 0.5), 1.01)
    p1, p2 = np.array([3.0, 0.5, 0.5]), np.array([3.0, 1.5, 0.5])
    x = np.vstack([body, p1, p2])
    n = len(body)

    def at(point):
        return int(np.flatnonzero((body == point).all(axis=1))[0])

    extra = [[at([2, 0, 0]), n], [at([2, 1, 1]), n], [at([2, 1, 0]), n + 1], [at([2, 2, 1]), n + 1], [n, n + 1]]
    pairs2 = np.vstack([pairs, extra])
    held = held_particles(x, pairs2)
    assert held[:n].all() and not held[n] and not held[n + 1]
    # a third firm bond for p1 makes it a firm support of p2 as well: both are held again
    pairs3 = np.vstack([pairs2, [[at([2, 0, 1]), n]]])
    assert held_particles(x, pairs3).all()


def test_protruding_names_the_loose_particles_a_start_plane_would_cut():
    """A loose particle reaching 0.2 below the held body's zlo is cut by a z wall, not by x or y walls; one inside
    the extent is not; held particles are never candidates."""
    from demspec.generator.loose import protruding

    x = np.array([[0.5, 0.5, 0.5], [0.5, 0.5, 3.5], [0.5, 0.5, -0.2], [1.0, 1.0, 2.0]])
    r = np.full(4, 0.5)
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([4.0, 4.0, 4.0])     # the held body's extent
    assert protruding(x, r, [2, 3], lo, hi, "z").tolist() == [2]
    assert protruding(x, r, [2, 3], lo, hi, "xy").tolist() == []
    assert protruding(x, r, [], lo, hi, "xyz").tolist() == []


def test_a_data_file_keeps_the_ids_of_the_rows_it_holds(tmp_path):
    """ids given: the Atoms, Velocities and Bonds sections name the kept particles by their own ids."""
    from demspec.generator.datafile import write_specimen_data

    x = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    write_specimen_data("liggghts", tmp_path / "d.data", x, np.full(3, 0.5), [1, 1, 1], 2500.0, [-1] * 3, [3] * 3, 2,
                        np.array([[0, 1], [1, 2]]), [1e6, 1e6], [1.0, 1.0], velocities=np.zeros((3, 6)),
                        ids=[1, 3, 7])
    text = (tmp_path / "d.data").read_text().split("\n\n")
    sections = {text[i].strip(): text[i + 1] for i in range(len(text) - 1)}
    assert [line.split()[0] for line in sections["Atoms"].splitlines()] == ["1", "3", "7"]
    assert [line.split()[0] for line in sections["Velocities"].splitlines()] == ["1", "3", "7"]
    assert [line.split()[2:] for line in sections["Bonds"].splitlines()] == [["1", "3"], ["3", "7"]]
