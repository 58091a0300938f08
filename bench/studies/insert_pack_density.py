"""LIGGGHTS fix insert/pack versus demspec's jiang packing: contact-free solid fraction for the same size law and box.

Renders bench/studies/insert_pack.in.j2 into bench/out/insert_pack_<ask>_ma<maxattempt>/ (git-ignored): the poly
scenario's size law (decks/poly.toml: normal, mean (r_min + r_max)/2, sd (r_max - r_min)/6, truncated to [r_min,
r_max]) discretised into --bins number-weighted particle templates (bin probability from the truncated normal CDF;
each template radius is the bin's volume-equivalent radius (E[r^3 | bin])^(1/3), so the solid volume per particle is
kept), asks insert/pack for the target volume fraction (the poly target 0.52, and --insert-targets) in the poly box
with overlapcheck yes and all_in yes, runs one step (zero velocity, no gravity), and reads the inserted solid
fraction from the log and from the dumped positions (checked contact-free with min_gap). Then runs
generator.jiang.jiang_packing on the same law and box and prints both densities and their ratio.

    .venv/bin/python -m bench.studies.insert_pack_density [--maxattempt 200] [--bins 20] [--target 0.52]
        [--insert-targets 0.40,0.45]
Needs the `liggghts` binary (Debian package liggghts). Seeds are primes > 10000 (docs/engines.md).
"""
from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import jinja2
import numpy as np
from scipy.special import ndtr

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]

from demspec.generator.jiang import jiang_packing  # noqa: E402
from demspec.generator.measures import min_gap  # noqa: E402
from demspec.generator.physics import packing_density  # noqa: E402


def primes_above(start: int, count: int) -> list[int]:
    out, k = [], start + 1
    while len(out) < count:
        if k > 1 and all(k % d for d in range(2, int(k ** 0.5) + 1)):
            out.append(k)
        k += 1
    return out


def templates_for_law(r_min: float, r_max: float, sd: float, bins: int, seeds: list[int]) -> list[dict]:
    """Equal-width radius bins over [r_min, r_max]; weight = truncated-normal probability of the bin (from the
    normal CDF Phi), radius = (E[r^3 | bin])^(1/3) by a 200-point midpoint rule inside the bin."""
    mu = 0.5 * (r_min + r_max)
    edges = np.linspace(r_min, r_max, bins + 1)
    z = (edges - mu) / sd
    prob = np.diff(ndtr(z))
    prob = prob / prob.sum()
    out = []
    for k in range(bins):
        x = edges[k] + (np.arange(200) + 0.5) * (edges[k + 1] - edges[k]) / 200
        w = np.exp(-0.5 * ((x - mu) / sd) ** 2)
        r_eq = float((np.sum(w * x ** 3) / np.sum(w)) ** (1.0 / 3.0))
        out.append({"radius": f"{r_eq:.9g}", "weight": f"{prob[k]:.9g}", "seed": seeds[k]})
    return out


def read_last_dump_frame(path: Path) -> np.ndarray:
    lines = path.read_text().splitlines()
    starts = [i for i, line in enumerate(lines) if line.startswith("ITEM: ATOMS")]
    if not starts:
        return np.empty((0, 5))
    cols = lines[starts[-1]].split()[2:]
    rows = [ln.split() for ln in lines[starts[-1] + 1:] if ln and not ln.startswith("ITEM")]
    data = np.array(rows, dtype=float).reshape(-1, len(cols))
    return data[:, [cols.index(c) for c in ("id", "x", "y", "z", "radius")]]


def run_insert_pack(exe, ask, box, r_min, r_max, sd, args):
    """Render and run the deck asking insert/pack for volume fraction `ask`; returns a dict or None on failure."""
    out = ROOT / "bench" / "out" / f"insert_pack_{ask:g}_ma{args.maxattempt}"
    out.mkdir(parents=True, exist_ok=True)
    seeds = primes_above(10000, args.bins + 2)
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(HERE)), undefined=jinja2.StrictUndefined,
                             keep_trailing_newline=True)
    deck = env.get_template("insert_pack.in.j2").render(
        law=f"normal mean {0.5 * (r_min + r_max):g} m sd {sd:g} m truncated to [{r_min:g}, {r_max:g}] m",
        templates=templates_for_law(r_min, r_max, sd, args.bins, seeds[2:]), dist_seed=seeds[0],
        insert_seed=seeds[1], box=[f"{x:g}" for x in box], skin=f"{0.5 * r_min:g}", target=f"{ask:g}",
        maxattempt=args.maxattempt, dump="insert_pack.dump")
    (out / "in.insert_pack").write_text(deck)
    t0 = time.perf_counter()
    proc = subprocess.run(["stdbuf", "-o0", exe, "-in", "in.insert_pack", "-log", "log.liggghts"], cwd=out,
                          capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    (out / "stdout.txt").write_text(proc.stdout + proc.stderr)
    m = re.search(r"INSERT_PACK_SOLID_FRACTION\s+(\S+)", proc.stdout)
    if proc.returncode != 0 or m is None:
        print(f"error: liggghts failed (rc {proc.returncode}); see {out / 'stdout.txt'}", file=sys.stderr)
        print("\n".join(proc.stdout.splitlines()[-15:]), file=sys.stderr)
        return None
    frame = read_last_dump_frame(out / "insert_pack.dump")
    return {"ask": ask, "phi": float(m.group(1)), "phi_dump": packing_density(frame[:, 4], box[0] * box[1] * box[2]),
            "n": len(frame), "gap": min_gap(frame[:, 1:4], frame[:, 4]), "seconds": seconds,
            "mean_r": float(frame[:, 4].mean()) if len(frame) else 0.0,
            "short": any("Less insertions than requested" in ln for ln in proc.stdout.splitlines())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--maxattempt", type=int, default=200, help="insert/pack attempts per particle (default 200)")
    ap.add_argument("--bins", type=int, default=20, help="particle templates for the size law (default 20)")
    ap.add_argument("--target", type=float, default=None, help="volume fraction asked of both (default: poly)")
    ap.add_argument("--insert-targets", default="0.40,0.45",
                    help="extra volume fractions asked of insert/pack (comma list; it saturates, and asking more "
                         "can give less); the best is compared")
    ap.add_argument("--executable", default="liggghts")
    args = ap.parse_args(argv)

    sc = tomllib.loads((ROOT / "decks" / "poly.toml").read_text())
    pk, b = sc["packing"], sc["box"]
    box = (b["x"], b["y"], b["z"])
    target = args.target or pk["target_density"]
    r_min, r_max = pk["radius_min"], pk["radius_max"]
    sd = pk["size_std"] if pk["size_std"] > 0 else (r_max - r_min) / 6.0
    exe = shutil.which(args.executable)
    if exe is None:
        print(f"error: {args.executable} not found (apt-get install -y liggghts)", file=sys.stderr)
        return 2

    asks = sorted({float(x) for x in args.insert_targets.split(",") if x} | {target})
    results = []
    for ask in asks:
        res = run_insert_pack(exe, ask, box, r_min, r_max, sd, args)
        if res is None:
            return 1
        results.append(res)
    t0 = time.perf_counter()
    ours = jiang_packing(box, r_min, r_max, target_density=target, size_law=pk["size_law"],
                         size_std=pk["size_std"], n_layers=pk["n_layers"],
                         undercompaction_first=pk["undercompaction_first"],
                         undercompaction_last=pk["undercompaction_last"],
                         undercompaction_profile=pk["undercompaction_profile"], gap=pk["gap"], seed=sc["seed"])
    our_seconds = time.perf_counter() - t0
    phi_ours = ours.info["packing_density"]

    print(f"# size law: normal, r {r_min:g}-{r_max:g} m, sd {sd:g} m, box {box[0]:g} x {box[1]:g} x {box[2]:g} m, "
          f"jiang target {target:g}")
    for res in results:
        print(f"insert/pack asked {res['ask']:.2f} ({args.bins} templates, maxattempt {args.maxattempt}): solid "
              f"fraction {res['phi']:.4f} (dump {res['phi_dump']:.4f}, {res['n']} spheres, mean r "
              f"{res['mean_r']:.3g} m, min gap {res['gap']:.3g} m){' short of request' if res['short'] else ''}"
              f" in {res['seconds']:.1f} s")
    best = max(results, key=lambda x: x["phi"])
    print(f"demspec jiang: solid fraction {phi_ours:.4f} ({ours.info['n_particles']} spheres, mean r "
          f"{ours.info['radius_mean']:.3g} m, min gap {ours.info['min_gap_relative']:.3g} r_min, layers "
          f"{min(ours.info['layer_densities']):.3f}-{max(ours.info['layer_densities']):.3f}) in {our_seconds:.2f} s")
    print(f"ratio jiang / best insert-pack ({best['phi']:.4f}, asked {best['ask']:.2f}): {phi_ours / best['phi']:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
