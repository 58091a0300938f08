"""Parse the engine's thermo output (screen or log) into a pandas DataFrame and thermo.csv.

The decks name every thermo value as a variable whose name is the CSV column (v_time_s -> time_s); the engine
truncates long headers, so the columns are taken from the deck's own list, in order, and each row is checked
against that count.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd


def parse_thermo(text: str, columns: list[str]) -> pd.DataFrame:
    """Rows of every thermo block (from a 'Step ...' header to 'Loop time'); duplicated steps keep the first row.

    A later `run` in the same deck repeats the last step of the previous one, and LIGGGHTS reports mesh forces
    twice on that repeated row (docs/engines.md), so the first occurrence is the right one.
    """
    names = ["step"] + list(columns)
    rows = []
    inside = False
    for line in text.splitlines():
        tokens = line.split()
        if not tokens:
            continue
        if tokens[0] == "Step":
            inside = True
            continue
        if tokens[0] == "Loop" or tokens[0].startswith("ERROR"):
            inside = False
            continue
        if inside and len(tokens) == len(names):
            try:
                rows.append([float(t) for t in tokens])
            except ValueError:
                continue
    frame = pd.DataFrame(np.array(rows, dtype=float).reshape(-1, len(names)), columns=names)
    frame["step"] = frame["step"].astype(np.int64)
    return frame.drop_duplicates(subset="step", keep="first").reset_index(drop=True)


def write_thermo_csv(stdout: Path, columns: list[str], path: Path) -> pd.DataFrame:
    frame = parse_thermo(Path(stdout).read_text(errors="replace"), columns)
    frame.to_csv(path, index=False, float_format="%.12g")
    return frame
