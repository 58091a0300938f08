"""Readings 2 and 3 of the reproduction: what Eq. (8)'s linearisation and the central bonds change
(docs/reproduction.md, "Model options"; the measurements: docs/results/2026-12-14-model-options.md).

    .venv/bin/python -m bench.studies.model_options overlaps RUN_DIR [RUN_DIR ...]   # h/R_ij at the end of compaction
    .venv/bin/python -m bench.studies.model_options table RUN_DIR [RUN_DIR ...]      # headline numbers side by side

`overlaps` reads each run's compaction/final.dump (or, for a compaction still running, the last frame of
compaction.partial/particles.dump), finds every overlapping pair with a cKDTree (|x_ij| < R_i + R_j), and prints
the distribution of h/R_ij (h = R_i + R_j - |x_ij|, R_ij the reduced radius of Eq. 9-10) with the ratio
k_t(h)/k_t(h_ref) of Eq. (8) at its median and contact-force-weighted mean, and the h_ref that would make the
linearised spring equal the exact one on average (<sqrt(h/R_ij)>^2 over the contacts, force-weighted too).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from demspec.runner.readers import iter_dump, read_last_frame


def last_compaction_frame(run: Path):
    done = run / "compaction" / "final.dump"
    if done.is_file():
        return read_last_frame(done, required=("id", "x", "y", "z", "radius")), "compaction/final.dump"
    partial = run / "compaction.partial" / "particles.dump"
    frame = None
    for frame in iter_dump(partial, required=("id", "x", "y", "z", "radius")):
        pass
    return frame, f"compaction.partial/particles.dump (step {frame.timestep}, compaction still running)"


def overlap_ratios(positions: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """h/R_ij and h [m] of every overlapping pair."""
    tree = cKDTree(positions)
    pairs = tree.query_pairs(2 * radii.max(), output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    d = np.linalg.norm(positions[i] - positions[j], axis=1)
    h = radii[i] + radii[j] - d
    keep = h > 0
    r_ij = radii[i] * radii[j] / (radii[i] + radii[j])        # Eq. (9)-(10)
    return (h / r_ij)[keep], h[keep]


def overlaps(runs: list[Path]) -> None:
    for run in runs:
        frame, source = last_compaction_frame(run)
        x = np.column_stack([frame["x"], frame["y"], frame["z"]])
        ratio, h = overlap_ratios(x, np.asarray(frame["radius"], float))
        scenario = (run / "scenario.toml").read_text()
        h_ref = float(next(l.split("=")[1] for l in scenario.splitlines() if l.startswith("tangential_overlap_ratio")))
        q = np.percentile(ratio, [5, 25, 50, 75, 95])
        # Hooke normal force ~ k_n h ~ R_ij h: weight each contact by it (the ones that carry the load)
        w = h * (h / ratio)
        sqrt_mean = float(np.mean(np.sqrt(ratio)))
        sqrt_wmean = float(np.sum(w * np.sqrt(ratio)) / np.sum(w))
        print(f"{run.name}: {len(ratio)} overlapping pairs ({source})")
        print(f"  h/R_ij  percentiles 5/25/50/75/95 %: " + " ".join(f"{v:.3g}" for v in q) + f"; max {ratio.max():.3g}")
        print(f"  k_t(h)/k_t(h_ref = {h_ref:g} R_ij) = sqrt(h/h_ref): median {np.sqrt(q[2] / h_ref):.3g}, "
              f"force-weighted mean {sqrt_wmean / np.sqrt(h_ref):.3g}")
        print(f"  h_ref matching <sqrt(h)>: {sqrt_mean ** 2:.3g} R_ij (contacts), {sqrt_wmean ** 2:.3g} R_ij (force-weighted)")


def table(runs: list[Path]) -> None:
    keys = ("n_particles", "D_transition", "T_transition", "Z_before_bonding", "Z_after_bonding", "D_final",
            "distortion_percent", "distortion_robust_percent", "E_macro_Pa", "E_r2", "nu_macro",
            "ke_rotational_final_J")
    rows = {}
    for run in runs:
        s = json.loads((run / "summary.json").read_text())
        row = {k: s.get(k) for k in keys}
        comp = pd.read_csv(run / "compaction" / "thermo.csv")
        last = comp.iloc[-1]
        area = ((last["wall_xhi_position_m"] - last["wall_xlo_position_m"])
                * (last["wall_zhi_position_m"] - last["wall_zlo_position_m"]))
        row["p_side_end_Pa"] = abs(last["wall_xlo_force_N"]) / area
        row["Z_end_thermo"] = 2 * last["n_contacts"] / s["n_particles"]
        stab = pd.read_csv(run / "stabilisation" / "thermo.csv")
        row["ke_rot_stab_start_J"] = stab["ke_rotational_J"].iloc[0]
        row["ke_rot_stab_end_J"] = stab["ke_rotational_J"].iloc[-1]
        rows[run.name] = row
    print(pd.DataFrame(rows).to_string(float_format=lambda v: f"{v:.5g}"))


if __name__ == "__main__":
    command, *paths = sys.argv[1:]
    {"overlaps": overlaps, "table": table}[command]([Path(p) for p in paths])
