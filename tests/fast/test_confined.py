"""Confined compression without an engine: the Mohr-Coulomb fit on synthetic peaks of known c and phi, its standard
errors against the scatter of repeated noisy fits, the servo gains (generator/servo.py), the measures of
postprocess/confined.py on a synthetic linear elastic thermo, and the bad inputs (one line, exit 2, nothing
written)."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from conftest import DECKS, demspec
from demspec.generator import servo
from demspec.postprocess.confined import confined_table, servo_hold
from demspec.postprocess.envelope import mohr_coulomb

C, PHI = 10e6, 30.0                                   # Pa, deg
Q = (1 + math.sin(math.radians(PHI))) / (1 - math.sin(math.radians(PHI)))     # 3
SIGMA_C = 2 * C * math.sqrt(Q)


def test_mohr_coulomb_recovers_c_and_phi_from_exact_points():
    s3 = np.array([0.0, 2e6, 5e6, 10e6])
    fit = mohr_coulomb(s3, SIGMA_C + Q * s3)
    assert fit["q"] == pytest.approx(3.0, rel=1e-12)
    assert fit["phi_deg"] == pytest.approx(PHI, rel=1e-10)
    assert fit["cohesion_Pa"] == pytest.approx(C, rel=1e-10)
    # c = sigma_c (1 - sin phi) / (2 cos phi), the textbook form of (MC3)
    p = math.radians(fit["phi_deg"])
    assert fit["cohesion_Pa"] == pytest.approx(fit["sigma_c_Pa"] * (1 - math.sin(p)) / (2 * math.cos(p)), rel=1e-12)
    assert fit["phi_se_deg"] == pytest.approx(0.0, abs=1e-6) and fit["r2"] == pytest.approx(1.0)


def test_mohr_coulomb_standard_errors_match_the_scatter_of_repeated_fits():
    rng = np.random.default_rng(10007)
    s3 = np.repeat([0.0, 2e6, 4e6, 8e6], 2)          # 4 confining stresses x 2 seeds
    noise = 1.5e6
    fits = [mohr_coulomb(s3, SIGMA_C + Q * s3 + rng.normal(0, noise, len(s3))) for _ in range(2000)]
    phi, c = np.array([f["phi_deg"] for f in fits]), np.array([f["cohesion_Pa"] for f in fits])
    se_phi = np.sqrt(np.mean([f["phi_se_deg"] ** 2 for f in fits]))
    se_c = np.sqrt(np.mean([f["cohesion_se_Pa"] ** 2 for f in fits]))
    assert abs(phi.mean() - PHI) < 0.1 * phi.std()
    assert se_phi == pytest.approx(phi.std(), rel=0.1)
    assert se_c == pytest.approx(c.std(), rel=0.1)


def test_mohr_coulomb_refuses_what_it_cannot_fit():
    with pytest.raises(ValueError, match="two distinct"):
        mohr_coulomb([1e6, 1e6], [5e6, 6e6])
    with pytest.raises(ValueError, match="no friction angle"):
        mohr_coulomb([0.0, 1e6], [5e6, 4e6])
    two = mohr_coulomb([0.0, 1e6], [5e6, 8e6])
    assert two["phi_se_deg"] is None and two["q"] == pytest.approx(3.0)


def test_servo_gains_follow_the_stiffness():
    g = servo.servo_gains(13e9, 2300.0, 0.6, 0.04, 1e-7)
    assert g["K_v_m_per_s_Pa"] * g["k_sigma_Pa_per_m"] * g["tau_s"] == pytest.approx(1.0)      # (S5)
    assert g["tau_s"] == pytest.approx(servo.SERVO_TIME_FACTOR * 0.04 / math.sqrt(13e9 / (2300 * 0.6)))
    assert g["T_i_s"] == pytest.approx(servo.SERVO_INTEGRAL_FACTOR * g["tau_s"])
    assert g["step_fraction"] == pytest.approx(1e-7 / g["tau_s"])
    stiffer = servo.servo_gains(4 * 13e9, 2300.0, 0.6, 0.04, 1e-7)
    assert stiffer["K_v_m_per_s_Pa"] == pytest.approx(g["K_v_m_per_s_Pa"] / 2)   # K_v ~ 1/(E t_w) ~ E^-1/2


def _elastic_thermo(E=5e9, nu=0.25, sigma3=5e6, a=0.01, L=0.016, n=50):
    """A linear elastic body: consolidated rows (phase 0), then end walls shortening it with the sides at sigma3."""
    eps = np.concatenate([np.zeros(3), np.linspace(0, 4e-3, n)])
    phase = np.r_[np.zeros(3), np.ones(n)]
    w = a * (1 + nu * eps)
    gap = L * (1 - eps)
    rows = {"step": np.arange(len(eps)) * 10, "time_s": np.arange(len(eps)) * 1e-6, "phase": phase,
            "ke_translational_J": 0.0, "ke_rotational_J": 0.0}
    pos = {"xlo": -w / 2, "xhi": w / 2, "ylo": -w / 2, "yhi": w / 2, "zlo": -gap / 2, "zhi": gap / 2}
    for k, v in pos.items():
        rows[f"wall_{k}_position_m"] = v
    side = sigma3 * w * gap * (1 + 0.01 * np.sin(np.arange(len(eps))))       # a servo error within 1 %
    rows.update({"wall_xlo_force_N": -side, "wall_xhi_force_N": side, "wall_ylo_force_N": -side,
                 "wall_yhi_force_N": side})
    axial = (sigma3 + E * eps) * a * a
    rows.update({"wall_zlo_force_N": -axial, "wall_zhi_force_N": axial})
    for ax, half in (("x", w / 2), ("y", w / 2), ("z", gap / 2)):
        rows[f"{ax}min_m"], rows[f"{ax}max_m"] = -half, half
    return pd.DataFrame(rows)


def test_confined_table_measures_a_linear_elastic_body():
    th = _elastic_thermo()
    table, ref = confined_table(th, 5e6)
    assert ref["loading_step"] == 20 and ref["L0_m"] == pytest.approx(0.016)
    slope = np.polyfit(table["axial_strain"], table["axial_stress_Pa"], 1)[0]
    assert slope == pytest.approx(5e9, rel=1e-9)                              # sigma_1 - sigma_3 = E eps_a
    nu = np.polyfit(table["axial_strain"], table["lateral_strain"], 1)[0]
    assert nu == pytest.approx(0.25, rel=1e-9)
    eps = table["axial_strain"].iloc[-1]
    assert table["volumetric_strain"].iloc[-1] == pytest.approx(1 - (1 - eps) * (1 + 0.25 * eps) ** 2, rel=1e-9)
    hold = servo_hold(table, 5e6)
    assert hold["max"] == pytest.approx(0.01, rel=0.01) and hold["held"]
    assert servo_hold(table, 0.0) is None


@pytest.mark.parametrize("override, message", [
    ("test.confining_stress=-1e6", "test.confining_stress = -1000000.0: must be >= 0"),
    ("test.confining_stress=1e6", "needs test.kind = 'confined_compression'"),
])
def test_bad_confining_stress_is_one_line_exit_2_nothing_written(tmp_path, override, message):
    out = tmp_path / "run"
    proc = demspec("generate", DECKS / "tiny.toml", "--set", override, "-o", out)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr
    assert not out.exists()


def test_the_sweep_report_fits_the_envelope_over_the_confining_stress(tmp_path):
    from demspec.postprocess.envelope import sweep_envelope

    s3 = np.repeat([0.0, 2e6, 4e6, 8e6], 2)
    table = pd.DataFrame({"test.confining_stress": s3, "seed": [10007, 10009] * 4,
                          "strength_Pa": SIGMA_C + Q * s3 + np.tile([1e5, -1e5], 4)})
    fit = sweep_envelope(table, ["test.confining_stress", "seed"], tmp_path / "plots")
    assert fit["n"] == 8 and fit["phi_deg"] == pytest.approx(PHI, abs=0.5)
    assert fit["plot"].name == "envelope.png" and fit["plot"].stat().st_size > 0
    assert sweep_envelope(table, ["seed"], tmp_path) is None                 # not a sweep over sigma_3
    flat = table.assign(strength_Pa=5e6 - s3)
    assert "no friction angle" in sweep_envelope(flat, ["test.confining_stress"], tmp_path)["error"]


def _render(tmp_path, engine, sigma3):
    from demspec.generator import physics
    from demspec.generator.confined import confined_deck
    from demspec.generator.scenario import load_scenario

    s = load_scenario(DECKS / "tiny.toml", [f"engine.name='{engine}'", "test.kind='confined_compression'",
                                            f"test.confining_stress={sigma3}"])
    radii = np.full(200, 0.0019)
    classes = physics.classes_for_radii(radii, s["timestep"]["size_class_tolerance"])
    lo, hi = np.array([0.0006, 0.0006, 0.0006]), np.array([0.0194, 0.0194, 0.0306])
    deck = tmp_path / engine / "in.confined"
    deck.parent.mkdir(parents=True)
    ctx = confined_deck(s, classes, radii, deck, "specimen.data", 600, 0.004, lo, hi, "meshes")
    return ctx, deck.read_text()


@pytest.mark.parametrize("engine", ["liggghts", "lammps"])
def test_the_confined_deck_carries_the_servo_gains(tmp_path, engine):
    ctx, text = _render(tmp_path, engine, 2e6)
    walls = {w["name"]: w for w in ctx["walls"]}
    for name, w in walls.items():
        width = (0.0188 if name[0] in "xy" else 0.03)
        g = w["gains"]
        assert g["k_sigma_Pa_per_m"] == pytest.approx(13e9 / width)                                  # (S2)
        assert w["K_v"] * g["k_sigma_Pa_per_m"] * g["tau_s"] == pytest.approx(1.0)                   # (S5)
        assert (tmp_path / engine / "meshes" / f"wall_{name}.stl").is_file()
    if engine == "liggghts":
        for name, w in walls.items():
            assert w["kp"] * w["vel_max"] == pytest.approx(w["K_v"] * 2e6)       # kp = K_v sigma_3 / vel_max
            assert f"fix wall_{name} all mesh/surface/stress/servo" in text
        # LIGGGHTS consolidates on the full target sigma_3 at once (the ramp of S8 drove its end walls away from
        # the paper's poly specimen: docs/confined.md)
        assert "target_val v_wall_xlo_target_N" in text and "variable wall_xlo_target_N equal 2000000*v_wall_xlo_area_m2" in text
        assert "fix_modify wall_zlo servo/ctrlParam 1 0 0" in text and "fix_modify wall_xlo" not in text
        assert ctx["thermo_columns"][-1] == "phase"
    else:
        # six proportional servos in the consolidation, the four side walls again with their integral part in the
        # loading, the four error means, the rate factor's lag and the axial travel's integrator (S9), and per side
        # wall the lag of its layer's velocity and that velocity's integral (S10)
        assert text.count("controller 1 ") == 24 and "unfix    servo_zlo" in text
        load = text.split("label consolidation_done")[1]
        assert load.count("controller 1 ") == 18 and "v_wall_xlo_error 0.0 wall_xlo_c" in load
        band = ctx["loading"]["layer_band_m"]
        assert band == pytest.approx(servo.LAYER_BAND_RADII * 0.0019)     # the radii of _render
        assert f"variable wall_xhi_near atom abs(x-v_wall_xhi_position_m)<{band:.10g}" in load
        assert "variable wall_yhi_v_layer equal (-1)*c_wall_yhi_layer[1]/(c_wall_yhi_layer[2]+1e-300)" in load
        xlo = next(w for w in ctx["walls"] if w["name"] == "xlo")
        assert f"controller 1 {1 / (servo.LAYER_FILTER * xlo['gains']['tau_s']):.10g} 1 0 0 v_wall_xlo_v_lag" in load
        assert "variable wall_xlo_shift equal (1)*(v_wall_xlo_c+v_wall_xlo_follow)" in load
        assert "variable wall_zlo_shift equal (1)*(${wall_zlo_c}+v_axial_travel)" in load
        assert ctx["thermo_columns"][-2:] == ["phase", "axial_rate_factor"]
    assert "label consolidation_loop" in text and ctx["consolidation"]["cap_steps"] > 0
    tau_max = max(w["gains"]["tau_s"] for w in ctx["walls"])
    assert ctx["consolidation"]["ramp_steps"] == math.ceil(servo.CONSOLIDATION_RAMP_FACTOR * tau_max / ctx["dt"])


@pytest.mark.parametrize("engine", ["liggghts", "lammps"])
def test_zero_confinement_renders_the_uniaxial_loading(tmp_path, engine):
    ctx, text = _render(tmp_path, engine, 0.0)
    assert "servo" not in text.split("# ---- boundary")[1] and "consolidation_loop" not in text
    sides = [w for w in ctx["walls"] if w["side"]]
    assert all(abs(w["position"] - (0.0006 - 0.0019 if w["name"].endswith("lo") else
                                    (0.0194 if w["name"][0] in "xy" else 0.0306) + 0.0019)) < 1e-12 for w in sides)
    ends = {w["name"]: w for w in ctx["walls"] if not w["side"]}
    assert ends["zlo"]["speed"] == pytest.approx(0.5) and ends["zhi"]["speed"] == pytest.approx(-0.5)


def test_a_body_too_thin_for_its_time_step_is_refused(tmp_path):
    from demspec.generator import physics
    from demspec.generator.confined import confined_deck
    from demspec.generator.scenario import load_scenario

    s = load_scenario(DECKS / "tiny.toml", ["test.kind='confined_compression'", "test.confining_stress=1e6"])
    radii = np.full(8, 0.0019)
    classes = physics.classes_for_radii(radii, 0.05)
    lo, hi = np.zeros(3), np.array([1e-5, 1e-5, 1e-5])            # tau_s ~ dt: no servo can hold it
    with pytest.raises(ValueError, match="too thin for its time step"):
        confined_deck(s, classes, radii, tmp_path / "in.confined", "specimen.data", 4, 0.004, lo, hi, "meshes")


@pytest.mark.parametrize("engine", ["liggghts", "lammps"])
def test_the_walls_load_the_held_body_only(tmp_path, engine):
    from demspec.generator import physics
    from demspec.generator.confined import confined_deck
    from demspec.generator.scenario import load_scenario

    s = load_scenario(DECKS / "tiny.toml", [f"engine.name='{engine}'", "test.kind='confined_compression'",
                                            "test.confining_stress=1e6"])
    radii = np.full(200, 0.0019)
    classes = physics.classes_for_radii(radii, 0.05)
    lo, hi = np.array([0.0006, 0.0006, 0.0006]), np.array([0.0194, 0.0194, 0.0306])
    deck = tmp_path / "in.confined"
    confined_deck(s, classes, radii, deck, "specimen.data", 600, 0.004, lo, hi, "meshes", loose_ids=[7, 9])
    text = deck.read_text()
    assert "group    loose id 7 9" in text or "group           loose id 7 9" in text
    assert ("fix walls held wall/gran" in text) if engine == "liggghts" else ("heldclass1 wall/gran/region" in text)


def test_the_loading_rate_follows_the_servo_error():
    """(S9): full speed up to e_free, halted from e_stop, linear between."""
    f = servo.loading_rate_factor
    assert f(0.0) == f(servo.LOADING_ERROR_FREE) == 1.0
    assert f(servo.LOADING_ERROR_STOP) == f(0.5) == 0.0
    assert f((servo.LOADING_ERROR_FREE + servo.LOADING_ERROR_STOP) / 2) == pytest.approx(0.5)


def test_the_post_peak_stop_is_armed_in_the_loading_only(tmp_path):
    """With breakage the post-peak stop (fix halt) comes after the consolidation and ignores the bonds broken in
    it; at sigma_3 = 0 (no consolidation) and in the uniaxial compression it is where it was."""
    from demspec.generator import physics
    from demspec.generator.confined import confined_deck
    from demspec.generator.scenario import load_scenario

    radii = np.full(200, 0.0019)
    lo, hi = np.array([0.0006, 0.0006, 0.0006]), np.array([0.0194, 0.0194, 0.0306])
    for sigma3 in (2e6, 0.0):
        s = load_scenario(DECKS / "poly-breakage-confined.toml", [f"test.confining_stress={sigma3}"])
        classes = physics.classes_for_radii(radii, s["timestep"]["size_class_tolerance"])
        deck = tmp_path / f"s{sigma3:g}" / "in.confined"
        deck.parent.mkdir()
        confined_deck(s, classes, radii, deck, "specimen.data", 600, 0.004, lo, hi, "meshes")
        text = deck.read_text()
        assert text.count("fix      post_peak all halt") == 1
        if sigma3 > 0:
            before, after = text.split("label consolidation_done")
            assert "all halt" not in before and "fix      axial_history" in after
            assert "variable n_bonds_broken_consolidation equal ${n_bonds_broken}" in after
            assert "(v_n_bonds_broken>v_n_bonds_broken_consolidation)" in after
        else:
            assert "consolidation" not in text.split("# ---- boundary")[1]
            assert "(v_n_bonds_broken>0)" in text


def test_the_smoothed_hold_separates_ringing_from_a_lag():
    """A wall stress that rings +-3 % about sigma_3 row by row holds sigma_3 on the servo's time scale; a lag of
    1 % over the whole window does not average away."""
    from demspec.postprocess.confined import smoothed_hold

    n = 200
    t = np.arange(n) * 1e-5
    ring = 0.03 * (-1.0) ** np.arange(n)
    table = pd.DataFrame({"time_s": t, **{f"servo_error_{w}": ring for w in ("xlo", "xhi", "ylo")},
                          "servo_error_yhi": ring + 0.01})
    out = smoothed_hold(table, 1e6, 2e-4, peak_row=100)
    assert out["window_rows"] == 20
    assert out["per_wall"]["xlo"] < 0.003 and out["per_wall"]["yhi"] == pytest.approx(0.01, abs=0.003)
    assert out["max"] == out["per_wall"]["yhi"] and out["max_to_peak"] <= out["max"]
    assert smoothed_hold(table, 0.0, 2e-4) is None and smoothed_hold(table, 1e6, None) is None
