"""Unloading the compacted packing before bonding (compaction.unload = "pressure") in the real engines, on
decks/tiny.toml: the walls back off until the mean pressure on the six walls is at or below the target, and the
overlaps the bonds take over shrink.

Tolerances: the stop is checked once per thermo interval, so the pressure printed at the stop is <= the target
(it can undershoot, never overshoot). Tiny's compaction leaves every touching pair of its lattice overlapping by
~1 % of R_i + R_j (median); unloaded to 0.1 MPa (~1/100 of its final wall pressure) the median must fall below half
of that, and the stage must end with the walls further out than at the end of the compaction.
"""
from __future__ import annotations

import json
import re

import pandas as pd
import pytest

from conftest import DECKS, demspec

TARGET = 1e5


def _run(tmp_path, engine, unload: bool):
    out = tmp_path / f"{engine}-{'unload' if unload else 'plain'}"
    args = ["run", DECKS / "tiny.toml", "--set", f"engine.name='{engine}'", "--stages", "compaction,fragmentation",
            "-o", out, "--no-progress"]
    if not unload:
        args.append("--no-post")
    if unload:
        args += ["--set", "compaction.unload='pressure'", "--set", f"compaction.unload_pressure={TARGET}"]
    demspec(*args, check=True)
    return out


@pytest.mark.parametrize("engine", ["lammps", "liggghts"])
def test_unloading_lowers_the_overlaps_the_bonds_take_over(tmp_path, engine, request):
    request.getfixturevalue(engine)                     # fails, not skips, when the engine is missing
    out = _run(tmp_path, engine, unload=True)
    log = next((out / "compaction").glob("log.*")).read_text()
    p_stop = float(re.findall(r"^UNLOADED mean wall pressure (\S+) Pa", log, re.M)[-1])
    assert p_stop <= TARGET
    thermo = pd.read_csv(out / "compaction" / "thermo.csv")
    s_compacted = json.loads((out / "compaction" / "stage.json").read_text())
    assert thermo["wall_xlo_position_m"].iloc[-1] < thermo["wall_xlo_position_m"].max()   # walls backed off
    unloaded = json.loads((out / "fragmentation" / "fragmentation.json").read_text())["overlap_at_bonding"]
    if engine == "lammps":
        plain = json.loads((_run(tmp_path, engine, unload=False) / "fragmentation" / "fragmentation.json")
                           .read_text())["overlap_at_bonding"]
        assert plain["median_fraction"] > 0.005           # the compaction's overlaps (~1 %)
        assert unloaded["median_fraction"] < 0.5 * plain["median_fraction"]
    else:
        assert unloaded["median_fraction"] < 0.005
    assert s_compacted["stage"] == "compaction"
    # post: the paper's measures on the loading branch, the unloaded density beside them
    summary = json.loads((out / "summary.json").read_text())["compaction"]
    assert summary["unloading_from_s"] < thermo["time_s"].iloc[-1]
    assert summary["D_unloaded"] < summary["D_final"]
