"""Benchmark of runner.readers.iter_dump against a plain line-by-line Python reader.

Writes a synthetic multi-frame LIGGGHTS-style dump (default 8 frames x 50 000 atoms, 65 MB, the 13 columns of
docs/run-directory.md, shuffled ids), reads it with both readers in the same run (alternated, best of --repeat),
checks they agree and prints MB/s of both in wall and CPU time, the ratios and the load average.

    .venv/bin/python -m bench.bench_dump_reader [--frames 8] [--atoms 50000] [--out bench/out] [--repeat 3]
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

from demspec.runner.readers import iter_dump
from tests.support.synthetic import DUMP_COLUMNS, random_frame_columns, write_dump


def naive_reader(path):
    """Line-by-line Python reader: the baseline (returns (timestep, {col: array sorted by id}))."""
    with open(path) as fh:
        while True:
            line = fh.readline()
            if not line:
                return
            assert line.strip() == "ITEM: TIMESTEP"
            ts = int(fh.readline())
            fh.readline()
            n = int(fh.readline())
            fh.readline()
            for _ in range(3):
                fh.readline()
            names = fh.readline().split()[2:]
            rows = []
            for _ in range(n):
                rows.append([float(w) for w in fh.readline().split()])
            arr = np.array(rows)
            arr = arr[np.argsort(arr[:, names.index("id")], kind="stable")]
            yield ts, {c: arr[:, j] for j, c in enumerate(names)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--atoms", type=int, default=50_000)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "out")
    ap.add_argument("--dump", type=Path, help="time an existing dump instead (read only; e.g. a run's particles.dump)")
    ap.add_argument("--repeat", type=int, default=3, help="timed reads of each reader, alternated (best is reported)")
    a = ap.parse_args(argv)
    if a.dump:
        path = a.dump
        required = ("id",)
        a.frames = sum(1 for _ in iter_dump(path, columns=("id",)))
        size_mb = path.stat().st_size / 1e6
        print(f"reading {path} ({a.frames} frames, {size_mb:.1f} MB)")
    else:
        rng = np.random.default_rng(12345)
        path = a.out / f"bench_{a.frames}x{a.atoms}.dump"
        required = DUMP_COLUMNS
        t0 = time.perf_counter()
        box = ((0, 0.04), (0, 0.04), (0, 0.16))
        write_dump(path, ((i * 50_000, box, random_frame_columns(a.atoms, rng)) for i in range(a.frames)),
                   order=DUMP_COLUMNS)
        size_mb = path.stat().st_size / 1e6
        print(f"wrote {path} ({a.frames} frames x {a.atoms} atoms, {size_mb:.1f} MB) in {time.perf_counter() - t0:.1f} s")

    load_before = os.getloadavg()
    fast_wall = fast_cpu = slow_wall = slow_cpu = float("inf")
    for _ in range(a.repeat):   # alternated, best of each: a changing load hits both readers alike
        t0, c0 = time.perf_counter(), time.process_time()
        fast = [(fr.timestep, fr.columns["x"][-1]) for fr in iter_dump(path, required=required)]
        fast_wall, fast_cpu = min(fast_wall, time.perf_counter() - t0), min(fast_cpu, time.process_time() - c0)
        t0, c0 = time.perf_counter(), time.process_time()
        slow = [(ts, c["x"][-1]) for ts, c in naive_reader(path)]
        slow_wall, slow_cpu = min(slow_wall, time.perf_counter() - t0), min(slow_cpu, time.process_time() - c0)
    load_after = os.getloadavg()
    assert len(fast) == len(slow) == a.frames, (len(fast), len(slow))
    assert all(f[0] == s[0] and f[1] == s[1] for f, s in zip(fast, slow)), "readers disagree"

    load = f"load average {load_before[0]:.1f} -> {load_after[0]:.1f} on {os.cpu_count()} cores"
    print(f"best of {a.repeat} alternated reads, {load}; CPU time is this process's only (a loaded machine inflates "
          f"wall time more)")
    print(f"iter_dump (pyarrow block parse):  wall {fast_wall:6.3f} s {size_mb / fast_wall:6.1f} MB/s   "
          f"CPU {fast_cpu:6.3f} s {size_mb / fast_cpu:6.1f} MB/s")
    print(f"line-by-line Python reader:       wall {slow_wall:6.3f} s {size_mb / slow_wall:6.1f} MB/s   "
          f"CPU {slow_cpu:6.3f} s {size_mb / slow_cpu:6.1f} MB/s")
    print(f"ratio iter_dump / line-by-line: wall {slow_wall / fast_wall:.2f}x, CPU {slow_cpu / fast_cpu:.2f}x")
    print(f"RATIO dump_reader_over_line_by_line: {slow_wall / fast_wall:.2f} (CPU {slow_cpu / fast_cpu:.2f}; "
          f"iter_dump {size_mb / fast_wall:.0f} MB/s wall, {size_mb / fast_cpu:.0f} MB/s CPU, {load}; "
          f"targets >= 5x and >= 150 MB/s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
