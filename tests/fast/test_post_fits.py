"""Eq. (15)-(18) fits (postprocess.fits): recover the paper's constants from curves built with them."""
import math

import numpy as np
import pytest

from demspec.postprocess.fits import (PAPER_EQ15, PAPER_TABLE2, coordination_arzt, fit_coordination, fit_pressure,
                              pressure_power_law, quality_delta, quality_factor, table2_rows)


@pytest.mark.parametrize("material", ["DEM poly", "DEM mono", "SF I", "SF II"])
def test_eq16_recovers_table2_constants(material):
    c = PAPER_TABLE2[material]
    D = np.linspace(c["D_c"] + 0.002, c["D_c"] + 0.12, 80)
    p = pressure_power_law(D, c["p_c"], c["D_c"])
    fit = fit_pressure(D, p)
    assert fit["D_c"] == pytest.approx(c["D_c"], abs=1e-9)
    assert fit["p_c"] == pytest.approx(c["p_c"], rel=1e-7)
    assert fit["f"] == pytest.approx(1.0, abs=1e-9)  # exact data -> f = 1 (Eq. 17 with delta = 0)


def test_eq16_with_noise_and_zero_rows():
    c = PAPER_TABLE2["DEM poly"]
    rng = np.random.default_rng(7)
    D = np.linspace(0.55, 0.70, 300)
    p = pressure_power_law(D, c["p_c"] * 1e6, c["D_c"])  # in Pa if the paper's p_c were in MPa
    noisy = p * (1 + 0.02 * rng.standard_normal(len(D)))
    fit = fit_pressure(D, noisy)  # rows with p = 0 (D <= D_c) are left out
    assert fit["n"] == int((D > c["D_c"]).sum())
    assert fit["D_c"] == pytest.approx(c["D_c"], abs=2e-3)
    assert fit["p_c"] == pytest.approx(c["p_c"] * 1e6, rel=0.05)
    assert 0 < fit["f"] < 1
    assert pressure_power_law(0.5, 1.0, 0.6) == 0.0


def test_quality_factor_as_printed_and_unit_dependence():
    p = np.array([10.0, 20.0, 30.0])
    pa = np.array([11.0, 19.0, 30.0])
    delta2 = ((10 - 11) ** 2 / 11 + (20 - 19) ** 2 / 19 + 0) / 3  # Eq. (18) by hand
    assert quality_delta(p, pa) == pytest.approx(math.sqrt(delta2))
    assert quality_factor(p, pa) == pytest.approx(1 / (1 + math.sqrt(delta2)))  # Eq. (17)
    assert quality_factor(p, p) == 1.0
    # not dimensionless: delta^2 scales as 1/unit
    assert quality_delta(p, pa, unit=1e3) ** 2 == pytest.approx(delta2 / 1e3)
    # points where the approximation is 0 are left out
    assert quality_delta([1.0, 5.0], [0.0, 5.0]) == 0.0


@pytest.mark.parametrize("material", ["mono", "poly"])
def test_eq15_recovers_paper_constants(material):
    c = PAPER_EQ15[material]  # mono: Z_0 6.8, C 30, D_i 0.60
    D = np.linspace(c["D_i"], c["D_i"] + 0.08, 60)
    Z = coordination_arzt(D, c["Z_0"], c["C"], c["D_i"])
    fit = fit_coordination(D, Z, c["D_i"])
    assert fit["Z_0"] == pytest.approx(c["Z_0"], abs=1e-9)
    assert fit["C"] == pytest.approx(c["C"], abs=1e-8)
    assert fit["f"] == pytest.approx(1.0, abs=1e-12)
    assert coordination_arzt(c["D_i"], c["Z_0"], c["C"], c["D_i"]) == pytest.approx(c["Z_0"])


def test_eq15_constants_not_identifiable_without_fixed_Di():
    """Z_0 + C((D/D_i)^(1/3) - 1) = (Z_0 - C) + C D_i^(-1/3) D^(1/3): other (Z_0, C, D_i) give the same curve."""
    D = np.linspace(0.6, 0.7, 20)
    z1 = coordination_arzt(D, 6.8, 30, 0.60)
    C2 = 30 * (0.62 / 0.60) ** (1 / 3)
    z2 = coordination_arzt(D, 6.8 - 30 + C2, C2, 0.62)
    np.testing.assert_allclose(z1, z2, rtol=1e-12)


def test_table2_layout():
    rows = table2_rows("DEM mono (ours)", {"D_c": 0.6, "p_c": 1.0, "f": 0.9})
    assert [r["Material"] for r in rows][-1] == "DEM mono (ours)"
    assert set(rows[0]) == {"Material", "D_c", "p_c", "f"}
    assert rows[2] == {"Material": "DEM poly (paper)", "D_c": 0.604162, "p_c": 3237.276, "f": 0.797388}
