"""The files of a multi-target calibration (demspec.calibrate_multi): DIR/calibration.csv (every search evaluation
with its seeds), DIR/calibration.json (the record), DIR/plots/calibration_metrics.png (each metric against each key
over the evaluations, the target line and the answer), DIR/plots/calibration_residual.png (the largest scaled
residual max_j |y_j - t_j| / (tol |t_j|) over the evaluations: <= 1 is within the tolerance), DIR/report.html; and
the answer's lines as `demspec calibrate` prints them.
"""
from __future__ import annotations

import html
import json
import math
from pathlib import Path

from demspec.layout import (CALIBRATION_CSV, CALIBRATION_JSON, CALIBRATION_METRICS_PNG, CALIBRATION_RESIDUAL_PNG,
                            PLOTS, REPORT_HTML)

DPI = 110


def public(row: dict) -> dict:
    return {k: v for k, v in row.items() if not k.startswith("_")}


def write_outputs(out: Path, record: dict, rows: list, outcome) -> None:
    """calibration.csv and calibration.json after every batch; the figures and report.html with the answer."""
    import pandas as pd

    pd.DataFrame([public(r) for r in rows]).to_csv(out / CALIBRATION_CSV, index=False, float_format="%.10g")
    if outcome is None:
        record = dict(record, evaluations=len(rows), value=None, converged=False, reason="running")
    tmp = out / (CALIBRATION_JSON + ".tmp")
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    tmp.rename(out / CALIBRATION_JSON)
    if outcome is not None and rows:
        plot_metrics(out / PLOTS / CALIBRATION_METRICS_PNG, record, rows)
        plot_residual(out / PLOTS / CALIBRATION_RESIDUAL_PNG, record, rows)
        (out / REPORT_HTML).write_text(report_html(record))


def _scaled_residual(record: dict, row: dict) -> float:
    return max(abs(row[f"relative_error_{m}"]) for m in record["metric"]) / record["tol"]


def plot_metrics(path: Path, record: dict, rows: list) -> Path:
    """M x N panels: metric j against key k over the evaluations (error bars: the seed standard error; design,
    steps and the answer told apart), the target as a horizontal line, the answer's key value as a vertical one and
    the verification (new seeds) as a diamond."""
    from matplotlib.figure import Figure

    keys, metrics = record["key"], record["metric"]
    fig = Figure(figsize=(3.2 * len(keys) + 0.6, 2.6 * len(metrics) + 0.6))
    axes = fig.subplots(len(metrics), len(keys), squeeze=False)
    styles = {"design": ("o", "C0"), "step": ("s", "C1"), "answer": ("^", "C3")}
    for j, m in enumerate(metrics):
        for k, key in enumerate(keys):
            ax = axes[j][k]
            for phase, (marker, colour) in styles.items():
                sel = [r for r in rows if r["phase"] == phase]
                if sel:
                    err = [r[f"{m}_stderr"] if isinstance(r[f"{m}_stderr"], float)
                           and math.isfinite(r[f"{m}_stderr"]) else 0.0 for r in sel]
                    ax.errorbar([r[key] for r in sel], [r[m] for r in sel], yerr=err, fmt=marker, color=colour,
                                ms=4, lw=0.8, label=phase)
            ax.axhline(record["target"][j], color="k", ls="--", lw=0.8, label="target")
            band = record["tol"] * abs(record["target"][j])
            ax.axhspan(record["target"][j] - band, record["target"][j] + band, color="k", alpha=0.08)
            ax.axvline(record["value"][k], color="C3", lw=0.8, label="answer")
            v = record.get("verification")
            if v:
                ax.plot([record["value"][k]], [v["mean"][j]], "D", color="C2", ms=6, label="verification")
            ax.set_xlabel(key, fontsize=8)
            ax.set_ylabel(m, fontsize=8)
            ax.tick_params(labelsize=7)
    axes[0][0].legend(fontsize=6)
    fig.suptitle(f"calibration of {record['scenario_name']}: metrics over the evaluations", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


def plot_residual(path: Path, record: dict, rows: list) -> Path:
    """The largest scaled residual of each evaluation and the best so far (log scale), the tolerance at 1."""
    from matplotlib.figure import Figure

    r = [_scaled_residual(record, row) for row in rows]
    best = [min(r[: i + 1]) for i in range(len(r))]
    fig = Figure(figsize=(5.5, 3.4))
    ax = fig.subplots()
    n = list(range(1, len(r) + 1))
    ax.semilogy(n, r, "o", color="C0", ms=4, label="evaluation")
    ax.semilogy(n, best, "-", color="C1", label="best so far")
    ax.axhline(1.0, color="k", ls="--", lw=0.8, label="tolerance")
    design = sum(row["phase"] == "design" for row in rows)
    if design:
        ax.axvspan(0.5, design + 0.5, color="C0", alpha=0.08, label="design")
    ax.set_xlabel("evaluation point")
    ax.set_ylabel("max_j |y_j - t_j| / (tol |t_j|)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


def _fmt(x, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{digits}g}" if isinstance(x, (int, float)) else str(x)


def answer_lines(record: dict) -> list[str]:
    """What `demspec calibrate` prints at the end: the answer (the last line), preceded by the verification and the
    sensitivity table."""
    lines = []
    sens = record.get("sensitivities")
    if sens:
        width = max(len(m) for m in sens["metrics"])
        lines.append("sensitivities (elasticities d ln metric / d ln key at the answer):")
        lines.append(" " * (width + 2) + "  ".join(f"{k:>28}" for k in sens["keys"]))
        for m, row in zip(sens["metrics"], sens["elasticity"]):
            lines.append(f"  {m:<{width}}" + "  ".join(f"{e:>28.3f}" for e in row))
    v = record.get("verification")
    if v:
        lines.append(f"verification on new seeds {', '.join(map(str, v['seeds']))}: " + ", ".join(
            f"{m} = {x:.6g} ({100 * e:+.2f} %, {'within' if ok else 'NOT within'} {100 * record['tol']:g} %)"
            for m, x, e, ok in zip(record["metric"], v["mean"], v["relative_error"], v["within"])))
    lines += [f"warning: {w}" for w in record.get("warnings", [])]
    unc = record.get("uncertainty") or [None] * len(record["key"])
    values = ", ".join(f"{k} = {x:.6g}" + (f" +- {u:.2g}" if u is not None else "")
                       for k, x, u in zip(record["key"], record["value"], unc))
    achieved = ", ".join(f"{m} = {a:.6g}, target {t:g}, {100 * e:+.2f} %" for m, a, t, e in
                         zip(record["metric"], record["achieved"], record["target"], record["relative_error"]))
    tail = f"; {record['evaluations']} evaluation points, {record['runs']} specimen runs"
    if record["converged"]:
        lines.append(f"{values}  ({achieved}{tail}; within {100 * record['tol']:g} %)")
    else:
        lines.append(f"{values}  ({achieved}{tail}; NOT within {100 * record['tol']:g} %: {record['reason']})")
    return lines


def report_html(record: dict) -> str:
    """DIR/report.html: the question, the answer with its uncertainty, the verification, the sensitivity table and
    the two figures."""
    e = html.escape
    unc = record.get("uncertainty") or [None] * len(record["key"])
    v = record.get("verification") or {}
    status = ("within the tolerance" if record["converged"] else f"NOT within the tolerance: {record['reason']}")
    keys = "".join(f"<tr><td>{e(k)}</td><td>{_fmt(lo)} .. {_fmt(hi)}</td><td><b>{_fmt(x, 6)}</b></td>"
                   f"<td>{_fmt(u, 2)}</td></tr>" for k, (lo, hi), x, u in
                   zip(record["key"], record["interval"], record["value"], unc))
    rows = []
    for j, (m, t, a, err, s) in enumerate(zip(record["metric"], record["target"], record["achieved"],
                                              record["relative_error"], record["achieved_stderr"])):
        check = (f"{_fmt(v['mean'][j], 6)} ({100 * v['relative_error'][j]:+.2f} %)",
                 "within" if v["within"][j] else "NOT within") if v else ("-", "-")
        rows.append(f"<tr><td>{e(m)}</td><td>{_fmt(t)}</td><td>{_fmt(a, 6)} ({100 * err:+.2f} %)</td>"
                    f"<td>{_fmt(s, 2)}</td><td>{check[0]}</td><td>{check[1]}</td></tr>")
    metrics = "".join(rows)
    sens = record["sensitivities"]
    head = "".join(f"<th>{e(k)}</th>" for k in sens["keys"])
    sens_rows = "".join(f"<tr><td>{e(m)}</td>" + "".join(f"<td>{x:.3f}</td>" for x in row) + "</tr>"
                        for m, row in zip(sens["metrics"], sens["elasticity"]))
    deriv_rows = "".join(f"<tr><td>{e(m)}</td>" + "".join(f"<td>{x:.4g}</td>" for x in row) + "</tr>"
                         for m, row in zip(sens["metrics"], sens["derivative"]))
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>calibration of {e(record['scenario_name'])}</title>
<style>body{{font-family:sans-serif;max-width:70em;margin:1em auto}}table{{border-collapse:collapse;margin:0.5em 0}}
td,th{{border:1px solid #ccc;padding:2px 8px;text-align:right}}td:first-child{{text-align:left}}</style></head>
<body><h1>Calibration of {e(record['scenario_name'])}</h1>
<p>{e(record['scenario_path'])} {e(' '.join('--set ' + s for s in record['set']))}; {len(record['key'])} key(s),
{len(record['metric'])} target(s) (tests: {e(', '.join(record['tests_run']))}); seeds {e(', '.join(map(str, record['seeds'])))}
per point; tolerance {100 * record['tol']:g} %; {record['evaluations']} evaluation points of a budget of
{record['budget']}, {record['runs']} specimen runs. Method: {e(record['method'])}.</p>
<p><b>{e(status)}</b></p>
<h2>Answer</h2>
<table><tr><th>key</th><th>interval</th><th>value</th><th>u (k = 1)</th></tr>{keys}</table>
<p>u: standard uncertainty from the seed scatter, Cov(x) = J<sup>+</sup> Cov(y) J<sup>+T</sup>.</p>
<table><tr><th>metric</th><th>target</th><th>achieved (search seeds)</th><th>standard error</th>
<th>verification (seeds {e(', '.join(map(str, v.get('seeds', []))))})</th><th>verification</th></tr>{metrics}</table>
<h2>Sensitivities at the answer</h2>
<p>Elasticities d ln(metric) / d ln(key):</p><table><tr><th></th>{head}</tr>{sens_rows}</table>
<p>Derivatives d(metric) / d(key) (metric and key units):</p><table><tr><th></th>{head}</tr>{deriv_rows}</table>
<h2>Figures</h2>
<p><img src="{PLOTS}/{CALIBRATION_METRICS_PNG}" alt="metrics against keys" style="max-width:100%"></p>
<p><img src="{PLOTS}/{CALIBRATION_RESIDUAL_PNG}" alt="residual over the evaluations"></p>
<p>Every evaluation: <a href="{CALIBRATION_CSV}">{CALIBRATION_CSV}</a>; the record: <a href="{CALIBRATION_JSON}">{CALIBRATION_JSON}</a>.</p>
</body></html>
"""
