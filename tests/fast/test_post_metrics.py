"""Transition detection, E window rule, compression modulus, distortion (postprocess.metrics)."""
import numpy as np
import pandas as pd
import pytest

from demspec.postprocess.metrics import (compression_modulus, detect_transition, distortion_statistic, frame_times,
                                         linear_segment, outer_layers, stabilisation_table)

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


def test_a_curve_to_failure_takes_e_below_half_its_peak_not_from_a_longer_straight_hardening():
    """The shape of a confined test to failure (measured on the paper's breakable poly at 2 MPa): elastic with slope E
    to 40 % of the peak, a short bend, then a LONGER straight run of a third of that slope (the damaged body
    hardening) up to the peak. Without a limit the longest run is the hardening; before the peak the window must
    start below half the peak stress, and E is the elastic slope."""
    E_soft = E / 3
    eps = np.linspace(0, 0.008, 161)
    knee, bend = 0.002, 0.0005
    p = np.where(eps < knee, E * eps, E * knee + E * (eps - knee) - (E - E_soft) * np.minimum(eps - knee, bend) ** 2
                 / (2 * bend))
    p = np.where(eps > knee + bend, E * knee + E * bend - (E - E_soft) * bend / 2 + E_soft * (eps - knee - bend), p)
    th = compression_thermo(n=len(eps))
    L0, A0 = 0.16, 0.0016
    th["wall_zlo_position_m"], th["wall_zhi_position_m"] = 0.0, L0 * (1 - eps)
    th["wall_zlo_force_N"], th["wall_zhi_force_N"] = -p * A0, p * A0
    free = compression_modulus(th, L0=L0, A0=A0)
    assert free["E_Pa"] == pytest.approx(E_soft, rel=0.02)            # what the rule alone picks
    peak_row = int(np.argmax(p))
    mod = compression_modulus(th, L0=L0, A0=A0, last_row=peak_row)
    assert mod["E_Pa"] == pytest.approx(E, rel=0.01)                 # the window may reach into the bend (5 % rule)
    assert mod["window_strain"][0] < 0.5 * p.max() / E and "below 50%" in mod["rule"]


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


def test_headline_distortion_is_the_mean_over_the_last_tenth_of_the_stabilisation_with_its_band():
    """The signal swings (a vibrating body): the headline is the mean over stage time >= 0.9 T (the rows of the
    last tenth), the band its min and max there; the last sample stays available as last_percent."""
    t = np.linspace(0.0, 1.0, 101)                                     # rows at 0, 0.01, ..., 1.0 s
    d = 0.01 * (1 + np.sin(2 * np.pi * 7.3 * t))                       # swings 0 .. 0.02 %
    stat = distortion_statistic(pd.DataFrame({"stage_time_s": t, "distortion_percent": d}))
    tail = d[90:]                                                      # t = 0.90 .. 1.00: 11 rows
    assert stat["rows"] == 11 and stat["window_s"] == pytest.approx([0.9, 1.0])
    assert stat["mean_percent"] == pytest.approx(tail.mean(), rel=1e-12)
    assert (stat["min_percent"], stat["max_percent"]) == (pytest.approx(tail.min()), pytest.approx(tail.max()))
    assert stat["std_percent"] == pytest.approx(tail.std(ddof=1))
    assert stat["last_percent"] == d[-1] and stat["mean_percent"] != pytest.approx(d[-1], rel=1e-3)
    assert "last 10%" in stat["definition"]
    assert distortion_statistic(pd.DataFrame({"stage_time_s": t})) is None


# ------------------------------------------------------------------ a compression that never loads: no E

def test_no_e_when_the_walls_never_reach_the_specimen():
    th = compression_thermo()
    th["wall_zhi_position_m"] = th["wall_zlo_position_m"] + 0.2   # the gap never closes below L0
    th["wall_zlo_force_N"] = th["wall_zhi_force_N"] = 0.0
    with pytest.warns(UserWarning, match="never reached"):
        mod = compression_modulus(th)
    assert mod["E_Pa"] is None and mod["r2"] is None and "never reached" in mod["reason"]


@pytest.mark.parametrize("force", [0.0, 1e-12])
def test_no_e_from_zero_or_round_off_forces(force):
    """Walls closing on a specimen that does not resist (the LAMMPS case of E = 0.0, R^2 = 1.0): no number."""
    th = compression_thermo()
    th["wall_zlo_force_N"], th["wall_zhi_force_N"] = -force, force
    with pytest.warns(UserWarning, match="no E"):
        mod = compression_modulus(th, p_min_Pa=13e9 * 1e-6)
    assert mod["E_Pa"] is None and "loaded rows" in mod["reason"]
    assert not mod["table"]["loaded"].any() and not mod["table"]["in_fit"].any()


def test_no_e_when_one_end_wall_carries_no_force():
    th = compression_thermo()
    th["wall_zlo_force_N"] = 0.0
    with pytest.warns(UserWarning, match="no E"):
        assert compression_modulus(th)["E_Pa"] is None


def test_no_e_from_a_handful_of_loaded_rows():
    """Loaded only in the last 4 rows (the walls barely touch it before the final strain): fewer than 6."""
    th = compression_thermo()
    p = th["wall_zhi_force_N"].to_numpy().copy()
    p[:-4] = 0.0
    th["wall_zlo_force_N"], th["wall_zhi_force_N"] = -p, p
    with pytest.warns(UserWarning, match="only 4 loaded rows"):
        mod = compression_modulus(th)
    assert mod["E_Pa"] is None
    with pytest.warns(UserWarning, match="e_window"):   # the override obeys the same rule
        assert compression_modulus(th, e_window=(0.0, 0.005))["E_Pa"] is None


def test_no_e_from_a_constant_force():
    """A constant force on both walls (a slope of 0 with R^2 = 1 by the old rule) is not a modulus."""
    th = compression_thermo()
    th["wall_zlo_force_N"], th["wall_zhi_force_N"] = -5.0, 5.0
    with pytest.warns(UserWarning, match="not positive"):
        mod = compression_modulus(th)
    assert mod["E_Pa"] is None


# ------------------------------------------------------------------ outer layers, robust distortion, nu

def cubic_block(n=(6, 6, 12), R=0.002):
    g = np.stack(np.meshgrid(*[np.arange(k) for k in n], indexing="ij"), -1).reshape(-1, 3)
    return (g + 0.5) * 2 * R, np.full(len(g), R)


def frame(step, x, r):
    """A dump frame as iter_dump yields it (ids 1..n sorted)."""
    from demspec.runner.readers import Frame
    n = len(x)
    return Frame(timestep=step, natoms=n, box=np.array([[-1.0, 1.0]] * 3), source="test", index=0,
                 columns={"id": np.arange(1, n + 1), "x": x[:, 0], "y": x[:, 1], "z": x[:, 2], "radius": r})


def test_outer_layers_are_the_face_layers_even_with_a_particle_standing_out():
    x, r = cubic_block()
    x[0, 0] -= 0.003              # particle 1 (a corner, on xmin) stands 3 mm = 1.5 diameters out of the body
    layers = outer_layers(x, r)
    assert len(layers["xmin"]) == 6 * 12 and 0 in layers["xmin"]        # the face layer, the outlier included
    assert set(np.round(x[layers["xmin"][1:], 0], 9)) == {0.002}
    assert len(layers["zmax"]) == 36 and len(layers["ymin"]) == 72


def test_robust_distortion_is_not_driven_by_single_particles():
    """One surface particle leaves the xmax face by up to 1 mm, another drifts 5 mm into the body through xmin (an
    unbonded particle, contacts excluded), while the body stretches along y by 1e-4: the bounding box reads 1 mm
    (4 %) of distortion, the outer layers read the stretch only."""
    from demspec.postprocess.metrics import layer_table, robust_distortion_table
    x0, r = cubic_block()
    out = np.flatnonzero(np.isclose(x0[:, 0], x0[:, 0].max()))[17]
    drifter = np.flatnonzero(np.isclose(x0[:, 0], x0[:, 0].min()))[30]
    frames = []
    for k, dx in enumerate((0.0, 0.5e-3, 1.0e-3)):
        x = x0.copy()
        x[out, 0] += dx
        x[drifter, 0] += 5 * dx
        x[:, 1] *= 1 + 1e-4 * k / 2
        frames.append(frame(k * 100, x, r))
    layers, info = layer_table(frames)
    rob = robust_distortion_table(layers, info)
    Lx, Ly = 12 * 0.002, 12 * 0.002
    assert info["body_length_x_m"] == pytest.approx(Lx) and info["n_xmax"] == 72
    assert rob["expansion_robust_xmax_m"].iloc[-1] == pytest.approx(0.0, abs=1e-15)
    assert rob["expansion_robust_xmin_m"].iloc[-1] == pytest.approx(0.0, abs=1e-15)
    assert rob["expansion_robust_ymax_m"].iloc[-1] == pytest.approx(1e-4 * x0[:, 1].max(), rel=1e-9)
    assert rob["distortion_robust_percent"].iloc[-1] == pytest.approx(100 * 1e-4 * x0[:, 1].max() / Ly, rel=1e-9)
    assert layers["left_xmin"].tolist() == [0, 1, 1] and layers["left_xmax"].tolist() == [0, 0, 0]
    bbox = 100 * 1e-3 / Lx                    # what the bounding box reads for the same frames
    assert rob["distortion_robust_percent"].iloc[-1] < bbox / 50


def test_poisson_ratio_of_an_affine_deformation_over_the_e_window():
    """Frames of a block deformed affinely (lateral = nu x axial), nu = 0.27; a frame outside the E window with a
    different ratio is left out of the fit; too few frames -> no nu, with the reason."""
    from demspec.postprocess.metrics import lateral_strain_table, layer_table, poisson_ratio
    x0, r = cubic_block()
    c = x0.mean(axis=0)
    frames, steps = [], []
    for k, ea in enumerate((0.0, 0.001, 0.002, 0.003, 0.004)):
        nu = 0.1 if k == 1 else 0.27     # frame 1 lies before the E window
        x = c + (x0 - c) * np.array([1 + nu * ea, 1 + nu * ea, 1 - ea])
        frames.append(frame(k * 1000, x, r))
        steps.append(k * 1000)
    lat = lateral_strain_table(layer_table(frames)[0])
    comp = pd.DataFrame({"step": steps, "axial_strain": [0.0, 0.001, 0.002, 0.003, 0.004]})
    res = poisson_ratio(lat, comp, (2000, 4000))
    assert res["nu"] == pytest.approx(0.27, rel=1e-9) and res["n_frames"] == 3
    assert res["table"]["in_fit"].tolist() == [False, False, True, True, True]
    res = poisson_ratio(lat, comp, (3500, 4000))
    assert res["nu"] is None and "strain_per_dump" in res["reason"]
    assert poisson_ratio(lat, comp, None)["nu"] is None


def test_layer_trim_mean_is_scipys_to_the_last_bit():
    from scipy.stats import trim_mean as scipy_trim_mean

    from demspec.postprocess.metrics import trim_mean

    rng = np.random.default_rng(7)
    for n in (1, 2, 5, 10, 11, 37, 1001):
        u = rng.normal(size=n)
        for cut in (0.0, 0.1, 0.25):
            assert trim_mean(u, cut) == scipy_trim_mean(u, cut), (n, cut)


# ------------------------------------------------------------------ when E cannot be trusted

def test_e_is_trusted_when_the_loaded_curve_is_linear_past_a_short_bedding():
    from demspec.postprocess.metrics import modulus_trust

    trust = modulus_trust(compression_modulus(compression_thermo(toe=5e-4)))
    assert trust["trusted"] and trust["reasons"] == [] and trust["more_strain"] == 0.0
    assert abs(trust["tail_deviation"]) < 0.05 and trust["n_loaded"] >= 20


def test_e_is_not_trusted_while_the_bedding_lasts_and_more_strain_is_named():
    """Bedding up to 0.4 % of a 0.5 % test: the linear stretch the fit finds (0.1 %) is shorter than the bedding,
    so the last half of the loaded curve (half of it bedding) gives another slope."""
    from demspec.postprocess.metrics import modulus_trust

    mod = compression_modulus(compression_thermo(toe=4e-3))
    trust = modulus_trust(mod)
    assert trust["trusted"] is False and "bedding not finished" in trust["reasons"][0]
    assert abs(trust["tail_deviation"]) > 0.05
    lo, hi = trust["loaded_strain"]
    assert trust["more_strain"] == pytest.approx(hi - lo)


def test_e_from_few_loaded_rows_is_not_trusted():
    from demspec.postprocess.metrics import modulus_trust

    trust = modulus_trust(compression_modulus(compression_thermo(toe=1e-5, n=15)))
    assert trust["trusted"] is False and any("loaded rows" in r for r in trust["reasons"])
    assert trust["more_strain"] > 0


def test_the_headline_distortion_uses_the_held_body_when_the_deck_reports_it():
    from demspec.postprocess.metrics import held_body_thermo

    n = 11
    box = {"xmin_m": 0.0, "xmax_m": 0.04, "ymin_m": 0.0, "ymax_m": 0.04, "zmin_m": 0.0, "zmax_m": 0.16}
    th = pd.DataFrame({"step": np.arange(n), "time_s": np.arange(n) * 0.01, **box,
                       **{f"held_{k}": v for k, v in box.items()}})
    th["xmax_m"] = 0.04 + np.linspace(0, 6.6e-4, n)       # one loose particle swings 0.66 mm out of xhi
    assert held_body_thermo(th.drop(columns=["held_xmin_m"])) is None
    every = distortion_statistic(stabilisation_table(th, None))
    held = distortion_statistic(stabilisation_table(held_body_thermo(th), None))
    assert every["last_percent"] == pytest.approx(100 * 6.6e-4 / 0.04) and held["mean_percent"] == 0.0
