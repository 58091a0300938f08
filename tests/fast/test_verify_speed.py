"""verify-speed without an engine: the study it plans, the slower reference and the verdict rule."""
from __future__ import annotations

from pathlib import Path

import pytest

from demspec import verify_speed as vs
from demspec.errors import UsageError

DECKS = Path(__file__).resolve().parents[2] / "decks"


def test_seeds_are_the_scenarios_then_the_next_primes():
    assert vs.seeds(10007, 3) == [10007, 10009, 10037]


def test_the_reference_is_the_slower_of_the_own_rates_and_half_the_inertial_numbers(tmp_path):
    study, labels, why = vs.make_study(DECKS / "poly.toml", 2, [], tmp_path / "p")
    assert "own rates" in why and [labels[v.name] for v in study.variants] == [
        ("fast", 10007), ("reference", 10007), ("fast", 10009), ("reference", 10009)]
    assert study.variants[1].scenario["speed"]["preset"] == "paper"
    study, labels, why = vs.make_study(DECKS / "tiny.toml", 2, [], tmp_path / "t")   # tiny's own rates are fast
    fast, ref = study.variants[0].scenario, study.variants[1].scenario
    assert "half its inertial numbers" in why and ref["speed"]["preset"] == "fast"
    assert ref["speed"]["inertial_number_max"] == pytest.approx(fast["speed"]["inertial_number_max"] / 2)
    assert ref["compression"]["wall_velocity"] < fast["compression"]["wall_velocity"]


def test_seed_and_speed_are_verify_speeds_own_and_two_seeds_are_needed(tmp_path):
    with pytest.raises(UsageError):
        vs.make_study(DECKS / "tiny.toml", 2, ["speed.preset=fast"], tmp_path)
    with pytest.raises(UsageError):
        vs.make_study(DECKS / "tiny.toml", 1, [], tmp_path)


def test_the_verdict_holds_within_the_seed_scatter_and_fails_beyond_it_or_on_a_missing_value():
    rows = {1: {"fast": {"E_macro_Pa": 2.02e9, "nu_macro": 0.20}, "reference": {"E_macro_Pa": 2.0e9, "nu_macro": 0.2}},
            2: {"fast": {"E_macro_Pa": 2.33e9, "nu_macro": None}, "reference": {"E_macro_Pa": 2.3e9, "nu_macro": 0.21}}}
    v = vs.verdict(rows, metrics=("E_macro_Pa", "nu_macro"))
    e = v["metrics"]["E_macro_Pa"]
    assert e["holds"] and e["paired_difference"] == pytest.approx(0.025e9)
    assert e["seed_scatter"] == pytest.approx(0.3e9 / 2 ** 0.5)
    assert v["metrics"]["nu_macro"]["holds"] is False and v["failing"] == ["nu_macro"] and not v["holds"]
    rows = {1: {"fast": {"E_macro_Pa": 2.5e9}, "reference": {"E_macro_Pa": 2.0e9}},
            2: {"fast": {"E_macro_Pa": 2.52e9}, "reference": {"E_macro_Pa": 2.01e9}}}
    v = vs.verdict(rows, metrics=("E_macro_Pa",))
    assert v["failing"] == ["E_macro_Pa"] and "exceeds the seed scatter" in v["metrics"]["E_macro_Pa"]["why"]
    text = vs.format_verdict(dict(v, scenario="x", reference="r", seeds=[1, 2], study_dir="/s"))
    assert "does NOT hold for this scenario (E_macro_Pa)" in text and "DOES NOT HOLD" in text


def _fast_synthetic_run(tmp_path):
    """A synthetic compaction-only run directory whose stage says it ran at the fast preset."""
    import json

    from tests.support.synthetic import make_synthetic_run

    run = tmp_path / "mono"
    make_synthetic_run(run, stages=("compaction",))
    record = run / "compaction" / "stage.json"
    record.write_text(json.dumps(dict(json.loads(record.read_text()), speed_preset="fast")))
    return run


def _write_verdict(folder: Path, scenario: dict, holds: bool, failing=()) -> Path:
    import json

    from demspec.postprocess.speed_verdict import identity

    folder.mkdir(parents=True)
    path = folder / "verdict.json"
    path.write_text(json.dumps({"holds": holds, "failing": list(failing), "seeds": [10007, 10009],
                                "scenario_identity": identity(scenario), "metrics": {}}))
    return path


@pytest.mark.parametrize("case", ["holds", "fails", "other version", "none"])
def test_a_fast_run_names_the_verdict_in_its_headline_and_in_report_html(tmp_path, monkeypatch, case):
    from demspec.generator.scenario import load_scenario
    from demspec.postprocess import post
    from demspec.postprocess.report import format_headline, headline_numbers

    monkeypatch.chdir(tmp_path)                       # ./runs/ of this test only
    run = _fast_synthetic_run(tmp_path)
    scenario = load_scenario(run / "scenario.toml")
    if case == "other version":
        scenario = load_scenario(run / "scenario.toml", ["packing.radius=0.0018"])
    path = None
    if case != "none":      # beside the run directory: RUN_DIR/../<name>-verify-speed/verdict.json
        path = _write_verdict(tmp_path / "mono-verify-speed", scenario, case != "fails", ["E_macro_Pa"] * (case == "fails"))
    s = post(run, vtk=False, plots=False)
    expected = {"holds": "verify-speed says it holds over seeds [10007, 10009]",
                "fails": "verify-speed says it does NOT hold (E_macro_Pa) over seeds [10007, 10009]",
                "other version": "verify-speed says it holds over seeds [10007, 10009]",
                "none": "fast, not verified for this scenario (demspec verify-speed)"}[case]
    headline = format_headline(headline_numbers(s, None, run))
    html = (run / "report.html").read_text()
    md = (run / "report.md").read_text()
    for text in (headline, html, md):
        assert expected in text
        assert (str(path.resolve()) in text) if path else True
        assert ("for another version of this scenario" in text) == (case == "other version")
    assert ('class="warn">Speed preset' in html) == (case != "holds")
    assert s["speed_verdict"]["path"] == (str(path.resolve()) if path else None)


def test_a_run_at_the_scenarios_own_rates_names_no_verdict(tmp_path, monkeypatch):
    import json

    from demspec.postprocess import post

    monkeypatch.chdir(tmp_path)
    run = _fast_synthetic_run(tmp_path)
    record = run / "compaction" / "stage.json"
    record.write_text(json.dumps(dict(json.loads(record.read_text()), speed_preset="paper")))
    s = post(run, vtk=False, plots=False)
    assert "speed_verdict" not in s and "verify-speed" not in (run / "report.html").read_text()
