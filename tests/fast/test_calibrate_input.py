"""`demspec calibrate` with several keys and targets: the question's validation (demspec.calibrate_multi.plan) and
bad input through the command: one line, exit 2, nothing written (M > N, a key twice, a metric no test of the
scenario gives, a test kind whose metric the engine refuses, LO >= HI, a test kind that does not exist). No engine."""
from __future__ import annotations

import pytest

from conftest import DECKS, demspec
from demspec.calibrate_multi import parse_target, plan
from demspec.errors import UsageError

TINY = DECKS / "tiny.toml"
E = "material.youngs_modulus=5e9:30e9"
A = "fragmentation.overlap_factor_alpha=1.2:1.6"


def test_a_target_names_its_test_or_takes_the_scenarios_own():
    assert parse_target("E_macro_Pa=3.7e9").kind is None
    t = parse_target("direct_tension:E_macro_Pa=3.0e9")
    assert (t.kind, t.metric, t.value, t.label) == ("direct_tension", "E_macro_Pa", 3.0e9, "direct_tension:E_macro_Pa")
    keys = [("material.youngs_modulus", 5e9, 30e9), ("fragmentation.overlap_factor_alpha", 1.2, 1.6),
            ("material.friction", 0.1, 0.5)]
    p = plan(TINY, keys, ["E_macro_Pa=3e9", "direct_tension:E_macro_Pa=2.5e9", "Z_after_bonding=8"])
    assert p.kinds == ["uniaxial_compression", "direct_tension"]            # both tests at every point
    assert p.source == ["uniaxial_compression", "direct_tension", "uniaxial_compression"]
    assert p.stages == ("compaction", "fragmentation", "stabilisation", "compression", "tension")
    only_z = plan(TINY, keys[1:2], ["Z_after_bonding=8"])
    assert only_z.kinds == ["uniaxial_compression"] and only_z.stages == ("compaction", "fragmentation")


@pytest.mark.parametrize("args,words", [
    (["--vary", E, "--target", "E_macro_Pa=3e9", "--target", "Z_after_bonding=8"], "need at least as many --vary"),
    (["--vary", E, "--vary", "material.youngs_modulus=6e9:20e9", "--target", "E_macro_Pa=3e9"], "given twice"),
    (["--vary", E, "--target", "E_macro=3e9"], "scalar metric of summary.json"),
    (["--vary", E, "--target", "direct_tension:strength_Pa=2e6"], "which this scenario refuses"),
    (["--vary", E, "--vary", A, "--target", "strength_Pa=2e6"], "which this scenario refuses"),
    (["--vary", "material.youngs_modulus=30e9:5e9", "--target", "E_macro_Pa=3e9"], "LO < HI"),
    (["--vary", E, "--target", "shear_box:E_macro_Pa=3e9"], "is not one of"),
    (["--vary", E, "--vary", A, "--target", "E_macro_Pa=3e9", "--target", "E_macro_Pa=2e9"], "given twice"),
    (["--vary", E, "--vary", A, "--target", "E_macro_Pa=3e9", "--seeds", "0"], "--seeds"),
    (["--vary", E, "--vary", A, "--target", "E_macro_Pa=3e9", "--budget", "3"], "--budget"),
])
def test_bad_input_is_one_line_and_nothing_written(tmp_path, args, words):
    """In process (the command's own dispatch, demspec.cli_calibrate.cmd_calibrate): one line, nothing written."""
    from demspec.cli import build_parser
    from demspec.cli_calibrate import cmd_calibrate

    out = tmp_path / "cal"
    with pytest.raises(UsageError) as err:
        cmd_calibrate(build_parser().parse_args(["calibrate", str(TINY), "-o", str(out), *args]))
    assert words in str(err.value) and "\n" not in str(err.value)
    assert not out.exists()


def test_the_command_says_one_line_exit_2(tmp_path):
    out = tmp_path / "cal"
    proc = demspec("calibrate", TINY, "-o", out, "--vary", E, "--target", "direct_tension:strength_Pa=2e6")
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stdout + proc.stderr
    assert not out.exists()


def test_dry_run_prints_the_plan_and_writes_nothing(tmp_path, capsys):
    from demspec.cli import build_parser
    from demspec.cli_calibrate import cmd_calibrate

    out = tmp_path / "cal"
    assert cmd_calibrate(build_parser().parse_args(
        ["calibrate", str(TINY), "-o", str(out), "--vary", E, "--vary", A, "--target", "E_macro_Pa=3e9",
         "--target", "direct_tension:E_macro_Pa=2.5e9", "--seeds", "2", "--budget", "10", "--dry-run"])) == 0
    printed = capsys.readouterr().out
    assert "tests at each point: uniaxial_compression, direct_tension" in printed
    assert "at most 44 specimen runs" in printed                        # (10 + 1 verification) x 2 seeds x 2 tests
    assert not out.exists()


def test_the_api_refuses_the_same_way():
    import demspec as api

    with pytest.raises(UsageError, match="need at least as many"):
        api.calibrate(TINY, vary={"material.youngs_modulus": (5e9, 30e9)},
                      target={"E_macro_Pa": 3e9, "nu_macro": 0.2})
    with pytest.raises(UsageError, match="method"):
        api.calibrate(TINY, vary={"material.youngs_modulus": (5e9, 30e9)}, target={"E_macro_Pa": 3e9},
                      method="newton")
