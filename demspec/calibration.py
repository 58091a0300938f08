"""`demspec calibrate`: solve METRIC(KEY) = TARGET with scipy.optimize.brentq, every evaluation a variant run.

Every evaluation is a variant in DIR/ sharing DIR/.stages/ (or the --stage-store given), and only the stages the
metric needs are run (Z_after_bonding: compaction and fragmentation; demspec.pipeline.METRIC_STAGE). Two targets from
two keys: block Gauss-Seidel of brentq solves (calibrate_keys). DIR/calibration.csv holds each evaluation,
DIR/calibration.json the answer. A directory holds one calibration: another question into a DIR that holds an answer
is refused (`check_same_question`; --force replaces it), so an earlier answer is never overwritten by another one.
Sits on top (it runs variants through demspec.local, which post-processes them).
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Callable

import numpy as np

from demspec.errors import DemspecError, StudyError, UsageError
from demspec.generator.scenario import scenario_hash
from demspec.layout import CALIBRATION_CSV, CALIBRATION_JSON, STORE, summary_path
from demspec.local import run_variants
from demspec.pipeline import METRIC_STAGE, last_stage, stages_for
from demspec.runner.sweep import check_study_dir, make_study
from demspec.runner.vary import Vary, rounded


class _Converged(Exception):
    """Raised inside the objective to stop brentq as soon as every metric is within the tolerance."""


class _Exhausted(Exception):
    """Raised inside the objective when the evaluation budget is spent."""


class _Solved(Exception):
    """Raised inside a one-key solve when that key's target is met (the other targets not yet)."""


class Calibration:
    """One calibration: its keys and intervals, targets, tolerance, budget, the evaluations so far (a cache by the
    values as run) and the files it writes."""

    def __init__(self, scenario_path: Path, keys, targets, tol: float, out: Path, base_overrides, base: dict,
                 max_evaluations: int, log: Callable[[str], None], store: Path | None = None):
        self.scenario_path, self.keys, self.tol, self.out = scenario_path, keys, tol, out
        self.store = Path(store) if store is not None else out / STORE
        self.base_overrides, self.base, self.max_evaluations, self.log = list(base_overrides), base, max_evaluations, log
        self.names = [k for k, _, _ in keys]
        self.metrics = [m for m, _ in targets]
        self.goals = [v for _, v in targets]
        self.one = len(keys) == 1
        own = stages_for(base)                      # the base scenario's test kind's stages
        self.stages = own[:own.index(last_stage(self.metrics, base)) + 1]
        self.evaluations: list[dict] = []
        self.cache: dict[tuple, tuple] = {}

    def errors_of(self, achieved) -> list[float]:
        return [(a - g) / abs(g) for a, g in zip(achieved, self.goals)]

    def within(self, achieved) -> bool:
        return all(abs(e) <= self.tol for e in self.errors_of(achieved))

    def write_outputs(self, extra: dict | None = None) -> dict:
        import pandas as pd

        pd.DataFrame(self.evaluations).to_csv(self.out / CALIBRATION_CSV, index=False, float_format="%.10g")
        fields = {"key": self.names, "interval": [[lo, hi] for _, lo, hi in self.keys], "metric": self.metrics,
                  "target": self.goals}
        if self.one:
            fields = {k: v[0] for k, v in fields.items()}
        record = {"kind": "calibration", "scenario_path": str(self.scenario_path), "scenario_name": self.base["name"],
                  "base_scenario_sha256": scenario_hash(self.base), "set": list(self.base_overrides), **fields,
                  "tol": self.tol, "stages_run": list(self.stages), "evaluations": len(self.evaluations),
                  **(extra or {})}
        (self.out / CALIBRATION_JSON).write_text(json.dumps(record, indent=2) + "\n")
        return record

    def run_point(self, xs) -> tuple:
        """The metrics at the key values xs (one variant run, or the cache)."""
        xs = tuple(float(f"{x:.8g}") for x in xs)          # the values as named and run (8 significant digits)
        if xs in self.cache:
            return self.cache[xs]
        if len(self.evaluations) >= self.max_evaluations:
            raise _Exhausted()
        v = make_study(self.scenario_path, [Vary(k, (x,)) for k, x in zip(self.names, xs)], self.base_overrides,
                       out=self.out).variants[0]
        start = time.monotonic()
        failed = run_variants([v], self.store, stages=self.stages, jobs=1, report=False, log=self.log)[v.name]
        where = ", ".join(f"{k} = {x:g}" for k, x in zip(self.names, xs))
        if failed:
            raise StudyError(f"calibrate: the evaluation at {where} failed: {failed}")
        summary = json.loads(summary_path(v.run_dir).read_text())
        achieved = tuple(summary.get(m) for m in self.metrics)
        for m, a in zip(self.metrics, achieved):
            if not isinstance(a, (int, float)) or not math.isfinite(a):
                raise StudyError(f"calibrate: {m} is missing from {summary_path(v.run_dir)} (got {a!r})")
        row = {"evaluation": len(self.evaluations) + 1, **dict(zip(self.names, xs)), **dict(zip(self.metrics, achieved))}
        row.update({f"target_{m}" if not self.one else "target": g for m, g in zip(self.metrics, self.goals)})
        row.update({f"relative_error_{m}" if not self.one else "relative_error": e
                    for m, e in zip(self.metrics, self.errors_of(achieved))})
        row.update({"run_dir": v.name, "wall_time_s": round(time.monotonic() - start, 3)})
        self.evaluations.append(row)
        self.write_outputs()
        self.log(f"calibrate: evaluation {len(self.evaluations)}: {where} -> "
                 + ", ".join(f"{m} = {a:.6g} (target {g:g}, {100 * e:+.2f} %)"
                             for m, a, g, e in zip(self.metrics, achieved, self.goals, self.errors_of(achieved))))
        self.cache[xs] = achieved
        return achieved

    def objective(self, i: int, xs: list, x: float) -> float:
        """metric_i - target_i with key i at x and the other keys at xs; stops brentq when the targets are met."""
        point = list(xs)
        point[i] = x
        achieved = self.run_point(point)
        if self.within(achieved):
            raise _Converged(point)
        if abs(self.errors_of(achieved)[i]) <= self.tol:
            raise _Solved(x)
        return achieved[i] - self.goals[i]

    def solve_one(self, i: int, xs: list) -> float:
        """brentq for key i's own target, the other keys fixed at xs."""
        from scipy.optimize import brentq

        _, lo, hi = self.keys[i]
        f_lo, f_hi = self.objective(i, xs, lo), self.objective(i, xs, hi)
        if f_lo * f_hi > 0:
            fixed = "".join(f" with {k} = {x:g}" for j, (k, x) in enumerate(zip(self.names, xs)) if j != i)
            self.write_outputs({"value": None, "achieved": None, "converged": False,
                                "reason": "interval does not bracket the target"})
            name, metric, goal = self.names[i], self.metrics[i], self.goals[i]
            raise StudyError(f"calibrate: [{lo:g}, {hi:g}] does not bracket {metric} = {goal:g}{fixed}: "
                             f"{metric}({name} = {lo:g}) = {f_lo + goal:.6g}, "
                             f"{metric}({name} = {hi:g}) = {f_hi + goal:.6g}; widen --vary {name}=LO:HI")
        try:
            return brentq(lambda x: self.objective(i, xs, x), lo, hi, xtol=1e-9 * (hi - lo),
                          rtol=4 * np.finfo(float).eps, maxiter=self.max_evaluations)
        except _Solved as solved:
            return solved.args[0]

    def solve(self, max_rounds: int) -> dict:
        xs = [(lo + hi) / 2 for _, lo, hi in self.keys]
        converged = False
        try:
            for _ in range(1 if self.one else max_rounds):
                for i in range(len(self.keys)):
                    xs[i] = self.solve_one(i, xs)
                if self.within(self.run_point(xs)):
                    raise _Converged(xs)
        except _Converged as hit:
            xs, converged = list(hit.args[0]), True
        except DemspecError:                    # no bracket, a failed evaluation (DemspecError is a RuntimeError)
            raise
        except (_Exhausted, RuntimeError):      # budget spent / brentq's own maxiter: the best evaluation is reported
            pass
        if not self.evaluations:
            raise StudyError("calibrate: no evaluation ran")
        if converged:
            key_of = tuple(float(f"{x:.8g}") for x in xs)
            best = next(e for e in self.evaluations if tuple(e[k] for k in self.names) == key_of)
        else:
            best = min(self.evaluations,
                       key=lambda e: max(abs(x) for x in self.errors_of([e[m] for m in self.metrics])))
        achieved = [best[m] for m in self.metrics]
        result = {"value": [best[k] for k in self.names], "achieved": achieved,
                  "relative_error": self.errors_of(achieved)}
        if self.one:
            result = {k: v[0] for k, v in result.items()}
        return self.write_outputs({**result, "converged": converged, "run_dir": str(self.out / best["run_dir"])})


def calibrate(scenario_path: Path, key: str, lo: float, hi: float, metric: str, target: float, tol: float = 0.02,
              out: Path | None = None, base_overrides: list[str] = (), max_evaluations: int = 12,
              log: Callable[[str], None] = print) -> dict:
    """Solve metric(key) = target on [lo, hi] with scipy.optimize.brentq, every evaluation a variant run.

    Stops as soon as |metric - target| <= tol |target|. Writes DIR/calibration.csv (each evaluation) and
    DIR/calibration.json (key, value, metric, target, achieved, evaluations, converged, ...). Raises StudyError when
    [lo, hi] does not bracket the target (naming both end values).
    """
    return calibrate_keys(scenario_path, [(key, lo, hi)], [(metric, target)], tol, out, base_overrides,
                          max_evaluations, log)


def question(keys, targets, tol: float, base: dict, base_overrides) -> dict:
    """What a calibration asks, as calibration.json records it (one key: scalars): two calibrations with the same
    question may share a directory (a rerun resumes it), others may not."""
    fields = {"key": [k for k, _, _ in keys], "interval": [[float(lo), float(hi)] for _, lo, hi in keys],
              "metric": [m for m, _ in targets], "target": [float(v) for _, v in targets]}
    if len(keys) == 1:
        fields = {k: v[0] for k, v in fields.items()}
    return {**fields, "tol": float(tol), "set": list(base_overrides), "base_scenario_sha256": scenario_hash(base)}


def check_same_question(out: Path, asked: dict, force: bool = False) -> None:
    """Refuse (UsageError, exit 2) a DIR whose calibration.json records another question, unless force."""
    path = Path(out) / CALIBRATION_JSON
    if force or not path.is_file():
        return
    try:
        recorded = json.loads(path.read_text())
    except (OSError, ValueError):
        raise UsageError("-o", str(out), f"holds a {CALIBRATION_JSON} that cannot be read; -o another directory or "
                                         "--force to replace it") from None
    differ = [k for k in asked if recorded.get(k) != asked[k]]
    if differ:
        was = ", ".join(f"{k} = {json.dumps(recorded.get(k))}" for k in differ)
        raise UsageError("-o", str(out), f"holds another calibration ({was}; its answer is kept): -o another "
                                         "directory (--stage-store " + f"{Path(out) / STORE} reuses its evaluations) "
                                         "or --force to replace it")


def calibrate_keys(scenario_path: Path, keys: list[tuple[str, float, float]], targets: list[tuple[str, float]],
                   tol: float = 0.02, out: Path | None = None, base_overrides: list[str] = (),
                   max_evaluations: int = 12, log: Callable[[str], None] = print, max_rounds: int = 4,
                   stage_store: Path | None = None, force: bool = False) -> dict:
    """One target per key (the i-th target is met by the i-th key), one or two of them.

    One key: brentq on [lo, hi]. Two keys (e.g. E from material.youngs_modulus and nu from
    fragmentation.overlap_factor_alpha): block Gauss-Seidel: from the middle of both intervals, each key in turn is
    solved for its own target by brentq with the other key fixed, until every target is within tol (at most
    max_rounds rounds); this converges when each metric depends mostly on its own key. The record holds lists
    (keys, values, metrics, targets, achieved) for two keys, scalars for one.
    """
    if not (0 < tol < 1):
        raise UsageError("--tol", tol, "must be in (0, 1) (relative to the target)")
    if len(keys) != len(targets) or len(keys) not in (1, 2):
        raise UsageError("--target", ", ".join(m for m, _ in targets),
                         f"give one --target per --vary KEY=LO:HI (one or two of each; got {len(keys)} --vary)")
    if len({k for k, _, _ in keys}) != len(keys) or len({m for m, _ in targets}) != len(targets):
        raise UsageError("--vary", ", ".join(k for k, _, _ in keys), "two different keys and two different metrics")
    for metric, _ in targets:
        if metric not in METRIC_STAGE:
            raise UsageError("--target", metric, "must be among " + ", ".join(sorted(METRIC_STAGE)))
    # validate every corner of the intervals before anything is written
    corners = make_study(scenario_path, [Vary(k, (rounded(lo), rounded(hi))) for k, lo, hi in keys], base_overrides,
                         out=out)
    out = Path(out) if out is not None else Path("runs") / f"{corners.base['name']}-calibrate"
    corners.out = out
    check_study_dir(corners, force)
    check_same_question(out, question(keys, targets, tol, corners.base, base_overrides), force)
    out.mkdir(parents=True, exist_ok=True)
    return Calibration(scenario_path, keys, targets, tol, out, base_overrides, corners.base, max_evaluations,
                       log, store=stage_store).solve(max_rounds)


def calibration_answer(record: dict) -> str:
    """What `demspec calibrate` prints: the answer is the last line (a least-squares record: the sensitivity table
    and the verification before it, demspec.calibration_report.answer_lines)."""
    if str(record.get("method", "")).startswith("least-squares"):
        from demspec.calibration_report import answer_lines

        return "\n".join(answer_lines(record))
    if record.get("value") is None:
        return f"calibrate: no answer for {record['metric']} = {record['target']}"
    as_list = (lambda v: v if isinstance(v, list) else [v])
    keys, values, metrics = as_list(record["key"]), as_list(record["value"]), as_list(record["metric"])
    targets, achieved, errors = as_list(record["target"]), as_list(record["achieved"]), as_list(record["relative_error"])
    head = (", ".join(f"{k} = {v:.8g}" for k, v in zip(keys, values)) + "  ("
            + ", ".join(f"{m} = {a:.6g}, target {t:g}, {100 * e:+.2f} %"
                        for m, a, t, e in zip(metrics, achieved, targets, errors))
            + f"; {record['evaluations']} evaluations")
    if record["converged"]:
        return head + f", within {100 * record['tol']:g} %)"
    return head + f"; NOT within {100 * record['tol']:g} %: the best evaluation)"
