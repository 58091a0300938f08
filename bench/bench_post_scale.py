"""The postprocess (and the fragmentation's bond search) at 1e6 particles: time and peak memory.

    .venv/bin/python -m bench.bench_post_scale RUN_DIR [--tiles 8] [--out bench/out/post-scale] [--keep]

RUN_DIR is a finished run (all four stages, e.g. `make specimen-poly SPEED=fast`: 1 999 particles). The script
writes a run directory of tiles^3 copies of it (8^3 = 512 copies: 1.02e6 particles): every copy shifted by whole
engine boxes (the BOX BOUNDS of each dump), ids offset by n per copy, every dump frame of compaction,
stabilisation and compression tiled (particles.dump, final.dump; the 100 trajectory particles stay 100, as in a
real run of any size), packing.csv and bonds.csv tiled, the thermo rows kept (extensive columns times the copies,
wall forces times the copies per face, far walls and bounding boxes moved to the far copies). A real 1e6 run has
as many dump frames as this one (their intervals are set in strain and time, not per particle), so the files are
those a 1e6-particle run would give `demspec post`; the physics of the copies is not one body's (E, nu and D of
the tiled directory are not a specimen's and are not printed).

Then it runs, each in its own process under /usr/bin/time (wall seconds, peak RSS):
  post       `demspec post TILED` (everything a user gets: metrics, plots, report, VTK)
  bonds      generator.bonds.build_bonds on the tiled compacted state (alpha of the scenario): the Python part of
             the fragmentation stage
and prints the per-particle cost against the original run's post (RATIO lines). The tiled directory is deleted at
the end unless --keep (it takes ~10 GB with the VTK files).
"""
from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.csv as pacsv

from demspec.postprocess.pipeline import write_csv
from demspec.runner import rundir
from demspec.runner.readers import iter_dump

ROOT = Path(__file__).resolve().parent.parent
DUMPS = {"compaction": ("particles.dump", "final.dump"), "stabilisation": ("particles.dump", "final.dump"),
         "compression": ("particles.dump", "final.dump")}
KEPT = {"stabilisation": ("trajectories.dump",)}
EXTENSIVE = ("ke_translational_J", "ke_rotational_J", "n_contacts", "n_bonds", "bond_energy_J")
STAGES = ("compaction", "fragmentation", "stabilisation", "compression")


def offsets(period: np.ndarray, tiles: int) -> np.ndarray:
    """(tiles^3, 3) shifts: whole periods along each axis."""
    g = np.stack(np.meshgrid(*(np.arange(tiles),) * 3, indexing="ij"), -1).reshape(-1, 3)
    return g * period


def _block(columns: dict[str, np.ndarray]) -> bytes:
    table = pa.table(columns)
    sink = pa.BufferOutputStream()
    pacsv.write_csv(table, sink, pacsv.WriteOptions(include_header=False, delimiter=" ", quoting_style="none"))
    return sink.getvalue().to_pybytes()


def tile_dump(src: Path, dst: Path, tiles: int) -> tuple[int, int]:
    """Write the tiled copy of every frame of `src`; (frames, atoms per frame)."""
    frames = atoms = 0
    with open(dst, "wb") as out:
        for f in iter_dump(src):
            period = f.box[:, 1] - f.box[:, 0]
            shift = offsets(period, tiles)
            n, k = f.natoms, len(shift)
            cols = {}
            for name, v in f.columns.items():
                if name == "id":
                    cols[name] = (v[None, :] + n * np.arange(k)[:, None]).ravel()
                elif name in ("x", "y", "z"):
                    ax = "xyz".index(name)
                    cols[name] = (v[None, :] + shift[:, ax][:, None]).ravel()
                else:
                    cols[name] = np.tile(v, k)
            hi = f.box[:, 0] + period * tiles
            head = ["ITEM: TIMESTEP", str(f.timestep), "ITEM: NUMBER OF ATOMS", str(n * k),
                    f"ITEM: BOX BOUNDS {' '.join(f.boundary) or 'ff ff ff'}"]
            head += [f"{float(lo)!r} {float(h)!r}" for lo, h in zip(f.box[:, 0], hi)]
            head.append("ITEM: ATOMS " + " ".join(cols))
            out.write(("\n".join(head) + "\n").encode())
            out.write(_block(cols))
            frames, atoms = frames + 1, n * k
    return frames, atoms


def tile_table(src: Path, dst: Path, k: int, n: int, id_cols=("id",), shift=None) -> None:
    t = pd.read_csv(src)
    parts = []
    for c in range(k):
        p = t.copy()
        for col in id_cols:
            p[col] = p[col] + n * c
        if shift is not None:
            for ax in range(3):
                p["xyz"[ax]] = p["xyz"[ax]] + shift[c, ax]
        parts.append(p)
    write_csv(pd.concat(parts, ignore_index=True), dst)


def tile_thermo(src: Path, dst: Path, tiles: int, period: np.ndarray) -> None:
    t = pd.read_csv(src)
    k = tiles ** 3
    for c in t.columns:
        if c in EXTENSIVE:
            t[c] = t[c] * k
        m = re.fullmatch(r"wall_([xyz])(lo|hi)_(position_m|force_N)", c)
        if m and m.group(3) == "force_N":
            t[c] = t[c] * tiles ** 2
        elif m and m.group(2) == "hi":
            t[c] = t[c] + (tiles - 1) * period["xyz".index(m.group(1))]
        m = re.fullmatch(r"([xyz])max_m", c)
        if m:
            t[c] = t[c] + (tiles - 1) * period["xyz".index(m.group(1))]
    t.to_csv(dst, index=False)


def first_box(path: Path) -> np.ndarray:
    f = next(iter_dump(path))
    return f.box[:, 1] - f.box[:, 0]


def make_tiled(run: Path, out: Path, tiles: int) -> dict:
    k = tiles ** 3
    rundir.remove_path(out)
    out.mkdir(parents=True)
    for name in (rundir.SCENARIO, "generate.json"):
        shutil.copyfile(run / name, out / name)
    shutil.copytree(run / "inputs", out / "inputs")
    n = len(pd.read_csv(run / "packing.csv"))
    period = first_box(run / "compaction" / "particles.dump")
    tile_table(run / "packing.csv", out / "packing.csv", k, n, shift=offsets(period, tiles))
    gen = json.loads((out / "generate.json").read_text())
    gen["physics"]["n_particles"] = n * k
    (out / "generate.json").write_text(json.dumps(gen, indent=2))
    sizes = {}
    for stage in STAGES:
        src, dst = run / stage, out / stage
        dst.mkdir()
        record = json.loads((src / rundir.STAGE_JSON).read_text())
        record["n_particles"] = n * k
        if stage == "fragmentation":
            tile_table(src / "bonds.csv", dst / "bonds.csv", k, n, id_cols=("i_id", "j_id"))
            rep = json.loads((src / "fragmentation.json").read_text())
            for key in ("n_bonds", "n_particles"):
                if key in rep:
                    rep[key] = rep[key] * k
            (dst / "fragmentation.json").write_text(json.dumps(rep, indent=2))
        else:
            tile_thermo(src / "thermo.csv", dst / "thermo.csv", tiles, period)
            for name in DUMPS[stage]:
                sizes[f"{stage}/{name}"] = tile_dump(src / name, dst / name, tiles)
            for name in KEPT.get(stage, ()):
                shutil.copyfile(src / name, dst / name)
            for extra in ("log.liggghts", "log.lammps", "stdout.txt"):
                if (src / extra).is_file():
                    shutil.copyfile(src / extra, dst / extra)
        (dst / rundir.STAGE_JSON).write_text(json.dumps(record, indent=2))
    return {"n_particles": n * k, "n_original": n, "dumps": sizes}


def timed(cmd: list[str], label: str) -> dict:
    """Run `cmd` under /usr/bin/time -v; wall seconds, peak RSS (MB), exit code."""
    start = time.monotonic()
    p = subprocess.run(["/usr/bin/time", "-v", *cmd], capture_output=True, text=True)
    wall = time.monotonic() - start
    m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", p.stderr)
    rss = int(m.group(1)) / 1024 if m else float("nan")
    if p.returncode != 0:
        print(f"  {label}: exit {p.returncode}\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}", flush=True)
    return {"wall_s": wall, "rss_mb": rss, "rc": p.returncode, "stdout": p.stdout}


BONDS_SNIPPET = """
import sys, time, json
from demspec.generator.bonds import build_bonds
from demspec.generator.scenario import load_scenario
from demspec.runner.stages import final_state
from pathlib import Path
run = Path(sys.argv[1])
s = load_scenario(run / "scenario.toml")
f = final_state(run / "compaction")
t = time.monotonic()
b = build_bonds(f.positions(), f["radius"], s["fragmentation"]["overlap_factor_alpha"],
                s["material"]["youngs_modulus"], s["material"]["poisson_ratio"],
                rest_length=s["fragmentation"]["rest_length"])
print(json.dumps({"n_bonds": int(len(b.pairs)), "build_s": time.monotonic() - t}))
"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--tiles", type=int, default=8, help="copies per axis (8: 512 copies)")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "out" / "post-scale")
    ap.add_argument("--keep", action="store_true", help="keep the tiled run directory")
    a = ap.parse_args(argv)
    demspec = str(Path(sys.executable).with_name("demspec"))
    tiled = a.out / f"tiled-{a.tiles}"
    t0 = time.monotonic()
    info = make_tiled(a.run_dir, tiled, a.tiles)
    n, n0 = info["n_particles"], info["n_original"]
    dump_bytes = sum(p.stat().st_size for p in tiled.glob("*/*.dump"))
    print(f"# bench_post_scale: {a.run_dir} x {a.tiles}^3 = {n} particles, dumps {dump_bytes / 1e9:.2f} GB "
          f"({', '.join(f'{k} {v[0]} frames' for k, v in info['dumps'].items())}), written in "
          f"{time.monotonic() - t0:.0f} s", flush=True)
    small = a.out / "original"
    rundir.remove_path(small)
    shutil.copytree(a.run_dir, small, symlinks=False)
    base = timed([demspec, "post", str(small)], "post original")
    print(f"  post, {n0} particles:  {base['wall_s']:7.1f} s wall, peak RSS {base['rss_mb']:7.0f} MB", flush=True)
    big = timed([demspec, "post", str(tiled)], "post tiled")
    summary = json.loads((tiled / "summary.json").read_text()) if (tiled / "summary.json").is_file() else {}
    print(f"  post, {n} particles: {big['wall_s']:7.1f} s wall, peak RSS {big['rss_mb']:7.0f} MB "
          f"(exit {big['rc']}; errors {len(summary.get('errors', []))}, VTK "
          f"{sum(p.stat().st_size for p in (tiled / 'vtk').glob('*')) / 1e9:.2f} GB)", flush=True)
    bonds = timed([sys.executable, "-c", BONDS_SNIPPET, str(tiled)], "bonds")
    b = json.loads(bonds["stdout"].strip().splitlines()[-1]) if bonds["rc"] == 0 else {}
    print(f"  bonds, {n} particles: {b.get('n_bonds')} bonds in {b.get('build_s', float('nan')):.1f} s "
          f"(process {bonds['wall_s']:.1f} s wall, peak RSS {bonds['rss_mb']:.0f} MB)", flush=True)
    per = (big["wall_s"] / n) / (base["wall_s"] / n0)
    print(f"RATIO post_time_per_particle_tiled_over_original: {per:.3f} ({big['wall_s']:.0f} s for {n}, "
          f"{base['wall_s']:.1f} s for {n0})")
    print(f"RATIO post_peak_rss_tiled_MB: {big['rss_mb']:.0f} ({big['rss_mb'] * 1024 / n:.2f} kB per particle)")
    if not a.keep:
        rundir.remove_path(tiled)
        rundir.remove_path(small)
    return 0 if big["rc"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
