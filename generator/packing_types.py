"""What every packing builder shares: the Packing type, PackingError, the radius report and the box check, and
the choices of the scenario's [packing] keys. Imports nothing of demspec and nothing heavier than numpy, so that
scenario.SCHEMA reads its [packing] choices from here (one owner) without importing a builder.

All lengths in metres; the box spans [0, Lx] x [0, Ly] x [0, Lz], z the long axis.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


__all__ = ["Packing", "PackingError", "size_report", "checked_box", "DEFAULT_SEED", "PACKING_KINDS", "FILL_ORDERS",
           "SIZE_LAWS", "SCENARIO_SIZE_LAWS", "SIZE_BASES", "PROFILES"]

DEFAULT_SEED = 10007
# the [packing] choices: packing.kind, and per kind the keys that take one of a few words
PACKING_KINDS = ("lattice", "jiang", "file")
FILL_ORDERS = ("bottom-up", "random", "centred")           # lattice: which cells are occupied (lattice_packing)
SIZE_LAWS = ("normal", "uniform")                          # jiang: the laws the builder draws (sizes.draw_radii)
SCENARIO_SIZE_LAWS = ("normal",)                           # the ones a scenario may name: the paper's law (Section 3)
SIZE_BASES = ("number", "mass")                            # jiang: the law by number or by mass of particles
PROFILES = ("linear", "uniform")                           # jiang: under-compaction profile (jiang.layer_targets)


class PackingError(ValueError):
    """A packing the builder cannot make; the message names the scenario key, the value and what is allowed."""


@dataclass
class Packing:
    positions: np.ndarray  # (N, 3) float64, m
    radii: np.ndarray  # (N,) float64, m
    info: dict = field(default_factory=dict)


def size_report(radii) -> dict:
    """radius_min, radius_max, radius_mean, radius_std [m] and size_ratio [1] of the radii (all 0 when empty)."""
    r = np.asarray(radii, dtype=float)
    if len(r) == 0:
        return {"radius_min": 0.0, "radius_max": 0.0, "radius_mean": 0.0, "radius_std": 0.0, "size_ratio": 0.0}
    return {"radius_min": float(r.min()), "radius_max": float(r.max()), "radius_mean": float(r.mean()),
            "radius_std": float(r.std()), "size_ratio": float(r.max() / r.min())}


def checked_box(box) -> np.ndarray:
    """The box (Lx, Ly, Lz) [m] as a float array; PackingError unless three finite positive lengths."""
    b = np.asarray([float(x) for x in box], dtype=float)
    if b.shape != (3,) or not np.all(np.isfinite(b)) or np.any(b <= 0):
        raise PackingError(f"box = {list(box)}: three positive lengths [m] are required")
    return b
