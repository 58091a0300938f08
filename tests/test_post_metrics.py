"""Transition detection, E window rule, compression modulus, distortion (postprocess.metrics)."""
import numpy as np
import pandas as pd
import pytest

from demspec.postprocess.metrics import (compression_modulus, detect_transition, frame_times, linear_segment,
                                 stabilisation_table)

E = 3.7e9


def toe_curve(n=201, eps_max=0.005, toe=0.001, soft_from=None):
    """p = E eps^2 / (2 toe) below the toe, then linear with slope E (tangent-continuous); optional softening."""
    x = np.linspace(0, eps_max, n)
    y = np.where(x < toe, E * x ** 2 / (2 * toe), E * (x - toe / 2))
    if soft_from is not None:
        y = y - np.where(x > soft_from, E * (x - soft_from) ** 2 / (2 * 0.001), 0.0)
    return x, y


def test_linear_segment_recovers_slope_despite_toe():
    x, y = toe_curve()
    seg = linear_segment(x, y)
    # the window starts inside the tail of the toe (where the thirds' slopes agree to 5 %): bias < 1.5 %
    assert seg["rule_satisfied"]
    assert seg["slope"] == pytest.approx(E, rel=0.015)
    assert 0.0002 < seg["x_lo"] < 0.001 and seg["x_hi"] == pytest.approx(0.005)
    assert seg["r2"] >= 0.995
    # R^2 alone would accept the whole curve, toe included: 3.7 % low
    from demspec.postprocess.metrics import _line_fit
    assert _line_fit(x, y)["slope"] < 0.97 * E


def test_linear_segment_toe_and_softening_and_noise():
    x, y = toe_curve(soft_from=0.0035)
    seg = linear_segment(x, y)
    assert seg["slope"] == pytest.approx(E, rel=0.02)
    assert seg["x_hi"] < 0.0045
    rng = np.random.default_rng(11)
    x, y = toe_curve()
    for _ in range(5):
        seg = linear_segment(x, y + rng.normal(0, 0.005 * y.max(), len(x)))
        assert seg["slope"] == pytest.approx(E, rel=0.02)


def test_linear_segment_exact_line_and_ties_take_larger_slope():
    x = np.linspace(0, 1, 50)
    seg = linear_segment(x, 2.5 * x + 1)
    assert seg["slope"] == pytest.approx(2.5) and seg["n_points"] == 50
    # two straight pieces of equal length: slope 1 then slope 3; no run spanning both is linear
    x = np.arange(40, dtype=float)
    y = np.where(x < 20, x, 19 + 3 * (x - 19))
    seg = linear_segment(x, y)
    assert seg["slope"] == pytest.approx(3.0) and seg["n_points"] in (20, 21)


def compression_thermo(L0=0.16, A0=0.04 * 0.04, gap_extra=1e-4, E_true=E, toe=5e-4, n=400, v=0.1):
    gap0 = L0 + gap_extra
    t = np.linspace(0, (gap_extra + 0.005 * L0) / (2 * v), n)
    gap = gap0 - 2 * v * t
    eps = (L0 - np.minimum(gap, L0)) / L0
    p = np.where(eps < toe, E_true * eps ** 2 / (2 * toe), E_true * (eps - toe / 2))
    zlo = -gap_extra / 2 + v * t
    return pd.DataFrame({"step": np.arange(n) * 1000, "time_s": t, "wall_zlo_position_m": zlo,
                         "wall_zhi_position_m": zlo + gap, "wall_zlo_force_N": -p * A0,
                         "wall_zhi_force_N": p * A0, "xmin_m": 0.0, "xmax_m": 0.04, "ymin_m": 0.0, "ymax_m": 0.04,
                         "zmin_m": 0.0, "zmax_m": L0})


def test_compression_modulus_auto_and_override():
    th = compression_thermo()
    mod = compression_modulus(th)
    assert mod["L0_m"] == pytest.approx(0.16) and mod["A0_m2"] == pytest.approx(0.0016)
    assert mod["E_Pa"] == pytest.approx(E, rel=0.015)
    lo, hi = mod["window_strain"]
    assert lo > 0 and hi == pytest.approx(0.005, rel=1e-6) and mod["r2"] >= 0.995
    table = mod["table"]
    assert table["in_fit"].sum() == mod["n_points"]
    assert (table["axial_strain"][: 10] == 0).all()  # walls not yet touching
    # override on the linear part: exact
    mod2 = compression_modulus(th, e_window=(0.001, 0.003))
    assert mod2["E_Pa"] == pytest.approx(E, rel=1e-9)
    assert mod2["window_strain"][0] >= 0.001 and mod2["window_strain"][1] <= 0.003
    assert "override" in mod2["rule"]


def test_compression_modulus_explicit_geometry_spring_lattice():
    """The shape of the engine test to come: a bonded simple-cubic lattice of m x m columns, spacing d, bond
    stiffness k, compressed axially: E = k / d. Given the thermo and the geometry, compression_modulus returns it."""
    k, d, m, layers = 2.0e6, 0.004, 5, 20
    L0, A0 = layers * d, (m * d) ** 2
    eps = np.linspace(0, 0.004, 60)
    F = m * m * k * (eps * L0 / layers)  # each column: springs in series, per-bond shortening eps d
    th = pd.DataFrame({"step": np.arange(60), "time_s": np.arange(60) * 1e-6,
                       "wall_zlo_position_m": 0.0 * eps, "wall_zhi_position_m": L0 * (1 - eps),
                       "wall_zlo_force_N": -F, "wall_zhi_force_N": F})
    mod = compression_modulus(th, L0=L0, A0=A0)
    assert mod["E_Pa"] == pytest.approx(k / d, rel=1e-9)


def test_transition_detection_sustained_rise():
    t = np.linspace(0, 0.3, 3001)
    T1 = 0.137
    p = 5e6 * np.clip(t - T1, 0, None) ** 1.25 / 0.163 ** 1.25
    p[[200, 201, 900, 1300]] = 2e5  # gas-phase wall collisions: spikes above the threshold, not sustained
    tr = detect_transition(t, p)
    dt = t[1] - t[0]
    # 1 % of p_max is reached at t - T1 = 0.163 * 0.01^(4/5) = 0.41 ms
    expected = T1 + 0.163 * 0.01 ** 0.8
    assert tr["time_s"] == pytest.approx(expected, abs=2 * dt)
    assert detect_transition(t, np.zeros_like(t)) is None
    # with a 0.1 % threshold the detected time moves towards T1
    tr2 = detect_transition(t, p, threshold_fraction=0.001)
    assert T1 < tr2["time_s"] < tr["time_s"]
    # k = 1 would take the first spike
    assert detect_transition(t, p, k=1)["index"] == 200


def test_frame_times_interpolate_and_extrapolate():
    th = pd.DataFrame({"step": [100, 200, 300], "time_s": [1.0, 1.1, 1.2]})
    np.testing.assert_allclose(frame_times([100, 150, 300, 400, 0], th), [1.0, 1.05, 1.2, 1.3, 0.9])


def test_stabilisation_distortion_and_energy():
    box = {"xlo": 0.0, "xhi": 0.04, "ylo": 0.0, "yhi": 0.04, "zlo": 0.0, "zhi": 0.16}
    n = 5
    th = pd.DataFrame({"step": np.arange(n), "time_s": 0.5 + np.arange(n) * 0.01,
                       "ke_translational_J": np.logspace(-2, -6, n), "ke_rotational_J": np.logspace(-3, -7, n),
                       "xmin_m": 0.0, "xmax_m": 0.04, "ymin_m": -np.linspace(0, 2e-5, n), "ymax_m": 0.04,
                       "zmin_m": 0.0, "zmax_m": 0.16 + np.linspace(0, 8e-5, n)})
    st = stabilisation_table(th, box)
    # ymin: 2e-5 / 0.04 = 0.05 %; zmax: 8e-5 / 0.16 = 0.05 % -> largest 0.05 %
    assert st["distortion_percent"].iloc[-1] == pytest.approx(0.05)
    assert st["distortion_ymin_percent"].iloc[-1] == pytest.approx(0.05)
    assert st["stage_time_s"].iloc[0] == 0 and st["stage_time_s"].iloc[-1] == pytest.approx(0.04)
    assert st["expansion_zmax_m"].iloc[-1] == pytest.approx(8e-5)
