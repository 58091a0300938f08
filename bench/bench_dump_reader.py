"""Benchmark of runner.readers.iter_dump against a plain line-by-line Python reader.

Writes a synthetic multi-frame LIGGGHTS-style dump (default 20 frames x 50 000 atoms, the 13 columns of
docs/ARCHITECTURE.md, shuffled ids), reads it with both readers in the same run, checks they agree and
prints MB/s of both and the speed ratio.

    .venv/bin/python bench/bench_dump_reader.py [--frames 20] [--atoms 50000] [--out bench/out]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from demspec.runner.readers import iter_dump  # noqa: E402
from demspec.postprocess.synthetic import DUMP_COLUMNS, random_frame_columns, write_dump  # noqa: E402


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
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--atoms", type=int, default=50_000)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "out")
    ap.add_argument("--repeat", type=int, default=3, help="timed reads of the fast reader (best is reported)")
    a = ap.parse_args(argv)
    rng = np.random.default_rng(12345)
    path = a.out / f"bench_{a.frames}x{a.atoms}.dump"
    t0 = time.perf_counter()
    box = ((0, 0.04), (0, 0.04), (0, 0.16))
    write_dump(path, ((i * 50_000, box, random_frame_columns(a.atoms, rng)) for i in range(a.frames)),
               order=DUMP_COLUMNS)
    size_mb = path.stat().st_size / 1e6
    print(f"wrote {path} ({a.frames} frames x {a.atoms} atoms, {size_mb:.1f} MB) in {time.perf_counter() - t0:.1f} s")

    best = best_cpu = float("inf")
    for _ in range(a.repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fast = [(fr.timestep, fr.columns["x"][-1]) for fr in iter_dump(path, required=DUMP_COLUMNS)]
        best, best_cpu = min(best, time.perf_counter() - t0), min(best_cpu, time.process_time() - c0)
    t0, c0 = time.perf_counter(), time.process_time()
    slow = [(ts, c["x"][-1]) for ts, c in naive_reader(path)]
    t_slow, cpu_slow = time.perf_counter() - t0, time.process_time() - c0
    assert len(fast) == len(slow) == a.frames, (len(fast), len(slow))
    assert all(f[0] == s[0] and f[1] == s[1] for f, s in zip(fast, slow)), "readers disagree"

    mb_fast, mb_slow = size_mb / best, size_mb / t_slow
    print(f"iter_dump (numpy/pandas block parse): {best:7.3f} s  {mb_fast:8.1f} MB/s  (best of {a.repeat})")
    print(f"line-by-line Python reader:           {t_slow:7.3f} s  {mb_slow:8.1f} MB/s")
    print(f"ratio fast/slow: {mb_fast / mb_slow:.1f}x")
    print(f"CPU time (this process only; a shared machine's load inflates wall time): iter_dump {size_mb / best_cpu:.1f} "
          f"MB/s, line-by-line {size_mb / cpu_slow:.1f} MB/s, ratio {cpu_slow / best_cpu:.1f}x")
    print(f"RATIO dump_reader_over_line_by_line: {mb_fast / mb_slow:.2f} (iter_dump {mb_fast:.0f} MB/s; targets >= 5x "
          f"and >= 150 MB/s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
