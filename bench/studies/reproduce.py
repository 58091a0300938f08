#!/usr/bin/env python3
"""The paper-reproduction study (docs/reproduction.md): `make reproduce`.

    python -m bench.studies.reproduce [--out DIR] [--specimens poly,mono] [--seeds 5] [--reading-seeds 3]
                       [--lammps-seeds 3] [--lammps-reading-seeds 2] [--rotational-seeds 1] [--preset fast]
                       [--no-lammps] [--no-friction] [--readings LABELS] [--no-run] [--jobs N]

For each specimen (decks/<specimen>.toml) one sweep, DIR/<specimen>/, holds every variant of the study, so that
variants share what they have in common through its stage store (every LIGGGHTS bonded-stage reading of a seed reuses
that seed's compaction; LAMMPS rotational bonds reuse the LAMMPS compaction):

  - the readings (READINGS), each over the first seeds of its group (--seeds, --reading-seeds, --lammps-seeds,
    --lammps-reading-seeds, --rotational-seeds):
    default; mass-basis grading with N = 3499 (poly); literal Eq. (19) (rest length R_i + R_j); contacts kept;
    the LAMMPS backend; exact Eq. (8) (LAMMPS tangential mindlin); rotational bonds (LAMMPS bpm/rotational);
    and alpha matched to the paper's Z after bonding (found from the alpha sweep below, then run over the seeds);
  - the alpha sweep 1.1 .. 1.6 in steps of 0.05 on the first seed;
  - a friction sweep of the compaction (mu 0 .. 1, first seed, compaction only) for the jamming anchor;
  - the frictionless reading (poly): the mass-basis grading (N = 3499) compacted with mu = 0, alpha matched to the
    paper's Z after bonding (DIR/poly-massmu0/, frictionless_study).

Then DIR/<specimen>/readings.json maps each variant to its reading, and DIR/reproduction.md holds the tables
(bench/studies/reproduction.py): readings x paper numbers (mean +- seed std), the closest reading per paper number,
the alpha sweep, the engines' agreement against the seed scatter, and the friction sweep. Rerunning resumes.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from demspec.generator.scenario import load_scenario
from demspec.postprocess.report import PAPER_VALUES
from demspec.postprocess.sweep_report import write_sweep_outputs
from demspec.runner.vary import value_text

from bench.studies import reproduction

ROOT = Path(__file__).resolve().parents[2]

SEEDS = (10007, 10009, 10037, 10039, 10061, 10067, 10069)         # primes > 10000 (scenario rule)
ALPHAS = [round(1.1 + 0.05 * i, 2) for i in range(11)]             # Eq. (5): the paper's range, step 0.05
FRICTIONS = [0.0, 0.1, 0.3, 0.6, 1.0]                              # particle-particle mu of the friction sweep

#: reading label -> (scenario overrides, seed group, specimens it applies to). The seed groups are the first
#: --seeds (default), --reading-seeds (the other LIGGGHTS readings), --lammps-seeds, --lammps-reading-seeds and
#: --rotational-seeds seeds (bpm/rotational costs ~23x bpm/spring per bond and step:
#: docs/results/2026-12-14-model-options.md, "Cost of rotational bonds").
READINGS = {
    "default": ({}, "seeds", ("poly", "mono")),
    "mass basis, N = 3499": ({"packing.size_basis": "mass", "packing.n_particles": 3499}, "reading_seeds", ("poly",)),
    "literal Eq. (19)": ({"fragmentation.rest_length": "contact"}, "reading_seeds", ("poly", "mono")),
    "contacts kept": ({"fragmentation.contacts": "keep"}, "reading_seeds", ("poly", "mono")),
    "alpha matched to Z": ({"fragmentation.overlap_factor_alpha": None}, "reading_seeds", ("poly", "mono")),
    "LAMMPS": ({"engine.name": "lammps"}, "lammps_seeds", ("poly", "mono")),
    "exact Eq. (8), LAMMPS mindlin": ({"engine.name": "lammps", "material.tangential_model": "mindlin"},
                                      "lammps_reading_seeds", ("poly", "mono")),
    "rotational bonds, LAMMPS": ({"engine.name": "lammps", "fragmentation.bond_model": "rotational"},
                                 "rotational_seeds", ("poly", "mono")),
}
ORDER = list(READINGS)   # the frictionless reading (FRICTIONLESS_LABEL) comes last


def base_value(base: dict, key: str):
    if "." not in key:
        return base[key]
    section, name = key.split(".", 1)
    return base[section][name]


def sweep_rows(specimen: str, counts: dict[str, int], alpha_star: float | None) -> list[tuple[str, dict]]:
    """(reading label, overrides) per variant; the alpha-sweep rows are labelled 'alpha sweep'. counts: seeds per
    seed group (READINGS); a group of 0 seeds is left out."""
    rows = []
    for label, (overrides, group, specimens) in READINGS.items():
        if specimen not in specimens:
            continue
        if "fragmentation.overlap_factor_alpha" in overrides:
            if alpha_star is None:
                continue
            overrides = {"fragmentation.overlap_factor_alpha": alpha_star}
        for seed in SEEDS[:counts[group]]:
            rows.append((label, {"seed": seed, **overrides}))
    for alpha in ALPHAS:
        rows.append(("alpha sweep", {"seed": SEEDS[0], "fragmentation.overlap_factor_alpha": alpha}))
    return rows


def columns(rows: list[tuple[str, dict]]) -> list[str]:
    keys = []
    for _, o in rows:
        keys += [k for k in o if k not in keys]
    return keys


def write_sweep_file(path: Path, specimen: str, rows: list[tuple[str, dict]], preset: str, description: str,
                     extra_set: dict | None = None, keys: list[str] | None = None) -> list[dict]:
    """A zipped sweep file: one [vary] column per key (``keys``, default: every key a row sets), the cells a row
    does not set at the scenario's value. The same columns for a subset of the rows keep the variants' names (and
    run directories) those of the whole study. Rows that come out equal (the alpha sweep's default alpha) are kept
    once. Returns the unique rows' values."""
    scenario = ROOT / "decks" / f"{specimen}.toml"
    sets = {"speed.preset": preset, **(extra_set or {})}
    base = load_scenario(scenario, [f"{k}={value_text(v)}" for k, v in sets.items()])
    keys = keys or columns(rows)
    table, seen = [], set()
    for _, o in rows:
        full = {k: o.get(k, base_value(base, k)) for k in keys}
        marker = json.dumps(full, sort_keys=True)
        if marker not in seen:
            seen.add(marker)
            table.append(full)
    lines = [f"# written by bench/studies/reproduce.py: {description}", f'scenario = "{scenario}"',
             f'description = "{description}"', "zip = true", "", "[set]"]
    lines += [f'"{k}" = {value_text(v)}' for k, v in sets.items()]
    lines += ["", "[vary]"]
    lines += [f'"{k}" = [{", ".join(value_text(r[k]) for r in table)}]' for k in keys]
    path.write_text("\n".join(lines) + "\n")
    return table


def run_sweep(sweep_file: Path, out: Path, jobs: int | None, stages: str | None = None) -> None:
    cmd = [str(Path(sys.executable).with_name("demspec")), "sweep", str(sweep_file), "-o", str(out)]
    if jobs:
        cmd += ["--jobs", str(jobs)]
    if stages:
        cmd += ["--stages", stages]
    print("$", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=False)


def variant_names(out: Path) -> dict[str, dict]:
    """{name: varied values} of the sweep directory's variants, one per distinct set of values: sweep.json lists the
    latest sweep's variants first, then those of earlier runs (an earlier set of columns names the same scenario
    differently; its run directory only links the same stages)."""
    record = json.loads((out / "sweep.json").read_text())
    names, seen = {}, set()
    for v in record["variants"]:
        marker = json.dumps(v["values"], sort_keys=True)
        if marker not in seen:
            seen.add(marker)
            names[v["name"]] = v["values"]
    return names


def label_of(values: dict, rows: list[tuple[str, dict]], base: dict) -> list[str]:
    """The reading labels (one variant can be several: the default of seed 1 is also the alpha sweep's 1.4)."""
    labels = []
    for label, o in rows:
        if all(values.get(k, base_value(base, k)) == v for k, v in o.items()) and \
                all(values[k] == base_value(base, k) for k in values if k not in o):
            labels.append(label)
    return labels


def alpha_match(sweep_dir: Path, alpha_rows: dict[str, float], target: float) -> float | None:
    """alpha where Z after bonding (linear interpolation over the alpha sweep) equals the paper's."""
    pts = []
    for name, alpha in alpha_rows.items():
        path = sweep_dir / name / "summary.json"
        if path.is_file():
            z = json.loads(path.read_text()).get("Z_after_bonding")
            if z is not None:
                pts.append((alpha, z))
    return alpha_for_z(pts, target)


def alpha_for_z(pts: list[tuple[float, float]], target: float) -> float | None:
    """alpha where Z after bonding, linearly interpolated over the (alpha, Z) points, equals ``target``; None with
    fewer than two points or a target outside their Z range."""
    if len(pts) < 2:
        return None
    a, z = np.array(sorted(pts)).T
    if not (z.min() <= target <= z.max()):
        return None
    return round(float(np.interp(target, z, a)), 4)


def specimen_study(args, specimen: str) -> dict:
    out = args.out / specimen
    out.mkdir(parents=True, exist_ok=True)
    counts = {"seeds": args.seeds, "reading_seeds": args.reading_seeds, "lammps_seeds": args.lammps_seeds,
              "lammps_reading_seeds": args.lammps_reading_seeds, "rotational_seeds": args.rotational_seeds}
    base = load_scenario(ROOT / "decks" / f"{specimen}.toml", [f"speed.preset={args.preset}"])
    target_z = PAPER_VALUES[specimen]["Z_after_bonding"]
    wanted = lambda rows: [r for r in rows if args.readings is None or r[0] in args.readings]  # noqa: E731
    # the same columns before and after alpha matched to Z is known, so that the variants keep their names
    keys = columns(sweep_rows(specimen, counts, base["fragmentation"]["overlap_factor_alpha"]))
    # phase 1: everything but alpha matched to Z (which needs the alpha sweep)
    rows = sweep_rows(specimen, counts, None)
    sweep_file = out.parent / f"reproduce-{specimen}.sweep.toml"
    if not args.no_run and wanted(rows):
        write_sweep_file(sweep_file, specimen, wanted(rows), args.preset,
                         f"{specimen}: the paper-reproduction study", keys=keys)
        run_sweep(sweep_file, out, args.jobs)
    names = variant_names(out) if (out / "sweep.json").is_file() else {}
    alpha_rows = {n: v.get("fragmentation.overlap_factor_alpha", base["fragmentation"]["overlap_factor_alpha"])
                  for n, v in names.items() if "alpha sweep" in label_of(v, rows, base)}
    # alpha matched to Z: the value an earlier run used (a variant alpha off the sweep's grid), else interpolated
    used = {v.get("fragmentation.overlap_factor_alpha") for v in names.values()} - set(ALPHAS) - {None}
    alpha_star = used.pop() if len(used) == 1 else alpha_match(out, alpha_rows, target_z)
    # phase 2: the same sweep file with the alpha-matched reading added (earlier variants are reused)
    if alpha_star is not None:
        rows = sweep_rows(specimen, counts, alpha_star)
        if not args.no_run and any(r[0] == "alpha matched to Z" for r in wanted(rows)):
            write_sweep_file(sweep_file, specimen, wanted(rows), args.preset,
                             f"{specimen}: the paper-reproduction study", keys=keys)
            run_sweep(sweep_file, out, args.jobs)
        names = variant_names(out)
    readings = {}
    for name, values in names.items():
        for label in label_of(values, rows, base):
            readings.setdefault(label, []).append(name)
    (out / "readings.json").write_text(json.dumps(readings, indent=1) + "\n")
    friction = None
    if not args.no_friction and (args.readings is None or "friction" in args.readings):
        fout = args.out / f"{specimen}-friction"
        frows = [("friction", {"material.friction": mu}) for mu in FRICTIONS]
        ffile = args.out / f"friction-{specimen}.sweep.toml"
        if not args.no_run:                 # --no-run only tabulates: it writes no sweep file
            write_sweep_file(ffile, specimen, frows, args.preset,
                             f"{specimen}: compaction against friction (jamming anchor)", extra_set={"seed": SEEDS[0]})
            run_sweep(ffile, fout, args.jobs, stages="compaction")
        friction = friction_table(fout) if (fout / "sweep.json").is_file() else None
    return {"readings": readings, "alpha_star": alpha_star, "alpha_rows": alpha_rows, "friction": friction,
            "target_z": target_z}


#: the frictionless-compaction reading (poly): the mass-basis grading (N = 3499) compacted with mu = 0, alpha matched
#: to the paper's Z after bonding over this grid (fragmentation only), then every stage at the matched alpha
FRICTIONLESS_SET = {"packing.size_basis": "mass", "packing.n_particles": 3499, "material.friction": 0.0}
FRICTIONLESS_ALPHAS = [1.25, 1.3, 1.35, 1.4]
FRICTIONLESS_LABEL = "mass basis, frictionless compaction, alpha matched"


def frictionless_study(args, specimen: str = "poly") -> pd.DataFrame | None:
    """N, D_1 and T_1 of the mass-basis grading compacted without friction (the friction sweep's mu = 0 end),
    with alpha matched to the paper's Z after bonding: OUT/<specimen>-massmu0/ (sweep A: seeds x FRICTIONLESS_ALPHAS,
    compaction and fragmentation; sweep B: seeds x the matched alpha, every stage). Returns the per-seed table."""
    out = args.out / f"{specimen}-massmu0"
    seeds = SEEDS[:args.reading_seeds]
    sets = {"speed.preset": args.preset, "engine.ranks": 1, **FRICTIONLESS_SET}
    demspec = str(Path(sys.executable).with_name("demspec"))
    base = [demspec, "sweep", str(ROOT / "decks" / f"{specimen}.toml"), "-o", str(out), "--jobs", str(args.jobs or 1)]
    base += [a for k, v in sets.items() for a in ("--set", f"{k}={value_text(v)}")]
    seed_list = "seed=" + ",".join(str(x) for x in seeds)
    if not args.no_run:
        cmd = base + ["--vary", seed_list, "--vary", "fragmentation.overlap_factor_alpha=" +
                      ",".join(str(a) for a in FRICTIONLESS_ALPHAS), "--stages", "compaction,fragmentation"]
        print("$", " ".join(cmd), flush=True)
        subprocess.run(cmd, check=False)
    if not (out / "sweep.json").is_file():
        return None
    target = PAPER_VALUES[specimen]["Z_after_bonding"]
    names = variant_names(out)
    zs = {}
    for name, values in names.items():
        alpha = values.get("fragmentation.overlap_factor_alpha")
        path = out / name / "fragmentation" / "fragmentation.json"
        if alpha in FRICTIONLESS_ALPHAS and path.is_file():
            z = json.loads(path.read_text()).get("z_after")     # runner's fragmentation record: Z after bonding
            if z is not None:
                zs.setdefault(alpha, []).append(z)
    alpha_star = alpha_for_z([(a, float(np.mean(z))) for a, z in zs.items()], target)   # seed mean per alpha
    if alpha_star is None:
        return None
    if not args.no_run:
        cmd = base + ["--vary", seed_list, "--vary", f"fragmentation.overlap_factor_alpha={alpha_star}"]
        print("$", " ".join(cmd), flush=True)
        subprocess.run(cmd, check=False)
    rows = []
    for name, values in variant_names(out).items():
        if values.get("fragmentation.overlap_factor_alpha") == alpha_star:
            v = reproduction.variant_values(out / name)
            rows.append({"seed": values.get("seed"), "alpha": alpha_star, "variant": name, **v})
    return pd.DataFrame(rows).sort_values("seed") if rows else None


def frictionless_markdown(table: pd.DataFrame) -> str:
    """The frictionless reading beside the paper: mean ± sample std over seeds per quantity."""
    keys = ("n_particles", "T_transition", "D_transition", "Z_min", "Z_before_bonding", "Z_after_bonding",
            "distortion_percent", "distortion_robust_percent", "E_macro_Pa", "nu_macro")
    labels = {k: (label, s) for k, label, s in reproduction.QUANTITIES}
    paper = {**PAPER_VALUES["poly"], **reproduction.PAPER_EXTRA["poly"]}
    lines = [f"alpha = {table['alpha'].iloc[0]:g} (matched to the paper's Z after bonding over alpha "
             f"{', '.join(str(a) for a in FRICTIONLESS_ALPHAS)})", "",
             "| quantity | paper | mass basis, N = 3499, compacted with mu = 0 |", "|---|---|---|"]
    for k in keys:
        x = pd.to_numeric(table[k], errors="coerce").dropna() * labels[k][1]
        p = paper.get(k)
        cell = "-" if x.empty else (f"{x.mean():.4g} ± {x.std(ddof=1):.2g} ({len(x)})" if len(x) > 1 else
                                    f"{x.iloc[0]:.4g} (1)")
        lines.append(f"| {labels[k][0]} | {'-' if p is None else f'{p * labels[k][1]:.4g}'} | {cell} |")
    return "\n".join(lines)


def friction_table(fout: Path) -> pd.DataFrame:
    rows = []
    for name, values in variant_names(fout).items():
        path = fout / name / "summary.json"
        s = json.loads(path.read_text()) if path.is_file() else {}
        rows.append({"mu": values["material.friction"], "D_1": s.get("D_transition"), "Z_min": s.get("Z_min"),
                     "T_1": s.get("T_transition"), "Z_max": s.get("Z_max"), "D_final": s.get("D_final")})
    return pd.DataFrame(rows).sort_values("mu")


ENGINE_KEYS = ("D_transition", "Z_min", "Z_after_bonding", "E_macro_Pa", "nu_macro", "distortion_robust_percent",
               "ke_translational_decay")


def paired_differences(sweep_dir: Path, readings: dict[str, list[str]], a: str = "default",
                       b: str = "LAMMPS") -> dict[str, list[float]]:
    """{quantity: [b - a per seed]} over the seeds both readings ran: the same seed is the same packing, so the
    pair differs only by the reading (here the engine). Their compactions are still two realisations (a
    compaction is chaotic), so the differences of compaction-borne numbers scatter like the specimens; a sign
    that holds over every seed is what the pairing adds."""
    def by_seed(label):
        out = {}
        for name in readings.get(label, []):
            path = sweep_dir / name / "scenario.toml"
            if path.is_file():
                out[load_scenario(path)["seed"]] = reproduction.variant_values(sweep_dir / name)
        return out
    va, vb = by_seed(a), by_seed(b)
    diffs = {k: [] for k in ENGINE_KEYS}
    for seed in sorted(set(va) & set(vb)):
        for k in ENGINE_KEYS:
            x, y = va[seed].get(k), vb[seed].get(k)
            if x is not None and y is not None and np.isfinite(x) and np.isfinite(y):
                diffs[k].append(float(y - x))
    return diffs


def engine_agreement(table: pd.DataFrame, paired: dict[str, list[float]] | None = None) -> str:
    """LIGGGHTS (default) against LAMMPS: difference of the means over the combined standard error, and the mean
    and sample std of the per-seed (paired) differences."""
    lines = ["| quantity | LIGGGHTS | LAMMPS | difference | difference / combined seed scatter "
             "| paired by seed: mean difference ± std (seeds) |", "|---|---|---|---|---|---|"]
    scales = {k: (label, s) for k, label, s in reproduction.QUANTITIES}
    for key in ENGINE_KEYS:
        a = table[(table["reading"] == "default") & (table["quantity"] == key)]
        b = table[(table["reading"] == "LAMMPS") & (table["quantity"] == key)]
        if a.empty or b.empty or not np.isfinite(a["mean"].iloc[0]) or not np.isfinite(b["mean"].iloc[0]):
            continue
        ma, sa, na = a["mean"].iloc[0], a["std"].iloc[0], a["n"].iloc[0]
        mb, sb, nb = b["mean"].iloc[0], b["std"].iloc[0], b["n"].iloc[0]
        se = np.sqrt((sa ** 2 / na if np.isfinite(sa) else 0) + (sb ** 2 / nb if np.isfinite(sb) else 0))
        label, s = scales[key]
        ratio = f"{abs(ma - mb) / se:.1f}" if se > 0 else "-"
        d = np.array((paired or {}).get(key, []))
        pair = (f"{d.mean() * s:+.3g} ± {d.std(ddof=1) * s:.2g} ({len(d)})" if len(d) > 1 else
                f"{d.mean() * s:+.3g} ({len(d)})" if len(d) else "-")
        lines.append(f"| {label} | {ma * s:.4g} ± {sa * s:.2g} ({na}) | {mb * s:.4g} ± {sb * s:.2g} ({nb}) "
                     f"| {100 * (mb - ma) / ma:+.2f} % | {ratio} | {pair} |")
    return "\n".join(lines)


def alpha_markdown(sweep_dir: Path, alpha_rows: dict[str, float]) -> str:
    lines = ["| alpha | Z after bonding | E [GPa] | nu | distortion bbox / layers [%] |", "|---|---|---|---|---|"]
    for name, alpha in sorted(alpha_rows.items(), key=lambda x: x[1]):
        v = reproduction.variant_values(sweep_dir / name)
        f = lambda x, d=4, s=1.0: "-" if x is None else f"{x * s:.{d}g}"     # noqa: E731
        lines.append(f"| {alpha:g} | {f(v['Z_after_bonding'])} | {f(v['E_macro_Pa'], 4, 1e-9)} | {f(v['nu_macro'], 3)} "
                     f"| {f(v['distortion_percent'], 2)} / {f(v['distortion_robust_percent'], 2)} |")
    return "\n".join(lines)


def markdown_frame(df: pd.DataFrame) -> str:
    cell = lambda v: "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.4g}"  # noqa: E731
    lines = ["| " + " | ".join(df.columns) + " |", "|" + "---|" * len(df.columns)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "out" / "reproduce")
    ap.add_argument("--specimens", default="poly,mono")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--reading-seeds", type=int, default=3, help="seeds of the other LIGGGHTS readings")
    ap.add_argument("--lammps-seeds", type=int, default=3, help="seeds of the LAMMPS default reading")
    ap.add_argument("--lammps-reading-seeds", type=int, default=2, help="seeds of the LAMMPS mindlin reading")
    ap.add_argument("--rotational-seeds", type=int, default=1, help="seeds of the LAMMPS rotational-bond reading")
    ap.add_argument("--preset", default="fast", choices=("fast", "paper"))
    ap.add_argument("--no-lammps", action="store_true")
    ap.add_argument("--no-friction", action="store_true")
    ap.add_argument("--no-run", action="store_true", help="tabulate the existing sweeps only")
    ap.add_argument("--readings", default=None,
                    help="run only these (semicolon-separated labels of READINGS, 'alpha sweep', 'friction', "
                         "'frictionless'); the "
                         "tables still show every variant run so far")
    ap.add_argument("--jobs", type=int, default=None)
    args = ap.parse_args(argv)
    if not 2 <= args.seeds <= len(SEEDS) or not all(0 <= n <= len(SEEDS) for n in (
            args.reading_seeds, args.lammps_seeds, args.lammps_reading_seeds, args.rotational_seeds)):
        ap.error(f"--seeds must be in 2..{len(SEEDS)}, the other seed counts in 0..{len(SEEDS)}")
    if args.no_lammps:
        args.lammps_seeds = args.lammps_reading_seeds = args.rotational_seeds = 0
    args.no_lammps = args.lammps_seeds == 0
    if args.readings is not None:
        args.readings = [r.strip() for r in args.readings.split(";") if r.strip()]
        extra = ("alpha sweep", "friction", "frictionless")
        unknown = [r for r in args.readings if r not in READINGS and r not in extra]
        if unknown:
            ap.error(f"--readings: {unknown[0]!r} is not one of: " + ", ".join([*READINGS, *extra]))
    args.out.mkdir(parents=True, exist_ok=True)
    doc = [f"# Paper reproduction (bench/studies/reproduce.py, preset {args.preset}; seeds: default {args.seeds}, "
           f"other readings {args.reading_seeds}, LAMMPS {args.lammps_seeds}, "
           f"LAMMPS mindlin {args.lammps_reading_seeds}, rotational {args.rotational_seeds})",
           ""]
    for specimen in [s.strip() for s in args.specimens.split(",") if s.strip()]:
        result = specimen_study(args, specimen)
        sweep_dir = args.out / specimen
        table = reproduction.reading_table(sweep_dir, reproduction.read_readings(sweep_dir) or {})
        fl = None
        if specimen == "poly" and not args.no_friction and (args.readings is None or "frictionless" in args.readings):
            fl = frictionless_study(args, specimen)
            if fl is not None:     # one more column of the readings table, from its own sweep directory
                fl_dir = args.out / f"{specimen}-massmu0"
                table = pd.concat([table, reproduction.reading_table(
                    fl_dir, {n: FRICTIONLESS_LABEL for n in fl["variant"]})], ignore_index=True)
        if (sweep_dir / "sweep.json").is_file():          # the sweep's own report gets its "closest reading" section
            write_sweep_outputs(sweep_dir, reproduction=reproduction.sweep_section(sweep_dir, specimen))
        table.to_csv(args.out / f"{specimen}-readings.csv", index=False)
        doc += [f"## {specimen}", "", "mean ± sample std over seeds (number of seeds)", "",
                reproduction.markdown_table(table, specimen, [*ORDER, FRICTIONLESS_LABEL]), "",
                "### Closest reading", "", reproduction.closest_markdown(reproduction.closest_readings(table, specimen)),
                "", f"### Alpha sweep (seed {SEEDS[0]}); paper Z after bonding {result['target_z']}: "
                    f"alpha = {result['alpha_star']}", "", alpha_markdown(sweep_dir, result["alpha_rows"]), ""]
        if not args.no_lammps:
            paired = paired_differences(sweep_dir, result["readings"])
            doc += ["### LIGGGHTS against LAMMPS", "", engine_agreement(table, paired), ""]
        if result["friction"] is not None:
            doc += [f"### Compaction against friction (seed {SEEDS[0]})", "",
                    markdown_frame(result["friction"]), ""]
        if fl is not None:
            fl.to_csv(args.out / f"{specimen}-massmu0.csv", index=False)
            doc += ["### Mass basis, compacted without friction", "", frictionless_markdown(fl), ""]
    (args.out / "reproduction.md").write_text("\n".join(doc) + "\n")
    print("\n".join(doc))
    print(f"wrote {args.out / 'reproduction.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
