"""The failure envelope's table from the run directories of a sweep over test.confining_stress and seed.

    .venv/bin/python -m bench.studies.envelope_table SWEEP_DIR [FIGURE.png]

Per variant (SWEEP_DIR/confining_stress=...,seed=.../summary.json, as `demspec post` wrote it): the peak sigma_1
(strength_Pa), the peak deviator, the strain at the peak, E under confinement, the broken bonds (those of the
consolidation in brackets), the servo's largest error up to the peak and over the whole loading, the same over a
moving mean of T_i (servo_hold.smoothed), per wall, the consolidation's largest overshoot and the loading's mean
rate factor (S9; the fraction of rows halted). Then the Mohr-Coulomb fit (postprocess.envelope.mohr_coulomb) per
seed and over every variant, and with FIGURE its plot (postprocess.envelope.plot_envelope). Works on a sweep that
was stopped: the variants without a summary are left out.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from demspec.postprocess.envelope import mohr_coulomb, plot_envelope


def rows(root: Path) -> list[dict]:
    out = []
    for d in sorted(root.glob("confining_stress=*")):
        f = d / "summary.json"
        if not f.is_file():
            continue
        s = json.loads(f.read_text())
        c = s.get("confined") or {}
        h = c.get("servo_hold") or {}
        sm = h.get("smoothed") or {}
        cons = c.get("consolidation") or {}
        lr = c.get("loading_rate") or {}
        kv = dict(p.split("=") for p in d.name.split(","))
        out.append({"sigma3": float(kv["confining_stress"]), "seed": int(kv["seed"]), "s1": s.get("strength_Pa"),
                    "q": s.get("deviator_peak_Pa"), "eps_peak": s.get("strain_at_peak"), "E": s.get("E_macro_Pa"),
                    "broken": s.get("n_bonds_broken"), "broken_cons": cons.get("bonds_broken"),
                    "hold_max": h.get("max"), "hold_peak": h.get("max_to_peak"), "per_wall": h.get("per_wall"),
                    "sm_max": sm.get("max"), "sm_peak": sm.get("max_to_peak"),
                    "overshoot": max(cons["overshoot"].values()) if cons.get("overshoot") else None,
                    "rate_mean": lr.get("mean"), "halted": lr.get("halted_fraction")})
    return sorted(out, key=lambda r: (r["seed"], r["sigma3"]))


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.2f} %"


def table(rs: list[dict]) -> str:
    lines = ["| seed | sigma_3 [MPa] | sigma_1 peak [MPa] | q peak [MPa] | strain at peak | E [GPa] | broken bonds "
             "(in the consolidation) | largest servo error: to the peak / whole loading | the same, mean over T_i | "
             "per wall, whole loading [%] | consolidation overshoot | mean rate factor s (halted) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rs:
        pw = ", ".join(f"{w} {100 * v:.1f}" for w, v in (r["per_wall"] or {}).items()) or "-"
        rate = "-" if r["rate_mean"] is None else f"{r['rate_mean']:.2f} ({100 * r['halted']:.0f} %)"
        cons = "-" if r["broken_cons"] is None else str(r["broken_cons"])
        lines.append(f"| {r['seed']} | {r['sigma3'] / 1e6:g} | {r['s1'] / 1e6:.3f} | {(r['q'] or 0) / 1e6:.3f} | "
                     f"{r['eps_peak'] or 0:.4f} | {(r['E'] or 0) / 1e9:.3f} | {r['broken']} ({cons}) | "
                     f"{_pct(r['hold_peak'])} / {_pct(r['hold_max'])} | {_pct(r['sm_peak'])} / {_pct(r['sm_max'])} | "
                     f"{pw} | {_pct(r['overshoot'])} | {rate} |")
    return "\n".join(lines)


def fit(rs: list[dict]):
    pts = [(r["sigma3"], r["s1"]) for r in rs if r["s1"] is not None]
    if len({p[0] for p in pts}) < 2:
        return None
    x, y = np.array(pts).T
    return x, y, mohr_coulomb(x, y)


def fit_text(label: str, f: dict) -> str:
    if f["q_se"] is None:                                            # two points: the line, no errors
        return (f"{label}: n = {f['n']} (the line through two points, no standard errors), sigma_c = "
                f"{f['sigma_c_Pa'] / 1e6:.3f} MPa, q = {f['q']:.3f}, phi = {f['phi_deg']:.2f} deg, "
                f"c = {f['cohesion_Pa'] / 1e6:.3f} MPa")
    return (f"{label}: n = {f['n']}, sigma_c = {f['sigma_c_Pa'] / 1e6:.3f} ± {f['sigma_c_se_Pa'] / 1e6:.3f} MPa, "
            f"q = {f['q']:.3f} ± {f['q_se']:.3f}, phi = {f['phi_deg']:.2f} ± {f['phi_se_deg']:.2f} deg, "
            f"c = {f['cohesion_Pa'] / 1e6:.3f} ± {f['cohesion_se_Pa'] / 1e6:.3f} MPa, R^2 = {f['r2']:.4f}")


def main(argv: list[str]) -> int:
    rs = rows(Path(argv[0]))
    print(table(rs))
    print()
    for seed in sorted({r["seed"] for r in rs}):
        f = fit([r for r in rs if r["seed"] == seed])
        print(f"- {fit_text(f'seed {seed}', f[2])}" if f else f"- seed {seed}: fewer than two confining stresses")
    pooled = fit(rs)
    if pooled:
        print(f"- {fit_text('both seeds', pooled[2])}")
        if len(argv) > 1:
            print(plot_envelope(pooled[0], pooled[1], pooled[2], Path(argv[1])))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
