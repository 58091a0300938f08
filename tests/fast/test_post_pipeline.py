"""post() on synthetic run directories (postprocess.pipeline, report, vtk)."""
import json
import shutil
import warnings

import numpy as np
import pandas as pd
import pytest

from demspec.postprocess.pipeline import post
from demspec.runner.readers import TruncatedFrameWarning
from tests.support.synthetic import SYNTH, make_synthetic_run

SUMMARY_KEYS = {"n_particles", "D_initial", "D_transition", "T_transition", "Z_min", "Z_max", "Z_after_bonding",
                "Z_before_bonding", "fit_eq15", "fit_eq16", "distortion_percent", "ke_translational_final_J",
                "ke_rotational_final_J", "E_macro_Pa", "E_window_strain", "E_r2", "engine", "engine_version",
                "ranks", "stages", "scenario_sha256", "material", "warnings", "errors", "missing_headlines", "nu_macro",
                "nu_method", "nu_bounding_box", "distortion_robust_percent", "distortion_robust_method"}


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("full")
    truth = make_synthetic_run(run)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a clean run directory gives no warning at all
        summary = post(run)
    return run, truth, summary


@pytest.mark.slow
def test_post_writes_everything(full_run):
    run, truth, s = full_run
    assert SUMMARY_KEYS <= set(s)
    assert json.loads((run / "summary.json").read_text()) == s
    for f in ("compaction", "compaction_frames", "table2", "stabilisation", "stabilisation_layers", "trajectories",
              "compression", "compression_lateral"):
        assert (run / "metrics" / f"{f}.csv").stat().st_size > 0
    for f in ("fig4_compaction", "fig5_coordination", "fig6_pressure_density", "fig7_kinetic_energy",
              "fig8_distortion", "fig9_trajectories", "fig10_compression", "fig11_poisson"):
        assert (run / "plots" / f"{f}.png").read_bytes()[:4] == b"\x89PNG"
    stages = ("compaction", "compression", "stabilisation")
    assert sorted(p.name for p in (run / "vtk").iterdir()) == sorted(
        [f"{st}{ext}" for st in stages for ext in ("", ".pvd", "_last.vtk")])   # <stage>/ holds the series' frames
    vtk = (run / "vtk" / "compaction_last.vtk").read_text().splitlines()
    assert vtk[0].startswith("# vtk DataFile") and vtk[3] == "DATASET POLYDATA"
    assert "POINTS 128 double" in vtk and any(l.startswith("SCALARS radius") for l in vtk)
    assert any(l.startswith("VECTORS velocity") for l in vtk) and any(l.startswith("SCALARS contacts") for l in vtk)


def test_post_values_match_the_curves_the_run_was_built_with(full_run):
    run, truth, s = full_run
    assert s["n_particles"] == 128 and s["material"] == "mono"
    assert s["D_initial"] == pytest.approx(truth["D_initial"], rel=1e-9)
    assert s["D_final"] == pytest.approx(truth["D_final"], rel=1e-9)
    # transition: 1 % of the final side pressure, reached just above D_c
    assert SYNTH["D_c"] < s["D_transition"] < SYNTH["D_c"] + 0.005
    assert s["fit_eq16"]["D_c"] == pytest.approx(SYNTH["D_c"], abs=1e-7)
    assert s["fit_eq16"]["p_c"] == pytest.approx(SYNTH["p_c"], rel=1e-6)
    assert s["fit_eq16"]["f"] == pytest.approx(1.0, abs=1e-6)
    # Eq. 15 with D_i fixed at D_1 is the same curve re-parametrised: C (D_1/D_c)^(1/3), exact fit
    assert s["fit_eq15"]["C"] == pytest.approx(SYNTH["C"] * np.cbrt(s["D_transition"] / SYNTH["D_c"]), rel=1e-9)
    assert s["fit_eq15"]["f"] == pytest.approx(1.0, abs=1e-9)
    assert s["Z_after_bonding"] == 10.49 and s["Z_before_bonding"] == 6.0
    # the bounding box's distortion (secondary): mean of the largest face deviation over the last tenth of the
    # stabilisation; the headline is the outer layers' at the last dump frame (checked below)
    stat = s["distortion_statistic"]
    assert stat["last_percent"] == pytest.approx(truth["distortion_percent"], rel=1e-6)
    stab = pd.read_csv(run / "metrics" / "stabilisation.csv")
    tail = stab.loc[stab["stage_time_s"] >= 0.9 * stab["stage_time_s"].iloc[-1], "distortion_percent"]
    box = s["distortion_bounding_box_percent"]
    assert box == pytest.approx(tail.mean(), rel=1e-12) == stat["mean_percent"]
    assert stat["min_percent"] <= box <= stat["max_percent"]
    assert s["distortion_percent"] == s["distortion_robust_percent"] and "outer particle layers" in s["distortion_headline"]
    assert s["ke_translational_final_J"] == pytest.approx(truth["ke_translational_final_J"], rel=1e-9)
    assert s["E_macro_Pa"] == pytest.approx(SYNTH["E"], rel=0.015)
    assert s["E_r2"] >= 0.995 and s["E_window_strain"][1] == pytest.approx(SYNTH["final_strain"], rel=1e-6)
    # the compression dumps deform affinely with nu: the outer layers and the bounding box both read it
    assert s["nu_macro"] == pytest.approx(SYNTH["nu"], rel=1e-6)
    assert s["nu_bounding_box"] == pytest.approx(SYNTH["nu"], rel=1e-6)
    assert s["nu_frames"] >= 3 and "outer particle layers" in s["nu_method"]
    # the stabilisation dumps move the faces out with the bounding box: both distortions agree
    assert s["distortion_robust_percent"] == pytest.approx(truth["distortion_robust_percent"], rel=1e-6)
    assert s["errors"] == [] and s["missing_headlines"] == {}
    assert s["stages"]["compaction"]["engine"] == "liggghts" and s["stages"]["compaction"]["steps"] == 24000
    assert s["stages"]["compaction"]["particle_steps_per_s"] == pytest.approx(24000 * 128 / 12.5)
    frames = pd.read_csv(run / "metrics" / "compaction_frames.csv")
    # c_contacts was written as the geometric count, so both Z per frame agree exactly
    np.testing.assert_allclose(frames["coordination_number_dump"], frames["coordination_number_geometric"])
    traj = pd.read_csv(run / "metrics" / "trajectories.csv")
    assert list(traj.columns[:5]) == ["id", "time_s", "x_m", "y_m", "z_m"]
    assert sorted(traj["id"].unique()) == list(truth["traj_ids"]) and len(traj) == 5 * truth["traj_frames"]


def test_report_has_paper_values_reading_and_provenance(full_run):
    run, truth, s = full_run
    md = (run / "report.md").read_text()
    assert '# "d = 1.9 mm" is read as a RADIUS (test comment kept verbatim)' in md
    for paper_value in ("5.72", "0.349", "10.49", "0.11", "1.78", "0.59859", "4299.2", "0.82289"):
        assert paper_value in md
    import hashlib
    assert hashlib.sha256((run / "scenario.toml").read_bytes()).hexdigest() in md
    assert "3.8.0" in md and "plots/fig10_compression.png" in md
    html = (run / "report.html").read_text()
    assert html.count("data:image/png;base64,") == len(s["plots"]) and "<table>" in html


@pytest.mark.slow
def test_compaction_only_run(tmp_path):
    make_synthetic_run(tmp_path, stages=("compaction",))
    s = post(tmp_path)
    assert s["D_transition"] is not None and s["fit_eq16"] is not None
    assert s["E_macro_Pa"] is None and s["distortion_percent"] is None and s["Z_after_bonding"] is None
    assert set(s["plots"]) == {"fig4", "fig5", "fig6"}
    assert s["stage_status"]["compression"] is None
    assert not (tmp_path / "metrics" / "compression.csv").exists()
    assert (tmp_path / "report.md").exists()


@pytest.mark.slow
def test_e_window_override(tmp_path):
    make_synthetic_run(tmp_path, stages=("compression",))
    s = post(tmp_path, e_window=(0.001, 0.004), vtk=False, report=False)
    assert s["E_macro_Pa"] == pytest.approx(SYNTH["E"], rel=1e-9)
    assert 0.001 <= s["E_window_strain"][0] < s["E_window_strain"][1] <= 0.004
    assert "override" in s["E_rule"]


@pytest.mark.slow
def test_partial_stage_and_truncated_dump_are_reported(tmp_path):
    make_synthetic_run(tmp_path, stages=("compaction",))
    shutil.move(tmp_path / "compaction", tmp_path / "compaction.partial")
    dump = tmp_path / "compaction.partial" / "particles.dump"
    dump.write_text(dump.read_text()[:-500])
    with pytest.warns(UserWarning) as rec:  # TruncatedFrameWarning + "stage not complete"
        s = post(tmp_path, report=False)
    assert any(issubclass(w.category, TruncatedFrameWarning) for w in rec)
    assert s["stage_status"]["compaction"] == "partial"
    assert any("truncated last frame" in w for w in s["warnings"])
    assert any("not complete" in w for w in s["warnings"])


@pytest.mark.slow
def test_missing_columns_skip_metric_with_warning(tmp_path):
    make_synthetic_run(tmp_path, stages=("compaction", "compression"))
    th = pd.read_csv(tmp_path / "compression" / "thermo.csv").drop(columns=["wall_zhi_force_N"])
    th.to_csv(tmp_path / "compression" / "thermo.csv", index=False)
    with pytest.warns(UserWarning, match="compression metrics skipped"):
        s = post(tmp_path, report=False, vtk=False)
    assert s["E_macro_Pa"] is None
    assert any("wall_zhi_force_N" in w and "compression" in w for w in s["warnings"])
    assert s["D_transition"] is not None


# ------------------------------------------------------------------ post on a damaged run (fault corpus class 9)

def _lines(path):
    return path.read_text().splitlines()


def _put(path, lines):
    path.write_text("\n".join(lines) + "\n")


def _atom_line(path, frame, row):
    """Index (0-based) in the dump's lines of atom line `row` of frame `frame`."""
    heads = [k for k, l in enumerate(_lines(path)) if l.startswith("ITEM: ATOMS")]
    return heads[frame] + 1 + row


def damage_dump_value(run):          # a non-numeric value in the middle of a frame
    p = run / "compaction" / "particles.dump"
    L = _lines(p)
    k = _atom_line(p, 2, 5)
    L[k] = L[k].replace(" ", " x", 1)
    _put(p, L)
    return p, f"line {k + 1}"


def damage_dump_natoms(run):         # NUMBER OF ATOMS is not a number
    p = run / "compaction" / "particles.dump"
    L = _lines(p)
    k = [i for i, l in enumerate(L) if l == "ITEM: NUMBER OF ATOMS"][1] + 1
    L[k] = "12x"
    _put(p, L)
    return p, f"line {k + 1}"


def damage_dump_missing_lines(run):  # a frame with fewer atom lines than it declares, in the middle of the file
    p = run / "compaction" / "particles.dump"
    L = _lines(p)
    k = _atom_line(p, 1, 3)
    del L[k:k + 4]
    _put(p, L)
    return p, "line"


def damage_dump_duplicate_ids(run):
    p = run / "compaction" / "particles.dump"
    L = _lines(p)
    k = _atom_line(p, 0, 0)
    L[k + 1] = L[k]
    _put(p, L)
    return p, "line"


def damage_dump_binary(run):
    p = run / "compaction" / "particles.dump"
    p.write_bytes(b"\x00\xff\xfe garbage \x89PNG\r\n" * 50)
    return p, "line 1"


def damage_thermo_value(run):        # a junk value in a middle row of the stabilisation thermo.csv
    p = run / "stabilisation" / "thermo.csv"
    L = _lines(p)
    f = L[5].split(",")
    f[2] = "abc"
    L[5] = ",".join(f)
    _put(p, L)
    return p, "line 6"


def damage_thermo_empty(run):
    p = run / "stabilisation" / "thermo.csv"
    p.write_text("")
    return p, "thermo"


def damage_thermo_extra_field(run):  # one row with a field too many
    p = run / "compression" / "thermo.csv"
    L = _lines(p)
    L[7] += ",1.0,2.0"
    _put(p, L)
    return p, "line 8"


def damage_thermo_binary(run):
    p = run / "compression" / "thermo.csv"
    p.write_bytes(b"step,time_s\n\xff\xfe\x00\x01\n")
    return p, "compression"


def damage_thermo_no_time(run):
    p = run / "compression" / "thermo.csv"
    pd.read_csv(p).drop(columns=["time_s"]).to_csv(p, index=False)
    return p, "time_s"


def damage_packing_radius(run):
    p = run / "packing.csv"
    L = _lines(p)
    L[3] = ",".join(L[3].split(",")[:-1] + ["big"])
    _put(p, L)
    return p, "line 4"


def damage_packing_empty(run):
    p = run / "packing.csv"
    p.write_text("")
    return p, "packing.csv"


def damage_packing_header_only(run):
    p = run / "packing.csv"
    p.write_text("id,x,y,z,radius\n")
    return p, "packing.csv"


def damage_packing_no_radius(run):
    p = run / "packing.csv"
    pd.read_csv(p).drop(columns=["radius"]).to_csv(p, index=False)
    return p, "radius"


def damage_compression_dump(run):    # the particle dump of the compression (nu): a non-numeric value
    p = run / "compression" / "particles.dump"
    L = _lines(p)
    k = _atom_line(p, 3, 2)
    L[k] = L[k] + " extra"
    _put(p, L)
    return p, "line"


def damage_trajectories(run):
    p = run / "stabilisation" / "trajectories.dump"
    L = _lines(p)
    L[1] = "not-a-step"
    _put(p, L)
    return p, "line 2"


def damage_thermo_header_only(run):  # the compression started but wrote no row
    p = run / "compression" / "thermo.csv"
    p.write_text(_lines(p)[0] + "\n")
    return p, "no data rows"


def damage_compaction_thermo_header_only(run):
    p = run / "compaction" / "thermo.csv"
    p.write_text(_lines(p)[0] + "\n")
    return p, "no data rows"


def damage_thermo_is_a_directory(run):
    p = run / "stabilisation" / "thermo.csv"
    p.unlink()
    p.mkdir()
    return p, "stabilisation"


DAMAGES = [damage_thermo_header_only, damage_compaction_thermo_header_only, damage_thermo_is_a_directory,
           damage_dump_value, damage_dump_natoms, damage_dump_missing_lines, damage_dump_duplicate_ids,
           damage_dump_binary, damage_thermo_value, damage_thermo_empty, damage_thermo_extra_field,
           damage_thermo_binary, damage_thermo_no_time, damage_packing_radius, damage_packing_empty,
           damage_packing_header_only, damage_packing_no_radius, damage_compression_dump, damage_trajectories]


@pytest.fixture(scope="module")
def clean_run_template(tmp_path_factory):
    run = tmp_path_factory.mktemp("template") / "run"
    make_synthetic_run(run)
    return run


@pytest.mark.parametrize("damage", DAMAGES, ids=lambda f: f.__name__[len("damage_"):])
def test_post_on_a_damaged_run_reports_the_file_and_keeps_the_rest(tmp_path, clean_run_template, damage):
    """Every reader error becomes one entry of summary["errors"] naming the file (and line where it has one);
    post() does not raise, and whatever does not depend on the damaged file is still computed and written."""
    run = tmp_path / "run"
    shutil.copytree(clean_run_template, run)
    path, where = damage(run)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = post(run, vtk=False, plots=False)
    assert any(str(path) in e and where in e for e in s["errors"]), s["errors"]
    assert json.loads((run / "summary.json").read_text())["errors"] == s["errors"]
    assert (run / "report.md").exists() and str(path) in (run / "report.md").read_text()
    assert str(path) in (run / "report.html").read_text()
    stage = path.parent.name if path.parent != run else "packing"
    # the stages that do not read the damaged file still give their numbers
    if stage not in ("compaction", "packing"):
        assert s["D_transition"] is not None
    if stage != "stabilisation":
        assert s["distortion_percent"] is not None
    if stage != "compression":
        assert s["E_macro_Pa"] is not None and s["nu_macro"] is not None
    if path.name == "particles.dump" and stage == "compression":
        assert s["E_macro_Pa"] is not None and s["nu_macro"] is None and "nu_macro" in s["missing_headlines"]


@pytest.mark.slow
def test_demspec_post_on_a_damaged_run_exits_1_with_one_line(tmp_path, clean_run_template):
    from conftest import demspec
    run = tmp_path / "run"
    shutil.copytree(clean_run_template, run)
    path, where = damage_thermo_value(run)
    proc = demspec("post", run)
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout
    err = [l for l in proc.stderr.splitlines() if l.startswith("demspec: error:")]
    assert len(err) == 1 and str(path) in err[0] and where in err[0] and "distortion_percent" in err[0]
    assert (run / "summary.json").exists() and (run / "metrics" / "compression.csv").exists()


@pytest.mark.slow
def test_unloaded_compression_gives_no_e_and_post_exits_1(tmp_path, clean_run_template):
    """The end walls close but the specimen carries no force: no E, no nu, why, exit 1."""
    from conftest import demspec
    run = tmp_path / "run"
    shutil.copytree(clean_run_template, run)
    p = run / "compression" / "thermo.csv"
    th = pd.read_csv(p)
    th["wall_zlo_force_N"] = 0.0
    th["wall_zhi_force_N"] = 0.0
    th.to_csv(p, index=False)
    with pytest.warns(UserWarning, match="no E"):
        s = post(run, vtk=False, report=False, plots=False)
    assert s["E_macro_Pa"] is None and s["E_r2"] is None and s["nu_macro"] is None
    assert "loaded rows" in s["missing_headlines"]["E_macro_Pa"] and "nu_macro" in s["missing_headlines"]
    assert s["errors"] == []
    proc = demspec("post", run)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert "no E_macro_Pa" in proc.stderr.splitlines()[-1]


def test_metrics_csv_round_trips_floats_exactly(tmp_path):
    """metrics/*.csv (pyarrow's writer): an unquoted header, every float back bit for bit, booleans and text as
    pandas reads them; a column arrow cannot type (lists) falls back to pandas' writer."""
    from demspec.postprocess.pipeline import write_csv

    rng = np.random.default_rng(7)
    df = pd.DataFrame({"step": np.arange(5), "time_s": rng.random(5) * 1e-3, "E_Pa": rng.random(5) * 1e10,
                       "in_fit": [True, False, True, True, False], "label": ["a", "b,c", "d", "e", "f"],
                       "gap_m": [1e-12, np.nan, 0.1, -2.5e-300, 3.0]})
    path = write_csv(df, tmp_path / "m.csv")
    assert path.read_text().splitlines()[0] == "step,time_s,E_Pa,in_fit,label,gap_m"
    back = pd.read_csv(path)
    for c in ("time_s", "E_Pa", "gap_m"):
        np.testing.assert_array_equal(back[c].to_numpy(), df[c].to_numpy())
    assert back["in_fit"].tolist() == df["in_fit"].tolist() and back["label"].tolist() == df["label"].tolist()
    odd = pd.DataFrame({"step": [1, 2], "pair": [[1, 2], [3]]})
    assert pd.read_csv(write_csv(odd, tmp_path / "odd.csv"))["step"].tolist() == [1, 2]
