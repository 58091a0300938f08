"""The rank crossover of engine.ranks = "auto" (runner.engine.RANK_CROSSOVER): particle-steps/s on 1 and 2 ranks
for each engine and stage kind, on specimens of a few sizes, a few hundred steps each.

    nice -n 10 .venv/bin/python -m bench.ranks --scenario decks/tiny.toml --scenario decks/poly.toml \
        --engine liggghts --engine lammps --steps 400 -o /tmp/ranks

For each scenario (at the fast preset) and engine: `demspec run --stages compaction,fragmentation` on 1 rank, then
  granular  the compaction deck started from the COMPACTED state (the dense phase: every particle in contact; the
            walls where the deck puts them), `run STEPS`;
  bonded    the stabilisation deck of the bonded body, `run STEPS`;
each on 1 and 2 ranks, one engine process at a time, alternating (1, 2, 1, 2: --repeat), each run about --loop-s
seconds long on 1 rank (its steps from a first run of --steps); the best rate of each rank count counts. The rate is
the engine's own "Loop time" (start-up excluded): atoms x steps / loop time. Writes OUT/ranks.json and prints a
table with the 2-rank speed-up; the crossover N* of a
kind is where the speed-up, interpolated linearly in log N between the sizes, reaches 1.

The crossover between 200 and 2000 particles, on one specimen family (the poly law, its box scaled; N ~ scale^3,
`--plan` prints the sizes from the generator alone, without an engine):

    .venv/bin/python -m bench.ranks --scenario decks/poly.toml --box-scale 0.5 --box-scale 0.585 \
        --box-scale 0.67 --box-scale 0.766 --box-scale 0.877 --box-scale 1 --plan
        -> N = 247, 394, 604, 888, 1335, 1999 (log-spaced, ~1.5x apart)
    nice -n 10 .venv/bin/python -m bench.ranks --scenario decks/poly.toml --box-scale 0.5 --box-scale 0.585 \
        --box-scale 0.67 --box-scale 0.766 --box-scale 0.877 --box-scale 1 --engine liggghts --engine lammps \
        --steps 400 --loop-s 10 -o bench/out/ranks-sizes

Run the second on an idle machine only: an MPI rank that shares its core waits for the other at every exchange.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

LOOP = re.compile(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")
RUN = re.compile(r"^run\s+\d+\s*$", re.M)


def loop_rate(stdout: Path) -> tuple[float, int]:
    """(particle-steps/s of the last `run`, atoms) from the engine's Loop time line."""
    found = LOOP.findall(stdout.read_text(errors="replace"))
    if not found:
        raise RuntimeError(f"no Loop time line in {stdout}")
    t, _, steps, atoms = found[-1]
    return int(atoms) * int(steps) / float(t), int(atoms)


def timed(engine: dict, deck: Path, steps: int, ranks: int) -> tuple[float, int]:
    from demspec.runner.engine import run_engine

    text = deck.read_text()
    if not RUN.search(text):
        raise RuntimeError(f"{deck}: no `run N` line")
    deck.write_text(RUN.sub(f"run             {steps}", text))
    run_engine(dict(engine, ranks=ranks), deck.name, deck.parent, deck.suffix.lstrip("."), steps, progress=False)
    return loop_rate(deck.parent / "stdout.txt")


def box_overrides(scenario_path: Path, scale: float) -> list[str]:
    """--set values that scale the scenario's box by `scale` on every axis (its N follows when the packing fills
    the box to a target density, packing.n_particles = 0); [] for scale 1."""
    from demspec.generator.scenario import load_scenario

    if scale == 1:
        return []
    s = load_scenario(scenario_path)
    if s["packing"].get("n_particles"):
        raise SystemExit(f"--box-scale: {scenario_path} fixes packing.n_particles = {s['packing']['n_particles']}; "
                         "scale a scenario whose N follows from its box (e.g. decks/poly.toml)")
    return [f"box.{a}={scale * s['box'][a]!r}" for a in "xyz"]


def planned_size(scenario_path: Path, overrides: list[str]) -> int:
    """N of the packing the scenario generates (the generator only, no engine; seconds)."""
    import tempfile

    from demspec.generator.generate import generate
    from demspec.generator.scenario import load_scenario

    with tempfile.TemporaryDirectory() as tmp:
        generate(load_scenario(scenario_path, ["speed.preset=fast", *overrides]), Path(tmp) / "run")
        return sum(1 for _ in open(Path(tmp) / "run" / "packing.csv")) - 1


def prepare(scenario_path: Path, engine_name: str, out: Path, extra: list[str] = (), tag: str = ""
            ) -> tuple[dict, Path, Path]:
    """Compaction and fragmentation on 1 rank; the dense compaction deck and the stabilisation deck to time."""
    from demspec.generator import physics
    from demspec.generator.datafile import write_granular_data
    from demspec.generator.generate import box_bounds
    from demspec.generator.scenario import load_scenario
    from demspec.runner import rundir
    from demspec.runner.stages import PREPARE, RunContext, final_state

    overrides = ["speed.preset=fast", f"engine.name='{engine_name}'", "engine.ranks=1", *extra]
    s = load_scenario(scenario_path, overrides)
    run_dir = out / f"{s['name']}{tag}-{engine_name}"
    cmd = [str(Path(sys.executable).parent / "demspec"), "run", str(scenario_path), "-o", str(run_dir),
           "--stages", "compaction,fragmentation", "--no-progress", "--force"]
    for o in overrides:
        cmd += ["--set", o]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    # granular, dense: the compaction deck reading the compacted state
    dense = run_dir / "bench-granular"
    shutil.rmtree(dense, ignore_errors=True)
    shutil.copytree(run_dir / "inputs", dense / "inputs")
    frame = final_state(run_dir / "compaction")
    radii = np.asarray(frame["radius"], float)
    classes = physics.classes_for_radii(radii, s["timestep"]["size_class_tolerance"])
    lo, hi = box_bounds(s)
    write_granular_data(dense / rundir.PACKING_DATA, frame.positions(), radii, classes.assign(radii),
                        s["material"]["density"], lo, hi, classes.count + 1, title="demspec bench: compacted state")
    (dense / "work").mkdir()
    shutil.copy(dense / rundir.COMPACTION_DECK, dense / "work" / "in.compaction")
    # bonded: the stabilisation deck (its data file is ../fragmentation/bonded.data)
    bonded = run_dir / "bench-bonded"
    shutil.rmtree(bonded, ignore_errors=True)
    bonded.mkdir()
    PREPARE["stabilisation"](RunContext(run_dir, s, progress=False, log=lambda _: None), bonded)
    return s, dense / "work" / "in.compaction", bonded / "in.stabilisation"


def crossover(rows: list[dict]) -> float | None:
    """N* where the 2-rank speed-up reaches 1 (linear in log N between measured sizes); None if never below or
    never above 1 in the range."""
    rows = sorted(rows, key=lambda r: r["n_particles"])
    for a, b in zip(rows, rows[1:]):
        if (a["speedup"] - 1) * (b["speedup"] - 1) <= 0 and a["speedup"] != b["speedup"]:
            f = (1 - a["speedup"]) / (b["speedup"] - a["speedup"])
            return math.exp(math.log(a["n_particles"]) + f * (math.log(b["n_particles"]) - math.log(a["n_particles"])))
    return None


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", type=Path, action="append", required=True)
    p.add_argument("--engine", action="append", default=None)
    p.add_argument("--steps", type=int, default=400, help="steps of the first 1-rank run (and at least of every run)")
    p.add_argument("--loop-s", type=float, default=10.0,
                   help="each timed run lasts about this long on 1 rank [s] (its steps from the first run's rate): a "
                        "loop of a fraction of a second measures start-up noise, not the rate")
    p.add_argument("--repeat", type=int, default=2, help="timed runs per rank count, alternating; the best counts")
    p.add_argument("--box-scale", type=float, action="append", default=None,
                   help="also run each scenario with its box scaled by this factor on every axis (repeatable; N "
                        "follows the box volume, for scenarios filled to a target density)")
    p.add_argument("--plan", action="store_true", help="print the sizes (generator only) and stop: no engine")
    p.add_argument("-o", "--out", type=Path, default=Path("bench/out/ranks"))
    args = p.parse_args(argv)
    engines = args.engine or ["liggghts"]
    sizes = [(path, f, box_overrides(path, f)) for path in args.scenario for f in (args.box_scale or [1.0])]
    if args.plan:
        for path, f, extra in sizes:
            print(f"{path} box x {f:g}: N = {planned_size(path, extra)}  (--set {' --set '.join(extra) or '-'})")
        return 0
    args.out.mkdir(parents=True, exist_ok=True)
    results = []
    for engine_name in engines:
        for path, f, extra in sizes:
            s, granular, bonded = prepare(path, engine_name, args.out, extra, "" if f == 1 else f"-box{f:g}")
            for kind, deck in (("granular", granular), ("bonded", bonded)):
                rate, atoms = timed(s["engine"], deck, args.steps, 1)          # sets the length of the timed runs
                steps = max(args.steps, math.ceil(args.loop_s * rate / atoms))
                rates = {1: [], 2: []}
                for _ in range(args.repeat):                                  # 1, 2, 1, 2 ...: the best of each
                    for ranks in (1, 2):
                        rates[ranks].append(timed(s["engine"], deck, steps, ranks)[0])
                best = {k: max(v) for k, v in rates.items()}
                row = {"engine": engine_name, "scenario": s["name"], "box_scale": f, "kind": kind, "n_particles": atoms,
                       "steps": steps, "rate_1": best[1], "rate_2": best[2], "speedup": best[2] / best[1],
                       "rates_1": rates[1], "rates_2": rates[2], "loadavg_after": os.getloadavg()[0]}
                rates = best
                results.append(row)
                print(f"{engine_name:<9} {s['name']:<8} {kind:<9} N {atoms:>6}  1 rank {rates[1]:.3g}  2 ranks "
                      f"{rates[2]:.3g} particle-steps/s  speed-up {row['speedup']:.2f}  (load {row['loadavg_after']:.1f})",
                      flush=True)
    cross = {}
    for engine_name in engines:
        for kind in ("granular", "bonded"):
            n = crossover([r for r in results if r["engine"] == engine_name and r["kind"] == kind])
            cross[f"{engine_name}/{kind}"] = n
            print(f"crossover {engine_name}/{kind}: N* = {'—' if n is None else f'{n:.0f}'} particles")
    (args.out / "ranks.json").write_text(json.dumps({"rows": results, "crossover_N": cross}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
