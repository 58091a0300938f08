"""Cost of the compaction deck's outputs: the rendered deck vs the same system with outputs stripped, in one run.

    .venv/bin/python -m bench.bench_deck_overhead [decks/mono.toml] [--steps 20000] [--ranks 1]

Renders the scenario's compaction deck (demspec generate into bench/out/), makes a bare copy with every compute,
variable, dump and write command removed and `thermo_style custom step`, runs both for the same number of steps
in the real engine (bare first, then rendered, then bare again to bracket drift) and prints particle-steps per
second and the ratio rendered / bare. The issue's target: the rendered deck keeps >= 90 % of the bare rate.
"""
from __future__ import annotations

import argparse
import re
import shutil
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

from demspec.generator.generate import generate  # noqa: E402
from demspec.generator.scenario import load_scenario  # noqa: E402
from demspec.runner.engine import run_engine  # noqa: E402

STRIP = re.compile(r"^(compute|variable|dump|dump_modify|write_dump|write_restart)\b")


def bare_deck(text: str, steps: int) -> str:
    out = []
    for line in text.splitlines():
        if STRIP.match(line):
            continue
        if line.startswith("thermo_style"):
            line = "thermo_style    custom step"
        elif line.startswith("thermo_modify"):
            line = "thermo_modify   lost error norm no"
        elif line.startswith("thermo "):
            line = f"thermo          {max(steps // 10, 1)}"
        elif line.startswith("run "):
            line = f"run             {steps}"
        out.append(line)
    return "\n".join(out) + "\n"


def timed(deck_text: str, workdir: Path, engine: dict, steps: int, n: int, label: str) -> float:
    if workdir.exists():
        shutil.rmtree(workdir)
    workdir.mkdir(parents=True)
    (workdir / "in.deck").write_text(deck_text)
    start = time.monotonic()
    run_engine(engine, "in.deck", workdir, label, steps, progress=False)
    rate = n * steps / (time.monotonic() - start)
    print(f"  {label:<9} {rate:.4g} particle-steps/s")
    return rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario", nargs="?", default=str(ROOT / "decks" / "mono.toml"))
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--ranks", type=int, default=1)
    args = parser.parse_args()
    s = load_scenario(args.scenario, [f"engine.ranks={args.ranks}"])
    out = ROOT / "bench" / "out" / f"deck-overhead-{s['name']}"
    report = generate(s, out)
    n = report["physics"]["n_particles"]
    rendered = (out / "inputs" / "in.compaction").read_text()
    rendered = re.sub(r"^run\s+\d+", f"run             {args.steps}", rendered, flags=re.M)
    bare = bare_deck(rendered, args.steps)
    print(f"{s['name']}: {n} particles, {args.steps} steps, {args.ranks} rank(s); "
          f"dump every {s['output']['dump_interval']}, thermo every {s['output']['thermo_interval']} steps")
    b1 = timed(bare, out / "compaction", s["engine"], args.steps, n, "bare")
    r = timed(rendered, out / "compaction", s["engine"], args.steps, n, "rendered")
    b2 = timed(bare, out / "compaction", s["engine"], args.steps, n, "bare")
    bare_rate = (b1 + b2) / 2
    print(f"ratio rendered / bare = {r / bare_rate:.3f} (bare runs differ by {abs(b1 - b2) / bare_rate:.1%})")
    print(f"RATIO deck_rendered_over_bare gas phase ({s['name']}): {r / bare_rate:.3f}")


if __name__ == "__main__":
    main()
