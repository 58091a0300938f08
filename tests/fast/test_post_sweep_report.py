"""Sweep outputs (postprocess.sweep_report) on a sweep directory written by hand: plots with titles and the paper's
value, flat metrics left out with a line in the report. No engine."""
import json

import numpy as np
import pandas as pd
import pytest

from demspec.postprocess.sweep_report import FLAT_SPREAD, draw_metric, flat_spread, write_sweep_outputs

KEY = "fragmentation.overlap_factor_alpha"
ALPHAS = (1.2, 1.4, 1.6)


@pytest.fixture
def sweep(tmp_path):
    """Three alpha variants of a mono specimen: E and Z rise with alpha, D_1 is the shared compaction's."""
    variants = []
    for i, a in enumerate(ALPHAS):
        name = f"overlap_factor_alpha={a}"
        (tmp_path / name).mkdir()
        summary = {"material": "mono", "D_transition": 0.4099, "E_macro_Pa": (2.0 + 0.3 * i) * 1e9,
                   "Z_after_bonding": 6.0 + i, "distortion_percent": 0.001 * (1 + i), "nu_macro": None}
        (tmp_path / name / "summary.json").write_text(json.dumps(summary))
        variants.append({"name": name, "values": {KEY: a}})
    record = {"scenario_name": "tiny", "scenario_path": "decks/tiny.toml", "set": [], "zip": False,
              "keys": [KEY], "vary": [{"key": KEY, "values": list(ALPHAS)}], "variants": variants}
    (tmp_path / "sweep.json").write_text(json.dumps(record))
    return tmp_path


@pytest.mark.slow
def test_flat_metric_gets_no_plot_but_a_line_in_the_report(sweep):
    write_sweep_outputs(sweep)
    plots = sorted(p.name for p in (sweep / "plots").iterdir())
    assert "D_transition_vs_fragmentation_overlap_factor_alpha.png" not in plots
    assert "E_macro_Pa_vs_fragmentation_overlap_factor_alpha.png" in plots
    report = (sweep / "report.md").read_text()
    assert f"transition density D_1 is flat against {KEY}" in report and "no plot" in report
    assert "E (GPa) is flat" not in report
    assert "is flat against" in (sweep / "report.html").read_text()


def test_flat_spread_is_the_relative_range_in_each_line_of_the_other_keys():
    table = pd.DataFrame({"a": [1, 2, 1, 2], "b": ["x", "x", "y", "y"], "m": [1.0, 1.0, 2.0, 2.2]})
    assert flat_spread(table, "m", "a", ["b"]) == pytest.approx(0.2 / 2.1)      # the y line is the spread one
    assert flat_spread(table.assign(m=[3.0, 3.0, 5.0, 5.0]), "m", "a", ["b"]) == 0.0 < FLAT_SPREAD


def test_sweep_plot_has_a_title_and_the_papers_value_for_the_specimen(sweep):
    table = pd.DataFrame({KEY: ALPHAS, "material": "mono", "E_macro_Pa": [2.0e9, 2.3e9, 2.6e9]})
    fig = draw_metric(table, "E_macro_Pa", KEY, [])
    ax = fig.axes[0]
    assert ax.get_title() == f"E (GPa) vs {KEY}"
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "paper, mono: 1.78 GPa" in labels
    paper_line = [l for l in ax.get_lines() if l.get_label() == "paper, mono: 1.78 GPa"][0]
    assert np.allclose(paper_line.get_ydata(), 1.78)                       # GPa, the axis unit
