"""Refresh the gold references of decks/tiny.toml from a finished run (LIGGGHTS example-case style).

    .venv/bin/demspec run decks/tiny.toml -o /tmp/gold-tiny --no-progress
    .venv/bin/python tests/gold/update.py /tmp/gold-tiny

Writes tests/gold/tiny/compaction.csv (the compaction thermo up to the predictability horizon, see
tests/engine/test_gold.py) and tests/gold/tiny/summary.json (the headline numbers). Commit them with a message saying
why the physics changed.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import pandas as pd

GOLD = Path(__file__).resolve().parent / "tiny"
HORIZON_STEP = 9000          # rows up to here are reproducible to round-off (the lattice's first collective impact
                             # comes later; a 1 nm nudge of one particle changes nothing before it)
KEYS = ("n_particles", "D_initial", "D_final", "Z_before_bonding", "Z_after_bonding", "E_macro_Pa")


def main(run_dir: Path) -> None:
    thermo = pd.read_csv(run_dir / "compaction" / "thermo.csv")
    thermo[thermo["step"] <= HORIZON_STEP].to_csv(GOLD / "compaction.csv", index=False, float_format="%.12g")
    summary = json.loads((run_dir / "summary.json").read_text())
    (GOLD / "summary.json").write_text(json.dumps({k: summary[k] for k in KEYS}, indent=2) + "\n")
    print(f"gold references written to {GOLD}")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
