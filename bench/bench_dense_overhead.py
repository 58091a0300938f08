"""Dense-phase profile of the rendered decks: outputs (thermo computes, dumps) and neighbour settings vs a bare deck.

    .venv/bin/python -m bench.bench_dense_overhead RUN_DIR [--steps 5000] [--repeats 2] [--ranks 1]

RUN_DIR is a finished run of decks/poly.toml (compaction, fragmentation and stabilisation done). From its compacted
state (dense compaction, walls moving) and its bonded body (bench/dense_state.py) it runs, back to back and in
alternation (so the load of the shared machine hits every variant alike):
  rendered   the deck as the templates render it (the paper's thermo and dump intervals)
  bare       the same deck without any compute, variable, dump or write (thermo prints the step only)
  skin x0.5 / x2, binsize r_max: the bare deck with the neighbour skin halved / doubled, or bins of r_max
and prints the engine's loop time, particle-steps/s, the neighbour-list builds, and each variant's rate relative to
bare. Target of the issue: rendered >= 0.95 of bare in the dense phase.
"""
from __future__ import annotations

import argparse
import os
import re
from pathlib import Path

import numpy as np

from bench.dense_state import bare_deck, bonded_window, compaction_window, timed_run

ROOT = Path(__file__).resolve().parent.parent


def with_neighbor(deck: str, skin_factor: float = 1.0, binsize: float | None = None) -> str:
    """The deck with its `neighbor SKIN bin` skin scaled and, optionally, `neigh_modify binsize`."""
    def repl(m):
        return f"neighbor        {float(m.group(1)) * skin_factor:.10g} bin"
    deck = re.sub(r"^neighbor\s+(\S+)\s+bin", repl, deck, flags=re.M)
    if binsize:
        deck = re.sub(r"^(neigh_modify\s+delay 0.*)$", rf"\1\nneigh_modify    binsize {binsize:.10g}", deck, count=1,
                      flags=re.M)
    return deck


def builds(stdout: str) -> int:
    m = re.findall(r"Neighbor list builds\s*=\s*(\d+)", stdout)
    return int(m[-1]) if m else -1


def profile(name: str, deck: str, ctx: dict, out: Path, repeats: int, ranks: int) -> dict:
    s, steps, n = ctx["scenario"], ctx["steps"], ctx["n_particles"]
    bare = bare_deck(deck, steps)
    r_max = float(np.max(ctx["radii"])) if "radii" in ctx else None
    variants = {"rendered": deck, "bare": bare, "bare skin x0.5": with_neighbor(bare, 0.5),
                "bare skin x2": with_neighbor(bare, 2.0)}
    if r_max:
        variants["bare binsize r_max"] = with_neighbor(bare, 1.0, r_max)
    loops = {k: [] for k in variants}
    nbuilds = {}
    engine = dict(s["engine"], ranks=ranks)
    for rep in range(repeats):
        for label, text in variants.items():
            tag = f"{name.split()[0]}-{label.replace(' ', '_')}-{rep}"
            r = timed_run(text, out, engine, steps, tag)
            loops[label].append(r["loop_s"])
            nbuilds[label] = builds(r["stdout"])
    base = np.mean(loops["bare"])
    print(f"{name}: {n} particles, {steps} steps, {ranks} rank(s), thermo every {ctx['thermo_interval']}, "
          f"dump every {ctx['dump_interval']} steps")
    for label in variants:
        t = np.mean(loops[label])
        print(f"  {label:<20} loop {t:7.2f} s ({', '.join(f'{x:.2f}' for x in loops[label])})  "
              f"{n * steps / t:.3g} particle-steps/s  {nbuilds[label]:>5} neighbour builds  rate / bare {base / t:.3f}")
    spread = abs(loops["bare"][0] - loops["bare"][-1]) / base if repeats > 1 else float("nan")
    print(f"RATIO deck_rendered_over_bare {name}: {base / np.mean(loops['rendered']):.3f} "
          f"(bare runs differ by {spread:.1%})", flush=True)
    return {"window": name, "ratio": base / np.mean(loops["rendered"])}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--ranks", type=int, default=1)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "out" / "dense-overhead")
    a = ap.parse_args(argv)
    overrides = ["speed.preset=paper"] + a.overrides
    print(f"# bench_dense_overhead: {a.run_dir}, load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    deck, ctx = compaction_window(a.run_dir, a.out / "compaction", a.steps, overrides)
    profile("dense compaction", deck, ctx, a.out / "compaction", a.repeats, a.ranks)
    deck, ctx = bonded_window(a.run_dir, a.out / "bonded", a.steps, overrides)
    profile("bonded (stabilisation)", deck, ctx, a.out / "bonded", a.repeats, a.ranks)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
