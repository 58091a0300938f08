"""`demspec calibrate` with N keys, M <= N targets, K seeds: the question, its validation, the evaluations and the
answer. The numerics are demspec.solver's (no engine there); the files beside the answer demspec.calibration_report's.

A target names its test: `--target METRIC=VALUE` is measured by the scenario's own test (test.kind), `--target
KIND:METRIC=VALUE` by the test KIND (demspec.pipeline.TEST_KINDS), e.g. `direct_tension:strength_Pa=2e6` beside
`strength_Pa=20e6` of the uniaxial compression. An evaluation point is the N key values; it runs K packing seeds of
every test its targets name, as the variants `DIR/<key=value,...>[,seed=S][,test=KIND]/` of one call of
demspec.local.run_variants: the stages the tests share (compaction, fragmentation, stabilisation: the test kind is
not part of their identity) run once per point and seed, from the stage store DIR/.stages (or --stage-store), and
the points of one iteration run in parallel (--jobs). A rerun of the same question takes every evaluation from the
store. A metric is the mean of its K seeds with the standard error s / sqrt(K). The search uses the seeds
`seed, next primes...` (K of them); the verification runs the answer on the K primes after those.

Sits on top (it runs variants through demspec.local, which post-processes them).
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from demspec.errors import ScenarioError, StudyError, UsageError
from demspec.generator.scenario import load_scenario, scenario_hash
from demspec.layout import CALIBRATION_JSON, scenario_path, summary_path
from demspec.pipeline import (FAILURE_METRICS, SPECIMEN_STAGES, STAGE, TEST_KINDS, metric_stage, stages_for,
                              test_kind, upstream_closure)
from demspec.runner.vary import check_target, value_text, variant_name

TARGET_FORMS = "METRIC=VALUE (the scenario's own test) or KIND:METRIC=VALUE (KIND: " + ", ".join(TEST_KINDS) + ")"


@dataclass(frozen=True)
class Target:
    kind: str | None                # the test kind named (None: the scenario's own)
    metric: str
    value: float
    text: str                       # as given (messages)

    @property
    def label(self) -> str:
        """The metric as the target named it (METRIC, or KIND:METRIC)."""
        return self.text.partition("=")[0].strip()


def parse_target(text: str) -> Target:
    """'[KIND:]METRIC=VALUE' -> Target (the metric and the kind are checked against the scenario by `plan`)."""
    name, sep, value = str(text).partition("=")
    kind, colon, metric = name.strip().rpartition(":")
    metric, kind = metric.strip(), kind.strip() or None
    if not sep or not metric or (colon and not kind):
        raise UsageError("--target", text, f"is written {TARGET_FORMS}")
    if kind is not None and kind not in TEST_KINDS:
        raise UsageError("--target", text, f"test kind {kind!r} is not one of " + ", ".join(TEST_KINDS))
    if metric not in STAGE_METRICS:
        raise UsageError("--target", text, "METRIC must be a scalar metric of summary.json: "
                         + ", ".join(sorted(STAGE_METRICS)))
    try:
        number = float(value)
    except ValueError:
        raise UsageError("--target", text, f"VALUE {value.strip()!r} is not a number; written {TARGET_FORMS}") from None
    if not math.isfinite(number):
        raise UsageError("--target", text, "VALUE must be finite")
    return Target(kind, metric, check_target(metric, number, "--target", text), str(text))


STAGE_METRICS = {m for s in STAGE.values() for m in s.metrics}


@dataclass
class Plan:
    """A validated question: the base scenario, the tests to run at each point and the stages they need."""
    base: dict
    keys: list                      # [(key, lo, hi)]
    targets: list                   # [Target] with .kind resolved (own kind where none was named)
    kinds: list                     # the test kinds run at each point, in order
    source: list                    # per target: the kind whose summary gives it
    stages: tuple                   # the stages run (their upstream closure)
    own: str                        # the scenario's own test kind


def _kind_overrides(kind: str, own: str) -> list[str]:
    return [] if kind == own else [f"test.kind={value_text(kind)}"]


def plan(scenario_path_: Path, keys: list, targets: list, base_overrides=()) -> Plan:
    """Validate the question before anything is written (UsageError / ScenarioError: one line, exit 2): M <= N,
    no key twice, no target twice, every target's test accepted by the scenario's engine and producing the metric,
    every corner of the box a valid scenario of every test run."""
    targets = [t if isinstance(t, Target) else parse_target(t) for t in targets]
    names = [k for k, _, _ in keys]
    if not keys or not targets:
        raise UsageError("--target" if keys else "--vary", "", "give at least one --vary KEY=LO:HI and one --target")
    for key in names:
        if names.count(key) > 1:
            raise UsageError("--vary", key, "is given twice: one interval per key")
        if key == "seed":
            raise UsageError("--vary", key, "the packing seeds are --seeds K (every point runs K seeds)")
        if any(o.partition("=")[0].strip() == key for o in base_overrides):
            raise UsageError("--vary", key, "is also given with --set: vary it or set it, not both")
    if len(targets) > len(keys):
        raise UsageError("--target", ", ".join(t.text for t in targets),
                         f"{len(targets)} targets need at least as many --vary keys (got {len(keys)})")
    base = load_scenario(scenario_path_, list(base_overrides))
    own = test_kind(base).name
    resolved, kinds, source, needed = [], [], [], set()
    scenarios = {}
    for t in targets:
        kind = t.kind or own
        if kind not in scenarios:
            try:
                scenarios[kind] = load_scenario(scenario_path_, list(base_overrides) + _kind_overrides(kind, own))
            except ScenarioError as err:
                raise UsageError("--target", t.text, f"the test {kind} cannot run with this scenario ({err})") from None
        s = scenarios[kind]
        given = {m for st in stages_for(s) for m in STAGE[st].metrics}
        if t.metric not in given:
            raise UsageError("--target", t.text, f"{t.metric} is produced by no stage of the {kind} test (its "
                             f"stages {', '.join(stages_for(s))} give {', '.join(sorted(given))})")
        if t.metric in FAILURE_METRICS and s["fragmentation"]["breakage"] != "strength":
            try:
                load_scenario(scenario_path_, list(base_overrides) + _kind_overrides(kind, own)
                              + ["fragmentation.breakage=\"strength\""])
            except ScenarioError as err:
                raise UsageError("--target", t.text, f"{t.metric} needs bonds that break (fragmentation.breakage "
                                 f"= 'strength'), which this scenario refuses: {err}") from None
            raise UsageError("--target", t.text, f"{t.metric} needs bonds that break: --set "
                             "fragmentation.breakage=strength")
        stage = metric_stage(t.metric, s)
        needed.add(stage)
        resolved.append(Target(kind, t.metric, t.value, t.text))
        if stage not in SPECIMEN_STAGES and kind not in kinds:
            kinds.append(kind)
    labels = [(t.kind, t.metric) for t in resolved]
    for t, lab in zip(resolved, labels):
        if labels.count(lab) > 1:
            raise UsageError("--target", t.text, "is given twice: one target per metric and test")
    kinds = kinds or [own]
    for t in resolved:                      # a specimen metric comes from the first test run at the point
        source.append(t.kind if t.kind in kinds else kinds[0])
    for kind in kinds:                      # every corner of the box, in every test
        scenarios.setdefault(kind, load_scenario(scenario_path_, list(base_overrides) + _kind_overrides(kind, own)))
        for corner in range(2 ** len(keys)):
            values = [(hi if corner >> i & 1 else lo) for i, (_, lo, hi) in enumerate(keys)]
            load_scenario(scenario_path_, list(base_overrides) + _kind_overrides(kind, own)
                          + [f"{k}={value_text(float(v))}" for k, v in zip(names, values)])
    return Plan(base, list(keys), resolved, kinds, source, upstream_closure(needed), own)


def question(p: Plan, tol: float, base_overrides, seeds: list) -> dict:
    """What a multi-target calibration asks (check_same_question compares it with the DIR's calibration.json)."""
    return {"key": [k for k, _, _ in p.keys], "interval": [[float(lo), float(hi)] for _, lo, hi in p.keys],
            "metric": [t.label for t in p.targets], "target": [float(t.value) for t in p.targets],
            "tol": float(tol), "set": list(base_overrides), "base_scenario_sha256": scenario_hash(p.base),
            "seeds": list(seeds)}


def plan_text(scenario_path_: Path, keys: list, targets: list, base_overrides=(), n_seeds: int = 1,
              budget: int | None = None, verify: bool = True) -> str:
    """What `demspec calibrate --dry-run` prints: the validated question and the most runs it can take."""
    from demspec.verify_speed import seeds as next_seeds

    p = plan(Path(scenario_path_), keys, targets, base_overrides)
    budget = default_budget(len(keys)) if budget is None else budget
    all_seeds = next_seeds(p.base["seed"], 2 * n_seeds)
    runs = (budget + (1 if verify else 0)) * n_seeds * len(p.kinds)
    lines = [f"calibrate {p.base['name']}: {len(keys)} key(s), {len(p.targets)} target(s) (nothing run)"]
    lines += [f"  --vary {k} in [{lo:g}, {hi:g}]" for k, lo, hi in keys]
    lines += [f"  --target {t.label} = {t.value:g}  (test {t.kind}, from the {s} summary)"
              for t, s in zip(p.targets, p.source)]
    lines += [f"  tests at each point: {', '.join(p.kinds)}; stages: {', '.join(p.stages)} (shared stages once)",
              f"  seeds: search {', '.join(map(str, all_seeds[:n_seeds]))}"
              + (f"; verification {', '.join(map(str, all_seeds[n_seeds:]))}" if verify else ""),
              f"  budget: {budget} evaluation points, at most {runs} specimen runs"]
    return "\n".join(lines)


def as_run(x: float) -> float:
    """A key value as named and run (8 significant digits)."""
    return float(f"{x:.8g}")


class Evaluator:
    """Runs evaluation points (every seed and test of each) through demspec.local.run_variants; keeps the rows of
    calibration.csv."""

    def __init__(self, scenario_path_: Path, p: Plan, base_overrides, out: Path, store: Path, jobs: int,
                 log: Callable[[str], None]):
        self.path, self.p, self.overrides, self.out, self.store = scenario_path_, p, list(base_overrides), out, store
        self.jobs, self.log = jobs, log
        self.names = [k for k, _, _ in p.keys]
        self.rows: list[dict] = []
        self.runs = 0                                    # specimen runs (variants) asked for

    def variant(self, xs, seed: int, kind: str):
        from demspec.runner.sweep import Variant

        values = dict(zip(self.names, xs))
        overrides = self.overrides + [f"{k}={value_text(v)}" for k, v in values.items()] + [f"seed={seed}"] \
            + _kind_overrides(kind, self.p.own)
        name = variant_name(values) + (f",seed={seed}" if seed != self.p.base["seed"] else "") \
            + (f",test={kind}" if kind != self.p.own else "")
        return Variant(name, values, overrides, load_scenario(self.path, overrides), self.out / name)

    def run(self, points: list, seeds: list, phase: str) -> list[dict]:
        """Each point's means, standard errors, per-seed values and run directories (one row each)."""
        from demspec.local import run_variants

        points = [tuple(as_run(x) for x in xs) for xs in points]
        variants = {(i, s, k): self.variant(xs, s, k) for i, xs in enumerate(points) for s in seeds
                    for k in self.p.kinds}
        start = time.monotonic()
        errors = run_variants(list(variants.values()), self.store, stages=self.p.stages, jobs=self.jobs,
                              report=False, log=self.log)
        self.runs += len(variants)
        wall = (time.monotonic() - start) / max(1, len(points))
        rows = []
        for i, xs in enumerate(points):
            per_seed = np.full((len(seeds), len(self.p.targets)), np.nan)
            problems = []
            for a, s in enumerate(seeds):
                failed = [f"{variants[(i, s, k)].name}: {errors[variants[(i, s, k)].name]}" for k in self.p.kinds
                          if errors[variants[(i, s, k)].name]]
                if failed:                      # a point that failed: no metrics, the search goes on without it
                    problems += failed
                    continue
                summaries = {k: json.loads(summary_path(variants[(i, s, k)].run_dir).read_text())
                             for k in self.p.kinds}
                for j, (t, src) in enumerate(zip(self.p.targets, self.p.source)):
                    value = summaries[src].get(t.metric)
                    if not isinstance(value, (int, float)) or not math.isfinite(value):
                        problems.append(f"{t.metric} missing from {summary_path(variants[(i, s, src)].run_dir)} "
                                        f"(got {value!r})")
                        continue
                    per_seed[a, j] = value
            from demspec.solver import standard_error_rows

            if problems:                        # the point counts in the budget but has no metrics
                per_seed[:] = np.nan
                self.log(f"calibrate: the evaluation at {', '.join(f'{k} = {x:g}' for k, x in zip(self.names, xs))} "
                         f"gives no metrics: {'; '.join(problems)}")
            mean, stderr = standard_error_rows(per_seed)
            row = {"evaluation": len(self.rows) + 1, "phase": phase, **dict(zip(self.names, xs))}
            for j, t in enumerate(self.p.targets):
                row[t.label] = mean[j]
                row[f"{t.label}_stderr"] = stderr[j]
                row[f"{t.label}_seeds"] = ";".join(f"{v:.10g}" for v in per_seed[:, j])
                row[f"relative_error_{t.label}"] = (mean[j] - t.value) / abs(t.value)
            row.update({"seeds": ";".join(map(str, seeds)), "error": "; ".join(problems),
                        "run_dir": variants[(i, seeds[0], self.p.kinds[0])].name,
                        "wall_time_s": round(wall, 3)})
            row["_mean"], row["_stderr"], row["_values"] = mean, stderr, per_seed
            rows.append(row)
            self.rows.append(row)
            self.log(f"calibrate: evaluation {row['evaluation']} ({phase}): "
                     + ", ".join(f"{k} = {x:g}" for k, x in zip(self.names, xs)) + " -> "
                     + ", ".join(f"{t.label} = {m:.6g} (target {t.value:g}, {100 * (m - t.value) / abs(t.value):+.2f} %)"
                                 for t, m in zip(self.p.targets, mean)))
        return rows


def default_budget(n_keys: int) -> int:
    """Evaluation points when --budget is not given: the design (2N + 1), about 4N steps and the answer."""
    return 6 * n_keys + 4


def calibrate_multi(scenario_path_: Path, keys: list, targets: list, tol: float = 0.02, out: Path | None = None,
                    base_overrides=(), budget: int | None = None, n_seeds: int = 1, jobs: int | None = None,
                    verify: bool = True, stage_store: Path | None = None, force: bool = False,
                    log: Callable[[str], None] = print) -> dict:
    """N keys, M <= N targets, K seeds (module docstring); returns the record written to DIR/calibration.json."""
    from demspec import solver
    from demspec.calibration import check_same_question
    from demspec.calibration_report import write_outputs
    from demspec.layout import STORE
    from demspec.local import default_jobs
    from demspec.verify_speed import seeds as next_seeds

    if not (0 < tol < 1):
        raise UsageError("--tol", tol, "must be in (0, 1) (relative to the target)")
    if not isinstance(n_seeds, int) or isinstance(n_seeds, bool) or n_seeds < 1:
        raise UsageError("--seeds", n_seeds, "must be an integer >= 1 (packing seeds per evaluation point)")
    p = plan(Path(scenario_path_), keys, targets, base_overrides)
    budget = default_budget(len(keys)) if budget is None else budget
    if not isinstance(budget, int) or isinstance(budget, bool) or budget < 2 * len(keys) + 2:
        raise UsageError("--budget", budget, f"must be an integer >= {2 * len(keys) + 2} (the design of 2N + 1 "
                         "points and the answer)")
    if jobs is not None and (not isinstance(jobs, int) or jobs < 1):
        raise UsageError("--jobs", jobs, "must be an integer >= 1")
    out = Path(out) if out is not None else Path("runs") / f"{p.base['name']}-calibrate"
    if scenario_path(out).is_file():
        raise UsageError("-o", str(out), "is a run directory, not a calibration directory; -o another directory")
    all_seeds = next_seeds(p.base["seed"], 2 * n_seeds)
    search, fresh = all_seeds[:n_seeds], all_seeds[n_seeds:]
    asked = question(p, tol, base_overrides, search)
    check_same_question(out, asked, force)
    out.mkdir(parents=True, exist_ok=True)
    store = Path(stage_store) if stage_store is not None else out / STORE
    jobs = jobs or default_jobs(p.base["engine"]["ranks"])
    batch = max(1, jobs // (n_seeds * len(p.kinds)))
    ev = Evaluator(Path(scenario_path_), p, base_overrides, out, store, jobs, log)
    ev.tol = tol                                        # the warnings of result_fields compare the scatter with it
    problem = solver.Problem([lo for _, lo, _ in keys], [hi for _, _, hi in keys], [t.value for t in p.targets], tol)
    start = time.monotonic()
    head = {"kind": "calibration", "method": "least-squares response surface (demspec.solver)",
            "scenario_path": str(scenario_path_), "scenario_name": p.base["name"], **asked,
            "test": [t.kind for t in p.targets], "tests_run": list(p.kinds), "stages_run": list(p.stages),
            "budget": budget, "verification_seeds": fresh if verify else []}
    log(f"calibrate {out}: {len(keys)} key(s), {len(p.targets)} target(s) ({', '.join(p.kinds)}), {n_seeds} "
        f"seed(s) per point, a budget of {budget} points, {jobs} variant stage(s) at a time")

    def evaluate(xs, phase):
        rows = ev.run(xs, search, phase)
        write_outputs(out, head, ev.rows, None)
        return [(r["_mean"], r["_stderr"]) for r in rows]

    try:
        outcome = solver.solve(problem, evaluate, budget=budget, batch=batch, log=log)
    except solver.NoMetrics as err:
        first = next((r["error"] for r in ev.rows if r["error"]), "")
        raise StudyError(f"calibrate: {err}; the first: {first}") from None
    answer_row = ev.rows[outcome.answer]
    value = [answer_row[k] for k in ev.names]
    verification = None
    if verify:
        v = ev.run([value], fresh, "verification")[0]
        ev.rows.pop()                                   # not a search evaluation
        verification = {"seeds": fresh, "mean": [float(x) for x in v["_mean"]],
                        "stderr": [None if not math.isfinite(x) else float(x) for x in v["_stderr"]],
                        "values": v["_values"].T.tolist(),
                        "relative_error": [v[f"relative_error_{t.label}"] for t in p.targets],
                        "within": [bool(abs(v[f"relative_error_{t.label}"]) <= tol) for t in p.targets],
                        "run_dir": str(out / v["run_dir"])}
    record = dict(head, **result_fields(p, outcome, answer_row, ev, out), verification=verification,
                  runs=ev.runs, wall_time_s=round(time.monotonic() - start, 3))
    write_outputs(out, record, ev.rows, outcome)
    return record


def result_fields(p: Plan, outcome, answer_row: dict, ev: Evaluator, out: Path) -> dict:
    """The answer's part of calibration.json."""
    names = ev.names
    bound = [{"key": names[k], "bound": side, "value": float(p.keys[k][1 if side == "lower" else 2])}
             for k, side in outcome.at_bound]
    reason = outcome.reason
    if bound:
        reason = ("unreachable inside the bounds: " + ", ".join(f"{b['key']} at its {b['bound']} bound "
                                                                f"{b['value']:g}" for b in bound)
                  + "; the least-squares compromise")
    elif not outcome.converged and "budget" not in reason:
        reason = f"the targets conflict ({reason}); the least-squares compromise"
    unc = outcome.uncertainty
    noisy = []
    for t in p.targets:      # the seed scatter of a point's mean, relative, pooled over the evaluations
        rel = [r[f"{t.label}_stderr"] / abs(r[t.label]) for r in ev.rows
               if math.isfinite(r[f"{t.label}_stderr"]) and r[t.label]]
        scatter = math.sqrt(sum(x * x for x in rel) / len(rel)) if rel else None
        if scatter is not None and scatter > ev.tol / 2:
            noisy.append(f"the seed scatter of {t.label} (standard error {100 * scatter:.2g} % of a point's mean) "
                         f"is comparable to the tolerance: more --seeds or a larger --tol")
    return {"warnings": noisy, "value": [float(answer_row[k]) for k in names],
            "uncertainty": None if unc is None else [float(u) for u in unc],
            "uncertainty_note": "standard uncertainty (k = 1) from the seed scatter: Cov(x) = J^+ Cov(y) J^+T",
            "achieved": [float(x) for x in answer_row["_mean"]],
            "achieved_stderr": [None if not math.isfinite(x) else float(x) for x in answer_row["_stderr"]],
            "relative_error": [answer_row[f"relative_error_{t.label}"] for t in p.targets],
            "evaluations": len(ev.rows), "converged": bool(outcome.converged), "reason": reason,
            "at_bound": bound,
            "sensitivities": {"metrics": [t.label for t in p.targets], "keys": names,
                              "derivative": outcome.jacobian.tolist(), "elasticity": outcome.elasticity.tolist()},
            "run_dir": str(out / answer_row["run_dir"])}
