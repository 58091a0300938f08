"""MPI speed-up of the rendered decks: 2 ranks against 1 on the paper poly specimen, dense compaction and bonded body.

    .venv/bin/python -m bench.bench_mpi RUN_DIR [--steps 20000] [--repeats 2] [--neighbor bin,multi]

RUN_DIR is a finished run of decks/poly.toml (compaction, fragmentation and stabilisation done; the speed preset
does not matter: the windows use the run's compacted and bonded states with the paper's dt). For each window
(bench/dense_state.py: the dense compaction restarted from compaction/final.dump with the walls still moving, and
the bonded body from fragmentation/bonded.data) it runs 1 rank, 2 ranks, 1 rank, 2 ranks ... back to back, so that
the load of this shared machine hits both alike, and prints the engine's loop time of each run, the speed-up
t(1 rank) / t(2 ranks) of each pair, their mean and spread, and the largest difference of the thermo columns
(kinetic energy, wall forces) between 1 and 2 ranks over the first 1000 steps (the same physics summed in another
order: equal to round-off until the chaotic dynamics amplify it). Last, the machine's own ceiling for each window
(`machine_ceiling`): two independent 1-rank runs at once against one alone, the most any 2-rank speed-up can reach
on these two cores.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

from bench.dense_state import bonded_window, compaction_window, thermo_rows, timed_run

ROOT = Path(__file__).resolve().parent.parent


def engine_for(s: dict, ranks: int) -> dict:
    return dict(s["engine"], ranks=ranks)


def early_difference(a: str, b: str, rows: int) -> float:
    """Largest |a - b| / max|a| over the thermo columns of the first `rows` rows of two runs."""
    ta, tb = thermo_rows(a), thermo_rows(b)
    k = min(rows, len(ta), len(tb))
    if k == 0:
        return float("nan")
    da, db = ta[:k, 1:], tb[:k, 1:]
    scale = np.maximum(np.abs(da).max(axis=0), 1e-300)
    return float((np.abs(da - db) / scale).max())


def measure(name: str, deck: str, ctx: dict, out: Path, repeats: int) -> dict:
    s = ctx["scenario"]
    steps, n = ctx["steps"], ctx["n_particles"]
    loops = {1: [], 2: []}
    outputs = {}
    for rep in range(repeats):
        for ranks in (1, 2):
            r = timed_run(deck, out, engine_for(s, ranks), steps, f"{name}-{ranks}r-{rep}")
            loops[ranks].append(r["loop_s"])
            outputs.setdefault(ranks, r["stdout"])
            print(f"  {name:<22} {ranks} rank(s)  loop {r['loop_s']:7.2f} s  {n * steps / r['loop_s']:.3g} "
                  f"particle-steps/s", flush=True)
    pairs = np.array(loops[1]) / np.array(loops[2])
    rows = 1 + max(1, 1000 // max(1, ctx["thermo_interval"]))
    diff = early_difference(outputs[1], outputs[2], rows)
    print(f"  {name:<22} speed-up 2/1 ranks: {pairs.mean():.3f} (pairs {', '.join(f'{p:.3f}' for p in pairs)}); "
          f"thermo 1 vs 2 ranks over the first {rows * ctx['thermo_interval']} steps differs by <= {diff:.2g} "
          f"(relative)", flush=True)
    return {"window": name, "speedup": float(pairs.mean()), "pairs": pairs.tolist(), "early_difference": diff}


def machine_ceiling(name: str, window, run_dir: Path, out: Path, steps: int, overrides, repeats: int) -> dict:
    """What two cores give this workload at best: two independent 1-rank runs of the window at the same time
    (no MPI, no communication), against one alone, back to back. throughput = 2 t_alone / t_together; 2.0 on two
    free physical cores, lower when the two vCPUs share a core, memory bandwidth or the host. An MPI speed-up
    cannot exceed it."""
    from concurrent.futures import ThreadPoolExecutor

    copies = [window(run_dir, out / f"copy{k}", steps, overrides) for k in range(2)]
    s = copies[0][1]["scenario"]
    ratios = []
    for rep in range(repeats):
        alone = timed_run(copies[0][0], out / "copy0", engine_for(s, 1), steps, f"alone-{rep}")["loop_s"]
        with ThreadPoolExecutor(2) as pool:
            runs = list(pool.map(lambda k: timed_run(copies[k][0], out / f"copy{k}", engine_for(s, 1), steps,
                                                     f"together-{rep}"), range(2)))
        together = float(np.mean([r["loop_s"] for r in runs]))
        ratios.append(2.0 * alone / together)
        print(f"  {name:<22} 1 rank alone {alone:7.2f} s, two 1-rank runs at once {together:7.2f} s each: "
              f"throughput of two cores {ratios[-1]:.3f}x", flush=True)
    return {"window": name, "throughput": float(np.mean(ratios)), "pairs": ratios}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--set", dest="overrides", action="append", default=[],
                    help="scenario override for the window decks (e.g. speed.preset=paper)")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "out" / "mpi")
    a = ap.parse_args(argv)
    overrides = ["speed.preset=paper"] + a.overrides
    print(f"# bench_mpi: {a.run_dir}, {a.steps} steps per window, {a.repeats} pairs, load average "
          f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    results = []
    deck, ctx = compaction_window(a.run_dir, a.out / "compaction", a.steps, overrides)
    results.append(measure("dense compaction", deck, ctx, a.out / "compaction", a.repeats))
    deck, ctx = bonded_window(a.run_dir, a.out / "bonded", a.steps, overrides)
    results.append(measure("bonded (stabilisation)", deck, ctx, a.out / "bonded", a.repeats))
    ceilings = [machine_ceiling("dense compaction", compaction_window, a.run_dir, a.out / "ceiling-compaction",
                                a.steps, overrides, a.repeats),
                machine_ceiling("bonded (stabilisation)", bonded_window, a.run_dir, a.out / "ceiling-bonded",
                                a.steps, overrides, a.repeats)]
    for r in results:
        print(f"RATIO mpi_speedup_2_over_1 {r['window']}: {r['speedup']:.3f}")
    for r in ceilings:
        print(f"RATIO two_core_throughput (two 1-rank runs at once / one alone) {r['window']}: {r['throughput']:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
