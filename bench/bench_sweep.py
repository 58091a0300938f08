"""A sweep with shared stages against the same variants run independently: wall time of each, and the ratio.

    .venv/bin/python -m bench.bench_sweep [SWEEP_FILE] [--jobs N] [--out bench/out/sweep] [--only sweep|independent]

Default SWEEP_FILE: decks/poly-alpha.sweep.toml (the paper's poly specimen bonded with alpha = 1.0 .. 1.5, six
variants): `demspec sweep` runs one compaction and six fragmentations, stabilisations and compressions; the six
independent `demspec run --set fragmentation.overlap_factor_alpha=...` each run all four stages. Both sides use the
same --jobs: the sweep's `--jobs N`, the independent runs N at a time. Each side starts from empty directories under
--out and includes `post` of every variant (without VTK files on both sides, as a sweep's variants). Prints one table (seconds per side, the stages each ran from the stage
records) and writes OUT/bench_sweep.json. Paper scale: ~15 min of compaction per run on one core, so the
independent side is ~6 x 17 min / N; the sweep ~15 min + 6 x 2 min / N.

Smoke check of the script itself (seconds): `python -m bench.bench_sweep decks/tiny-alpha.sweep.toml --jobs 2`.
"""
from __future__ import annotations

import argparse
import json
import platform
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEMSPEC = Path(sys.executable).parent / "demspec"
STAGES = ("compaction", "fragmentation", "stabilisation", "compression")


def stages_run(run_dirs: list[Path]) -> dict[str, int]:
    """How many distinct stage runs the run directories hold (a stage linked from a store counts once)."""
    seen: dict[str, set] = {s: set() for s in STAGES}
    for run_dir in run_dirs:
        for stage in STAGES:
            if (run_dir / stage / "stage.json").is_file():
                seen[stage].add((run_dir / stage).resolve())
    return {s: len(v) for s, v in seen.items()}


def bench_sweep(sweep_file: Path, out: Path, jobs: int) -> dict:
    target = out / "sweep"
    shutil.rmtree(target, ignore_errors=True)
    start = time.monotonic()
    subprocess.run([str(DEMSPEC), "sweep", str(sweep_file), "-o", str(target), "--jobs", str(jobs)], check=True)
    seconds = time.monotonic() - start
    names = [v["name"] for v in json.loads((target / "sweep.json").read_text())["variants"]]
    return {"seconds": round(seconds, 1), "stage_runs": stages_run([target / n for n in names])}


def bench_independent(sweep_file: Path, out: Path, jobs: int) -> dict:
    from demspec.runner.sweep import load_sweep_file, make_study

    spec = load_sweep_file(sweep_file)
    study = make_study(spec["scenario"], spec["varies"], spec["overrides"], zipped=spec["zip"])
    target = out / "independent"
    shutil.rmtree(target, ignore_errors=True)

    def one(variant) -> None:
        sets = [a for o in variant.overrides for a in ("--set", o)]
        run_dir = target / variant.name
        subprocess.run([str(DEMSPEC), "run", str(spec["scenario"]), *sets, "-o", str(run_dir), "--no-progress",
                        "--no-post"], check=True, stdout=subprocess.DEVNULL)
        # post as a sweep variant's (no VTK files): the same work on both sides
        subprocess.run([sys.executable, "-c", f"from demspec import postprocess; postprocess.post({str(run_dir)!r}, "
                        "vtk=False)"], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    start = time.monotonic()
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        list(pool.map(one, study.variants))
    seconds = time.monotonic() - start
    return {"seconds": round(seconds, 1), "stage_runs": stages_run([target / v.name for v in study.variants])}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("sweep_file", nargs="?", type=Path, default=ROOT / "decks" / "poly-alpha.sweep.toml")
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "out" / "sweep")
    parser.add_argument("--only", choices=("sweep", "independent"), default=None)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    result = {"sweep_file": str(args.sweep_file), "jobs": args.jobs, "machine": platform.node(),
              "cpus": len(__import__("os").sched_getaffinity(0)),
              "date_utc": datetime.now(timezone.utc).isoformat(timespec="seconds")}
    if args.only in (None, "sweep"):
        result["sweep"] = bench_sweep(args.sweep_file, args.out, args.jobs)
    if args.only in (None, "independent"):
        result["independent"] = bench_independent(args.sweep_file, args.out, args.jobs)
    print(f"{'side':<12} {'seconds':>9}  stage runs ({', '.join(STAGES)})")
    for side in ("sweep", "independent"):
        if side in result:
            r = result[side]
            print(f"{side:<12} {r['seconds']:>9.1f}  {', '.join(str(r['stage_runs'][s]) for s in STAGES)}")
    if "sweep" in result and "independent" in result:
        result["ratio_independent_over_sweep"] = round(result["independent"]["seconds"] / result["sweep"]["seconds"], 3)
        print(f"independent / sweep = {result['ratio_independent_over_sweep']:.2f}")
    (args.out / "bench_sweep.json").write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
