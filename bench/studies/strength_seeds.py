"""Strength of one scenario over packing seeds: the table of a test to failure, with its scatter.

    .venv/bin/python -m bench.studies.strength_seeds SCENARIO --out OUT [--seeds 10007,10009,10037]
                                                     [--set KEY=VALUE ...] [--stage-store STORE] [--ranks N]
    .venv/bin/python -m bench.studies.strength_seeds --table RUN_DIR [RUN_DIR ...]

The first form runs `demspec run SCENARIO --set seed=S` for each seed into OUT/<name>-<seed>/ (one after another:
one engine job at a time), sharing the specimen stages through the stage store (default OUT/.stages: a second test
kind on the same seeds, e.g. decks/poly-tension.toml after decks/poly-breakage.toml, reuses the compaction, the
fragmentation and the stabilisation). A run directory whose summary.json exists is read, not rerun. The second form
only reads finished run directories.

It prints, per run and over the runs (mean, sample standard deviation, standard error): strength_Pa, strain_at_peak,
n_bonds_broken and its fraction, crack_initiation_stress_Pa, E_macro_Pa (the pre-peak window) and E_trust, the
density at bonding (D_unloaded when the scenario unloads), and the wall time [s] of every stage with the time from
the compacted packing to the end of the test (fragmentation + stabilisation + loading stage), as `demspec run`
recorded them in stage.json (a stage reused from the store keeps the time of the run that made it).
"""
from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

from demspec.pipeline import SPECIMEN_STAGES

QUANTITIES = ("strength_Pa", "strain_at_peak", "n_bonds_broken", "bonds_broken_fraction",
              "crack_initiation_stress_Pa", "E_macro_Pa", "nu_macro", "D_bonding")


def run_seeds(scenario: Path, out: Path, seeds: list[int], sets: list[str], store: Path | None,
              ranks: str | None) -> list[Path]:
    """`demspec run` per seed (skipped when its summary.json exists); the run directories."""
    out.mkdir(parents=True, exist_ok=True)
    store = store or out / ".stages"
    dirs = []
    for seed in seeds:
        run_dir = out / f"{scenario.stem}-{seed}"
        dirs.append(run_dir)
        if (run_dir / "summary.json").exists():
            continue
        cmd = [sys.executable, "-m", "demspec.cli", "run", str(scenario), "--set", f"seed={seed}", "-o", str(run_dir),
               "--stage-store", str(store), "--no-progress"]
        for s in sets:
            cmd += ["--set", s]
        if ranks:
            cmd += ["--set", f"engine.ranks={ranks}"]
        print("$", " ".join(cmd), flush=True)
        subprocess.run(cmd, check=False)
    return dirs


def row(run_dir: Path) -> dict | None:
    """One run's numbers from its summary.json (None when it has none)."""
    path = run_dir / "summary.json"
    if not path.exists():
        return None
    s = json.loads(path.read_text())
    stages = s.get("stages") or {}
    times = {k: (v or {}).get("wall_time_s") for k, v in stages.items()}
    loading = [k for k in times if k not in SPECIMEN_STAGES]
    after = [times.get(k) for k in SPECIMEN_STAGES[1:] + tuple(loading)]   # from the compacted packing on
    out = {"run": run_dir.name, "seed": (s.get("generate") or {}).get("seed"),
           **{q: s.get(q) for q in QUANTITIES if q != "D_bonding"},
           "D_bonding": s.get("D_unloaded", s.get("D_final")), "E_trust": (s.get("E_trust") or {}).get("trusted"),
           "times_s": times, "after_compaction_s": sum(after) if all(t is not None for t in after) else None}
    return out


def _stats(values) -> str:
    v = np.array([x for x in values if x is not None and math.isfinite(x)], float)
    if len(v) == 0:
        return "-"
    if len(v) == 1:
        return f"{v[0]:.4g} (1 run)"
    sd = float(np.std(v, ddof=1))
    return f"{v.mean():.4g} +- {sd:.2g} (sd; se {sd / math.sqrt(len(v)):.2g}, n = {len(v)}, cv {100 * sd / abs(v.mean()):.2g} %)"


def table(dirs: list[Path]) -> str:
    rows = [r for r in (row(d) for d in dirs) if r is not None]
    if not rows:
        return "no finished run (summary.json) among " + ", ".join(map(str, dirs))
    lines = ["| run | " + " | ".join(QUANTITIES) + " | E_trust | wall time per stage [s] | after compaction [s] |",
             "|" + "---|" * (len(QUANTITIES) + 4)]
    for r in rows:
        cells = [f"{r[q]:.4g}" if isinstance(r[q], (int, float)) else "-" for q in QUANTITIES]
        times = ", ".join(f"{k} {v:.0f}" for k, v in r["times_s"].items() if v is not None)
        after = f"{r['after_compaction_s']:.0f}" if r["after_compaction_s"] is not None else "-"
        lines.append(f"| {r['run']} | " + " | ".join(cells) + f" | {r['E_trust']} | {times} | {after} |")
    lines.append("")
    for q in QUANTITIES + ("after_compaction_s",):
        lines.append(f"- {q}: {_stats([r[q] for r in rows])}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", type=Path)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--seeds", default="10007,10009,10037")
    ap.add_argument("--set", action="append", default=[], dest="sets")
    ap.add_argument("--stage-store", type=Path)
    ap.add_argument("--ranks")
    ap.add_argument("--table", nargs="+", type=Path, metavar="RUN_DIR")
    a = ap.parse_args(argv)
    if a.table:
        print(table(a.table))
        return 0
    if a.scenario is None or a.out is None:
        ap.error("SCENARIO and --out are needed (or --table RUN_DIR ...)")
    dirs = run_seeds(a.scenario, a.out, [int(s) for s in a.seeds.split(",")], a.sets, a.stage_store, a.ranks)
    print(table(dirs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
