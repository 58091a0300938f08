"""LIGGGHTS vs LAMMPS speed on the paper-scale monosized specimen (decks/mono.toml, 3500 spheres), same machine, same run.

Each engine runs the same compaction stage from the same packing for STEPS steps (default 20 000) on 1 rank:
  gas     the paper's walls (0.01 m/s): no particle touches anything in the first 20 000 steps (neighbour lists,
          six walls, integration: the cost of the gas phase);
  dense   walls at 0.4 m/s, so that the lattice gaps close within the run and the second half is a dense packing
          with contacts on every particle (the cost of the solid phase, where most of a run's steps are).
Particle-steps/s = N x steps / the engine's own "Loop time" (its stdout.txt), and also per stage.json wall time
(which includes start-up and reading the data file). Prints one table and the LIGGGHTS/LAMMPS ratio.

    .venv/bin/python -m bench.bench_engines [--steps 20000] [--ranks 1] [--out bench/out/engines]
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEMSPEC = Path(sys.executable).parent / "demspec"
DT = 2.180099286e-07                      # decks/mono.toml: Eq. (14), R = 1.9 mm (demspec info decks/mono.toml)
CASES = {"gas": [], "dense": ["--set", "compaction.wall_velocity=[0.4, 0.4, 0.4]"]}


def run(engine: str, case: str, steps: int, ranks: int, out: Path) -> dict:
    run_dir = out / f"{case}-{engine}"
    args = [str(DEMSPEC), "run", str(ROOT / "decks" / "mono.toml"), "-o", str(run_dir), "--stages", "compaction",
            "--no-progress", "--no-post", "--force", "--set", f"engine.name={engine}", "--set", f"engine.ranks={ranks}",
            "--set", f"compaction.time={steps * DT:.10g}", *CASES[case]]
    subprocess.run(args, check=True, capture_output=True, text=True)
    stage = json.loads((run_dir / "compaction" / "stage.json").read_text())
    loop = re.search(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms",
                     (run_dir / "compaction" / "stdout.txt").read_text())
    loop_s, n_steps, n_atoms = float(loop.group(1)), int(loop.group(3)), int(loop.group(4))
    thermo = (run_dir / "compaction" / "thermo.csv").read_text().splitlines()
    last = dict(zip(thermo[0].split(","), thermo[-1].split(",")))
    return {"engine": engine, "case": case, "steps": n_steps, "n": n_atoms, "loop_s": loop_s,
            "loop_rate": n_atoms * n_steps / loop_s, "stage_rate": stage["particle_steps_per_s"],
            "wall_s": stage["wall_time_s"], "z_end": 2 * float(last["n_contacts"]) / n_atoms}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=20000)
    p.add_argument("--ranks", type=int, default=1)
    p.add_argument("--out", type=Path, default=ROOT / "bench" / "out" / "engines")
    p.add_argument("--cases", default="gas,dense")
    args = p.parse_args()
    rows = []
    for case in args.cases.split(","):
        for engine in ("liggghts", "lammps"):
            rows.append(run(engine, case, args.steps, args.ranks, args.out))
            r = rows[-1]
            print(f"{case:6s} {engine:9s} {r['n']} particles x {r['steps']} steps on {args.ranks} rank(s): loop "
                  f"{r['loop_s']:.2f} s = {r['loop_rate']:.3g} particle-steps/s (stage incl. start-up "
                  f"{r['stage_rate']:.3g}), Z at the end {r['z_end']:.2f}", flush=True)
    print()
    for case in args.cases.split(","):
        lig, lmp = (next(r for r in rows if r["case"] == case and r["engine"] == e) for e in ("liggghts", "lammps"))
        print(f"{case:6s} LIGGGHTS/LAMMPS speed ratio {lig['loop_rate'] / lmp['loop_rate']:.2f} "
              f"(loop time), {lig['stage_rate'] / lmp['stage_rate']:.2f} (stage wall time)")
    (args.out / "bench_engines.json").write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
