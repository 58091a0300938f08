"""post() on synthetic run directories (postprocess.pipeline, report, vtk)."""
import json
import shutil
import warnings

import numpy as np
import pandas as pd
import pytest

from demspec.postprocess.pipeline import post
from demspec.runner.readers import TruncatedFrameWarning
from demspec.postprocess.synthetic import SYNTH, make_synthetic_run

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
    assert s["distortion_percent"] == pytest.approx(truth["distortion_percent"], rel=1e-6)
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


def test_compaction_only_run(tmp_path):
    make_synthetic_run(tmp_path, stages=("compaction",))
    s = post(tmp_path)
    assert s["D_transition"] is not None and s["fit_eq16"] is not None
    assert s["E_macro_Pa"] is None and s["distortion_percent"] is None and s["Z_after_bonding"] is None
    assert set(s["plots"]) == {"fig4", "fig5", "fig6"}
    assert s["stage_status"]["compression"] is None
    assert not (tmp_path / "metrics" / "compression.csv").exists()
    assert (tmp_path / "report.md").exists()


def test_e_window_override(tmp_path):
    make_synthetic_run(tmp_path, stages=("compression",))
    s = post(tmp_path, e_window=(0.001, 0.004), vtk=False, report=False)
    assert s["E_macro_Pa"] == pytest.approx(SYNTH["E"], rel=1e-9)
    assert 0.001 <= s["E_window_strain"][0] < s["E_window_strain"][1] <= 0.004
    assert "override" in s["E_rule"]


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


def test_missing_columns_skip_metric_with_warning(tmp_path):
    make_synthetic_run(tmp_path, stages=("compaction", "compression"))
    th = pd.read_csv(tmp_path / "compression" / "thermo.csv").drop(columns=["wall_zhi_force_N"])
    th.to_csv(tmp_path / "compression" / "thermo.csv", index=False)
    with pytest.warns(UserWarning, match="compression metrics skipped"):
        s = post(tmp_path, report=False, vtk=False)
    assert s["E_macro_Pa"] is None
    assert any("wall_zhi_force_N" in w and "compression" in w for w in s["warnings"])
    assert s["D_transition"] is not None
