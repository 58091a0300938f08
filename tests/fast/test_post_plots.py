"""The figures draw the paper's values (postprocess.plots draw_* return the Figure; its artists are read here),
the facts beside them (postprocess.marks) and the report's captions. Pure: no engine, no file but PNGs."""
import numpy as np
import pandas as pd
import pytest

from demspec.postprocess import marks, plots
from demspec.postprocess.fits import coordination_arzt, pressure_power_law
from demspec.postprocess.report import FIGURE_CAPTIONS, comparison_rows, figure_caption

POLY = marks.paper_for("poly")
MONO = marks.paper_for("mono")


def labels(ax):
    legend = ax.get_legend()
    return [t.get_text() for t in legend.get_texts()] if legend else []


def line(ax, start):
    found = [l for l in ax.get_lines() if l.get_label().startswith(start)]
    assert found, (start, [l.get_label() for l in ax.get_lines()])
    return found[0]


def compaction(t_end=0.023):
    t = np.linspace(0, t_end, 200)
    D = 0.52 + 7.5 * t
    p = np.where(t > 0.0077, 6e9 * (t - 0.0077), 0.0)
    return pd.DataFrame({"time_s": t, "packing_density": D, "side_wall_pressure_Pa": p,
                         "end_wall_pressure_Pa": 0.8 * p, "coordination_number_thermo": 4 + 20 * (D - 0.52)})


def test_paper_values_are_the_papers_per_specimen():
    assert POLY["E_macro_Pa"] == 3.7e9 and MONO["E_macro_Pa"] == 1.78e9
    assert (POLY["D_transition"], POLY["T_transition"]) == (0.61, 0.137)
    assert (MONO["D_transition"], MONO["T_transition"]) == (0.60, 0.349)
    assert POLY["distortion_percent"] == 0.07 and POLY["f"] == pytest.approx(0.797388)
    assert marks.paper_for(None) == {} and marks.paper_for("tiny") == {}


def test_fig4_marks_the_papers_T1_and_D1_and_scales_T1_to_the_papers_wall_speed():
    s = {"T_transition": 0.0077, "D_transition": 0.5695, "compaction_wall_speed_factor": 10.35}
    fig = plots.draw_fig4_compaction(compaction(), s, POLY)
    a, b = fig.axes[:2]
    T1p = line(b, "paper, poly: T_1 = 0.137 s")
    assert T1p.get_xdata()[0] == pytest.approx(0.137 / 10.35)          # on this run's time axis
    assert line(b, "paper, poly: D_1 = 0.61").get_ydata()[0] == 0.61
    ours = line(a, "T_1 = 0.0077 s (ours")
    assert "0.0797 s at the paper's wall speed" in ours.get_label()    # 0.0077 x 10.35
    assert any("time at the paper's wall speed" in ax.get_xlabel() for ax in a.child_axes)   # the top axis


def test_fig4_lists_a_paper_mark_far_off_the_axis_in_the_legend():
    s = {"T_transition": 0.0026, "D_transition": 0.41}
    fig = plots.draw_fig4_compaction(compaction(0.003), s, MONO)
    assert "paper, mono: T_1 = 0.349 s (beyond the axis)" in labels(fig.axes[0])
    assert max(fig.axes[0].get_xlim()) < 0.01                          # the run's curve is not squashed


def test_fig5_draws_eq15_with_the_papers_constants():
    fig = plots.draw_fig5_coordination(compaction(), None, None, {}, POLY)
    curve = line(fig.axes[0], "paper, poly: Eq. (15) Z_0=5.6, C=35, D_i=0.61")
    D = curve.get_xdata()
    assert D[0] == 0.61 and np.allclose(curve.get_ydata(), coordination_arzt(D, 5.6, 35.0, 0.61))


def test_fig6_shows_f_with_p_in_MPa_and_the_papers_eq16_curve_in_MPa():
    fit = {"D_c": 0.5651, "p_c": 1.8036e9, "f": 0.0067, "f_MPa": 0.8709}
    fig = plots.draw_fig6_pressure_density(compaction(), fit, None, POLY)
    ax = fig.axes[0]
    assert "f=0.871 (p in MPa)" in line(ax, "Eq. (16), ours").get_label()
    curve = line(ax, "paper, poly: D_c=0.6042, p_c=3237 (read as MPa), f=0.797")
    assert np.allclose(curve.get_ydata(), pressure_power_law(curve.get_xdata(), 3237.276, 0.604162))
    assert ax.get_ylabel() == "side-wall pressure p (MPa)"


def test_fig7_says_the_rotational_energy_is_constant_under_central_bonds():
    t = np.linspace(0, 0.06, 100)
    stab = pd.DataFrame({"stage_time_s": t, "ke_translational_J": 0.4 * np.exp(-t / 0.01),
                         "ke_rotational_J": np.full(100, 1.1)})
    scenario = {"fragmentation": {"bond_model": "central", "contacts": "exclude"}}
    inert = marks.ke_rotational_inert(stab, scenario)
    assert inert["spread"] == 0 and not inert["zero"] and inert["ratio"] == pytest.approx(1.1 / stab.iloc[-1, 1])
    assert 'bond_model = "rotational"' in inert["note"]
    ax = plots.draw_fig7_kinetic_energy(stab, inert).axes[0]
    assert "rotational: constant (spin left over from the compaction)" in labels(ax)
    assert any('"rotational"' in t.get_text() for t in ax.texts)
    # rotational bonds, kept contacts or a decaying spin: no such note
    assert marks.ke_rotational_inert(stab, {"fragmentation": {"bond_model": "rotational"}}) is None
    assert marks.ke_rotational_inert(stab, {"fragmentation": {"contacts": "keep"}}) is None
    assert marks.ke_rotational_inert(stab.assign(ke_rotational_J=np.exp(-t / 0.02)), scenario) is None


def test_fig8_draws_the_box_statistic_its_band_and_the_papers_distortion():
    t = np.linspace(0, 0.06, 101)
    d = 0.002 * (1 + np.sin(300 * t))
    stab = pd.DataFrame({"stage_time_s": t, "distortion_percent": d,
                         **{f"distortion_{f}_percent": d / 2 for f in ("xmin", "xmax", "ymin", "ymax", "zmin", "zmax")}})
    from demspec.postprocess.metrics import distortion_statistic
    stat = distortion_statistic(stab)
    ax = plots.draw_fig8_distortion(stab, None, stat, POLY).axes[0]
    assert line(ax, "paper, poly: 0.07 %").get_ydata()[0] == 0.07
    head = line(ax, "bounding box: mean over the last 10%")            # the headline without a robust counterpart
    assert np.allclose(head.get_ydata(), stat["mean_percent"]) and head.get_xdata()[0] == pytest.approx(0.054)
    assert head.get_label().endswith("(the headline)")
    assert any(t.startswith("band over the last 10%") for t in labels(ax))
    assert ax.get_yscale() == "log"                                    # 0.07 % is > 5 x the run's 0.004 %


def test_fig9_magnifies_the_displacements_by_a_stated_round_factor():
    rows = []
    for i in range(40):
        x0 = np.array([i % 5, (i // 5) % 4, i // 20], float) * 4e-3
        for j in range(20):
            rows.append({"id": i + 1, "time_s": j * 1e-4, **dict(zip(("x_m", "y_m", "z_m"), x0 + 2e-6 * np.sin(j + i)))})
    traj = pd.DataFrame(rows)
    fig = plots.draw_fig9_trajectories(traj)
    M = plots.magnification(2e-6 * np.sqrt(3), 4e-3)
    assert M in (100, 200, 500) and f"magnified x {M:g}" in fig._suptitle.get_text()
    assert f"{plots.FIG9_PARTICLES} of 40" in fig.axes[0].get_title()
    assert plots.magnification(0.0, 4e-3) == 1.0
    assert plots.draw_fig9_displacements(traj) is not None


def test_fig10_draws_a_line_of_the_papers_E_through_our_segment():
    e = np.linspace(0, 0.02, 41)
    table = pd.DataFrame({"axial_strain": e, "end_wall_pressure_Pa": 3.45e9 * e, "in_fit": e >= 0.005})
    mod = {"E_Pa": 3.45e9, "intercept_Pa": 0.0, "window_strain": [0.005, 0.02], "r2": 0.9998}
    ax = plots.draw_fig10_compression(table, mod, POLY).axes[0]
    paper = line(ax, "paper, poly: E = 3.7 GPa")
    x, y = paper.get_xdata(), paper.get_ydata()
    assert (y[1] - y[0]) / (x[1] - x[0]) == pytest.approx(3.7e9 / 1e6)   # MPa per unit strain
    assert y[0] == pytest.approx(3.45e9 * 0.005 / 1e6)                   # through the segment's start


def test_every_figure_has_a_caption_and_the_report_compares_like_with_like():
    for key in ("fig4", "fig5", "fig6", "fig7", "fig8", "fig9", "fig9b", "fig10", "fig11"):
        assert key in FIGURE_CAPTIONS and figure_caption(key, {}) != key
    s = {"material": "poly", "T_transition": 0.0077, "compaction_wall_speed_factor": 10.35,
         "T_transition_paper_speed": marks.t1_at_paper_speed(0.0077, 10.35),
         "fit_eq16": {"D_c": 0.565, "p_c": 1.8e9, "f": 0.0067, "f_MPa": 0.871}}
    rows = {r["label"]: r for r in comparison_rows(s)}
    t1 = rows["T_1 at the paper's wall speed (T_1 x 10.35)"]
    assert (t1["ours"], t1["paper"]) == ("0.079695", "0.137")
    f = rows["Eq. (17)-(18) quality factor f, p in MPa"]
    assert (f["ours"], f["paper"], f["unit"]) == ("0.871", "0.79739", "1 (p in MPa)")
    assert not any("wall speed" in r["label"] for r in comparison_rows({**s, "compaction_wall_speed_factor": 1.0}))
    assert "walls 10.35 x the paper's speed" in figure_caption("fig4", s)
