"""One rule for range arguments (runner.vary.check_range: LO < HI, both finite; never swapped), and a post request
that cannot be met refuses in one line and leaves the previous summary, report and figures as they were."""
from __future__ import annotations

import math
import subprocess
import sys

import pytest

from demspec.errors import UsageError
from demspec.postprocess.pipeline import post
from demspec.runner.vary import check_range, parse_range, parse_vary
from tests.support.synthetic import make_synthetic_run


@pytest.mark.parametrize("lo,hi", [(0.02, 0.01), (0.01, 0.01), (math.nan, 0.01), (0.0, math.inf), ("a", 1)])
def test_check_range_refuses_descending_equal_and_non_finite(lo, hi):
    with pytest.raises(UsageError, match="LO < HI"):
        check_range("--e-window", lo, hi)


def test_sweep_and_calibrate_ranges_follow_the_same_rule():
    for text in ("K=1.5:1.2:3", "K=1.5:1.5:3", "K=nan:1:3"):
        with pytest.raises(UsageError, match="LO < HI|finite"):
            parse_vary(text)
    for text in ("K=1.5:1.2", "K=1.5:1.5"):
        with pytest.raises(UsageError, match="LO < HI"):
            parse_range(text)
    assert parse_vary("K=1.2:1.5:4").values == (1.2, 1.3, 1.4, 1.5)
    assert parse_vary("K=1.5,1.2").values == (1.5, 1.2)        # a descending sweep is a list
    assert parse_range("K=1.2:1.5") == ("K", 1.2, 1.5)


@pytest.fixture()
def posted(tmp_path):
    make_synthetic_run(tmp_path, stages=("compression",))
    post(tmp_path, vtk=False, plots=False)
    kept = {p: p.read_bytes() for p in (tmp_path / "summary.json", tmp_path / "report.md")}
    mtimes = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*") if p.is_file()}
    return tmp_path, kept, mtimes


@pytest.mark.parametrize("window,words", [((0.5, 0.6), "cannot be met"), ((0.004, 0.001), "LO < HI"),
                                          ((math.nan, 0.004), "finite"), ((-0.01, 0.004), ">= 0")])
def test_a_post_window_that_cannot_be_met_keeps_the_previous_summary(posted, window, words):
    run, kept, mtimes = posted
    with pytest.raises(UsageError, match=words) as err:
        post(run, e_window=window, vtk=False, plots=False)
    assert str(err.value).startswith("--e-window = ")
    for path, data in kept.items():
        assert path.read_bytes() == data
    assert {p: p.stat().st_mtime_ns for p in run.rglob("*") if p.is_file()} == mtimes     # nothing written


def test_a_window_on_the_curve_still_fits(posted):
    run, kept, _ = posted
    s = post(run, e_window=(0.001, 0.004), vtk=False, plots=False)
    assert s["E_macro_Pa"] is not None and "override" in s["E_rule"]


@pytest.mark.slow
@pytest.mark.parametrize("window", [["0.5", "0.6"], ["0.02", "0.01"], ["nan", "0.01"]])
def test_the_command_says_one_line_exit_2(posted, window):
    run, kept, _ = posted
    proc = subprocess.run([sys.executable, "-m", "demspec.cli", "post", str(run), "--e-window", *window],
                          capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("demspec: error: --e-window = "), proc.stderr
    assert (run / "summary.json").read_bytes() == kept[run / "summary.json"]


@pytest.mark.parametrize("text,words", [("E_macro_Pa=3.7", "GPa meant"), ("D_final=0.95", "no packing"),
                                        ("D_transition=-0.6", "no packing"), ("nu_macro=0.7", "(-1, 0.5)"),
                                        ("Z_after_bonding=0", "non-zero")])
def test_a_calibration_target_physics_rules_out_or_a_unit_slip_gives_is_refused(text, words):
    from demspec.runner.vary import parse_target

    with pytest.raises(UsageError, match=r"^--target = ") as err:
        parse_target(text)
    assert words in str(err.value)
    assert parse_target("E_macro_Pa=3.7e9") == ("E_macro_Pa", 3.7e9)
