"""Peak memory per particle of the packing builders (the basis of generator/limits.py's MAX_PARTICLES).

    .venv/bin/python -m bench.memory_per_particle lattice 1000000 [bottom-up|random|centred]
    .venv/bin/python -m bench.memory_per_particle jiang 20000

Prints the peak resident set (ru_maxrss) above the interpreter's baseline, per particle. Measured 2026-12-14 on
the 2-core, 24 GB workstation: lattice 1e6 ~350-395 B per particle (centred the most), jiang 2e4 ~1.06 kB.
One process per measurement: ru_maxrss is a high-water mark.
"""
from __future__ import annotations

import math
import resource
import sys
import time

from demspec.generator.jiang import jiang_packing
from demspec.generator.lattice import lattice_packing


def main(kind: str, n: int, fill_order: str = "bottom-up") -> None:
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    start = time.perf_counter()
    if kind == "lattice":
        c = round(n ** (1 / 3)) + 1
        lattice_packing([c, c, c], n, 0.4, [c, c, c], fill_order=fill_order)
    else:
        side = (n * 4 / 3 * math.pi * 0.0015 ** 3 / 0.4) ** (1 / 3)
        jiang_packing([side, side, side], radius_min=0.001, radius_max=0.002, n_particles=n)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(f"{kind} {fill_order if kind == 'lattice' else ''} N = {n}: {(peak - base) * 1024 / n:.0f} B per particle "
          f"(peak {peak / 1024:.0f} MB, {time.perf_counter() - start:.1f} s)")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), *sys.argv[3:4])
