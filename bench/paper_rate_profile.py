"""Where the paper-rate poly compaction spends its steps outside Pair: the rendered deck against bare decks with one
piece removed or changed at a time, per-step cost on 1 rank, in one sitting.

    nice -n 10 .venv/bin/python -m bench.paper_rate_profile [--dense RUN_DIR] [--steps 20000] [--dense-steps 10000]
        [--repeats 2] [--only gas|dense] [--variant NAME ...] [-o bench/out/paper-rate]

Two windows of decks/poly.toml at the paper's rates (speed.preset = "paper", 1 rank):
  gas     the compaction deck as `demspec generate` renders it, from its start (no contacts yet: the walls approach);
  dense   the same deck continued from RUN_DIR/compaction/final.restart (every particle in contact, the walls still
          moving inwards; bench/dense_state.py). RUN_DIR is any finished compaction of decks/poly.toml, e.g.
          `demspec run decks/poly.toml --set speed.preset=fast --stages compaction -o bench/out/poly-fast`. Without
          --dense the dense window is skipped.
Each variant (VARIANTS) is the rendered deck with one change; the rendered deck ("rendered") runs again between every
two variants, and each variant's cost is divided by the mean of the two "rendered" runs around it, so that the
host's drift (a shared machine) hits both alike. Prints per variant: the engine's loop time per step (us), the
ratio to the rendered deck, and LIGGGHTS's own breakdown (Pair, Neigh, Comm, Outpt, Other, % of the loop).

Only ratios measured in one sitting count: the per-step times move with the load of the machine.
"""
from __future__ import annotations

import argparse
import os
import re
import resource
import shutil
import subprocess
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
LOOP = re.compile(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")
BREAKDOWN = re.compile(r"^(\w+)\s+time \(%\) = (\S+) \((\S+)\)", re.M)
BUILDS = re.compile(r"Neighbor list builds\s*=\s*(\d+)")


# ---- deck variants: each a function of the rendered deck's text -----------------------------------------------------
def _drop(prefixes):
    def f(deck: str) -> str:
        return "\n".join(ln for ln in deck.splitlines() if not ln.startswith(tuple(prefixes))) + "\n"
    return f


def _sub(pattern, repl):
    def f(deck: str) -> str:
        out, n = re.subn(pattern, repl, deck, flags=re.M)
        if not n:
            raise ValueError(f"variant: {pattern!r} not in the deck")
        return out
    return f


def _chain(*fs):
    def f(deck: str) -> str:
        for g in fs:
            deck = g(deck)
        return deck
    return f


def _thermo_step_only(deck: str) -> str:
    deck = re.sub(r"^thermo_style.*$", "thermo_style    custom step", deck, flags=re.M)
    return re.sub(r"^thermo_modify.*$", "thermo_modify   lost error norm no", deck, flags=re.M)


_no_output = _chain(_drop(["compute", "variable", "dump", "dump_modify"]), _thermo_step_only)
_no_walls = _drop(["fix wall_", "fix walls", "fix move_"])

def _one_triangle(deck: str) -> str:
    """Each wall one triangle that holds its rectangle (margin half the shorter side), the STLs beside the deck."""
    def repl(m):
        src = Path(m.group(2))
        src = src if src.is_absolute() else Path(_WORK[0]) / src
        v = np.array([[float(w) for w in ln.split()[1:]] for ln in src.read_text().splitlines()
                      if ln.strip().startswith("vertex")])
        lo, hi = v.min(axis=0), v.max(axis=0)
        a = int(np.argmin(hi - lo))
        u, w = [i for i in range(3) if i != a]
        m_ = 0.5 * min(hi[u] - lo[u], hi[w] - lo[w])
        o = lo.copy()
        o[u] -= m_
        o[w] -= m_
        p1, p2 = o.copy(), o.copy()
        p1[u] += 2 * (hi[u] - lo[u] + 2 * m_)
        p2[w] += 2 * (hi[w] - lo[w] + 2 * m_)
        n_in = [ln for ln in src.read_text().splitlines() if "facet normal" in ln][0].split()[2:]
        n_in = np.array([float(x) for x in n_in])
        tri = [o, p1, p2]
        if np.dot(np.cross(p1 - o, p2 - o), n_in) < 0:
            tri = [o, p2, p1]
        name = src.stem
        lines = [f"solid {name}", f"  facet normal {n_in[0]:g} {n_in[1]:g} {n_in[2]:g}", "    outer loop"]
        lines += [f"      vertex {q[0]:.12g} {q[1]:.12g} {q[2]:.12g}" for q in tri]
        lines += ["    endloop", "  endfacet", f"endsolid {name}"]
        dst = Path(_WORK[0]) / f"one_triangle_{src.name}"
        dst.write_text("\n".join(lines) + "\n")
        return f"{m.group(1)}{dst.name}"
    return re.sub(r"^(fix \S+ all mesh/surface\S* file )(\S+)", repl, deck, flags=re.M)


_WORK: list = [None]      # the working directory of the window being run (the one-triangle meshes go there)

#: name -> (what it removes or changes, deck transform). "rendered" is the reference of every ratio.
#: GAS_ONLY: variants without particle-wall contact, run in the gas phase only (the dense packing would burst out)
VARIANTS = {
    "rendered": ("the deck as rendered", lambda d: d),
    "no output": ("no computes, variables, dump; thermo prints the step only", _no_output),
    "thermo x10": ("thermo every 10x the rendered interval", _sub(r"^thermo\s+(\d+)$",
                                                                  lambda m: f"thermo          {10 * int(m.group(1))}")),
    "no move/mesh": ("walls do not move (fix move/mesh removed)", _drop(["fix move_"])),
    "no wall/gran": ("meshes kept, no particle-wall contact (fix wall/gran and move/mesh removed)",
                     _chain(_drop(["fix walls", "fix move_"]))),
    "no walls": ("no meshes, no wall/gran, no move/mesh; no output (the wall variables need the meshes)",
                 _chain(_no_output, _no_walls)),
    "mesh/surface": ("fix mesh/surface instead of mesh/surface/stress (no wall force); no output",
                     _chain(_no_output, _sub(r"mesh/surface/stress", "mesh/surface"))),
    "skin x2": ("neighbour skin doubled", _sub(r"^neighbor\s+(\S+)\s+bin",
                                              lambda m: f"neighbor        {2 * float(m.group(1)):.10g} bin")),
    "skin x0.5": ("neighbour skin halved", _sub(r"^neighbor\s+(\S+)\s+bin",
                                               lambda m: f"neighbor        {0.5 * float(m.group(1)):.10g} bin")),
    "skin x0.75": ("neighbour skin x 0.75", _sub(r"^neighbor\s+(\S+)\s+bin",
                                                 lambda m: f"neighbor        {0.75 * float(m.group(1)):.10g} bin")),
    "small pages": ("neigh_modify delay 0 one 1000 page 10000 (default one 2000 page 100000; 1000 >= the most "
                    "neighbours a poly particle can have, ~860): each mesh wall's contact history zeroes a page a "
                    "step", _sub(r"^neigh_modify\s+delay 0$", "neigh_modify    delay 0 one 1000 page 10000")),
    "one triangle": ("each wall one triangle holding its rectangle (no coplanar diagonal)", _one_triangle),
    "no wall history": ("wall/gran without tangential history (mu_w = 0 makes it force-free)",
                        _sub(r"^(fix walls all wall/gran model hooke/stiffness) tangential history",
                             r"\1 tangential no_history")),
}


# ---- running -----------------------------------------------------------------------------------------------------
GAS_ONLY = ("no wall/gran", "no walls", "no wall history", "mesh/surface")  # the last: a restart keeps its history model
WINDOWS = {"gas": "gas phase (the compaction from its start)",
           "dense": "dense phase (the compaction continued from a compacted state)"}


def engine_run(deck: str, workdir: Path, label: str) -> dict:
    """Run `deck` with liggghts on 1 rank in `workdir`; the engine's loop time per step and its breakdown."""
    (workdir / f"in.{label}").write_text(deck)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run(["liggghts", "-in", f"in.{label}", "-log", f"log.{label}"], cwd=workdir,
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, errors="replace")
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    text = proc.stdout
    (workdir / f"stdout.{label}.txt").write_text(text)
    loops = LOOP.findall(text)
    if proc.returncode or not loops:
        err = next((ln for ln in text.splitlines() if ln.startswith("ERROR")), text[-400:])
        raise RuntimeError(f"{label}: liggghts failed ({err}); see {workdir / f'stdout.{label}.txt'}")
    t, _, steps, atoms = loops[-1]
    last = text[text.rfind("Loop time of"):]
    builds = BUILDS.findall(last)
    return {"loop_s": float(t), "cpu_s": cpu, "steps": int(steps), "atoms": int(atoms),
            "us_per_step": 1e6 * float(t) / int(steps),
            "breakdown": {k: float(p) for k, _, p in BREAKDOWN.findall(last)},
            "builds": int(builds[-1]) if builds else None}


def gas_deck(out: Path, steps: int, overrides=()) -> tuple[str, Path]:
    """The paper-rate compaction deck of decks/poly.toml as generated, shortened to `steps`; (text, workdir)."""
    from demspec.generator.generate import generate
    from demspec.generator.scenario import load_scenario

    run_dir = out / "poly-paper"
    shutil.rmtree(run_dir, ignore_errors=True)
    run_dir.mkdir(parents=True)
    generate(load_scenario(ROOT / "decks" / "poly.toml", ["speed.preset=paper", *overrides]), run_dir)
    text = (run_dir / "inputs" / "in.compaction").read_text()
    text = _sub(r"^run\s+\d+$", f"run             {steps}")(text)
    text = _drop(["write_"])(text)
    work = run_dir / "profile-gas"
    work.mkdir(exist_ok=True)
    return text, work


def dense_deck(run_dir: Path, out: Path, steps: int, overrides=()) -> tuple[str, Path]:
    """The paper-rate compaction deck continued from RUN_DIR's compacted state (bench/dense_state.py)."""
    from bench.dense_state import compaction_window

    work = out / "profile-dense"
    text, _ = compaction_window(run_dir, work, steps, ["speed.preset=paper", *overrides])
    return text, work


def profile(window: str, deck: str, work: Path, names: list[str], repeats: int) -> dict:
    """Run every variant `repeats` times, "rendered" before and after each; per-variant costs and ratios.

    Cost of a run: the engine process's CPU seconds (user + system) less those of a 1-step run of the rendered
    deck (start-up: reading the data, setup), per step [us]. CPU time is what the process itself used: on a shared
    machine it moves less with the load than the engine's Loop time (wall clock), which is printed beside it."""
    runs: dict[str, list[dict]] = {n: [] for n in names}
    ratios: dict[str, list[float]] = {n: [] for n in names}
    ref = []
    k = 0

    def go(name, text=None):
        nonlocal k
        k += 1
        return engine_run(text or VARIANTS[name][1](deck), work,
                          f"{k:03d}-{name.replace(' ', '_').replace('/', '_')}")

    _WORK[0] = work
    setup = go("setup", _sub(r"^run\s+\d+$", "run             1")(deck))["cpu_s"]

    def cost(r):
        r["us_per_step"] = 1e6 * max(r["cpu_s"] - setup, 0.0) / r["steps"]
        r["wall_us_per_step"] = 1e6 * r["loop_s"] / r["steps"]
        return r

    ref.append(cost(go("rendered")))
    for _ in range(repeats):
        for n in names:
            if n == "rendered" or (window != "gas" and n in GAS_ONLY):
                continue
            r = cost(go(n))
            ref.append(cost(go("rendered")))
            runs[n].append(r)
            ratios[n].append(r["us_per_step"] / (0.5 * (ref[-2]["us_per_step"] + ref[-1]["us_per_step"])))
    runs["rendered"] = ref
    ratios["rendered"] = [1.0]
    return {"window": window, "runs": runs, "ratios": ratios, "setup_cpu_s": setup}


def print_table(res: dict, names: list[str]) -> None:
    ref = res["runs"]["rendered"]
    r0 = ref[0]
    each_ref = ", ".join(f"{r['us_per_step']:.0f}" for r in ref)
    print(f"\n{WINDOWS[res['window']]}: {r0['atoms']} particles, {r0['steps']} steps a run, 1 rank; start-up "
          f"{res['setup_cpu_s']:.2f} CPU s; rendered deck {np.mean([r['us_per_step'] for r in ref]):.1f} CPU us/step "
          f"(runs {each_ref})")
    keys = ["Pair", "Neigh", "Comm", "Outpt", "Other"]
    print(f"  {'variant':<27} {'CPU us':>7} {'wall us':>8} {'/ rendered':>10} {'(each)':>20}  "
          + " ".join(f"{k:>5}" for k in keys) + f"  {'builds':>6}  change")
    for n in names:
        runs = res["runs"][n]
        if not runs:
            continue
        bd = {k: np.mean([r["breakdown"].get(k, 0.0) for r in runs]) for k in keys}
        each = ", ".join(f"{x:.3f}" for x in res["ratios"][n]) if n != "rendered" else ""
        print(f"  {n:<27} {np.mean([r['us_per_step'] for r in runs]):7.1f} "
              f"{np.mean([r['wall_us_per_step'] for r in runs]):8.1f} {np.mean(res['ratios'][n]):10.3f} "
              f"{each:>20}  " + " ".join(f"{bd[k]:5.1f}" for k in keys) + f"  {runs[-1]['builds']!s:>6}  "
              f"{VARIANTS[n][0]}")


#: LIGGGHTS 3.8 functions (perf symbols) -> the piece of the deck they belong to; first match wins
PIECES = (
    ("mesh walls: contact history (6 meshes x every atom, every step; libc memset: its page zeroing)",
     ("FixContactHistoryMesh", "memset")),
    ("mesh walls: triangle contacts, forces, stress, motion",
     ("TriMesh", "FixWallGran", "Walls::Granular", "MeshModule", "FixMeshSurface", "FixMoveMesh", "MultiNodeMesh",
      "FixNeighlistMesh", "MultiVectorContainer", "AssociativePointerArray", "Mesh")),
    ("pair loop (particle-particle, the contact model inlined)", ("PairStyles::Granular", "PairGran",
                                                                   "FixContactHistory")),
    ("contact model called out of line (pair and walls: normal, tangential history)", ("ContactModels",)),
    ("neighbour lists", ("Neighbor::", "NeighList", "NPair", "NBin")),
    ("integration (nve/sphere)", ("FixNVESphere",)),
    ("thermo, computes, dump", ("Thermo", "Compute", "Dump", "Variable", "Output")),
)


def perf_pieces(deck: str, work: Path, label: str) -> dict[str, float] | None:
    """% of the engine's CPU samples per piece (PIECES) from `perf record` of one run; None without perf."""
    if shutil.which("perf") is None:
        return None
    (work / f"in.{label}").write_text(deck)
    data = work / f"perf.{label}.data"
    rec = subprocess.run(["perf", "record", "-F", "999", "-o", str(data), "liggghts", "-in", f"in.{label}", "-log",
                          f"log.{label}"], cwd=work, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if rec.returncode:
        print(f"# perf record failed: {rec.stderr.strip().splitlines()[-1:]}")
        return None
    rep = subprocess.run(["perf", "report", "-i", str(data), "--no-children", "--sort", "symbol", "--stdio"],
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True).stdout
    out: dict[str, float] = {name: 0.0 for name, _ in PIECES}
    out["other (libc, kernel, MPI, start-up)"] = 0.0
    top = []
    for line in rep.splitlines():
        m = re.match(r"^\s+([0-9.]+)%\s+\[[.k]\]\s+(.+?)\s*$", line)
        if not m:
            continue
        pct, sym = float(m.group(1)), re.sub(r"(\s+-)+\s*$", "", m.group(2))
        top.append((pct, sym))
        for name, keys in PIECES:
            if any(k in sym for k in keys):
                out[name] += pct
                break
        else:
            out["other (libc, kernel, MPI, start-up)"] += pct
    out["_top"] = top[:12]
    return out


def print_pieces(window: str, pieces: dict, variant: str = "rendered") -> None:
    print(f"\n{WINDOWS[window]}, {variant} deck, perf samples by piece (% of the engine's CPU samples):")
    for name, pct in pieces.items():
        if not name.startswith("_"):
            print(f"  {pct:5.1f} %  {name}")
    print("  top functions: " + "; ".join(f"{p:.1f} % {s.split('(')[0].split('<')[0].split('::')[-1]}"
                                         for p, s in pieces["_top"][:8]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dense", type=Path, help="a finished compaction of decks/poly.toml (its compaction/final.restart)")
    ap.add_argument("--steps", type=int, default=20000, help="steps of a gas-phase run")
    ap.add_argument("--dense-steps", type=int, default=10000, help="steps of a dense-phase run")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--only", choices=("gas", "dense"))
    ap.add_argument("--variant", action="append", choices=list(VARIANTS), help="only these variants (repeatable)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], help="scenario override for both windows")
    ap.add_argument("--perf", action="append", nargs="?", const="rendered", choices=list(VARIANTS),
                    help="also sample this variant (default: the rendered deck) with perf, by piece (repeatable)")
    ap.add_argument("-o", "--out", type=Path, default=ROOT / "bench" / "out" / "paper-rate")
    a = ap.parse_args(argv)
    if shutil.which("liggghts") is None:
        raise SystemExit("liggghts not on PATH")
    names = ["rendered"] + [n for n in (a.variant or VARIANTS) if n != "rendered"]
    a.out.mkdir(parents=True, exist_ok=True)
    print(f"# paper_rate_profile: load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} on "
          f"{os.cpu_count()} cores")
    if a.only in (None, "gas"):
        deck, work = gas_deck(a.out, a.steps, a.overrides)
        print_table(profile("gas", deck, work, names, a.repeats), names)
        for v in a.perf or ():
            if p := perf_pieces(VARIANTS[v][1](deck), work, f"perf-{v.replace(' ', '_').replace('/', '_')}"):
                print_pieces("gas", p, v)
    if a.dense is not None and a.only in (None, "dense"):
        deck, work = dense_deck(a.dense, a.out, a.dense_steps, a.overrides)
        print_table(profile("dense", deck, work, names, a.repeats), names)
        for v in a.perf or ():
            if p := perf_pieces(VARIANTS[v][1](deck), work, f"perf-{v.replace(' ', '_').replace('/', '_')}"):
                print_pieces("dense", p, v)
    print(f"# load average at the end {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
