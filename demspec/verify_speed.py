"""`demspec verify-speed SCENARIO [--seeds K] [--set ...]`: does the fast speed preset hold for this scenario?

The scenario runs at the fast preset and at a slower reference, over K seeds, as one study through the sweep
machinery (runner.sweep's study, demspec.local.run_variants: the variants are seed x speed, zipped; every stage
the two speeds have in common runs once, from the shared store SWEEP_DIR/.stages). The variants are post-processed
for their numbers only (no plots, report or VTK: `demspec post SWEEP_DIR/<variant>` draws them).

Reference: the slower of (a) the scenario's own rates (speed.preset = "paper") and (b) the fast preset at half its
inertial numbers (speed.inertial_number_max and compression_inertial_number_max halved). "Slower" = more engine
steps, estimated before the packing is built (generator.estimates: the stage durations over dt).

Verdict, per headline metric m (demspec.pipeline.HEADLINES): for each seed the paired difference
d_i = m_fast,i - m_ref,i; the seed scatter s = the sample standard deviation of m_ref over the seeds. The preset
holds for m when |mean d| <= max(s, FLOOR x |mean m_ref|): the preset moves m by no more than changing the seed
does (FLOOR, 1 %, for metrics the seed does not move, e.g. Z of a lattice). A metric that one speed gives and the
other does not (no E) does not hold. The preset holds for the scenario when it holds for every metric.

Writes SWEEP_DIR/verdict.json (default SWEEP_DIR: runs/<name>-verify-speed/); a later run of the scenario at the
fast preset names it in its headline and report.html (postprocess.speed_verdict: a verdict beside the run directory
or under runs/, for the same scenario apart from seed and [speed]).
"""
from __future__ import annotations

import json
import math
from datetime import datetime, timezone
from pathlib import Path

from demspec.generator.scenario import _is_prime, load_scenario, parse_override
from demspec.layout import VERDICT, verify_speed_dir
from demspec.pipeline import HEADLINES
FLOOR = 0.01                # relative tolerance of a metric the seeds do not scatter [-]


def seeds(first: int, k: int) -> list[int]:
    """first, then the next primes after it: k seeds LIGGGHTS accepts (primes > 10000)."""
    out, n = [first], first
    while len(out) < k:
        n += 1
        if n > 10000 and _is_prime(n):
            out.append(n)
    return out


def _steps(s: dict) -> float:
    from demspec.generator.estimates import estimated_stage_durations, stage_time_step

    return sum(estimated_stage_durations(s).values()) / stage_time_step(s)


def reference(path: Path, overrides: list[str]) -> tuple[dict, str]:
    """The slower reference ({key: value} of the speed keys it sets) and a sentence saying which it is and why."""
    fast = load_scenario(path, list(overrides) + ["speed.preset=fast"])
    paper = load_scenario(path, list(overrides) + ["speed.preset=paper"])
    half = {"speed.inertial_number_max": fast["speed"]["inertial_number_max"] / 2,
            "speed.compression_inertial_number_max": fast["speed"]["compression_inertial_number_max"] / 2}
    halved = load_scenario(path, list(overrides) + ["speed.preset=fast"] + [f"{k}={v!r}" for k, v in half.items()])
    n_paper, n_half, n_fast = _steps(paper), _steps(halved), _steps(fast)
    if n_paper >= n_half:
        return {"speed.preset": "paper"}, (f"the scenario's own rates (~{n_paper:.3g} steps; half the inertial "
                                           f"numbers ~{n_half:.3g}; fast ~{n_fast:.3g})")
    return dict({"speed.preset": "fast"}, **half), (f"the fast preset at half its inertial numbers (~{n_half:.3g} "
                                                    f"steps; the scenario's own rates ~{n_paper:.3g}; fast "
                                                    f"~{n_fast:.3g})")


def make_study(path: Path, k: int, overrides: list[str], out: Path | None = None):
    """The study: seed x {fast, reference}, zipped (variant names seed=...,speed=fast|ref)."""
    from demspec.errors import UsageError
    from demspec.runner import sweep
    from demspec.runner.vary import Vary

    if k < 2:
        raise UsageError("--seeds", k, "must be an integer >= 2 (the seed scatter needs two seeds)")
    for o in overrides:
        section, key, _ = parse_override(o)
        if section == "speed" or (section == "" and key == "seed"):
            raise UsageError("--set", o, "verify-speed sets seed and [speed] itself")
    base = load_scenario(path, list(overrides))
    ref, why = reference(path, overrides)
    # zipped keys: every speed key the reference sets; the fast variants give it its fast-preset value
    fast = {key: ("fast" if key == "speed.preset" else base["speed"][key.split(".", 1)[1]]) for key in ref}
    ss = seeds(base["seed"], k)
    varies = [Vary("seed", tuple(s for s in ss for _ in (0, 1)))]
    varies += [Vary(key, tuple(v for _ in ss for v in (fast[key], ref[key]))) for key in ref]
    out = Path(out) if out is not None else Path("runs") / verify_speed_dir(base["name"])
    study = sweep.make_study(Path(path), varies, list(overrides), zipped=True, out=out)
    labels = {v.name: ("fast" if i % 2 == 0 else "reference", ss[i // 2]) for i, v in enumerate(study.variants)}
    return study, labels, why


def _number(summary: dict, metric: str):
    v = summary.get(metric)
    return float(v) if isinstance(v, (int, float)) and math.isfinite(v) else None


def verdict(rows: dict[int, dict[str, dict]], metrics=tuple(HEADLINES)) -> dict:
    """rows: {seed: {"fast": summary, "reference": summary}} -> the verdict (module docstring)."""
    import numpy as np

    table, failing = {}, []
    for m in metrics:
        pairs = [(_number(r["fast"], m), _number(r["reference"], m)) for r in rows.values()]
        missing = [seed for seed, (f, r) in zip(rows, pairs) if (f is None) != (r is None)]
        both = [(f, r) for f, r in pairs if f is not None and r is not None]
        entry = {"fast": [p[0] for p in pairs], "reference": [p[1] for p in pairs], "seeds": list(rows)}
        if missing:
            entry.update(holds=False, why=f"given by one speed only (seeds {missing})")
        elif len(both) < 2:
            entry.update(holds=None, why="fewer than two seeds give it")
        else:
            f, r = np.array(both).T
            d = f - r
            scatter = float(np.std(r, ddof=1))
            tol = max(scatter, FLOOR * abs(float(np.mean(r))))
            entry.update(mean_reference=float(np.mean(r)), paired_difference=float(np.mean(d)),
                         paired_difference_relative=float(np.mean(d) / np.mean(r)) if np.mean(r) else None,
                         seed_scatter=scatter, tolerance=tol, holds=bool(abs(np.mean(d)) <= tol))
            if not entry["holds"]:
                entry["why"] = (f"paired difference {np.mean(d):.4g} exceeds the seed scatter {scatter:.4g} "
                                f"(and {FLOOR:.0%} of the mean)")
        table[m] = entry
        if entry["holds"] is False:
            failing.append(m)
    return {"holds": not failing, "failing": failing, "metrics": table,
            "rule": (f"per metric: |mean paired difference (fast - reference)| <= max(seed scatter of the "
                     f"reference, {FLOOR:.0%} of its mean); a metric one speed gives and the other not fails")}


def run(path: Path, k: int = 3, overrides: list[str] = (), out: Path | None = None, jobs: int | None = None,
        force: bool = False, log=print) -> dict:
    """Run the study (demspec.local.run_variants), write SWEEP_DIR/verdict.json and return it; a failed variant
    leaves its metrics missing (the verdict says which) and is named in "failed"."""
    from demspec import local

    import warnings

    from demspec import postprocess
    from demspec.postprocess.speed_verdict import identity
    from demspec.runner import sweep

    study, labels, why = make_study(path, k, list(overrides), out)
    log(f"verify-speed {study.base['name']}: fast preset against {why}, {k} seeds")
    sweep.check_study_dir(study, force)
    jobs = jobs or min(local.default_jobs(study.base["engine"]["ranks"]), len(study.variants))
    sweep.write_record(study)
    # the sweep machinery runs the stages (shared ones once, from SWEEP_DIR/.stages); the variants are then
    # post-processed for their numbers only (no plots, report or VTK: `demspec post VARIANT` draws them)
    errors = local.run_variants(study.variants, study.store, jobs=jobs, post=False, log=log)
    failed = "; ".join(f"{n}: {e}" for n, e in errors.items() if e) or None
    rows: dict[int, dict] = {}
    for v in study.variants:
        speed, seed = labels[v.name]
        summary = {}
        if not errors[v.name]:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")          # listed in the variant's summary.json
                summary = postprocess.post(v.run_dir, vtk=False, report=False, plots=False)
        rows.setdefault(seed, {})[speed] = summary
    result = verdict(rows)
    result.update(scenario=study.base["name"], scenario_path=str(path), scenario_identity=identity(study.base),
                  set=list(overrides), seeds=list(rows), reference=why,
                  reference_overrides=[o for o in study.variants[1].overrides if o not in overrides],
                  study_dir=str(study.out), failed=failed,
                  written_at=datetime.now(timezone.utc).isoformat(timespec="seconds"))
    (study.out / VERDICT).write_text(json.dumps(result, indent=2) + "\n")
    return result


def format_verdict(v: dict) -> str:
    def num(x):
        return "—" if x is None else f"{x:.4g}"

    lines = [f"verify-speed {v['scenario']}: fast preset against {v['reference']}, seeds "
             f"{', '.join(map(str, v['seeds']))}",
             f"  {'metric':<20} {'reference (mean)':>16} {'fast - ref':>12} {'relative':>9} {'seed scatter':>13}  verdict"]
    for m, e in v["metrics"].items():
        rel = e.get("paired_difference_relative")
        state = {True: "holds", False: "DOES NOT HOLD", None: "not measured"}[e["holds"]]
        lines.append(f"  {m:<20} {num(e.get('mean_reference')):>16} {num(e.get('paired_difference')):>12} "
                     f"{('—' if rel is None else f'{rel:+.2%}'):>9} {num(e.get('seed_scatter')):>13}  {state}"
                     + (f" ({e['why']})" if e.get("why") else ""))
    lines.append(f"  verdict: the fast preset {'holds' if v['holds'] else 'does NOT hold'} for this scenario"
                 + ("" if v["holds"] else f" ({', '.join(v['failing'])})"))
    if v.get("failed"):
        lines.append(f"  failed variants: {v['failed']}")
    lines.append(f"  written to {Path(v['study_dir']) / VERDICT}")
    return "\n".join(lines)
