"""Time the jiang packing builder (generator/jiang.py) for 3.5k, 1e5 and 1e6 spheres.

The poly scenario's size law (decks/poly.toml: truncated normal, r 0.918-3.925 mm, sd = range/6, gap 0.001,
8 layers, linear under-compaction 0.02 -> 0) is kept; for each N the box keeps the poly aspect ratio
(a x a x 4a) and is scaled so that N spheres of the law fill it to the poly target density (0.52), then
jiang_packing(n_particles=N) is timed. Prints wall seconds, the CPU seconds of this process (time.process_time: the
fair number on a loaded machine), the 1-min load average before the run, spheres/s (wall), reached density,
per-layer spread, relaxation sweeps, outer neighbour-list builds and the ratio of each rate to the smallest run's
rate (measured in this one run; 1.0 = perfectly linear).

    .venv/bin/python -m bench.bench_packing [--max N] [--density D] [--seed S]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from demspec.generator.jiang import jiang_packing  # noqa: E402
from demspec.generator.physics import sphere_volume  # noqa: E402
from demspec.generator.sizes import draw_radii  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--max", type=int, default=1_000_000, help="largest N to run (default 1e6)")
    ap.add_argument("--density", type=float, default=None, help="solid fraction to scale the box to "
                    "(default: the poly scenario's target_density)")
    ap.add_argument("--seed", type=int, default=None)
    args = ap.parse_args(argv)
    sc = tomllib.loads((ROOT / "decks" / "poly.toml").read_text())
    pk = sc["packing"]
    density = args.density or pk["target_density"]
    seed = args.seed if args.seed is not None else sc["seed"]
    law = dict(size_law=pk["size_law"], radius_min=pk["radius_min"], radius_max=pk["radius_max"],
               size_std=pk["size_std"])
    v_mean = float(sphere_volume(draw_radii(np.random.default_rng(1), 1_000_000, **law)).mean())
    sizes = [n for n in (3500, 100_000, 1_000_000) if n <= args.max]
    if args.max not in sizes and args.max > 3500:
        sizes.append(args.max)
    print(f"# jiang_packing, poly size law, box a x a x 4a scaled to density {density}, seed {seed}")
    print(f"{'N':>9} {'box_a_m':>9} {'seconds':>9} {'cpu_s':>8} {'load':>5} {'spheres/s':>10} {'density':>8} "
          f"{'layer_spread':>12} {'sweeps':>6} {'builds':>6} {'rate_ratio':>10}")
    base = None
    for n in sizes:
        a = (n * v_mean / density / 4.0) ** (1.0 / 3.0)
        load = os.getloadavg()[0]
        t0, c0 = time.perf_counter(), time.process_time()
        p = jiang_packing((a, a, 4 * a), n_particles=n, n_layers=pk["n_layers"],
                          undercompaction_first=pk["undercompaction_first"],
                          undercompaction_last=pk["undercompaction_last"],
                          undercompaction_profile=pk["undercompaction_profile"], gap=pk["gap"], seed=seed, **law)
        sec, cpu = time.perf_counter() - t0, time.process_time() - c0
        rate = n / sec
        base = base or rate
        print(f"{n:>9} {a:>9.4f} {sec:>9.2f} {cpu:>8.2f} {load:>5.2f} {rate:>10.0f} {p.info['packing_density']:>8.4f} "
              f"{p.info['layer_density_spread']:>12.4f} {p.info['attempts']:>6} {p.info['neighbour_list_builds']:>6} "
              f"{rate / base:>10.2f}", flush=True)
        if n >= 1_000_000:
            print(f"RATIO jiang_1e6_seconds_over_60: {sec / 60:.2f} ({sec:.1f} s wall, {cpu:.1f} s CPU, load {load:.2f}; "
                  f"target < 1)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
