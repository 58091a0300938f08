"""Scenario files: the shipped decks load, overrides work, bad input gives one line, exit code 2, nothing written."""
from __future__ import annotations

import tomllib

import pytest

from conftest import DECKS, demspec
from demspec.generator.scenario import SCHEMA, ScenarioError, dumps_scenario, load_scenario, validate
from tests.support.refusal import assert_generate_refused


@pytest.mark.parametrize("name", ["mono", "poly", "tiny"])
def test_shipped_decks_load_and_round_trip(name):
    s = load_scenario(DECKS / f"{name}.toml")
    assert s["name"] == name
    again = validate(tomllib.loads(dumps_scenario(s)))
    assert again == s
    assert set(s) >= {sec for sec in SCHEMA if sec}


def test_paper_values_in_decks():
    mono, poly = load_scenario(DECKS / "mono.toml"), load_scenario(DECKS / "poly.toml")
    for s in (mono, poly):  # Table 1
        m = s["material"]
        assert (m["density"], m["youngs_modulus"], m["poisson_ratio"]) == (2300.0, 13e9, 0.2)
        assert (m["damping_normal"], m["damping_tangential"], m["friction"], m["friction_wall"]) == (150, 100, 0.3, 0)
        assert s["compaction"]["wall_velocity"] == [0.01, 0.01, 0.01]
        assert s["fragmentation"]["overlap_factor_alpha"] == 1.4
        assert s["fragmentation"]["stabilisation_time"] == 0.06
        assert s["compression"]["wall_velocity"] == 0.1
        assert s["reading"]["size_bounds"] == "radius"
    assert mono["packing"]["cells"] == [10, 10, 40] and mono["packing"]["n_particles"] == 3500
    assert mono["compaction"]["time"] == 0.432 and poly["compaction"]["time"] == 0.237
    assert poly["packing"]["radius_max"] / poly["packing"]["radius_min"] == pytest.approx(4.3, abs=0.03)


def test_override_is_applied_and_validated():
    s = load_scenario(DECKS / "tiny.toml", ["material.youngs_modulus=2e9", "engine.ranks=2", "seed=10009"])
    assert s["material"]["youngs_modulus"] == 2e9 and s["engine"]["ranks"] == 2 and s["seed"] == 10009
    with pytest.raises(ScenarioError, match="material.poisson_ratio = 0.5"):
        load_scenario(DECKS / "tiny.toml", ["material.poisson_ratio=0.5"])


BAD = [
    (["material.youngs_modulus=-1e9"], "material.youngs_modulus = -1000000000.0: must be > 0"),
    (["material.poisson_ratio=0.5"], "material.poisson_ratio = 0.5: must be in (-1, 0.5)"),
    (["fragmentation.overlap_factor_alpha=0.9"], "fragmentation.overlap_factor_alpha = 0.9: must be >= 1"),
    (["packing.n_particles=300"], "packing.n_particles = 300: more than the 250 lattice cells"),
    (["material.youngs_modulusx=1"], "did you mean 'youngs_modulus'?"),
    (["materail.density=1"], "did you mean 'material'?"),
    (["material.density='heavy'"], "material.density = 'heavy': must be a finite number"),
    (["timestep.beta=0.5"], "timestep.beta = 0.5: gives dt"),
    (["packing.radius=0.0021"], "packing.radius = 0.0021: must be < half the smallest cell"),
    (["packing.kind='jiang'", "packing.radius_min=0.003", "packing.radius_max=0.002", "packing.target_density=0.4"],
     "packing.radius_min = 0.003: must be < packing.radius_max = 0.002"),
    (["packing.kind='jiang'", "packing.radius_min=0.001", "packing.radius_max=0.011", "packing.target_density=0.4"],
     "packing.radius_max = 0.011: must be < half the smallest box side"),
    (["packing.kind='jiang'", "packing.radius_min=0.001", "packing.radius_max=0.002", "packing.n_particles=100000"],
     "exceed the densest packing"),
    (["engine.name='abaqus'"], "engine.name = 'abaqus': must be one of 'liggghts'"),
]


@pytest.mark.parametrize("overrides,message", BAD, ids=[b[1][:40] for b in BAD])
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, overrides, message):
    assert_generate_refused(tmp_path, overrides, message)



def test_unknown_key_in_file(tmp_path):
    deck = tmp_path / "bad.toml"
    deck.write_text((DECKS / "tiny.toml").read_text().replace("friction_wall = 0.0", "friction_wal = 0.0"))
    proc = demspec("generate", deck, "-o", tmp_path / "run")
    assert proc.returncode == 2
    assert "material.friction_wal = 0.0: unknown key in [material] (did you mean 'friction_wall'?)" in proc.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_existing_run_of_other_scenario_is_not_overwritten(tmp_path):
    run_dir = tmp_path / "run"
    demspec("generate", DECKS / "tiny.toml", "-o", run_dir, check=True)
    before = (run_dir / "scenario.toml").read_text()
    proc = demspec("generate", DECKS / "tiny.toml", "-o", run_dir, "--set", "material.friction=0.5")
    assert proc.returncode == 2 and "use --force" in proc.stderr
    assert (run_dir / "scenario.toml").read_text() == before
    demspec("generate", DECKS / "tiny.toml", "-o", run_dir, "--set", "material.friction=0.5", "--force", check=True)
    assert "friction = 0.5" in (run_dir / "scenario.toml").read_text()


# ---- what demspec writes, it reads back (fault corpus class 11): property-based round trip ---------------------------

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

# any Unicode text TOML can hold: every character except lone surrogates (UTF-8 cannot encode them)
TEXT = st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=40)
FINITE = st.floats(allow_nan=False, allow_infinity=False)


@st.composite
def scenarios(draw):
    """decks/tiny.toml with drawn strings (description, readings with any keys), numbers and a seed."""
    raw = tomllib.loads((DECKS / "tiny.toml").read_text())
    raw["description"] = draw(TEXT)
    raw["reading"] = draw(st.dictionaries(st.text(alphabet=st.characters(blacklist_categories=("Cs",)),
                                                  min_size=1, max_size=12), TEXT, max_size=5))
    raw["seed"] = draw(st.sampled_from([10007, 10009, 10037, 99991, 15485863, 2147483647]))
    m = raw["material"]
    m["density"] = draw(st.floats(100.0, 2e4))
    m["youngs_modulus"] = draw(st.floats(1e6, 1e12))
    m["poisson_ratio"] = draw(st.floats(-0.99, 0.49))
    m["friction"] = draw(st.floats(0.0, 2.0))
    raw["plausibility"] = draw(st.sampled_from(["check", "off"]))    # "off": any finite gravity is plausible
    bound = st.floats(-50.0, 50.0) if raw["plausibility"] == "check" else FINITE
    raw["gravity"]["acceleration"] = draw(st.lists(bound, min_size=3, max_size=3))
    raw["output"]["thermo_interval"] = draw(st.integers(1, 10**6))
    raw["engine"]["executable"] = draw(st.sampled_from(["liggghts", "/opt/LIGGGHTS 3.8/bin/lmp_auto",
                                                        "'my engine' -sf omp", 'env "A=b c" liggghts']))
    return raw


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenarios())
def test_load_dump_load_round_trip(raw):
    """validate -> dumps_scenario (tomli-w) -> tomllib -> validate gives the same scenario and the same text,
    for strings with every kind of character (line breaks, quotes, backslashes, controls, non-BMP) and any
    finite float (-0.0, subnormals, 1e308)."""
    s = validate(raw)
    text = dumps_scenario(s)
    again = validate(tomllib.loads(text))
    assert again == s
    assert dumps_scenario(again) == text
    assert again["description"] == raw["description"] and again["reading"] == raw["reading"]
    for got, want in zip(again["gravity"]["acceleration"], raw["gravity"]["acceleration"]):
        assert str(got) == str(float(want))     # bit for bit, the sign of -0.0 included


def test_same_scenario_compares_parsed_toml(tmp_path):
    """A recorded scenario.toml in another writer's formatting (inline arrays, comments) is the same scenario."""
    from demspec.generator.scenario import same_scenario

    s = load_scenario(DECKS / "tiny.toml")
    path = tmp_path / "scenario.toml"
    path.write_text("# written by hand\n" + dumps_scenario(s).replace("[\n    5,\n    5,\n    10,\n]", "[5, 5, 10]"))
    assert "[5, 5, 10]" in path.read_text() and same_scenario(path, s)
    assert not same_scenario(path, load_scenario(DECKS / "tiny.toml", ["material.friction=0.5"]))
    path.write_bytes(b"\xff\xfe binary")
    assert not same_scenario(path, s)
