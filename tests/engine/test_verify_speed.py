"""`demspec verify-speed` on tiny with the real engine (K = 2 seeds): the study runs, the verdict has a row per
headline metric, verdict.json is written, and a later fast `run` names the verdict. Must finish well under a
minute (tiny: 200 spheres, 4 variants, one at a time)."""
from __future__ import annotations

import json
import time

from conftest import DECKS, demspec
from demspec.pipeline import HEADLINES


def test_verify_speed_on_tiny_gives_a_verdict_and_a_fast_run_names_it(tmp_path, liggghts):
    study = tmp_path / "tiny-verify-speed"
    start = time.monotonic()
    proc = demspec("verify-speed", DECKS / "tiny.toml", "--seeds", "2", "-o", study, "--jobs", "1", check=True)
    elapsed = time.monotonic() - start
    assert elapsed < 60, f"verify-speed on tiny took {elapsed:.0f} s"
    verdict = json.loads((study / "verdict.json").read_text())
    assert set(verdict["metrics"]) == set(HEADLINES) and verdict["seeds"] == [10007, 10009]
    assert "half its inertial numbers" in verdict["reference"]          # tiny's own rates are faster than fast
    assert isinstance(verdict["holds"], bool)
    for metric in HEADLINES:
        assert metric in proc.stdout
    assert "verdict: the fast preset" in proc.stdout
    e = verdict["metrics"]["E_macro_Pa"]
    assert all(v is not None for v in e["fast"] + e["reference"])        # tiny gives E at both speeds
    # the same scenario at the fast preset, its stages taken from the study's store: the verdict is named
    run = demspec("run", DECKS / "tiny.toml", "--set", "speed.preset=fast", "-o", tmp_path / "tiny", "--no-progress",
                  "--stage-store", study / ".stages", check=True)
    assert "verify-speed says it" in run.stdout and str(study / "verdict.json") in run.stdout
