"""The outputs of a sweep directory (runner/sweep.py): sweep.csv, one plot per headline metric and varied key, and
the sweep report.

    SWEEP_DIR/sweep.csv              one row per variant: variant (its directory), the varied keys (column names =
                                     the full keys as given), status, then every scalar of its summary.json
    SWEEP_DIR/plots/<metric>_vs_<key>.png      E_macro_Pa, nu_macro, Z_after_bonding, D_transition,
                                     distortion_percent (strength_Pa too in a sweep of runs to failure)
                                     against each varied key (one line per combination of the
                                     other keys; the paper's value of the variants' specimen as a line). A metric
                                     flat against the key (relative spread below FLAT_SPREAD in every line: D_1
                                     against alpha, whose compaction is shared) gets no plot but a line in the
                                     report saying so
    SWEEP_DIR/plots/envelope.png     a sweep over test.confining_stress: the Mohr-Coulomb fit of strength_Pa
                                     (postprocess/envelope.py), its numbers in the report
    SWEEP_DIR/report.md, report.html the table of headline metrics, the plots, which stages were shared
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import jinja2
import numpy as np
import pandas as pd

from .envelope import sweep_envelope
from .marks import PAPER_VALUES
from .report import _img_b64

from demspec.layout import SWEEP_CSV, summary_path

TEMPLATES = Path(__file__).resolve().parent / "templates"
#: strength_Pa only in a sweep of runs to failure (absent from the table otherwise: no plot, no column)
HEADLINE = ("E_macro_Pa", "nu_macro", "Z_after_bonding", "D_transition", "distortion_percent", "strength_Pa")
LABELS = {"E_macro_Pa": ("E (GPa)", 1e-9), "nu_macro": ("Poisson ratio nu", 1.0),
          "strength_Pa": ("strength (MPa)", 1e-6),
          "Z_after_bonding": ("Z after bonding", 1.0), "D_transition": ("transition density D_1", 1.0),
          "distortion_percent": ("shape distortion (%)", 1.0)}
DPI = 110
#: a metric whose (max - min) / |mean| is below this along the key, in every line of the other keys, is flat
FLAT_SPREAD = 0.005


def summary_scalars(summary: dict) -> dict:
    """The top-level scalars of a summary.json (numbers, strings, booleans)."""
    return {k: v for k, v in summary.items() if isinstance(v, (int, float, str, bool)) and not isinstance(v, dict)}


def _cell(value):
    return json.dumps(value) if isinstance(value, list) else value


def sweep_table(sweep_dir: Path) -> pd.DataFrame:
    """One row per variant of SWEEP_DIR/sweep.json (in its order)."""
    from demspec.runner.sweep import read_record, variant_status

    sweep_dir = Path(sweep_dir)
    record = read_record(sweep_dir)
    if record is None:
        raise FileNotFoundError(f"{sweep_dir} is not a sweep directory (no sweep.json)")
    errors = record.get("last_run", {}).get("errors", {})
    keys = record["keys"]
    rows = []
    for v in record["variants"]:
        run_dir = sweep_dir / v["name"]
        row = {"variant": v["name"]}
        row.update({k: _cell(v["values"].get(k)) for k in keys})
        row["status"] = variant_status(run_dir, error=errors.get(v["name"], ""))
        summary = summary_path(run_dir)
        if summary.is_file():
            scalars = summary_scalars(json.loads(summary.read_text()))
            row.update({k: x for k, x in scalars.items() if k not in row})
        rows.append(row)
    return pd.DataFrame(rows)


def _numeric(series: pd.Series) -> bool:
    return pd.api.types.is_numeric_dtype(series) and series.notna().any()


def flat_spread(table: pd.DataFrame, metric: str, key: str, others: list[str]) -> float | None:
    """The largest relative spread (max - min) / |mean| of metric along key over the lines of the other keys
    (None without two values in any line)."""
    if metric not in table or not _numeric(table[metric]):
        return None
    groups = table.groupby(others, sort=True) if others else [((), table)]
    spreads = []
    for _, group in groups:
        v = group[metric].dropna().to_numpy(float)
        if len(v) >= 2:
            mean = abs(float(np.mean(v)))
            spreads.append(0.0 if np.ptp(v) == 0 else float(np.ptp(v) / mean) if mean > 0 else np.inf)
    return max(spreads) if spreads else None


def _material(table: pd.DataFrame) -> str | None:
    kinds = set(table["material"].dropna()) if "material" in table else set()
    return kinds.pop() if len(kinds) == 1 else None


def draw_metric(table: pd.DataFrame, metric: str, key: str, others: list[str]):
    """The Figure of metric against key: one line per combination of the other varied keys, the title naming both,
    and the paper's value for the variants' specimen (all mono or all poly) as a labelled line."""
    from matplotlib.figure import Figure
    from matplotlib.layout_engine import TightLayoutEngine

    if metric not in table or not _numeric(table[metric]):
        return None
    label, scale = LABELS.get(metric, (metric, 1.0))
    numeric_x = _numeric(table[key])
    fig = Figure(figsize=(5.6, 4.0))
    ax = fig.subplots()
    groups = table.groupby(others, sort=True) if others else [((), table)]
    for name, group in groups:
        group = group.sort_values(key) if numeric_x else group
        x = group[key] if numeric_x else group[key].astype(str)
        tag = ", ".join(f"{k}={v}" for k, v in zip(others, name if isinstance(name, tuple) else (name,)))
        ax.plot(x, group[metric] * scale, marker="o", label=tag or "variants")
    material = _material(table)
    paper = (PAPER_VALUES.get(material) or {}).get(metric) if material else None
    if paper is not None:
        v = table[metric].dropna().to_numpy(float) * scale
        lo, hi = float(v.min()), float(v.max())
        span = max(hi - lo, abs(hi) * 0.05, 1e-300)
        unit = label[label.rfind("(") + 1:-1] if label.endswith(")") else ""
        text = f"paper, {material}: {paper * scale:.3g} {unit}".rstrip()
        if lo - 3 * span <= paper * scale <= hi + 3 * span:
            ax.axhline(paper * scale, color="C2", ls="-.", lw=1.2, label=text)
        else:
            ax.plot([], [], color="C2", ls="-.", label=f"{text} (beyond the axis)")
    ax.set_xlabel(key)
    ax.set_ylabel(label)
    ax.set_title(f"{label} vs {key}", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    TightLayoutEngine().execute(fig)          # once, and no layout engine left for savefig to run again
    return fig


def plot_metric(table: pd.DataFrame, metric: str, key: str, others: list[str], path: Path) -> Path | None:
    """metric against key (:func:`draw_metric`) as a PNG."""
    fig = draw_metric(table, metric, key, others)
    if fig is None:
        return None
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


def shared_stages(sweep_dir: Path, n_variants: int, variants: list[str] | None = None) -> list[dict]:
    """How many distinct runs of each stage the variants use (the distinct folders their <stage> links resolve to,
    in SWEEP_DIR/.stages or a store shared with other studies), against the number of variants. Without the
    variants' names: the entries of SWEEP_DIR/.stages."""
    from demspec.runner.stages import STAGES
    from demspec.layout import STORE

    rows = []
    for stage in STAGES:
        if variants is not None:
            dirs = [Path(sweep_dir) / name / stage for name in variants]
            kept = {d.resolve() for d in dirs if d.is_dir()}
        else:
            folder = Path(sweep_dir) / STORE / stage
            kept = [p for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".")] if folder.is_dir() else []
        rows.append({"stage": stage, "runs": len(kept), "variants": n_variants})
    return rows


def fmt(value) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def write_sweep_outputs(sweep_dir: Path, reproduction: dict | None = None) -> pd.DataFrame:
    """sweep.csv, plots and report of SWEEP_DIR; returns the table. ``reproduction``: a "closest reading" section
    for the report (keys material, table_md, closest_md, closest), given by the study that defines the readings
    (bench/studies/reproduce.py); None leaves it out."""
    from demspec.runner.sweep import read_record

    sweep_dir = Path(sweep_dir)
    record = read_record(sweep_dir)
    table = sweep_table(sweep_dir)
    table.to_csv(sweep_dir / SWEEP_CSV, index=False, float_format="%.10g")
    keys = record["keys"]
    plots, flat = [], []
    for metric in HEADLINE:
        for key in keys:
            others = [k for k in keys if k != key]
            path = sweep_dir / "plots" / f"{metric}_vs_{key.replace('.', '_')}.png"
            spread = flat_spread(table, metric, key, others)
            if spread is not None and spread < FLAT_SPREAD:
                flat.append(f"{LABELS.get(metric, (metric,))[0]} is flat against {key} (relative spread "
                            f"{spread:.2g} < {FLAT_SPREAD:g} in every line): no plot")
                path.unlink(missing_ok=True)               # an earlier sweep's plot of it
                continue
            path = plot_metric(table, metric, key, others, path)
            if path is not None:
                plots.append(path)
    envelope = sweep_envelope(table, keys, sweep_dir / "plots")      # a sweep over test.confining_stress
    if envelope and envelope.get("plot"):
        plots.append(envelope.pop("plot"))
    columns = ["variant", *keys, "status", *[m for m in HEADLINE if m in table]]
    rows = [[fmt(r[c] * (LABELS[c][1] if c in LABELS and isinstance(r[c], (int, float)) else 1)) for c in columns]
            for r in table.to_dict("records")]
    headers = [LABELS[c][0] if c in LABELS else c for c in columns]
    variant_names = [v["name"] for v in record.get("variants", [])]
    ctx = {"record": record, "sweep_dir": sweep_dir, "headers": headers, "rows": rows,
           "shared": shared_stages(sweep_dir, len(table), variant_names),
           "plots": [p.relative_to(sweep_dir) for p in plots],
           "flat": flat,
           "images": {str(p.relative_to(sweep_dir)): _img_b64(p) for p in plots},
           "statuses": table["status"].value_counts().to_dict() if len(table) else {},
           # a reproduction study (bench/studies/reproduce.py): the closest reading per paper number
           "reproduction": reproduction,
           "envelope": envelope}
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES)), keep_trailing_newline=True,
                             trim_blocks=True)
    (sweep_dir / "report.md").write_text(env.get_template("sweep.md.j2").render(**ctx))
    html_env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES)), autoescape=True)
    (sweep_dir / "report.html").write_text(html_env.get_template("sweep.html.j2").render(**ctx))
    return table
