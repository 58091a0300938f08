"""Writers of synthetic engine output (dumps, thermo CSVs, run directories) for tests and benchmarks.

They follow docs/run-directory.md, so a file written here is what the reader expects from the engine.
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

DUMP_COLUMNS = ("id", "type", "x", "y", "z", "radius", "vx", "vy", "vz", "omegax", "omegay", "omegaz",
                "c_contacts")
_INT = {"id", "type", "c_contacts"}


def format_frame(timestep: int, box: Sequence[Sequence[float]], columns: Mapping[str, np.ndarray],
                 order: Sequence[str] | None = None, boundary: str = "ff ff ff") -> str:
    """Text of one LAMMPS dump frame (``%d`` for id/type/c_contacts, ``%.10g`` otherwise)."""
    order = list(order or columns.keys())
    n = len(columns[order[0]])
    lines = ["ITEM: TIMESTEP", str(int(timestep)), "ITEM: NUMBER OF ATOMS", str(n),
             f"ITEM: BOX BOUNDS {boundary}"]
    lines += [f"{lo:.10g} {hi:.10g}" for lo, hi in box]
    lines.append("ITEM: ATOMS " + " ".join(order))
    head = "\n".join(lines) + "\n"
    if n == 0:
        return head
    fmts = ["%d" if c in _INT else "%.10g" for c in order]
    arr = np.column_stack([np.asarray(columns[c], dtype=float) for c in order])
    # one formatting call for the whole block (np.savetxt-like, but to a string)
    fmt = " ".join(fmts)
    body = "\n".join(fmt % tuple(row) for row in arr.tolist())
    return head + body + "\n"


def write_dump(path: str | Path, frames: Iterable[tuple[int, Sequence[Sequence[float]], Mapping[str, np.ndarray]]],
               order: Sequence[str] | None = None) -> Path:
    """Write frames ``(timestep, box, columns)`` to a text dump; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as fh:
        for ts, box, cols in frames:
            fh.write(format_frame(ts, box, cols, order))
    return path


def random_frame_columns(n: int, rng: np.random.Generator, box=((0, 0.04), (0, 0.04), (0, 0.16))) -> dict:
    """Columns of DUMP_COLUMNS filled with plausible random values, ids 1..n shuffled."""
    box = np.asarray(box, float)
    cols = {
        "id": rng.permutation(n) + 1,
        "type": rng.integers(1, 4, n),
        "radius": rng.uniform(0.0009, 0.0039, n),
        "c_contacts": rng.integers(0, 12, n),
    }
    for k, ax in enumerate("xyz"):
        cols[ax] = rng.uniform(box[k, 0], box[k, 1], n)
    for c in ("vx", "vy", "vz", "omegax", "omegay", "omegaz"):
        cols[c] = rng.normal(0, 1e-3, n)
    return cols


# ------------------------------------------------------------------------------------ synthetic run dirs

SYNTH_SCENARIO = '''# synthetic run for postprocess tests
name = "mono"
description = "synthetic"
seed = 10007

[reading]
# "d = 1.9 mm" is read as a RADIUS (test comment kept verbatim)
size_bounds = "radius"
gravity = "off"

[box]
x = 0.016
y = 0.016
z = 0.032

[packing]
kind = "lattice"
cells = [4, 4, 8]
n_particles = 128
radius = 0.0019

[engine]
name = "liggghts"
ranks = 1
'''

#: the constants the synthetic compaction is built with
SYNTH = {"R": 0.0019, "cells": (4, 4, 8), "cell": 0.004, "v": 0.5, "dt": 1e-7, "thermo_every": 100,
         "dump_every": 2000, "T": 2.4e-3, "p_c": 4.299227e9, "D_c": 0.598595, "Z_0": 6.8, "C": 30.0,
         "E": 2.0e9, "toe_strain": 5e-4, "final_strain": 5e-3, "nu": 0.25}


def _lattice(cells, spacing, origin=(0.0, 0.0, 0.0)):
    nx, ny, nz = cells
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), -1).reshape(-1, 3)
    g = g[np.lexsort((g[:, 0], g[:, 1], g[:, 2]))]  # x fastest, then y, then z
    return np.asarray(origin) + (g + 0.5) * np.asarray(spacing)


def make_synthetic_run(run_dir: str | Path, stages: Sequence[str] = ("compaction", "fragmentation",
                                                                      "stabilisation", "compression"),
                       seed: int = 0) -> dict:
    """Write a run directory with the documented files, built from known curves (see SYNTH).

    compaction: six walls at v inwards, side pressure = p_c (D - D_c)^(5/4) for D > D_c (end walls 1.1 x),
    engine Z = Eq. (15) with (Z_0, C, D_i = D_c) for D > D_c and 0 below; dumps of the affinely shrunk
    simple-cubic lattice (c_contacts = geometric contacts). stabilisation: decaying kinetic energies, bounding box growing by a known
    amount. compression: end walls closing, pressure = toe then E * strain. Returns the ground truth.
    """
    import json
    import pandas as pd

    run = Path(run_dir)
    run.mkdir(parents=True, exist_ok=True)
    S = SYNTH
    rng = np.random.default_rng(seed)
    (run / "scenario.toml").write_text(SYNTH_SCENARIO)
    cells = np.array(S["cells"])
    L0 = cells * S["cell"]
    pos0 = _lattice(cells, S["cell"])
    n = len(pos0)
    R = S["R"]
    pd.DataFrame({"id": np.arange(1, n + 1), "x": pos0[:, 0], "y": pos0[:, 1], "z": pos0[:, 2],
                  "radius": np.full(n, R)}).to_csv(run / "packing.csv", index=False)
    vs = 4.0 / 3.0 * np.pi * R ** 3 * n
    truth: dict = {"n_particles": n, "solid_volume": vs, "D_initial": vs / np.prod(L0)}

    def stage_json(d, steps, wall):
        (d / "stage.json").write_text(json.dumps({"engine": "liggghts", "engine_version": "3.8.0", "ranks": 1,
                                                  "wall_time_s": wall, "steps": steps, "n_particles": n,
                                                  "particle_steps_per_s": steps * n / wall}))

    comp_final = None
    if "compaction" in stages:
        d = run / "compaction"
        d.mkdir(exist_ok=True)
        steps = np.arange(0, int(round(S["T"] / S["dt"])) + 1, S["thermo_every"])
        t = steps * S["dt"]
        shrink = S["v"] * t
        lo = shrink[:, None] * np.ones(3)
        hi = L0[None, :] - shrink[:, None]
        Ls = hi - lo
        D = vs / np.prod(Ls, axis=1)
        p = S["p_c"] * np.clip(D - S["D_c"], 0, None) ** 1.25
        pz = 1.1 * p
        D_i = S["D_c"]
        Z = np.where(D > S["D_c"], S["Z_0"] + S["C"] * (np.cbrt(D / D_i) - 1.0), 0.0)
        th = {"step": steps, "time_s": t, "ke_translational_J": 1e-6 * np.ones_like(t),
              "ke_rotational_J": 1e-8 * np.ones_like(t), "n_contacts": Z * n / 2.0}
        areas = {"x": Ls[:, 1] * Ls[:, 2], "y": Ls[:, 0] * Ls[:, 2], "z": Ls[:, 0] * Ls[:, 1]}
        for k, ax in enumerate("xyz"):
            pp = pz if ax == "z" else p
            th[f"wall_{ax}lo_position_m"] = lo[:, k]
            th[f"wall_{ax}hi_position_m"] = hi[:, k]
            th[f"wall_{ax}lo_force_N"] = -pp * areas[ax]   # sign kept, as the engine reports it
            th[f"wall_{ax}hi_force_N"] = pp * areas[ax]
        pd.DataFrame(th).to_csv(d / "thermo.csv", index=False)
        frames = []
        for i in range(0, len(steps), S["dump_every"] // S["thermo_every"]):
            x = lo[i] + (pos0 / L0) * Ls[i]
            cols = {"id": np.arange(1, n + 1), "type": np.ones(n, int), "x": x[:, 0], "y": x[:, 1], "z": x[:, 2],
                    "radius": np.full(n, R), "vx": np.zeros(n), "vy": np.zeros(n), "vz": np.zeros(n),
                    "omegax": np.zeros(n), "omegay": np.zeros(n), "omegaz": np.zeros(n),
                    "c_contacts": np.zeros(n, int)}
            from demspec.postprocess.metrics import geometric_contacts
            cols["c_contacts"] = geometric_contacts(x, cols["radius"])[1]
            perm = rng.permutation(n)
            frames.append((int(steps[i]), list(zip(lo[i], hi[i])), {k: v[perm] for k, v in cols.items()}))
        write_dump(d / "particles.dump", frames, order=["id", "type", "x", "y", "z", "radius", "vx", "vy", "vz",
                                                        "omegax", "omegay", "omegaz", "c_contacts"])
        stage_json(d, int(steps[-1]), 12.5)
        comp_final = (lo[-1], hi[-1], frames[-1])
        truth.update({"D": D, "p": p, "t": t, "D_final": D[-1], "wall_lo": lo[-1], "wall_hi": hi[-1]})
    if "fragmentation" in stages:
        d = run / "fragmentation"
        d.mkdir(exist_ok=True)
        (d / "fragmentation.json").write_text(json.dumps({"z_before": 6.0, "z_after": 10.49, "n_bonds": 640}))
    if "stabilisation" in stages:
        d = run / "stabilisation"
        d.mkdir(exist_ok=True)
        lo, hi = (comp_final[0], comp_final[1]) if comp_final else (np.zeros(3), L0)
        t0 = S["T"]
        steps = np.arange(0, 2001, 100) + (int(round(t0 / S["dt"])) if comp_final else 0)
        t = steps * S["dt"]
        tau = (t - t[0]) / 5e-5
        grow = 1e-6 * (1 - np.exp(-tau))  # m, each face moves outwards by up to 1 um; zmax by 2 um
        th = {"step": steps, "time_s": t, "ke_translational_J": 1e-3 * np.exp(-tau) + 1e-9,
              "ke_rotational_J": 1e-4 * np.exp(-tau) + 1e-10, "n_contacts": np.full(len(t), 300.0),
              "n_bonds": np.full(len(t), 640), "bond_energy_J": np.full(len(t), 1e-6)}
        for k, ax in enumerate("xyz"):
            th[f"{ax}min_m"] = lo[k] - grow
            th[f"{ax}max_m"] = hi[k] + (2 if ax == "z" else 1) * grow
        pd.DataFrame(th).to_csv(d / "thermo.csv", index=False)
        truth["distortion_percent"] = max(100 * (2 if ax == "z" else 1) * grow[-1] / (hi[k] - lo[k])
                                          for k, ax in enumerate("xyz"))
        truth["ke_translational_final_J"] = th["ke_translational_J"][-1]
        ids = np.array([3, 17, 42, 99, 120])
        tframes = []
        for j, st in enumerate(steps[::4]):
            xx = pos0[ids - 1] + 1e-6 * j * np.array([1.0, -1.0, 0.5])
            tframes.append((int(st), list(zip(lo, hi)), {"id": ids, "x": xx[:, 0], "y": xx[:, 1], "z": xx[:, 2]}))
        write_dump(d / "trajectories.dump", tframes, order=["x", "y", "z", "id"])
        if comp_final:
            # the compacted lattice, its faces moving out with the bounding box (affinely), every 5th row
            fr = comp_final[2]
            x0 = np.column_stack([fr[2][c] for c in "xyz"])
            mid = x0.mean(axis=0)
            half = (x0.max(axis=0) - x0.min(axis=0)) / 2
            sframes = []
            for i in range(0, len(steps), 5):
                g = grow[i] * np.array([1.0, 1.0, 1.5])        # half-length growth: faces +1, +1, (+1 and +2) um
                x = mid + (x0 - mid) * (1 + g / half)
                x[:, 2] += 0.5 * grow[i]                       # zmin face moves out by 1 um, zmax by 2 um
                cols = dict(fr[2]) | {"x": x[:, 0], "y": x[:, 1], "z": x[:, 2]}
                sframes.append((int(steps[i]), fr[1], cols))
            write_dump(d / "particles.dump", sframes,
                       order=["id", "type", "x", "y", "z", "radius", "vx", "vy", "vz", "c_contacts"])
            r = fr[2]["radius"]
            length = (x0 + r[:, None]).max(axis=0) - (x0 - r[:, None]).min(axis=0)
            g_last = grow[(len(steps) - 1) // 5 * 5]
            truth["distortion_robust_percent"] = float(np.max(100 * g_last * np.array([1.0, 1.0, 2.0]) / length))
        stage_json(d, int(steps[-1] - steps[0]), 3.0)
        truth["traj_ids"] = ids
        truth["traj_frames"] = len(tframes)
    if "compression" in stages:
        d = run / "compression"
        d.mkdir(exist_ok=True)
        Lz = 0.03
        A = 0.015 * 0.015
        v = 0.25  # each end wall
        gap0 = Lz + 2e-5  # walls start 10 um outside each end of the body
        tt = np.linspace(0, (gap0 - Lz * (1 - S["final_strain"])) / (2 * v), 301)
        gap = gap0 - 2 * v * tt
        eps = (Lz - np.minimum(gap, Lz)) / Lz
        et = S["toe_strain"]
        pr = np.where(eps < et, S["E"] * eps ** 2 / (2 * et), S["E"] * (eps - et / 2))
        zlo = 0.001 - 1e-5 + v * tt
        zmin, zmax = np.maximum(zlo, 0.001), np.minimum(zlo + gap, 0.001 + Lz)
        eb = 1 - (zmax - zmin) / Lz                            # body strain: the lateral faces follow with nu
        wide = 1 + S["nu"] * eb
        th = {"step": np.arange(len(tt)) * 100, "time_s": 1.0 + tt,
              "wall_zlo_position_m": zlo, "wall_zhi_position_m": zlo + gap,
              "wall_zlo_force_N": -pr * A, "wall_zhi_force_N": pr * A,
              "xmin_m": 0.0075 * (1 - wide), "xmax_m": 0.0075 * (1 + wide),
              "ymin_m": 0.0075 * (1 - wide), "ymax_m": 0.0075 * (1 + wide),
              "zmin_m": zmin, "zmax_m": zmax,
              "ke_translational_J": np.full(len(tt), 1e-6), "ke_rotational_J": np.full(len(tt), 1e-7)}
        pd.DataFrame(th).to_csv(d / "thermo.csv", index=False)
        # a 4 x 4 x 8 lattice filling the body, deformed affinely with the body (every 20th row)
        rc = 0.0018
        xl = _lattice((4, 4, 8), (0.015 - 2 * rc) / 3, origin=(0, 0, 0)) - (0.015 - 2 * rc) / 6 + rc
        xl[:, 2] = (xl[:, 2] - xl[:, 2].min()) * (Lz - 2 * rc) / np.ptp(xl[:, 2]) + 0.001 + rc
        nl = len(xl)
        cframes = []
        for i in range(0, len(tt), 20):
            x = xl.copy()
            x[:, :2] = 0.0075 + (x[:, :2] - 0.0075) * wide[i]
            x[:, 2] = zmin[i] + (x[:, 2] - 0.001) * (1 - eb[i])
            cframes.append((int(th["step"][i]), [(-0.01, 0.025)] * 2 + [(0.0, 0.032)],
                            {"id": np.arange(1, nl + 1), "type": np.ones(nl, int), "x": x[:, 0], "y": x[:, 1],
                             "z": x[:, 2], "radius": np.full(nl, rc)}))
        write_dump(d / "particles.dump", cframes, order=["id", "type", "x", "y", "z", "radius"])
        stage_json(d, int(th["step"][-1]), 2.0)
        truth.update({"E": S["E"], "L0": Lz, "A0": A})
    return truth


# ------------------------------------------------------------------------------------ a test run to failure

BREAKAGE_TOML = '''
[fragmentation]
breakage = "strength"
bond_model = "rotational"
bond_tensile_strength = 2.0e6
bond_shear_strength = 4.0e6
bond_radius_ratio = 0.5

[material]
youngs_modulus = 2.0e9
poisson_ratio = 0.25
tangential_overlap_ratio = 0.01
density = 2500.0
damping_normal = 0.0
damping_tangential = 0.0
'''
#: the synthetic run to failure: compressive stress rising with E to the peak at PEAK_STRAIN, then falling
#: linearly to DROP x the peak at the final strain; broken bonds at BREAK_STEPS (lateral x-bonds, in tension)
BREAK = {"peak_strain": 0.003, "drop": 0.5, "every": 100}


def write_broken_dump(path: str | Path, records: np.ndarray, every: int, last_step: int,
                      names: str = "id1 id2 time x y z", box=((-0.01, 0.025), (-0.01, 0.025), (0.0, 0.032))) -> Path:
    """A LAMMPS `dump local` of store/local records (rows id1 id2 step x y z): a block every `every` steps holding
    the breaks since the previous block (LAMMPS clears the records at each dump), to last_step."""
    records = np.asarray(records, float).reshape(-1, 6)
    out = []
    for t in range(0, last_step + 1, every):
        rows = records[(records[:, 2] > t - every) & (records[:, 2] <= t)]
        out += ["ITEM: TIMESTEP", str(t), "ITEM: NUMBER OF ENTRIES", str(len(rows)), "ITEM: BOX BOUNDS ff ff ff"]
        out += [f"{lo:.16e} {hi:.16e}" for lo, hi in box]
        out.append(f"ITEM: ENTRIES {names}")
        out += [f"{int(r[0])} {int(r[1])} {int(r[2])} {r[3]:.6g} {r[4]:.6g} {r[5]:.6g}" for r in rows]
    Path(path).write_text("\n".join(out) + "\n")
    return Path(path)


def make_breakage_run(run_dir: str | Path, seed: int = 0) -> dict:
    """make_synthetic_run with bonds that break in its compression: the scenario's breakage keys, a bonded data
    file of the compression's 4 x 4 x 8 lattice (nearest neighbours, bpm/rotational coefficients), a stress that
    peaks and falls, thermo n_bonds / n_bonds_broken, orientations (1, 0, 0, 0) in the particle dump and the
    broken_bonds.dump of lateral x-bonds broken at known steps. Returns the ground truth."""
    import pandas as pd
    from demspec.generator.datafile import write_bpm_data

    run = Path(run_dir)
    truth = make_synthetic_run(run, seed=seed)
    (run / "scenario.toml").write_text(SYNTH_SCENARIO.replace('name = "liggghts"', 'name = "lammps"') + BREAKAGE_TOML)
    d = run / "compression"
    th = pd.read_csv(d / "thermo.csv")
    Lz, A = truth["L0"], truth["A0"]
    gap = th["wall_zhi_position_m"] - th["wall_zlo_position_m"]
    eps = ((Lz - np.minimum(gap, Lz)) / Lz).to_numpy()
    et, ep, E = SYNTH["toe_strain"], BREAK["peak_strain"], SYNTH["E"]
    rise = np.where(eps < et, E * eps ** 2 / (2 * et), E * (eps - et / 2))
    peak = E * (ep - et / 2)
    fall = peak * (1 - (1 - BREAK["drop"]) * (eps - ep) / (eps[-1] - ep))
    pr = np.where(eps <= ep, rise, fall)
    th["wall_zlo_force_N"], th["wall_zhi_force_N"] = -pr * A, pr * A
    # the lattice of the compression dumps at its first frame = the bonding state
    fr = next(iter(_read_frames(d / "particles.dump")))
    ids, x0 = fr["id"], np.column_stack([fr[c] for c in "xyz"])
    n = len(ids)
    order = np.lexsort((x0[:, 0], x0[:, 1], x0[:, 2]))          # x fastest, then y, then z: 4 x 4 x 8
    grid = np.empty((8, 4, 4), dtype=np.int64)
    grid.reshape(-1)[:] = order
    pairs = [(grid[k, j, i], grid[k, j, i + 1]) for k in range(8) for j in range(4) for i in range(3)]   # x-bonds
    pairs += [(grid[k, j, i], grid[k, j + 1, i]) for k in range(8) for j in range(3) for i in range(4)]  # y-bonds
    pairs += [(grid[k, j, i], grid[k + 1, j, i]) for k in range(7) for j in range(4) for i in range(4)]  # z-bonds
    pairs = np.array(pairs, dtype=np.int64)
    rad = np.full(n, fr["radius"][0])
    frag = run / "fragmentation"
    import tomllib
    material = tomllib.loads(BREAKAGE_TOML)["material"]
    write_bpm_data(frag / "bonded.data", x0, rad, np.ones(n, int), 2500.0, (-0.01, -0.01, 0.0), (0.025, 0.025, 0.032),
                   1, pairs, np.ones(len(pairs)), bond_model="rotational", material=material)
    # x-bonds break: 2 before the peak, the rest after it (every 5th thermo interval, a few at each step)
    xb = pairs[:96]
    steps = th["step"].to_numpy()
    i_peak = int(np.argmax(pr))
    before = [int(steps[i_peak // 2]) + 37, int(steps[i_peak - 3]) + 41]
    after = [int(steps[j]) + 13 for j in range(i_peak + 1, len(steps) - 1, 3)]
    break_steps = sorted(before + [after[k % len(after)] for k in range(len(xb) - 2)])
    mids = (x0[xb[:, 0]] + x0[xb[:, 1]]) / 2
    rec = np.column_stack([ids[xb[:, 0]], ids[xb[:, 1]], break_steps, mids])
    write_broken_dump(d / "broken_bonds.dump", rec, BREAK["every"], int(steps[-1]))
    nb = np.searchsorted(np.array(break_steps), steps, side="right")
    th["n_bonds"] = len(pairs) - nb
    th["n_bonds_broken"] = nb
    th.to_csv(d / "thermo.csv", index=False)
    # the compression dump with orientations (every particle unrotated)
    frames = []
    for f in _read_frames(d / "particles.dump"):
        cols = {c: f[c] for c in ("id", "type", "x", "y", "z", "radius")}
        cols |= {"quatw": np.ones(n), "quati": np.zeros(n), "quatj": np.zeros(n), "quatk": np.zeros(n)}
        frames.append((f.timestep, f.box.tolist(), cols))
    write_dump(d / "particles.dump", frames, order=["id", "type", "x", "y", "z", "radius", "quatw", "quati",
                                                    "quatj", "quatk"])
    truth.update({"stress": pr, "strain": eps, "steps": steps, "peak_Pa": float(pr.max()),
                  "peak_strain": float(eps[i_peak]), "break_steps": np.array(break_steps), "n_bonds": len(pairs),
                  "n_broken": len(xb)})
    return truth


def _read_frames(path):
    from demspec.runner.readers import iter_dump
    return list(iter_dump(path, required=("id", "x", "y", "z")))
