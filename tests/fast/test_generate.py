"""`demspec generate`: the files it writes, byte-identical for the same scenario and seed."""
from __future__ import annotations

import pytest

import json

import numpy as np
import pandas as pd

from conftest import DECKS, demspec
from demspec.generator.walls import read_stl_vertices

FILES = ["scenario.toml", "packing.csv", "generate.json", "inputs/packing.data", "inputs/in.compaction"] + [
    f"inputs/meshes/wall_{w}.stl" for w in ("xlo", "xhi", "ylo", "yhi", "zlo", "zhi")]


@pytest.mark.slow
def test_same_scenario_and_seed_give_identical_files(tmp_path):
    for name in ("a", "b"):
        demspec("generate", DECKS / "poly.toml", "-o", tmp_path / name, "--set", "packing.target_density=0.45",
                check=True)
    for f in FILES:
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f
    demspec("generate", DECKS / "poly.toml", "-o", tmp_path / "c", "--set", "packing.target_density=0.45",
            "--set", "seed=10009", check=True)
    assert (tmp_path / "c" / "packing.csv").read_bytes() != (tmp_path / "a" / "packing.csv").read_bytes()


@pytest.mark.slow
def test_poly_generation_report_and_classes(tmp_path):
    proc = demspec("generate", DECKS / "poly.toml", "-o", tmp_path / "poly", check=True)
    report = json.loads((tmp_path / "poly" / "generate.json").read_text())
    packing = pd.read_csv(tmp_path / "poly" / "packing.csv")
    assert list(packing.columns) == ["id", "x", "y", "z", "radius"]
    assert report["physics"]["n_particles"] == len(packing)
    # the poly reading: D0 = 0.52 honoured (within half the largest sphere's volume), size bounds respected
    assert abs(report["physics"]["initial_packing_density"] - 0.52) < 2e-3
    assert packing["radius"].min() >= 0.000918 and packing["radius"].max() <= 0.003925
    classes = report["physics"]["size_classes"]
    assert classes["count"] > 1 and classes["kn_bound"] <= 0.05
    data = (tmp_path / "poly" / "inputs" / "packing.data").read_text()
    assert f"{classes['count'] + 1} atom types" in data
    deck = (tmp_path / "poly" / "inputs" / "in.compaction").read_text()
    assert f"peratomtypepair {classes['count'] + 1}" in deck
    assert "D0 =" in proc.stdout


@pytest.mark.slow
def test_wall_meshes_cover_the_box_faces(tmp_path):
    demspec("generate", DECKS / "mono.toml", "-o", tmp_path / "mono", check=True)
    for w in ("xlo", "xhi", "ylo", "yhi", "zlo", "zhi"):
        v = read_stl_vertices(tmp_path / "mono" / "inputs" / "meshes" / f"wall_{w}.stl")
        axis = "xyz".index(w[0])
        plane = 0.0 if w.endswith("lo") else [0.04, 0.04, 0.16][axis]
        assert np.allclose(v[:, axis], plane)
        others = [i for i in range(3) if i != axis]
        assert np.allclose(v[:, others].min(axis=0), 0) and np.allclose(v[:, others].max(axis=0),
                                                                       [[0.04, 0.04, 0.16][i] for i in others])


def test_info_prints_the_derived_physics():
    proc = demspec("info", DECKS / "mono.toml", check=True)
    assert "k_n [N/m] Eq.9" in proc.stdout and "dt = 2.1801e-07 s" in proc.stdout
    assert "compaction        0.432 s = 1981562 steps" in proc.stdout
    assert "D0 = 0.3928" in proc.stdout
