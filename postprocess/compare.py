"""`demspec compare RUN_A RUN_B [-o DIR]`: two runs' metrics side by side (e.g. the same scenario in LIGGGHTS and
LAMMPS), with their differences.

    compare(run_a, run_b, out_dir) -> 0

Reads RUN/summary.json and RUN/metrics/*.csv of both runs (runs `postprocess.post` first on a run without
metrics/), then writes into out_dir:

  compare.csv / compare.md   one row per quantity: scalars of summary.json (E, D, Z, distortion, ...) with A, B,
                             B - A and (B - A)/|A|; and per curve the largest and RMS difference on the common grid
                             (absolute and relative to max |A|)
  curves.csv                 every curve of both runs interpolated onto the common grids, and B - A
  compare_<curve>.png        A and B overlaid (top) and B - A (bottom), one figure per curve group
  compare_E.png              E of both runs and their difference
  scenario_keys.csv          the scenario keys whose resolved values differ (key, A, B), also named in compare.md
                             and printed; the runs are labelled by their directory names

Curves: packing density D(t), side- and end-wall pressure p(t) (compaction), coordination number Z(t) (compaction
thermo), the contacts acting in the bonded stages (thermo n_contacts), kinetic energies (compaction and stabilisation, translational and rotational), axial stress-strain
(compression). Common grid: the overlap of both runs' ranges (time or axial strain), with as many points as the
longer of the two series; linear interpolation (np.interp).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

DPI = 110
# (group/figure, curve name, source, x column, y column, y label, y scale)
CURVES = (
    ("density", "D(t) compaction", "metrics/compaction.csv", "time_s", "packing_density", "packing density D", 1.0),
    ("pressure", "side-wall p(t) compaction", "metrics/compaction.csv", "time_s", "side_wall_pressure_Pa",
     "side-wall pressure (MPa)", 1e-6),
    ("pressure", "end-wall p(t) compaction", "metrics/compaction.csv", "time_s", "end_wall_pressure_Pa",
     "end-wall pressure (MPa)", 1e-6),
    ("coordination", "Z(t) compaction", "metrics/compaction.csv", "time_s", "coordination_number_thermo",
     "coordination number Z", 1.0),
    # n_contacts: pairs that overlap and are not excluded from the contact model, i.e. the contacts that act
    # (0 inside the bonded body with fragmentation.contacts = "exclude"), the same meaning in both engines
    ("coordination", "contacts acting stabilisation", "stabilisation/thermo.csv", "time_s", "n_contacts",
     "contacts acting, stabilisation", 1.0),
    ("coordination", "contacts acting compression", "compression/thermo.csv", "time_s", "n_contacts",
     "contacts acting, compression", 1.0),
    ("kinetic_energy", "KE translational compaction", "compaction/thermo.csv", "time_s", "ke_translational_J",
     "KE transl. compaction (J)", 1.0),
    ("kinetic_energy", "KE rotational compaction", "compaction/thermo.csv", "time_s", "ke_rotational_J",
     "KE rot. compaction (J)", 1.0),
    ("kinetic_energy", "KE translational stabilisation", "metrics/stabilisation.csv", "stage_time_s",
     "ke_translational_J", "KE transl. stabilisation (J)", 1.0),
    ("kinetic_energy", "KE rotational stabilisation", "metrics/stabilisation.csv", "stage_time_s",
     "ke_rotational_J", "KE rot. stabilisation (J)", 1.0),
    ("stress_strain", "stress-strain compression", "metrics/compression.csv", "axial_strain", "end_wall_pressure_Pa",
     "axial stress (MPa)", 1e-6),
)
SCALARS = ("E_macro_Pa", "E_r2", "nu_macro", "nu_bounding_box", "D_initial", "D_transition", "T_transition",
           "D_final", "Z_min", "Z_max", "Z_before_bonding", "Z_after_bonding", "distortion_percent",
           "distortion_max_during_percent", "distortion_robust_percent", "distortion_robust_max_during_percent",
           "ke_translational_final_J", "ke_rotational_final_J", "n_particles")


def _summary(run: Path) -> dict:
    if not (run / "metrics").is_dir() or not (run / "summary.json").is_file():
        from demspec.postprocess import post

        post(run)
    return json.loads((run / "summary.json").read_text())


def _series(run: Path, source: str, x: str, y: str) -> tuple[np.ndarray, np.ndarray] | None:
    path = run / source
    if not path.is_file():
        stage, _, name = source.partition("/")
        partial = run / f"{stage}.partial" / name
        if stage in ("compaction", "stabilisation", "compression") and partial.is_file():
            path = partial
        else:
            return None
    frame = pd.read_csv(path)
    if x not in frame or y not in frame:
        return None
    frame = frame[[x, y]].dropna()
    if frame.empty:
        return None
    frame = frame.groupby(x, as_index=False, sort=True)[y].mean()     # np.interp wants increasing, unique x
    return frame[x].to_numpy(float), frame[y].to_numpy(float)


def common_grid(xa: np.ndarray, xb: np.ndarray) -> np.ndarray | None:
    """The overlap of both ranges with as many points as the longer series (None if they do not overlap)."""
    lo, hi = max(xa.min(), xb.min()), min(xa.max(), xb.max())
    if not hi > lo:
        return None
    return np.linspace(lo, hi, max(len(xa), len(xb)))


def _fmt(v) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{v:.6g}"


def _flat_scenario(run: Path) -> dict:
    """RUN/scenario.toml as {"section.key": value} (top-level keys without a section)."""
    import tomllib

    path = run / "scenario.toml"
    raw = tomllib.loads(path.read_text()) if path.is_file() else {}
    flat = {}
    for key, value in raw.items():
        if isinstance(value, dict):
            flat.update({f"{key}.{k}": v for k, v in value.items()})
        else:
            flat[key] = value
    return flat


def differing_keys(run_a: Path, run_b: Path) -> list[tuple[str, object, object]]:
    """(key, A, B) for every scenario key whose resolved value differs between the two runs (None: absent)."""
    a, b = _flat_scenario(Path(run_a)), _flat_scenario(Path(run_b))
    return [(k, a.get(k), b.get(k)) for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]


def run_labels(run_a: Path, run_b: Path) -> tuple[str, str]:
    """The runs' directory names (with their parents when the names are equal)."""
    a, b = Path(run_a).resolve(), Path(run_b).resolve()
    if a.name != b.name:
        return a.name, b.name
    return f"{a.parent.name}/{a.name}", f"{b.parent.name}/{b.name}"


def compare(run_a: Path, run_b: Path, out_dir: Path) -> int:
    run_a, run_b, out_dir = Path(run_a), Path(run_b), Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    sa, sb = _summary(run_a), _summary(run_b)
    name_a, name_b = run_labels(run_a, run_b)
    engines = "" if sa.get("engine") == sb.get("engine") else "engine"
    label_a = f"A: {name_a}" + (f" ({sa.get('engine') or '?'})" if engines else "")
    label_b = f"B: {name_b}" + (f" ({sb.get('engine') or '?'})" if engines else "")
    keys = differing_keys(run_a, run_b)
    pd.DataFrame(keys, columns=["key", "A", "B"]).to_csv(out_dir / "scenario_keys.csv", index=False)

    rows = []
    for key in SCALARS:
        a, b = sa.get(key), sb.get(key)
        if not isinstance(a, (int, float)) or not isinstance(b, (int, float)):
            continue
        rel = (b - a) / abs(a) if a else float("nan")
        rows.append({"quantity": key, "kind": "scalar", "A": a, "B": b, "B_minus_A": b - a, "relative": rel,
                     "rms_B_minus_A": None, "rms_relative": None, "grid": ""})

    curves, groups = {}, {}
    for group, name, source, x, y, ylabel, scale in CURVES:
        a, b = _series(run_a, source, x, y), _series(run_b, source, x, y)
        if a is None or b is None:
            continue
        grid = common_grid(a[0], b[0])
        if grid is None:
            continue
        ya, yb = np.interp(grid, *a), np.interp(grid, *b)
        diff = yb - ya
        ref = float(np.max(np.abs(ya))) or 1.0
        i = int(np.argmax(np.abs(diff)))
        rms = float(np.sqrt(np.mean(diff ** 2)))
        rows.append({"quantity": name, "kind": f"curve vs {x}", "A": float(ya[i]), "B": float(yb[i]),
                     "B_minus_A": float(diff[i]), "relative": float(diff[i]) / ref, "rms_B_minus_A": rms,
                     "rms_relative": rms / ref, "grid": f"{grid[0]:.6g}..{grid[-1]:.6g} ({len(grid)} points)"})
        curves[name] = (x, grid, ya, yb)
        groups.setdefault(group, []).append((name, x, grid, ya, yb, ylabel, scale, a, b))

    table = pd.DataFrame(rows, columns=["quantity", "kind", "A", "B", "B_minus_A", "relative", "rms_B_minus_A",
                                        "rms_relative", "grid"])
    table.to_csv(out_dir / "compare.csv", index=False, float_format="%.10g")
    long = []
    for name, (x, grid, ya, yb) in curves.items():
        long.append(pd.DataFrame({"curve": name, "x_name": x, "x": grid, "A": ya, "B": yb, "B_minus_A": yb - ya}))
    (pd.concat(long) if long else pd.DataFrame(columns=["curve", "x_name", "x", "A", "B", "B_minus_A"])).to_csv(
        out_dir / "curves.csv", index=False, float_format="%.10g")

    plots = []
    for group, items in groups.items():
        fig, axes = plt.subplots(2, len(items), figsize=(4.6 * len(items), 6.2), squeeze=False,
                                 gridspec_kw={"height_ratios": [2, 1]})
        for k, (name, x, grid, ya, yb, ylabel, scale, a, b) in enumerate(items):
            top, bottom = axes[0, k], axes[1, k]
            xs = 1e3 if x.endswith("_s") else 1.0
            top.plot(a[0] * xs, a[1] * scale, label=label_a, lw=1.6)
            top.plot(b[0] * xs, b[1] * scale, label=label_b, lw=1.1, ls="--")
            top.set_title(name, fontsize=10)
            top.set_ylabel(ylabel)
            top.legend(fontsize=8)
            bottom.plot(grid * xs, (yb - ya) * scale, color="C3", lw=1)
            bottom.axhline(0, color="k", lw=0.5)
            bottom.set_ylabel("B - A")
            bottom.set_xlabel("time (ms)" if x.endswith("_s") else x.replace("_", " "))
        fig.tight_layout()
        path = out_dir / f"compare_{group}.png"
        fig.savefig(path, dpi=DPI)
        plt.close(fig)
        plots.append(path.name)

    ea, eb = sa.get("E_macro_Pa"), sb.get("E_macro_Pa")
    if isinstance(ea, (int, float)) and isinstance(eb, (int, float)):
        fig, (left, right) = plt.subplots(1, 2, figsize=(8, 3.6))
        left.bar([label_a, label_b], [ea / 1e9, eb / 1e9], color=["C0", "C1"])
        left.set_ylabel("E (GPa)")
        left.tick_params(axis="x", labelsize=7)
        right.bar(["B - A"], [(eb - ea) / 1e6], color="C3")
        right.set_ylabel("E difference (MPa)")
        right.set_title(f"(B - A)/A = {(eb - ea) / ea:+.3%}" if ea else "", fontsize=10)
        fig.tight_layout()
        fig.savefig(out_dir / "compare_E.png", dpi=DPI)
        plt.close(fig)
        plots.append("compare_E.png")

    md = [f"# demspec compare", "", f"- A: `{run_a}` — {sa.get('engine_version') or sa.get('engine')}",
          f"- B: `{run_b}` — {sb.get('engine_version') or sb.get('engine')}",
          f"- scenarios: A `{sa.get('scenario_name')}` ({str(sa.get('scenario_sha256', ''))[:12]}), "
          f"B `{sb.get('scenario_name')}` ({str(sb.get('scenario_sha256', ''))[:12]})",
          "- scenario keys that differ: " + ("; ".join(f"`{k}` A {a!r}, B {b!r}" for k, a, b in keys)
                                             if keys else "none"), "",
          "Scalars: A, B, B - A, (B - A)/|A|. Curves (interpolated onto the common grid): the point of the largest "
          "|B - A| and the RMS of B - A, relative to max |A|.", "",
          "| quantity | kind | A | B | B - A | rel. | RMS(B - A) | RMS rel. |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        md.append(f"| {r['quantity']} | {r['kind']} | {_fmt(r['A'])} | {_fmt(r['B'])} | {_fmt(r['B_minus_A'])} | "
                  f"{_fmt(r['relative'])} | {_fmt(r['rms_B_minus_A'])} | {_fmt(r['rms_relative'])} |")
    md += ["", "Plots: " + ", ".join(f"[{p}]({p})" for p in plots), ""]
    (out_dir / "compare.md").write_text("\n".join(md))
    print(f"compare: A = {name_a}, B = {name_b}; scenario keys that differ: "
          + (", ".join(f"{k} (A {a!r}, B {b!r})" for k, a, b in keys) if keys else "none"))
    print(f"compare: {len(rows)} rows, {len(plots)} plots in {out_dir}")
    return 0
