"""Regression against the gold references of decks/tiny.toml (tests/gold/tiny/, refreshed by tests/gold/update.py).

The compaction thermo up to the predictability horizon (step 9000: before the lattice's first collective impact,
where a 1 nm nudge of one particle changes nothing) must match to round-off of the printed digits (1e-9). After
it the dynamics is chaotic, so the headline numbers that depend on the final state (Z, E) get 2 %: the same binary
reproduces them exactly, a different build or CPU may not. D depends on the walls only: 1e-12.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import DECKS, demspec

GOLD = Path(__file__).resolve().parents[1] / "gold" / "tiny"


@pytest.fixture(scope="module")
def run(tmp_path_factory, liggghts):
    run_dir = tmp_path_factory.mktemp("gold") / "tiny"
    demspec("run", DECKS / "tiny.toml", "-o", run_dir, "--no-progress", check=True)
    return run_dir


def test_compaction_matches_gold_within_the_horizon(run):
    gold = pd.read_csv(GOLD / "compaction.csv")
    ours = pd.read_csv(run / "compaction" / "thermo.csv")
    ours = ours[ours["step"] <= gold["step"].iloc[-1]].reset_index(drop=True)
    assert list(ours.columns) == list(gold.columns) and len(ours) == len(gold)
    for col in gold.columns:
        scale = max(np.abs(gold[col]).max(), 1e-300)
        assert np.allclose(ours[col], gold[col], rtol=1e-9, atol=1e-9 * scale), col
    assert (gold.filter(like="_force_N") != 0).any().any()          # the horizon includes wall contacts


def test_headline_numbers_match_gold(run):
    gold = json.loads((GOLD / "summary.json").read_text())
    ours = json.loads((run / "summary.json").read_text())
    assert ours["n_particles"] == gold["n_particles"]
    for key in ("D_initial", "D_final"):
        assert ours[key] == pytest.approx(gold[key], rel=1e-12), key
    for key in ("Z_before_bonding", "Z_after_bonding", "E_macro_Pa"):
        assert ours[key] == pytest.approx(gold[key], rel=0.02), key
