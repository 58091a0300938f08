"""Writers of synthetic engine output (dumps, thermo CSVs, run directories) for tests and benchmarks.

They follow docs/ARCHITECTURE.md, so a file written here is what the reader expects from the engine.
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

DUMP_COLUMNS = ("id", "type", "x", "y", "z", "radius", "vx", "vy", "vz", "omegax", "omegay", "omegaz",
                "c_contacts")
_INT = {"id", "type", "c_contacts"}


def format_frame(timestep: int, box: Sequence[Sequence[float]], columns: Mapping[str, np.ndarray],
                 order: Sequence[str] | None = None, boundary: str = "ff ff ff") -> str:
    """Text of one LAMMPS dump frame (``%d`` for id/type/c_contacts, ``%.10g`` otherwise)."""
    order = list(order or columns.keys())
    n = len(columns[order[0]])
    lines = ["ITEM: TIMESTEP", str(int(timestep)), "ITEM: NUMBER OF ATOMS", str(n),
             f"ITEM: BOX BOUNDS {boundary}"]
    lines += [f"{lo:.10g} {hi:.10g}" for lo, hi in box]
    lines.append("ITEM: ATOMS " + " ".join(order))
    head = "\n".join(lines) + "\n"
    if n == 0:
        return head
    fmts = ["%d" if c in _INT else "%.10g" for c in order]
    arr = np.column_stack([np.asarray(columns[c], dtype=float) for c in order])
    # one formatting call for the whole block (np.savetxt-like, but to a string)
    fmt = " ".join(fmts)
    body = "\n".join(fmt % tuple(row) for row in arr.tolist())
    return head + body + "\n"


def write_dump(path: str | Path, frames: Iterable[tuple[int, Sequence[Sequence[float]], Mapping[str, np.ndarray]]],
               order: Sequence[str] | None = None) -> Path:
    """Write frames ``(timestep, box, columns)`` to a text dump; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as fh:
        for ts, box, cols in frames:
            fh.write(format_frame(ts, box, cols, order))
    return path


def random_frame_columns(n: int, rng: np.random.Generator, box=((0, 0.04), (0, 0.04), (0, 0.16))) -> dict:
    """Columns of DUMP_COLUMNS filled with plausible random values, ids 1..n shuffled."""
    box = np.asarray(box, float)
    cols = {
        "id": rng.permutation(n) + 1,
        "type": rng.integers(1, 4, n),
        "radius": rng.uniform(0.0009, 0.0039, n),
        "c_contacts": rng.integers(0, 12, n),
    }
    for k, ax in enumerate("xyz"):
        cols[ax] = rng.uniform(box[k, 0], box[k, 1], n)
    for c in ("vx", "vy", "vz", "omegax", "omegay", "omegaz"):
        cols[c] = rng.normal(0, 1e-3, n)
    return cols
