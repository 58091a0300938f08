"""Continue one specimen in both engines from a shared state: in which stage is an engine difference made?

    .venv/bin/python -m bench.studies.engine_split STUDY_DIR [STUDY_DIR ...] --out OUT
                                                   [--split compression|stabilisation] [--seeds 10007,10009]

STUDY_DIR holds finished run directories (a sweep's, e.g. bench/studies/reproduce.py's OUT/poly). Two of them form a
pair when their scenario.toml files are equal except for engine.name (liggghts and lammps): the same packing seed
and every other key alike. A compaction is chaotic, so the two engines' stabilised bodies are two realisations,
and a difference of E or nu between the pair mixes the engines' later stages with the realisations. This script
separates them at a stage boundary (--split). For each pair it makes four run directories under OUT/<pair>/, one
per (body, press):

    <body>-body_<press>-press/   the stages before the split: links to the <body> engine's run
                                 the split stage and those after it: run here by the <press> engine

    --split compression     (default) body = compaction, fragmentation, stabilisation; press = compression
    --split stabilisation   body = compaction; press = fragmentation (bonds written for the press engine),
                            stabilisation, compression

Each stage is prepared as `demspec run` prepares it (runner.stages.run_stage: e.g. compression's specimen.data
from the body's stabilisation/final.dump and fragmentation/bonds.csv, positions, velocities and bond rest lengths
as the body left them), so both engines continue one and the same state. The two same-engine cells rerun the
study's own stages (a control: they give its E and nu back, up to the code changes since). Then `post` (no plots,
VTK or report) measures E, nu and the lateral strain of each axis (nu_x, nu_y: the same least squares as nu over
the E window's frames, per axis) and the script prints per pair and over the pairs (mean +- standard error):

    press effect = X(press lammps) - X(press liggghts), same body    -> the split stage and those after it
    body effect  = X(body lammps)  - X(body liggghts),  same press   -> the stages before it (realisation)

Resumable: a cell whose summary.json exists is read, not rerun. Cost per cell (fast preset, poly, 1 rank, idle
machine): compression ~5 s LIGGGHTS, ~20 s LAMMPS; stabilisation ~20 s LIGGGHTS, ~90 s LAMMPS.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd

from demspec.generator.scenario import load_scenario
from demspec.postprocess.metrics import fabric_tensor
from demspec.postprocess.pipeline import post
from demspec.runner import rundir
from demspec.runner.stages import RunContext, final_state, run_stage

ENGINES = ("liggghts", "lammps")
#: --split: (the body's stages, linked; the stages run by the press engine)
SPLITS = {"compression": (("compaction", "fragmentation", "stabilisation"), ("compression",)),
          "stabilisation": (("compaction",), ("fragmentation", "stabilisation", "compression"))}
RUN_FILES = ("generate.json", "packing.csv")
QUANTITIES = ("E_GPa", "nu", "nu_x", "nu_y")


def pairs_in(study_dirs: list[Path], seeds: set[int] | None) -> list[dict]:
    """[{key, seed, liggghts: run dir, lammps: run dir}] for every two finished runs whose scenarios differ only
    in engine.name."""
    groups: dict[str, dict] = {}
    for study in study_dirs:
        for run in sorted(p for p in study.iterdir() if (p / "summary.json").is_file()):
            raw = tomllib.loads((run / rundir.SCENARIO).read_text())
            engine = raw.get("engine", {}).get("name")
            if engine not in ENGINES:
                continue
            seed = raw.get("seed")
            if seeds is not None and seed not in seeds:
                continue
            raw["engine"] = {k: v for k, v in raw["engine"].items() if k not in ("name", "ranks")}
            key = json.dumps(raw, sort_keys=True, default=str)
            groups.setdefault(key, {"seed": seed, "scenario": raw.get("name", "run")})[engine] = run
    return [g for g in groups.values() if all(e in g for e in ENGINES)]


def make_cell(cell: Path, body_run: Path, press_run: Path, body_stages) -> None:
    """A run directory with the body run's stages `body_stages` linked and the press run's scenario (its engine)."""
    cell.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(press_run / rundir.SCENARIO, cell / rundir.SCENARIO)
    for name in RUN_FILES:
        shutil.copyfile(body_run / name, cell / name)
    for stage in body_stages:
        link = cell / stage
        if not link.exists():
            os.symlink((body_run / stage).resolve(), link)


def lateral_by_axis(cell: Path) -> dict[str, float | None]:
    """nu of each lateral axis over the frames of the E window (metrics/compression_lateral.csv, column in_fit)."""
    path = cell / "metrics" / "compression_lateral.csv"
    if not path.is_file():
        return {"nu_x": None, "nu_y": None}
    t = pd.read_csv(path)
    sel = t["in_fit"].astype(bool).to_numpy()
    if sel.sum() < 2:
        return {"nu_x": None, "nu_y": None}
    ea = t["axial_strain_layers"].to_numpy()[sel]
    return {f"nu_{ax}": float(np.polyfit(ea, t[f"lateral_strain_{ax}"].to_numpy()[sel], 1)[0]) for ax in "xy"}


def press(cell: Path, stages) -> dict:
    """Run (or read) the cell's `stages` and post; its numbers."""
    summary = cell / "summary.json"
    if not summary.is_file():
        scenario = load_scenario(cell / rundir.SCENARIO)
        ctx = RunContext(run_dir=cell, scenario=scenario, progress=False, log=lambda m: print(f"    {m}", flush=True))
        for stage in stages:
            run_stage(ctx, stage)
        post(cell, vtk=False, report=False, plots=False)
    s = json.loads(summary.read_text())
    e = s.get("E_macro_Pa")
    return {"E_GPa": e / 1e9 if e is not None else None, "nu": s.get("nu_macro"), **lateral_by_axis(cell)}


def compacted_fabric(run: Path) -> dict[str, float]:
    """Contact-normal fabric of the run's compacted packing (compaction/final.dump; metrics.fabric_tensor)."""
    frame = final_state(run / "compaction")
    F = fabric_tensor(frame.positions(), frame["radius"])
    return {"F_xx": F[0, 0], "F_yy": F[1, 1], "F_zz": F[2, 2], "F_xy_split": abs(F[0, 0] - F[1, 1])}


def effects(rows: pd.DataFrame) -> pd.DataFrame:
    """Per pair: press effect (same body) and body effect (same press), each averaged over the other factor."""
    out = []
    for name, g in rows.groupby("pair", sort=False):
        cell = {(r.body, r.press): r for r in g.itertuples()}
        row = {"pair": name}
        for q in QUANTITIES:
            v = {k: getattr(r, q) for k, r in cell.items()}
            if any(x is None or not np.isfinite(x) for x in v.values()):
                continue
            row[f"press_{q}"] = np.mean([v[(b, "lammps")] - v[(b, "liggghts")] for b in ENGINES])
            row[f"body_{q}"] = np.mean([v[("lammps", p)] - v[("liggghts", p)] for p in ENGINES])
            row[f"study_{q}"] = v[("lammps", "lammps")] - v[("liggghts", "liggghts")]
        out.append(row)
    return pd.DataFrame(out)


def fmt(x) -> str:
    return "-" if x is None else f"{x:.4f}"


def mean_se(values) -> str:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], float)
    if len(v) == 0:
        return "-"
    se = v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1 else float("nan")
    return f"{v.mean():+.4f} +- {se:.4f} (n={len(v)})"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study_dirs", type=Path, nargs="+")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--split", default="compression", choices=tuple(SPLITS))
    ap.add_argument("--seeds", default=None, help="comma-separated packing seeds (default: every pair found)")
    a = ap.parse_args()
    seeds = {int(s) for s in a.seeds.split(",")} if a.seeds else None
    body_stages, press_stages = SPLITS[a.split]
    pairs = pairs_in(a.study_dirs, seeds)
    if not pairs:
        print("no pair of finished runs that differ only in engine.name", file=sys.stderr)
        return 2
    rows = []
    for k, pair in enumerate(pairs):
        name = f"{pair['scenario']}-seed{pair['seed']}"
        if sum((p["scenario"], p["seed"]) == (pair["scenario"], pair["seed"]) for p in pairs) > 1:
            name += f"-{k}"
        print(f"{name}: {pair['liggghts'].name}", flush=True)
        fabric = {e: compacted_fabric(pair[e]) for e in ENGINES}
        for e in ENGINES:
            f = fabric[e]
            print(f"  {e:>8} compaction: fabric F_xx {f['F_xx']:.4f} F_yy {f['F_yy']:.4f} F_zz {f['F_zz']:.4f} "
                  f"|F_xx - F_yy| {f['F_xy_split']:.4f}", flush=True)
        for body in ENGINES:
            for press_engine in ENGINES:
                cell = a.out / name / f"{body}-body_{press_engine}-press"
                make_cell(cell, pair[body], pair[press_engine], body_stages)
                r = press(cell, press_stages)
                study = json.loads((pair[body] / "summary.json").read_text()) if body == press_engine else None
                rows.append({"pair": name, "body": body, "press": press_engine, **r,
                             **{f"body_{k}": v for k, v in fabric[body].items()},
                             "study_nu": study.get("nu_macro") if study else None})
                print(f"  {body:>8} body, {press_engine:>8} press: E {fmt(r['E_GPa'])} GPa  nu {fmt(r['nu'])}  "
                      f"nu_x {fmt(r['nu_x'])}  nu_y {fmt(r['nu_y'])}"
                      + (f"  (the study's run: nu {fmt(study.get('nu_macro'))})" if study else ""), flush=True)
    table = pd.DataFrame(rows)
    a.out.mkdir(parents=True, exist_ok=True)
    table.to_csv(a.out / "engine_split.csv", index=False)
    eff = effects(table)
    eff.to_csv(a.out / "engine_split_effects.csv", index=False)
    print(f"\nsplit at {a.split}; over {len(eff)} pair(s), mean +- standard error (lammps - liggghts):")
    print(f"{'quantity':<8} {'press effect (same body)':<34} {'body effect (same press)':<34} {'study (both)':<34}")
    for q in QUANTITIES:
        print(f"{q:<8} {mean_se(eff.get(f'press_{q}', [])):<34} {mean_se(eff.get(f'body_{q}', [])):<34} "
              f"{mean_se(eff.get(f'study_{q}', [])):<34}")
    for k in ("F_zz", "F_xy_split"):
        per = table.drop_duplicates(["pair", "body"]).pivot(index="pair", columns="body", values=f"body_{k}")
        print(f"compacted fabric {k:<10} liggghts {mean_se(per['liggghts'])[1:]:<28} lammps "
              f"{mean_se(per['lammps'])[1:]:<28} lammps larger in {int((per['lammps'] > per['liggghts']).sum())}"
              f" of {len(per)}")
    for q in ("E_GPa", "nu"):
        for kind in ("press", "body"):
            col = eff.get(f"{kind}_{q}")
            if col is not None and len(col):
                print(f"RATIO engine_split {a.split} {kind}_effect_{q} {np.mean(col):+.5f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
