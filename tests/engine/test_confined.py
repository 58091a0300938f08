"""Confined compression in the real engines on a small elastic body (tests/support/confined.py: a 5 x 5 x 8 cubic
lattice, nearest-neighbour and face-diagonal bonds, unbreakable, contacts excluded; a linear spring network).

By superposition the slope of q = sigma_1 - sigma_3 against the axial strain is the uniaxial E of the same body and
the lateral strain ratio its nu, whatever sigma_3. Tolerances: E 1 %, nu 2 %. What separates the two tests:
(i) the servo: q uses the measured lateral stress, but sigma_3 drifting by d over the window shifts the axial strain
by (1 - 2 nu) d / E: with the servo's 2 % goal at sigma_3 = 5 MPa, <= 0.3 % of E over a 0.4 % strain window;
(ii) the consolidated body is prestrained (sigma_3 / E ~ 1e-3), which changes the spring network's geometry by as
much; (iii) the engineering stress uses the cross-section at the start of the loading. Measured (LIGGGHTS, LAMMPS):
E +0.40 %, +0.42 %; nu -0.01 %, +0.13 %. At sigma_3 = 0 the deck is the uniaxial loading: E and nu agree to 1e-9.
The servo holds sigma_3 within its 2 % goal on every side wall after the consolidation (measured 1.2 %, 1.3 %).
"""
from __future__ import annotations

import json

import pytest

from conftest import demspec
from tests.support.confined import confined_scenario

SIGMA3 = 5e6


def _run(root, engine, name, **kw):
    scenario = confined_scenario(root / name, name=name, engine=engine, **kw)
    run = root / name / "run"
    demspec("run", scenario, "-o", run, "--no-progress", check=False, timeout=600)
    return json.loads((run / "summary.json").read_text())


@pytest.fixture(scope="module", params=["liggghts", "lammps"])
def trio(request, tmp_path_factory):
    engine = request.param
    request.getfixturevalue(engine)                   # the engine must be installed
    root = tmp_path_factory.mktemp(f"confined-{engine}")
    return {"engine": engine, "uniaxial": _run(root, engine, "u", kind="uniaxial_compression"),
            "confined": _run(root, engine, "c", sigma3=SIGMA3),
            "zero": _run(root, engine, "z", sigma3=0.0)}


def test_confined_slope_is_the_uniaxial_modulus(trio):
    e_u, e_c = trio["uniaxial"]["E_macro_Pa"], trio["confined"]["E_macro_Pa"]
    assert e_u and e_c
    assert abs(e_c / e_u - 1.0) < 0.01, (e_c, e_u)


def test_confined_lateral_ratio_is_the_uniaxial_poisson_ratio(trio):
    nu_u, nu_c = trio["uniaxial"]["nu_macro"], trio["confined"]["nu_macro"]
    assert 0.2 < nu_u < 0.3                            # the face diagonals give the lattice its nu
    assert abs(nu_c / nu_u - 1.0) < 0.02, (nu_c, nu_u)


def test_zero_confinement_is_the_uniaxial_test(trio):
    u, z = trio["uniaxial"], trio["zero"]
    assert abs(z["E_macro_Pa"] / u["E_macro_Pa"] - 1.0) < 1e-6
    assert abs(z["nu_macro"] / u["nu_macro"] - 1.0) < 1e-6
    assert z["servo_error_max"] is None


def test_servo_holds_sigma3_after_consolidation(trio):
    c = trio["confined"]
    assert c["confining_stress_Pa"] == SIGMA3
    hold = c["confined"]["servo_hold"]
    assert hold["max"] <= 0.02, hold
    cons = c["confined"]["consolidation"]
    assert cons["steps"] > 0 and all(abs(e) <= 0.01 for e in cons["final_errors"].values()), cons
    # LAMMPS: the proportional servo on the ramped target (generator/servo.py, S8) does not overshoot sigma_3;
    # LIGGGHTS consolidates on the full target (its overshoot then relaxes; no bond of it can break)
    if trio["engine"] == "lammps":
        assert max(cons["overshoot"].values()) <= 0.03, cons["overshoot"]
    # under confinement the body is compacted by sigma_3 and dilates less than a free one: eps_v > 0
    assert c["volumetric_strain_final"] > 0
