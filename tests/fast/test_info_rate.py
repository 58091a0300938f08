"""`info --rate`: each engine stage's time as a range, start-up + loop time at the gas-phase rate x the stage's
factors (demspec/console.py RATE_FACTORS); the actual times of tiny and of mono at the fast preset fall inside."""
from __future__ import annotations

import re

from demspec.console import RATE_FACTORS, rate_lines

TINY = {"scenario": {"engine": {"name": "liggghts"}, "fragmentation": {"contacts": "exclude"}},
        "d": {"n_particles": 200, "stage_steps": {"compaction": 13761, "stabilisation": 13761, "compression": 1606}}}


def seconds(text: str) -> float:
    value, unit = text.split()
    return float(value) * (60 if unit == "min" else 1)


def test_each_stage_gets_a_range_from_start_up_and_its_factors():
    lines = rate_lines(TINY["scenario"], TINY["d"], rate=3.09e6, ranks=1, startup_s=0.58)
    assert "in the time-step loop, start-up 0.58 s" in lines[0]
    ranges = {}
    for line in lines[1:]:
        stage, lo, hi = re.match(r"\s+(\w+)\s+~(.+? (?:s|min)) to (.+? (?:s|min)) \(start-up", line).groups()
        ranges[stage] = seconds(lo), seconds(hi)
    for stage, (lo, hi) in ranges.items():
        loop = TINY["d"]["stage_steps"][stage] * 200 / 3.09e6
        f_lo, f_hi = RATE_FACTORS[stage]
        assert abs(lo - (0.58 + f_lo * loop)) < 0.05 * lo and abs(hi - (0.58 + f_hi * loop)) < 0.05 * hi
    # the wall times tiny's stages took, with that rate and start-up measured on the same machine
    for stage, actual in {"compaction": 1.87, "stabilisation": 0.77, "compression": 0.63}.items():
        assert ranges[stage][0] * 0.95 <= actual <= ranges[stage][1] * 1.05, (stage, ranges[stage])
