"""The paper-reproduction study's tables (bench/studies/reproduce.py, `make reproduce`): the headline numbers of a
sweep's variants grouped by reading (a set of scenario keys), as mean +- sample standard deviation over the seeds,
beside the paper's values, and the reading closest to each paper number.

    readings      SWEEP_DIR/readings.json, written by reproduce.py: {reading label: [variant names]};
                  read_readings() turns it into {variant name: reading label} (the alpha sweep left out)
    table         reading_table(): one row per quantity, per reading the mean, std and number of seeds
    closest       closest_readings(): per paper number, the reading whose mean is nearest, the deviation in % and
                  in units of that reading's seed scatter
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from demspec.postprocess.report import PAPER_VALUES, ours_flat

#: (key, label, display scale). Keys are those of report.ours_flat(summary) plus the derived ones of
#: variant_values (n_particles, ke_rotational_decay, ke_translational_decay).
QUANTITIES = [
    ("n_particles", "N", 1.0),
    ("T_transition", "T_1 at the paper's wall speed [s] (T_1 x the preset's wall factor)", 1.0),
    ("D_transition", "D_1", 1.0),
    ("Z_min", "Z_min (at the transition)", 1.0),
    ("eq15_Z_0", "Eq. (15) Z_0", 1.0),
    ("eq15_C", "Eq. (15) C", 1.0),
    ("D_c", "Eq. (16) D_c (Table 2)", 1.0),
    ("f", "Eq. (17)-(18) f (Table 2; ours with p in Pa)", 1.0),
    ("Z_before_bonding", "Z before bonding", 1.0),
    ("Z_after_bonding", "Z after bonding", 1.0),
    ("distortion_percent", "distortion, bounding box [%]", 1.0),
    ("distortion_robust_percent", "distortion, outer layers [%]", 1.0),
    ("ke_rotational_decay", "Fig. 7: rotational KE, end / start of stabilisation", 1.0),
    ("ke_translational_decay", "Fig. 7: translational KE, end / start of stabilisation", 1.0),
    ("E_macro_Pa", "E [GPa]", 1e-9),
    ("nu_macro", "nu", 1.0),
]

#: the paper's particle counts (Section 3) and its Fig. 7 behaviour, beside report.PAPER_VALUES
PAPER_EXTRA = {"poly": {"n_particles": 3499, "ke_rotational_decay": "decays with the translational KE"},
               "mono": {"n_particles": 3500, "ke_rotational_decay": "decays with the translational KE"}}


READINGS_FILE = "readings.json"


def read_readings(sweep_dir: Path) -> dict[str, str] | None:
    """{variant: reading} from SWEEP_DIR/readings.json (None without it). A variant in two readings (the first seed's
    default is also the alpha sweep's 1.4) counts for the reading, not for 'alpha sweep'."""
    path = Path(sweep_dir) / READINGS_FILE
    if not path.is_file():
        return None
    out = {}
    for label, names in json.loads(path.read_text()).items():
        if label == "alpha sweep":
            continue
        for name in names:
            out.setdefault(name, label)
    return out


def sweep_section(sweep_dir: Path, material: str) -> dict | None:
    """The "closest reading" section of a reproduction sweep's report (postprocess.sweep_report.write_sweep_outputs'
    "reproduction" argument): the readings table
    and the closest reading per paper number, as markdown, plus the rows for HTML. None for other sweeps."""
    readings = read_readings(sweep_dir)
    if not readings:
        return None
    table = reading_table(sweep_dir, readings)
    order = list(dict.fromkeys(readings.values()))
    closest = closest_readings(table, material)
    return {"material": material, "table_md": markdown_table(table, material, order),
            "closest_md": closest_markdown(closest), "closest": closest}


#: quantities whose paper value has another (unstated) unit: tabulated, never "closest"
NOT_COMPARABLE = {"f"}


def paper_values(material: str) -> dict:
    return {**PAPER_VALUES.get(material, {}), **PAPER_EXTRA.get(material, {})}


def energy_decays(run_dir: Path) -> dict[str, float | None]:
    """Fig. 7: each kinetic energy at the end of the stabilisation over its value at the release
    (stabilisation/thermo.csv, last row / first row), {"ke_rotational_J": ..., "ke_translational_J": ...}; None
    where the file or column is missing or starts at 0. Rotational: ~1 when the spins are inert (central bonds),
    << 1 when they decay; translational: the bond damping's decay, the same in both engines when the damping is."""
    columns = ("ke_rotational_J", "ke_translational_J")
    path = Path(run_dir) / "stabilisation" / "thermo.csv"
    if not path.is_file():
        return dict.fromkeys(columns)
    thermo = pd.read_csv(path)
    out = {}
    for column in columns:
        ke = thermo[column].to_numpy(float) if column in thermo else np.empty(0)
        out[column] = (float(ke[-1] / ke[0]) if len(ke) >= 2 and np.isfinite(ke[0]) and ke[0] > 0 else None)
    return out


def wall_speed_factor(run_dir: Path) -> float:
    """The speed preset's compaction wall-speed factor of a run (postprocess.marks owns the rule)."""
    from demspec.postprocess.marks import wall_speed_factor as factor

    return factor(run_dir)


def variant_values(run_dir: Path) -> dict:
    """The quantities of QUANTITIES for one run directory (None where it has no value)."""
    run_dir = Path(run_dir)
    path = run_dir / "summary.json"
    summary = json.loads(path.read_text()) if path.is_file() else {}
    flat = ours_flat(summary)
    values = {key: flat.get(key) for key, _, _ in QUANTITIES}
    factor = wall_speed_factor(run_dir)
    if values.get("T_transition") is not None:
        values["T_transition"] *= factor             # the walls' travel at T_1 is what compares across presets
    decays = energy_decays(run_dir)                      # one read of stabilisation/thermo.csv for both
    values["ke_rotational_decay"] = decays["ke_rotational_J"]
    values["ke_translational_decay"] = decays["ke_translational_J"]
    return values


def reading_table(sweep_dir: Path, readings: dict[str, str]) -> pd.DataFrame:
    """Per (reading, quantity): mean, std (sample, ddof=1; NaN for one seed), n (seeds with a value) and the
    variants' values, over the sweep's variants labelled with that reading."""
    rows = []
    for name, reading in readings.items():
        values = variant_values(Path(sweep_dir) / name)
        for key, _, _ in QUANTITIES:
            v = values.get(key)
            rows.append({"reading": reading, "quantity": key, "variant": name,
                         "value": float(v) if isinstance(v, (int, float)) and v is not None else np.nan})
    long = pd.DataFrame(rows, columns=["reading", "quantity", "variant", "value"])
    stats = long.groupby(["reading", "quantity"], sort=False)["value"].agg(
        mean="mean", std=lambda x: x.std(ddof=1) if x.notna().sum() > 1 else np.nan, n="count")
    return stats.reset_index()


def closest_readings(table: pd.DataFrame, material: str) -> list[dict]:
    """For each numeric paper value: the reading whose mean is nearest, its deviation in % of the paper's value and
    in units of that reading's seed scatter (|mean - paper| / std). Fig. 7 (a behaviour): the reading with the
    smallest end/start rotational energy."""
    paper = paper_values(material)
    out = []
    for key, label, scale in QUANTITIES:
        sub = table[(table["quantity"] == key) & table["mean"].notna()]
        if sub.empty or key not in paper or paper[key] is None or key in NOT_COMPARABLE:
            continue
        target = paper[key]
        if isinstance(target, str):
            best = sub.loc[sub["mean"].idxmin()]
            out.append({"quantity": key, "label": label, "paper": target, "reading": best["reading"],
                        "mean": best["mean"], "std": best["std"], "n": int(best["n"]), "deviation_percent": None,
                        "deviation_sigma": None})
            continue
        dev = (sub["mean"] - target).abs()
        best = sub.loc[dev.idxmin()]
        sigma = abs(best["mean"] - target) / best["std"] if best["std"] and np.isfinite(best["std"]) \
            and best["std"] > 0 else None
        out.append({"quantity": key, "label": label, "paper": target, "reading": best["reading"],
                    "mean": best["mean"], "std": best["std"], "n": int(best["n"]),
                    "deviation_percent": 100.0 * (best["mean"] - target) / target if target else None,
                    "deviation_sigma": sigma})
    return out


def _cell(mean: float, std: float, n: int, scale: float) -> str:
    if not np.isfinite(mean):
        return "-"
    text = f"{mean * scale:.4g}"
    if np.isfinite(std):
        text += f" ± {std * scale:.2g}"
    return text + f" ({n})"


def markdown_table(table: pd.DataFrame, material: str, readings_order: list[str]) -> str:
    """One row per quantity, a column for the paper and one per reading: mean ± std (seeds)."""
    paper = paper_values(material)
    measured = set(table.loc[table["mean"].notna(), "reading"])
    readings_order = [r for r in readings_order if r in measured]           # a reading with no run yet: no column
    head = "| quantity | paper | " + " | ".join(readings_order) + " |"
    lines = [head, "|" + "---|" * (2 + len(readings_order))]
    for key, label, scale in QUANTITIES:
        p = paper.get(key)
        ptext = "-" if p is None else (p if isinstance(p, str) else f"{p * scale:.4g}")
        cells = []
        for r in readings_order:
            row = table[(table["reading"] == r) & (table["quantity"] == key)]
            cells.append(_cell(row["mean"].iloc[0], row["std"].iloc[0], int(row["n"].iloc[0]), scale)
                         if len(row) else "-")
        lines.append(f"| {label} | {ptext} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def closest_markdown(closest: list[dict]) -> str:
    """The report's "closest reading" section: per paper number, the nearest reading and how far it is."""
    lines = ["| quantity | paper | closest reading | its value (seeds) | deviation | in seed scatters |",
             "|---|---|---|---|---|---|"]
    scales = {k: s for k, _, s in QUANTITIES}
    for c in closest:
        s = scales[c["quantity"]]
        paper = c["paper"] if isinstance(c["paper"], str) else f"{c['paper'] * s:.4g}"
        dev = "-" if c["deviation_percent"] is None else f"{c['deviation_percent']:+.1f} %"
        sig = "-" if c["deviation_sigma"] is None else f"{c['deviation_sigma']:.1f}"
        lines.append(f"| {c['label']} | {paper} | {c['reading']} | {_cell(c['mean'], c['std'], c['n'], s)} "
                     f"| {dev} | {sig} |")
    return "\n".join(lines)
