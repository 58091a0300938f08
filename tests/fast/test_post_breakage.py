"""A test run to failure, post-processed without an engine: the broken-bond catalogue on LAMMPS's own records of
lattice bodies (tests/fast/data/breakage, cut from LAMMPS 2025 runs), the strength metrics and their definitions,
and post() on a synthetic compression to failure (tests.support.synthetic.make_breakage_run)."""
import json
import math
import os
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from demspec.pipeline import METRIC_STAGE, STAGE
from demspec.postprocess import breakage, failure, strength
from demspec.postprocess.pipeline import post
from demspec.postprocess.report import format_headline, headline_numbers
from demspec.runner.readers import iter_dump
from tests.support.synthetic import BREAK, SYNTH, make_breakage_run, make_synthetic_run, write_broken_dump

DATA = Path(__file__).parent / "data" / "breakage"
# the prototype decks' bonds (R = 1 mm, lambda = 0.5): k_r, k_s [N/m], k_t = k_s r_b^2 / 2, k_b = k_r r_b^2 / 4
BAR = {"k_r": 1e6, "k_s": 4e5, "k_t": 0.05, "k_b": 0.0625}
COLUMNS = BAR | {"k_b": 6.25}                      # the sheared columns: k_b x 100 (stiff in bending)


def _catalogue(body, broken, particles, strengths, stiffness, axis):
    b = breakage.read_broken_dump(DATA / broken)
    props = breakage.bond_properties(b, breakage.read_bonded_data(DATA / body), strengths, stiffness)
    return breakage.catalogue(b, iter_dump(DATA / particles), props, np.asarray(axis, float))


def test_bond_limits_follow_the_strength_mapping():
    # r_b = 0.5 mm: A = pi r_b^2 = 7.854e-7 m^2, I = pi r_b^4 / 4, J = 2 I
    lim = breakage.bond_limits([1e-3], [2e-3], 2e6, 4e6, 0.5)
    assert lim["f_rc"][0] == pytest.approx(1.5707963, rel=1e-7)
    assert lim["f_sc"][0] == pytest.approx(3.1415927, rel=1e-7)
    assert lim["tau_bc"][0] == pytest.approx(1.9634954e-4, rel=1e-7)
    assert lim["tau_tc"][0] == pytest.approx(7.8539816e-4, rel=1e-7)


def test_tension_bar_breaks_in_tension_along_the_load_axis():
    """3x3x12 bar pulled along z: the 45 bonds that broke are axial and broke in tension; under linear loading
    the criterion at the last frame before the first breaks (step 14100) is 14100 / 14135 of 1."""
    cat = _catalogue("bar.data", "bar_broken.dump", "bar_particles.dump",
                     {"bond_tensile_strength": 2e6, "bond_shear_strength": 4e6, "bond_radius_ratio": 0.5}, BAR,
                     (0, 0, 1))
    assert len(cat) == 45
    assert (cat["mode"] == "tension").all()
    assert np.allclose(cat["angle_to_load_axis_deg"], 0.0, atol=1e-6)
    first = cat[cat["step"] == cat["step"].min()]
    assert first["step"].iloc[0] == 14135 and len(first) == 9 and (first["frame_step"] == 14100).all()
    assert first["B_frame"].to_numpy() == pytest.approx(14100 / 14135, abs=1e-3)
    assert (cat[["term_shear", "term_bending", "term_twisting"]].to_numpy() < 1e-3).all()


def test_sheared_columns_break_in_shear_across_the_load_axis():
    """Vertical columns sheared along x: every break is shear, the bonds at ~90 deg to the load (x); the frame
    at the break step (29700 > 29690) is not used, the one before is."""
    cat = _catalogue("columns.data", "columns_broken.dump", "columns_particles.dump",
                     {"bond_tensile_strength": 1e30, "bond_shear_strength": 2e6, "bond_radius_ratio": 0.5},
                     COLUMNS, (1, 0, 0))
    assert len(cat) == 45
    assert (cat["mode"] == "shear").all()
    assert cat["angle_to_load_axis_deg"].between(89.7, 90.0).all()
    assert cat["angle_to_load_axis_deg"].max() == pytest.approx(89.86, abs=0.01)
    assert (cat["frame_step"] == 29600).all()
    assert cat["B_frame"].to_numpy() == pytest.approx(29600 / 29690, abs=1e-3)


def test_no_quaternions_or_no_frame_gives_mode_unknown(tmp_path):
    text = (DATA / "bar_particles.dump").read_text()
    lines = [" ".join(l.split()[:5]) if l and l[0].isdigit() and len(l.split()) == 9 else l
             for l in text.split("\n")]
    (tmp_path / "p.dump").write_text("\n".join(lines).replace("c_q[1] c_q[2] c_q[3] c_q[4]", "").replace(
        "ATOMS id type x y z ", "ATOMS id type x y z"))
    b = breakage.read_broken_dump(DATA / "bar_broken.dump")
    props = breakage.bond_properties(b, breakage.read_bonded_data(DATA / "bar.data"),
                                     {"bond_tensile_strength": 2e6, "bond_shear_strength": 4e6}, BAR)
    cat = breakage.catalogue(b, iter_dump(tmp_path / "p.dump"), props)
    assert (cat["mode"] == "unknown").all() and np.allclose(cat["angle_to_load_axis_deg"], 0.0, atol=1e-6)
    cat = breakage.catalogue(b, [], props)                 # no frame at all: the reference state's angle
    assert (cat["mode"] == "unknown").all() and (cat["frame_step"] == -1).all()
    assert np.allclose(cat["angle_to_load_axis_deg"], 0.0, atol=1e-9)


def test_broken_dump_reader_takes_both_column_namings_and_drops_a_truncated_block(tmp_path):
    a = breakage.read_broken_dump(DATA / "bar_broken.dump")            # id1 id2 time x y z
    b = breakage.read_broken_dump(DATA / "columns_broken.dump")        # id1 id2 step x y z xref yref zref
    assert list(a.columns) == ["id1", "id2", "step", "x_m", "y_m", "z_m"] == list(b.columns)
    assert a["step"].min() == 14135 and b["step"].unique().tolist() == [29690]
    assert (a["id1"] < a["id2"]).all()
    rec = np.array([[5, 2, 150, 0.0, 0.0, 0.01], [7, 9, 260, 0.0, 0.0, 0.02]])
    path = write_broken_dump(tmp_path / "b.dump", rec, 100, 300, names="f_brk[1] f_brk[2] f_brk[3] f_brk[4] "
                                                                        "f_brk[5] f_brk[6]")
    got = breakage.read_broken_dump(path)
    assert got[["id1", "id2", "step"]].to_numpy().tolist() == [[2, 5, 150], [7, 9, 260]]
    text = path.read_text().rstrip("\n").split("\n")
    path.write_text("\n".join(text[:-1]) + "\n")                       # the last block loses its record
    assert len(breakage.read_broken_dump(path)) == 1


def test_crack_initiation_is_the_stress_at_one_percent_of_the_breaks_by_the_peak():
    steps = np.arange(0, 2001, 100)
    stress = np.where(steps <= 1000, steps * 1e3, 1e6 - (steps - 1000) * 500.0)
    curve = pd.DataFrame({"step": steps, "time_s": steps * 1e-7, "axial_strain": steps * 1e-6,
                          "axial_stress_Pa": stress})
    # 250 bonds broken by the peak (step 1000): 1 % = 2.5 -> the 3rd break, at step 450
    br = np.r_[[150, 300, 450], np.full(247, 990), np.full(50, 1500)]
    cat = pd.DataFrame({"step": br})
    res = strength.strength_summary(curve, cat, 1000)
    assert res["strength_Pa"] == 1e6 and res["strain_at_peak"] == pytest.approx(1e-3) and res["peak_step"] == 1000
    assert res["n_bonds_broken_at_peak"] == 250 and res["crack_initiation_count"] == 3
    assert res["crack_initiation_step"] == 450
    assert res["crack_initiation_stress_Pa"] == pytest.approx(4.5e5)            # linear in step between rows
    assert res["n_bonds_broken"] == 300 and res["bonds_broken_fraction"] == pytest.approx(0.3)
    none = strength.strength_summary(curve, cat.iloc[:0], 1000)
    assert none["crack_initiation_stress_Pa"] is None and none["strength_Pa"] == 1e6


def test_tension_table_reads_the_grips():
    th = pd.DataFrame({"step": [0, 100, 200], "time_s": [0.0, 1e-5, 2e-5],
                       "wall_zlo_position_m": [0.0, 0.0, 0.0], "wall_zhi_position_m": [0.02, 0.02002, 0.02004],
                       "wall_zlo_force_N": [0.0, -2.0, -4.0], "wall_zhi_force_N": [0.0, 2.0, 4.0],
                       "xmin_m": 0.0, "xmax_m": 0.01, "ymin_m": 0.0, "ymax_m": 0.01, "zmin_m": 0.0,
                       "zmax_m": 0.02})
    table, L0, A0 = strength.tension_table(th)
    assert L0 == 0.02 and A0 == pytest.approx(1e-4)
    assert table["axial_strain"].to_numpy() == pytest.approx([0, 1e-3, 2e-3])
    assert table["axial_stress_Pa"].to_numpy() == pytest.approx([0, 2e4, 4e4])     # tensile positive


def test_failure_metrics_are_metrics_of_the_loading_stage():
    for m in failure.STRENGTH_KEYS:
        assert METRIC_STAGE[m] == "compression" and m in STAGE["compression"].metrics
        assert m not in STAGE["compression"].headlines           # a run without breakage has none of them


# ---------------------------------------------------------------------------------------------- post() to failure

@pytest.fixture(scope="module")
def failed(tmp_path_factory):
    run = tmp_path_factory.mktemp("failure")
    truth = make_breakage_run(run)
    return run, truth, post(run)


def test_post_of_a_run_to_failure_gives_strength_and_broken_bonds(failed):
    run, truth, s = failed
    assert s["errors"] == [] and s["missing_headlines"] == {}
    assert s["strength_Pa"] == pytest.approx(truth["peak_Pa"], rel=1e-12)
    assert s["strain_at_peak"] == pytest.approx(truth["peak_strain"], rel=1e-12)
    assert s["n_bonds_broken"] == truth["n_broken"] == 96
    assert s["bonds_broken_fraction"] == pytest.approx(96 / truth["n_bonds"])
    info = s["breakage"]
    assert info["n_bonds_total"] == truth["n_bonds"] and info["n_bonds_catalogued"] == 96
    # two breaks before the peak: 1 % of 2 -> the first break; its stress, linear in step between thermo rows
    first = truth["break_steps"][0]
    assert info["n_bonds_broken_at_peak"] == 2 and info["crack_initiation_count"] == 1
    assert s["crack_initiation_stress_Pa"] == pytest.approx(np.interp(first, truth["steps"], truth["stress"]))
    # E over the pre-peak window: the linear part of the synthetic curve
    assert s["E_macro_Pa"] == pytest.approx(SYNTH["E"], rel=0.015)
    assert s["E_window_strain"][1] <= BREAK["peak_strain"] + 1e-9
    assert info["modes"] == {"tension": 96, "shear": 0, "bending": 0, "twisting": 0, "unknown": 0}
    assert json.loads((run / "summary.json").read_text()) == s


def test_catalogue_and_curve_files(failed):
    run, truth, s = failed
    assert s["breakage"]["catalogue_csv"] == "compression/broken_bonds.csv"
    cat = pd.read_csv(run / "compression" / "broken_bonds.csv")
    assert tuple(cat.columns) == breakage.CATALOGUE_COLUMNS
    assert cat["step"].tolist() == sorted(truth["break_steps"].tolist())
    assert (cat["mode"] == "tension").all()
    assert np.allclose(cat["angle_to_load_axis_deg"], 90.0, atol=1e-6)   # lateral bonds of an axial splitting
    assert cat["axial_strain"].to_numpy() == pytest.approx(np.interp(cat["step"], truth["steps"], truth["strain"]))
    curve = pd.read_csv(run / "metrics" / "compression_stress_strain.csv")
    assert len(curve) == len(truth["steps"]) and curve["axial_stress_Pa"].to_numpy() == pytest.approx(truth["stress"])
    assert curve["n_bonds_broken"].iloc[-1] == 96 and (curve["n_bonds_broken_catalogue"] == curve["n_bonds_broken"]).all()


def test_figures_report_closing_block_and_paraview_points(failed):
    run, truth, s = failed
    for key, name in (("fig12", "fig12_stress_strain"), ("fig13", "fig13_broken_bonds_map"),
                      ("fig14", "fig14_broken_bonds_orientation"), ("fig15", "fig15_broken_bonds_modes")):
        assert s["plots"][key] == f"plots/{name}.png"
        assert (run / "plots" / f"{name}.png").read_bytes()[:4] == b"\x89PNG"
    md = (run / "report.md").read_text()
    assert "strength, peak axial stress (compressive)" in md and "crack initiation stress" in md
    block = format_headline(headline_numbers(s, None, run))
    lines = block.splitlines()
    e = next(i for i, l in enumerate(lines) if l.strip().startswith("E "))
    assert lines[e + 1].strip().startswith("strength") and f"{truth['peak_Pa'] / 1e6:.4g} MPa" in lines[e + 1]
    assert "96 (31.6 % of the bonds)" in block
    pvd = ET.parse(run / "vtk" / "compression.pvd").getroot()
    parts = [d for d in pvd.iter("DataSet") if d.get("part") == "2"]
    assert parts
    from demspec.postprocess.vtk import read_data_array
    last = ET.parse(run / "vtk" / parts[-1].get("file")).getroot()
    piece = last.find(".//Piece")
    n_last = int(piece.get("NumberOfPoints"))
    assert n_last == int(np.searchsorted(truth["break_steps"], int(parts[-1].get("file")[-14:-4]), side="right"))
    arrays = {a.get("Name"): read_data_array(a) for a in last.iter("DataArray")}
    assert (arrays["mode"] == 0).all() and len(arrays["axial_strain"]) == n_last


def test_catalogue_goes_to_metrics_when_the_stage_is_a_store_link(tmp_path):
    run = tmp_path / "run"
    make_breakage_run(run)
    store = tmp_path / "store" / "compression"
    store.parent.mkdir()
    shutil.move(run / "compression", store)
    os.symlink(os.path.relpath(store, run), run / "compression")
    s = post(run, report=False, plots=False, vtk=False)
    assert s["breakage"]["catalogue_csv"] == "metrics/broken_bonds.csv"
    assert (run / "metrics" / "broken_bonds.csv").is_file() and not (store / "broken_bonds.csv").exists()


def test_a_run_without_breakage_has_none_of_the_new_keys(tmp_path):
    make_synthetic_run(tmp_path)
    s = post(tmp_path, report=False, vtk=False, plots=False)
    assert not set(failure.STRENGTH_KEYS) & set(s) and "breakage" not in s
    assert not (tmp_path / "compression" / "broken_bonds.csv").exists()
    assert "metrics/compression_stress_strain.csv" not in s["metrics_files"]
    gold = json.loads((Path(__file__).parents[1] / "gold" / "tiny" / "summary.json").read_text())
    assert not set(failure.STRENGTH_KEYS) & set(gold)


def test_post_tension_gives_e_in_tension_and_strength(tmp_path):
    """The direct-tension post function on a grip-loaded bar (run directly: the stage table gets its
    `tension` row with the engine side)."""
    from demspec.postprocess import pipeline as pp
    d = tmp_path / "tension"
    d.mkdir()
    steps = np.arange(0, 6001, 100)
    eps = steps * 1e-7
    E = 1e9
    sig = np.where(eps <= 4e-4, E * eps, E * 4e-4 * (1 - (eps - 4e-4) / 4e-4))
    A = 1e-4
    pd.DataFrame({"step": steps, "time_s": steps * 1e-7, "wall_zlo_position_m": 0.0,
                  "wall_zhi_position_m": 0.02 * (1 + eps), "wall_zlo_force_N": -sig * A, "wall_zhi_force_N": sig * A,
                  "xmin_m": 0.0, "xmax_m": 0.01, "ymin_m": 0.0, "ymax_m": 0.01, "zmin_m": 0.0,
                  "zmax_m": 0.02 * (1 + eps), "n_bonds": 300 - (steps > 4000) * 10,
                  "n_bonds_broken": (steps > 4000) * 10}).to_csv(d / "thermo.csv", index=False)
    # an affine bar: elongation eps between the grips, lateral contraction nu eps
    from tests.support.synthetic import write_dump
    g = np.stack(np.meshgrid(np.arange(4), np.arange(4), np.arange(8), indexing="ij"), -1).reshape(-1, 3)
    x0 = (g + 0.5) * np.array([0.0025, 0.0025, 0.0025])
    nu_true = 0.2
    frames = []
    for k in range(0, len(steps), 5):
        f = np.array([1 - nu_true * eps[k], 1 - nu_true * eps[k], 1 + eps[k]])
        x = x0 * f
        frames.append((int(steps[k]), [(0, 0.01), (0, 0.01), (0, 0.03)],
                       {"id": np.arange(1, len(x) + 1), "type": np.ones(len(x), int), "x": x[:, 0], "y": x[:, 1],
                        "z": x[:, 2], "radius": np.full(len(x), 0.001)}))
    write_dump(d / "particles.dump", frames, order=["id", "type", "x", "y", "z", "radius"])
    scenario = {"fragmentation": {"breakage": "strength", "bond_tensile_strength": 1e6, "bond_shear_strength": 1e6},
                "test": {"kind": "direct_tension"}}
    run = pp._PostRun({}, {"metrics": [], "plots": {}, "vtk": [], "mdir": tmp_path / "metrics"}, pp._Errors(), {},
                      scenario, None, None, {"e_window": None, "r2_min": 0.995, "slope_tol": 0.05}, run_dir=tmp_path)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")                  # no broken_bonds.dump here: warned, not needed
        mod, _ = pp._post_tension(run, d)
    s = run.summary
    assert s["E_macro_Pa"] == pytest.approx(E, rel=1e-6) and s["E_window_strain"][1] <= 4e-4 + 1e-12
    assert s["strength_Pa"] == pytest.approx(E * 4e-4) and s["strain_at_peak"] == pytest.approx(4e-4)
    assert s["n_bonds_broken"] == 10 and s["bonds_broken_fraction"] == pytest.approx(10 / 300)
    assert s["breakage"]["test_kind"] == "direct_tension" and "tensile" in s["breakage"]["stress_sense"]
    assert s["crack_initiation_stress_Pa"] == pytest.approx(sig[steps > 4000][0])
    assert s["nu_macro"] == pytest.approx(nu_true, rel=1e-6) and "grips' elongation" in s["nu_method"]
    assert (tmp_path / "metrics" / "tension.csv").is_file()
    assert (tmp_path / "metrics" / "tension_stress_strain.csv").is_file()


def test_atoms_lost_counts_them_in_all_and_by_the_peak():
    """n_atoms 100 -> 99 before the peak (step 20), -> 97 after it: 3 lost, 1 by the peak; no column, no count."""
    thermo = pd.DataFrame({"step": [0, 10, 20, 30, 40], "n_atoms": [100, 100, 99, 98, 97]})
    curve = pd.DataFrame({"step": [0, 10, 20, 30, 40], "axial_stress_Pa": [0, 1, 3, 2, 1]})
    assert failure.atoms_lost(thermo, curve, 2) == {"atoms_lost": 3, "atoms_lost_before_peak": 1}
    assert failure.atoms_lost(thermo, curve, 0) == {"atoms_lost": 3, "atoms_lost_before_peak": 0}
    assert failure.atoms_lost(thermo.drop(columns="n_atoms"), curve, 2) is None
