#!/usr/bin/env python3
"""The speed convergence study (docs/speed.md), for both paper specimens.

    python -m bench.studies.convergence [--out DIR] [--specimens poly,mono] [--no-run] [--jobs N]

Runs `demspec sweep bench/studies/convergence-<specimen>.sweep.toml -o DIR/<specimen>` (one factor at a time against the
paper's rates: compaction walls x2/x5/x10, Eq. (14) beta 10/5 on top of walls x10, compression walls x0.5/x2, and
the fast preset with dt 0.15 and 0.3 of the critical step;
variants share their common stages), then tabulates, for each variant, the headline numbers, their change against
row 1 (the paper's rates) and the preset criteria of the issue (E and nu within 2 %, D_1 within 0.005, Z after
bonding within 1 %), and the engine's wall time. Writes DIR/convergence.csv, DIR/convergence.md and
DIR/convergence.png, and prints a RATIO line per variant (paper-rate wall time / variant wall time, one run).
--no-run tabulates existing sweep directories. A sweep is resumable: rerunning it runs only what is missing.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
STAGES = ("compaction", "fragmentation", "stabilisation", "compression")

# the bounds on a preset's change against the paper's rates: (column, kind, bound)
CRITERIA = (("E_macro_Pa", "relative", 0.02), ("nu_macro", "relative", 0.02), ("D_transition", "absolute", 0.005),
            ("Z_after_bonding", "relative", 0.01))

COLUMNS = {  # summary.json key -> table heading
    "D_transition": "D_1", "T_transition": "T_1 [s]", "Z_min": "Z_min", "eq15_Z_0": "Eq.15 Z_0",
    "eq15_C": "Eq.15 C", "eq15_f": "Eq.15 f", "eq16_D_c": "Eq.16 D_c", "eq16_f_MPa": "Eq.16 f [MPa]",
    "Z_after_bonding": "Z after bonding", "distortion_percent": "distortion bbox [%]",
    "distortion_robust_percent": "distortion layers [%]", "E_macro_Pa": "E [Pa]", "nu_macro": "nu",
    "nu_frames": "nu frames",
}


def run_sweep(specimen: str, out: Path, jobs: int | None) -> None:
    demspec = Path(sys.executable).with_name("demspec")
    cmd = [str(demspec), "sweep", str(HERE / f"convergence-{specimen}.sweep.toml"), "-o", str(out)]
    if jobs:
        cmd += ["--jobs", str(jobs)]
    print("$", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=False)


def variant_label(values: dict, ref: dict) -> str:
    """What a variant changes against row 1 of the sweep ('compaction walls x2', 'beta 10', 'fast preset')."""
    if values.get("speed.preset") == "fast":
        return f"fast preset (dt {values.get('speed.dt_fraction', 0.15):g} of the critical step)"
    parts = []
    v0 = ref["compaction.wall_velocity"][0]
    if values["compaction.wall_velocity"][0] != v0:
        parts.append(f"compaction walls x{values['compaction.wall_velocity'][0] / v0:g}")
    if values["timestep.beta"] != ref["timestep.beta"]:
        parts.append(f"beta {values['timestep.beta']:g}")
    if values["compression.wall_velocity"] != ref["compression.wall_velocity"]:
        parts.append(f"compression walls x{values['compression.wall_velocity'] / ref['compression.wall_velocity']:g}")
    return ", ".join(parts) or "paper rates"


def variant_row(run_dir: Path) -> dict:
    """Headline numbers of one variant (summary.json) and its stages' steps and wall time (stage.json)."""
    summary = json.loads((run_dir / "summary.json").read_text()) if (run_dir / "summary.json").is_file() else {}
    row = {k: summary.get(k) for k in COLUMNS if not k.startswith(("eq15_", "eq16_"))}
    for k, v in (summary.get("fit_eq15") or {}).items():
        row[f"eq15_{k}"] = v
    for k, v in (summary.get("fit_eq16") or {}).items():
        row[f"eq16_{k}"] = v
    row["speed_preset"] = summary.get("speed_preset")
    steps = wall = 0.0
    for stage in STAGES:
        record = run_dir / stage / "stage.json"
        if record.is_file():
            info = json.loads(record.read_text())
            steps += info.get("steps", 0) or 0
            wall += info.get("wall_time_s", 0) or 0
            row[f"{stage}_wall_s"] = info.get("wall_time_s")
            row[f"{stage}_steps"] = info.get("steps")
            row[f"{stage}_dt_s"] = info.get("dt_s")
    row["steps"], row["engine_wall_s"] = (steps or np.nan), (wall or np.nan)
    return row


def study_variants(specimen: str) -> list[tuple[str, dict]]:
    """(name, varied values) of the sweep file's rows, in its order: the study is the file, not whatever else an
    earlier version of it left listed in the sweep directory."""
    from demspec.runner import sweep as study

    spec = study.load_sweep_file(HERE / f"convergence-{specimen}.sweep.toml")
    st = study.make_study(spec["scenario"], spec["varies"], spec["overrides"], zipped=spec["zip"])
    return [(v.name, v.values) for v in st.variants]


def specimen_table(specimen: str, sweep_dir: Path) -> pd.DataFrame:
    variants = study_variants(specimen)
    ref = variants[0][1]
    rows = []
    for name, values in variants:
        row = {"variant": variant_label(values, ref), "run_dir": name}
        row.update(variant_row(sweep_dir / name))
        rows.append(row)
    table = pd.DataFrame(rows)
    base = table.iloc[0]
    for column, kind, bound in CRITERIA:
        values = pd.to_numeric(table[column], errors="coerce")
        change = values - base[column] if kind == "absolute" else values / base[column] - 1.0
        table[f"change_{column}"] = change
        table[f"ok_{column}"] = change.abs() <= bound
    table["all_criteria"] = table[[f"ok_{c}" for c, _, _ in CRITERIA]].all(axis=1)
    table["speedup_steps"] = base["steps"] / table["steps"]
    table["speedup_wall"] = base["engine_wall_s"] / table["engine_wall_s"]
    return table


def fmt(value, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "-"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "NO"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return f"{value:.{digits}g}"


def markdown(tables: dict[str, pd.DataFrame]) -> str:
    out = []
    for specimen, t in tables.items():
        out.append(f"### {specimen}\n")
        out.append("| variant | D_1 (change) | Z after bonding (change) | E [GPa] (change) | nu (change, frames) | "
                   "Eq.15 Z_0 / C / f | Eq.16 D_c / f [MPa] | distortion bbox / layers [%] | steps | "
                   "engine wall [s] | criteria |")
        out.append("|---|---|---|---|---|---|---|---|---|---|---|")
        for _, r in t.iterrows():
            if r[["E_macro_Pa", "D_transition"]].isna().all():
                out.append(f"| {r['variant']} | not run yet |" + " |" * 9)
                continue
            failed = [COLUMNS[c].split(" [")[0] for c, _, _ in CRITERIA if not r[f"ok_{c}"]]
            out.append(
                f"| {r['variant']} | {fmt(r['D_transition'])} ({fmt(r['change_D_transition'], 2)}) "
                f"| {fmt(r['Z_after_bonding'])} ({100 * r['change_Z_after_bonding']:+.2f} %) "
                f"| {fmt(r['E_macro_Pa'] / 1e9)} ({100 * r['change_E_macro_Pa']:+.2f} %) "
                f"| {fmt(r['nu_macro'], 3)} ({100 * r['change_nu_macro']:+.1f} %, {fmt(r['nu_frames'])}) "
                f"| {fmt(r.get('eq15_Z_0'), 3)} / {fmt(r.get('eq15_C'), 3)} / {fmt(r.get('eq15_f'), 3)} "
                f"| {fmt(r.get('eq16_D_c'), 4)} / {fmt(r.get('eq16_f_MPa'), 3)} "
                f"| {fmt(r['distortion_percent'], 2)} / {fmt(r['distortion_robust_percent'], 2)} "
                f"| {fmt(r['steps'])} | {fmt(r['engine_wall_s'], 4)} "
                f"| {'all met' if not failed else 'not met: ' + ', '.join(failed)} |")
        out.append("")
    return "\n".join(out)


def plot(tables: dict[str, pd.DataFrame], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(tables), figsize=(6.5 * len(tables), 4.8), squeeze=False)
    for ax, (specimen, t) in zip(axes[0], tables.items()):
        x = np.arange(len(t))
        width = 0.2
        for i, (column, kind, bound) in enumerate(CRITERIA):
            change = t[f"change_{column}"].to_numpy(float)
            scaled = change / bound                      # 1 = the criterion's bound
            ax.bar(x + (i - 1.5) * width, scaled, width, label=f"{COLUMNS[column]} (bound {bound:g}"
                                                                 f"{' abs' if kind == 'absolute' else ''})")
        ax.axhspan(-1, 1, color="0.9", zorder=0)
        ax.set_xticks(x, t["variant"], rotation=35, ha="right", fontsize=8)
        ax.set_ylabel("change against the paper's rates / criterion bound")
        ax.set_title(f"{specimen}: inside the grey band = criterion met")
        ax.legend(fontsize=7)
        ax.set_ylim(-4, 4)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "out" / "convergence")
    ap.add_argument("--specimens", default="poly,mono")
    ap.add_argument("--no-run", action="store_true", help="tabulate existing sweep directories only")
    ap.add_argument("--jobs", type=int, default=None)
    args = ap.parse_args(argv)
    specimens = [s.strip() for s in args.specimens.split(",") if s.strip()]
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.no_run:
        for specimen in specimens:
            run_sweep(specimen, args.out / specimen, args.jobs)
    tables = {s: specimen_table(s, args.out / s) for s in specimens if (args.out / s / "sweep.json").is_file()}
    if not tables:
        print("no sweep directory to tabulate", file=sys.stderr)
        return 1
    pd.concat([t.assign(specimen=s) for s, t in tables.items()]).to_csv(args.out / "convergence.csv", index=False)
    text = markdown(tables)
    (args.out / "convergence.md").write_text(text + "\n")
    plot(tables, args.out / "convergence.png")
    print(text)
    for specimen, t in tables.items():
        for _, r in t.iloc[1:].iterrows():
            if not np.isfinite(r["speedup_steps"]) or not np.isfinite(pd.to_numeric(r["E_macro_Pa"], errors="coerce")):
                print(f"RATIO convergence {specimen} {r['variant']}: not finished (no E yet)")
                continue
            print(f"RATIO convergence {specimen} {r['variant']}: paper-rate steps / variant steps "
                  f"{r['speedup_steps']:.2f}, engine wall {r['speedup_wall']:.2f} "
                  f"({'criteria met' if r['all_criteria'] else 'criteria NOT met'})")
    print(f"wrote {args.out / 'convergence.md'}, convergence.csv, convergence.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
