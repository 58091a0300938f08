"""Studies: `demspec sweep` (variants of one scenario) and `demspec calibrate` (solve METRIC(KEY) = VALUE).

    SWEEP_DIR/sweep.json            the study: base scenario, --set, --vary, zip, the variants and their overrides
    SWEEP_DIR/<key=value,...>/      one complete run directory per variant (its resolved scenario.toml, stages, post)
    SWEEP_DIR/.stages/              the shared stage store: a finished stage is kept once per identity and reused by
                                    every variant whose stage has the same identity (what the stage's engine reads)
    SWEEP_DIR/sweep.csv, plots/, report.md, report.html      (postprocess/study.py)

Variants run stage by stage ("waves"): for each stage the variants that still need it are grouped by the stage's
identity; one variant per group runs it (up to --jobs groups at a time, in separate processes), then the others of
its group take it from the store. An alpha sweep therefore runs one compaction; a compression-speed sweep one
compaction, one fragmentation and one stabilisation. A killed sweep resumes where it stopped (completed stages are
kept by their markers); an unchanged rerun runs nothing.

Calibration (`calibrate`) evaluates the metric with scipy.optimize.brentq over [LO, HI]; every evaluation is a
variant in DIR/ sharing DIR/.stages/, and only the stages the metric needs are run (Z_after_bonding: compaction and
fragmentation). Two targets from two keys: block Gauss-Seidel of brentq solves (calibrate_keys).

On Slurm (submit_sweep): one job array per stage, task i = variant i, chained aftercorr; shared stages run once
through the store entry's lock (the other tasks wait and link).
"""
from __future__ import annotations

import itertools
import json
import math
import os
import re
import shutil
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any, Callable

import numpy as np

from demspec.generator.scenario import ScenarioError, dumps_scenario, load_scenario, parse_override, read_toml, \
    scenario_hash
from demspec.layout import STORE, SWEEP_RECORD  # noqa: F401  (postprocess reads them from here)
from demspec.pipeline import ENGINE_STAGES, METRIC_STAGE, STAGES  # noqa: F401  (METRIC_STAGE: the API reads it here)
from demspec.runner.stages import RunContext, StageError, current_identity, is_done, run_stages

VARY_FORMS = "KEY=V1,V2,... (a list) or KEY=LO:HI:N (N evenly spaced values, N >= 2)"

class StudyError(Exception):
    """A study could not finish (a variant failed, the interval does not bracket the target): one line."""


# ---- --vary: what is varied and how -------------------------------------------------------------------------------

@dataclass(frozen=True)
class Vary:
    key: str                        # the full key as given, e.g. "fragmentation.overlap_factor_alpha"
    values: tuple                   # parsed values (TOML), in order


def _split_top_level(text: str) -> list[str]:
    """Split 'a,b,[1,2,3]' at commas outside brackets."""
    parts, depth, current = [], 0, ""
    for c in text:
        if c in "[(":
            depth += 1
        elif c in "])":
            depth -= 1
        if c == "," and depth == 0:
            parts.append(current)
            current = ""
        else:
            current += c
    parts.append(current)
    return [p.strip() for p in parts]


def _number(text: str, option: str, whole: str, what: str, forms: str = VARY_FORMS) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ScenarioError(option, whole, f"{what} {text!r} is not a number; written {forms}") from None
    if not math.isfinite(value):
        raise ScenarioError(option, whole, f"{what} must be finite")
    return value


def rounded(value: float) -> float:
    """A value as it is named and run: 12 significant digits (linspace and root finders give 1.2000000000000002)."""
    return float(f"{value:.12g}")


def parse_range(text: str, option: str = "--vary") -> tuple[str, float, float]:
    """'KEY=LO:HI' (calibrate) -> (key, lo, hi)."""
    key, sep, rest = text.partition("=")
    parts = rest.split(":")
    if not sep or not key.strip() or len(parts) != 2:
        raise ScenarioError(option, text, "is written KEY=LO:HI (the interval to search)")
    lo, hi = (_number(p.strip(), option, text, w, "KEY=LO:HI") for p, w in zip(parts, ("LO", "HI")))
    if not lo < hi:
        raise ScenarioError(option, text, "needs LO < HI")
    return key.strip(), lo, hi


def parse_vary(text: str, option: str = "--vary", repeats: bool = False) -> Vary:
    """'KEY=V1,V2,...' or 'KEY=LO:HI:N' -> Vary (values read as TOML, like --set). A value may repeat only with
    ``repeats`` (zipped lists: one factor at a time; :func:`combinations` then refuses repeated rows)."""
    key, sep, rest = text.partition("=")
    key, rest = key.strip(), rest.strip()
    if not sep or not key or not rest:
        raise ScenarioError(option, text, f"is written {VARY_FORMS}")
    if ":" in rest and not rest.startswith(("[", '"', "'")):
        parts = rest.split(":")
        if len(parts) != 3:
            raise ScenarioError(option, text, f"a range is written KEY=LO:HI:N; {VARY_FORMS}")
        lo, hi = (_number(p.strip(), option, text, w) for p, w in zip(parts[:2], ("LO", "HI")))
        try:
            n = int(parts[2])
        except ValueError:
            n = 0
        if n < 2:
            raise ScenarioError(option, text, f"N = {parts[2].strip()!r} must be an integer >= 2 (values from LO to HI)")
        grid = np.linspace(lo, hi, n)
        integral = all(re.fullmatch(r"\s*-?\d+\s*", p) for p in parts[:2]) and np.allclose(grid, np.round(grid))
        values = tuple(int(round(v)) for v in grid) if integral else tuple(rounded(v) for v in grid)
    else:
        values = tuple(parse_override(f"{key}={piece}")[2] for piece in _split_top_level(rest))
        if any(piece == "" for piece in _split_top_level(rest)):
            raise ScenarioError(option, text, f"has an empty value; {VARY_FORMS}")
    if not repeats and len(set(map(repr, values))) != len(values):
        raise ScenarioError(option, text, "lists a value twice")
    return Vary(key, values)


def value_text(value: Any) -> str:
    """A value as TOML text (for the override) and in directory names."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.12g}" if ("e" in f"{value:.12g}" or "." in f"{value:.12g}") else f"{value:.12g}.0"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, list):
        return "[" + ",".join(value_text(v) for v in value) + "]"
    return '"' + str(value).replace('"', '\\"') + '"'


def _name_text(value: Any) -> str:
    text = value_text(value)
    if isinstance(value, float) and text.endswith(".0"):
        text = text[:-2]
    return re.sub(r"[^A-Za-z0-9.,+\-_\[\]=]", "_", text.strip('"'))


def short_keys(keys: list[str]) -> dict[str, str]:
    """The last component of each key, or the full key when two keys share their last component."""
    last = [k.rpartition(".")[2] for k in keys]
    return {k: (s if last.count(s) == 1 else k) for k, s in zip(keys, last)}


def variant_name(values: dict[str, Any]) -> str:
    """'overlap_factor_alpha=1.2' (several keys: joined by ',')."""
    short = short_keys(list(values))
    return ",".join(f"{short[k]}={_name_text(v)}" for k, v in values.items())


# ---- the study: variants of one scenario --------------------------------------------------------------------------

@dataclass
class Variant:
    name: str
    values: dict                    # varied key -> value
    overrides: list                 # --set of the study, then KEY=VALUE of each varied key
    scenario: dict
    run_dir: Path


@dataclass
class Study:
    scenario_path: Path
    base_overrides: list
    varies: list
    zip: bool
    out: Path
    variants: list = field(default_factory=list)
    base: dict = field(default_factory=dict)     # the scenario with the --set overrides only

    @property
    def store(self) -> Path:
        return self.out / STORE

    @property
    def keys(self) -> list[str]:
        return [v.key for v in self.varies]


def combinations(varies: list[Vary], zipped: bool) -> list[dict]:
    """The cartesian product of the value lists (zipped: element by element)."""
    if zipped:
        lengths = {v.key: len(v.values) for v in varies}
        if len(set(lengths.values())) > 1:
            raise ScenarioError("--zip", ", ".join(f"{k}: {n}" for k, n in lengths.items()),
                                "pairs the --vary lists element by element: they need the same length")
        rows = list(zip(*(v.values for v in varies)))
        seen = [repr(r) for r in rows]
        twice = next((r for r, t in zip(rows, seen) if seen.count(t) > 1), None)
        if twice is not None:
            raise ScenarioError("--zip", ", ".join(f"{v.key}={value_text(x)}" for v, x in zip(varies, twice)),
                                "appears twice among the zipped rows (each row is one variant)")
    else:
        rows = itertools.product(*(v.values for v in varies))
    return [dict(zip([v.key for v in varies], row)) for row in rows]


def make_study(scenario_path: Path, varies: list[Vary], base_overrides: list[str] = (), zipped: bool = False,
               out: Path | None = None) -> Study:
    """Validate every variant (ScenarioError on the first bad one) and name it; nothing is written."""
    if not varies:
        raise ScenarioError("--vary", "", f"at least one --vary is needed: {VARY_FORMS}")
    keys = [v.key for v in varies]
    for key in keys:
        if keys.count(key) > 1:
            raise ScenarioError("--vary", key, "is varied twice: give all its values in one --vary")
        if any(parse_override(o)[0:2] == tuple(key.rpartition(".")[0::2]) for o in base_overrides):
            raise ScenarioError("--vary", key, "is also given with --set: vary it or set it, not both")
    base = load_scenario(scenario_path, list(base_overrides))
    out = Path(out) if out is not None else Path("runs") / f"{base['name']}-sweep"
    study = Study(Path(scenario_path), list(base_overrides), list(varies), zipped, out, base=base)
    for values in combinations(varies, zipped):
        overrides = list(base_overrides) + [f"{k}={value_text(v)}" for k, v in values.items()]
        s = load_scenario(scenario_path, overrides)
        name = variant_name(values)
        study.variants.append(Variant(name, values, overrides, s, out / name))
    return study


def load_sweep_file(path: Path) -> dict:
    """A sweep file (decks/*.sweep.toml): scenario (relative to the file), [set], [vary], zip, jobs, output."""
    path = Path(path)
    raw = read_toml(path, "sweep file")
    allowed = {"scenario", "description", "set", "vary", "zip", "jobs", "output"}
    for key in raw:
        if key not in allowed:
            raise ScenarioError(f"{path.name}: {key}", raw[key], "unknown key in a sweep file; allowed: "
                                + ", ".join(sorted(allowed)))
    if not isinstance(raw.get("scenario"), str):
        raise ScenarioError(f"{path.name}: scenario", raw.get("scenario"), "the scenario file (relative to the sweep file)")
    vary = raw.get("vary")
    if not isinstance(vary, dict) or not vary:
        raise ScenarioError(f"{path.name}: [vary]", vary, 'a table of KEY = [V1, V2, ...] or KEY = "LO:HI:N"')
    varies = []
    zipped = bool(raw.get("zip", False))
    for key, spec in vary.items():
        if isinstance(spec, list):
            varies.append(parse_vary(f"{key}=" + ",".join(value_text(v) for v in spec), f"{path.name}: [vary]",
                                     repeats=zipped))
        elif isinstance(spec, str):
            varies.append(parse_vary(f"{key}={spec}", f"{path.name}: [vary]", repeats=zipped))
        else:
            raise ScenarioError(f"{path.name}: vary.{key}", spec, 'a list of values or "LO:HI:N"')
    sets = raw.get("set", {})
    if not isinstance(sets, dict):
        raise ScenarioError(f"{path.name}: [set]", sets, "a table of KEY = VALUE")
    jobs = raw.get("jobs")
    if jobs is not None and (not isinstance(jobs, int) or isinstance(jobs, bool) or jobs < 1):
        raise ScenarioError(f"{path.name}: jobs", jobs, "must be an integer >= 1")
    scenario = Path(raw["scenario"])
    return {"scenario": scenario if scenario.is_absolute() else path.parent / scenario,
            "overrides": [f"{k}={value_text(v)}" for k, v in sets.items()], "varies": varies,
            "zip": bool(raw.get("zip", False)), "jobs": jobs,
            "output": Path(raw["output"]) if raw.get("output") else None}


def plan_text(study: Study) -> str:
    """What `demspec sweep --dry-run` prints: the sweep directory and each variant's run directory and overrides."""
    lines = [f"sweep {study.out}: {len(study.variants)} variant(s) of {study.scenario_path} (nothing run)"]
    if study.base_overrides:
        lines.append("  --set " + " ".join(study.base_overrides))
    for i, v in enumerate(study.variants):
        lines.append(f"  [{i}] {v.name}: " + " ".join(v.overrides))
    return "\n".join(lines)


def is_sweep_file(path: Path) -> bool:
    return Path(path).name.endswith(".sweep.toml")


def record_of(study: Study) -> dict:
    return {"kind": "sweep", "scenario_path": str(study.scenario_path), "scenario_name": study.base["name"],
            "base_scenario_sha256": scenario_hash(study.base), "set": study.base_overrides,
            "vary": [{"key": v.key, "values": list(v.values)} for v in study.varies], "zip": study.zip,
            "keys": study.keys,
            "variants": [{"name": v.name, "values": v.values, "overrides": v.overrides} for v in study.variants]}


def read_record(out: Path) -> dict | None:
    from demspec.runner.rundir import read_json

    return read_json(Path(out) / SWEEP_RECORD)


def is_study_dir(path: Path) -> bool:
    return (Path(path) / SWEEP_RECORD).is_file()


def check_out_dir(study: Study, force: bool = False) -> None:
    """Refuse a SWEEP_DIR that holds a study of a different base scenario (or a plain run) unless --force."""
    out = study.out
    if (out / "scenario.toml").is_file():
        raise ScenarioError("-o", str(out), "is a run directory, not a sweep directory; -o another directory")
    previous = read_record(out)
    if previous and previous.get("base_scenario_sha256") != scenario_hash(study.base) and not force:
        raise ScenarioError("-o", str(out), "holds a sweep of a different base scenario (or --set); use --force to "
                                            "reuse it or -o another directory")
    for v in study.variants:
        existing = v.run_dir / "scenario.toml"
        if existing.is_file() and existing.read_text() != dumps_scenario(v.scenario) and not force:
            raise ScenarioError("-o", str(v.run_dir), "holds a run of a different scenario; use --force")


def write_record(study: Study, extra: dict | None = None) -> None:
    study.out.mkdir(parents=True, exist_ok=True)
    record = dict(record_of(study), **(extra or {}))
    previous = read_record(study.out) or {}
    names = {v["name"] for v in record["variants"]}
    # variants of an earlier, wider sweep in the same directory stay listed (their run dirs are kept)
    record["variants"] += [v for v in previous.get("variants", []) if v["name"] not in names]
    tmp = study.out / (SWEEP_RECORD + ".tmp")
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    tmp.rename(study.out / SWEEP_RECORD)


def ensure_generated(scenario: dict, run_dir: Path) -> None:
    """Generate the run directory unless it already holds this scenario's inputs."""
    from demspec.generator.generate import generate

    existing = run_dir / "scenario.toml"
    if not (existing.is_file() and existing.read_text() == dumps_scenario(scenario)
            and (run_dir / "inputs" / "in.compaction").is_file() and (run_dir / "generate.json").is_file()):
        generate(scenario, run_dir)


# ---- the seam: one variant's stages, with the shared store -------------------------------------------------------

def _context(run_dir: Path, scenario: dict, log: Callable[[str], None] = lambda _: None) -> RunContext:
    return RunContext(run_dir=Path(run_dir), scenario=scenario, progress=False, log=log)


def stage_identity(run_dir: Path, scenario: dict, stage: str) -> str | None:
    """The identity of `stage` in this run directory (None while its inputs do not exist)."""
    return current_identity(_context(run_dir, scenario), stage)


def stage_done(run_dir: Path, scenario: dict, stage: str) -> bool:
    identity = stage_identity(run_dir, scenario, stage)
    return identity is not None and is_done(_context(run_dir, scenario), stage, identity)


def run_variant_stages(run_dir: Path, scenario: dict, stages: tuple, store: Path,
                       log: Callable[[str], None] = print) -> dict:
    """Run `stages` of one variant with the shared stage store (runner.stages: a stage whose identity is in `store`
    is linked from there, one that runs is kept there). THE seam between studies and the stage runner."""
    ctx = RunContext(run_dir=Path(run_dir), scenario=scenario, progress=False, log=log, stage_store=Path(store),
                     wait_lock=True)
    return run_stages(ctx, stages)


# ---- running variants: waves of stages, --jobs processes ----------------------------------------------------------

def cores() -> int:
    return max(1, len(os.sched_getaffinity(0)))


def default_jobs(ranks) -> int:
    """As many variant stages at a time as the machine has cores for (jobs x ranks <= cores); engine.ranks = "auto"
    counts as 1 rank per variant stage (the cores are shared out, see run_scenario)."""
    return max(1, cores() // (1 if ranks == "auto" else max(1, int(ranks))))


def run_scenario(scenario: dict, jobs: int) -> dict:
    """The scenario a variant stage runs with: engine.ranks = "auto" becomes (the cores, or the Slurm allocation) //
    jobs; not written to the run directory's scenario.toml, so another --jobs is not another scenario."""
    from demspec.runner.engine import resolve_ranks

    if scenario["engine"]["ranks"] != "auto":
        return scenario
    engine = dict(scenario["engine"], ranks=max(1, resolve_ranks("auto") // max(1, jobs)))
    return dict(scenario, engine=engine)


def _stage_task(run_dir: str, scenario: dict, stage: str, store: str, prefix: str) -> tuple[str, str]:
    """Run one stage of one variant (in a worker process): ('ok', '') or ('failed', the one-line error)."""
    from demspec.runner.engine import EngineError

    try:
        run_variant_stages(Path(run_dir), scenario, (stage,), Path(store), log=lambda m: print(f"[{prefix}] {m}",
                                                                                               flush=True))
        return "ok", ""
    except (EngineError, StageError, ScenarioError) as exc:
        message = str(exc)
        return "failed", message if message.startswith(f"{stage}:") else f"{stage}: {message}"


def _post_task(run_dir: str, report: bool) -> tuple[str, str]:
    from demspec import postprocess

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")      # post lists its warnings in summary.json["warnings"]
            postprocess.post(Path(run_dir), vtk=False, report=report)    # VTK: `demspec post <variant>`
        return "ok", ""
    except Exception as exc:    # noqa: BLE001 -- one line per variant, the sweep goes on
        return "failed", f"post: {type(exc).__name__}: {exc}"


def _map(tasks: list[tuple], function: Callable, jobs: int) -> list[tuple[str, str]]:
    if jobs <= 1 or len(tasks) <= 1:
        return [function(*t) for t in tasks]
    with ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), mp_context=get_context("fork")) as pool:
        return list(pool.map(function, *zip(*tasks)))


def post_done(run_dir: Path, last_stage: str) -> bool:
    summary, marker = run_dir / "summary.json", run_dir / last_stage / "stage.json"
    return summary.is_file() and marker.is_file() and summary.stat().st_mtime >= marker.stat().st_mtime


def run_variants(variants: list[Variant], store: Path, stages: tuple = STAGES, jobs: int = 1, post: bool = True,
                 report: bool = True, log: Callable[[str], None] = print) -> dict[str, str]:
    """Run the stages of every variant wave by wave (shared stages once); {name: '' or the error that stopped it}."""
    errors: dict[str, str] = {v.name: "" for v in variants}
    for v in variants:
        ensure_generated(v.scenario, v.run_dir)
    for stage in STAGES:
        if stage not in stages:
            continue
        groups: dict[str, list[Variant]] = {}
        for v in variants:
            if errors[v.name]:
                continue
            identity = stage_identity(v.run_dir, v.scenario, stage)
            if identity is not None and is_done(_context(v.run_dir, v.scenario), stage, identity):
                continue
            groups.setdefault(identity or v.name, []).append(v)
        alive = [v for g in groups.values() for v in g]
        if not groups:
            continue
        log(f"{stage}: {len(alive)} variant(s) need it, {len(groups)} distinct (run once each, {min(jobs, len(groups))} "
            f"at a time)")
        leaders = [g[0] for g in groups.values()]
        results = _map([(str(v.run_dir), run_scenario(v.scenario, jobs), stage, str(store), v.name) for v in leaders],
                       _stage_task, jobs)
        followers = []
        for (state, message), group in zip(results, groups.values()):
            if state != "ok":
                for v in group:
                    errors[v.name] = message if v is group[0] else f"{message} (shared with {group[0].name})"
                log(f"{group[0].name}: failed: {message}")
            else:
                followers += group[1:]
        for v in followers:                      # from the store: quick, in this process
            state, message = _stage_task(str(v.run_dir), run_scenario(v.scenario, jobs), stage, str(store), v.name)
            if state != "ok":
                errors[v.name] = message
    last = [s for s in STAGES if s in stages][-1]
    if post:
        todo = [v for v in variants if not errors[v.name] and not post_done(v.run_dir, last)]
        if todo:
            log(f"post: {len(todo)} variant(s)")
        for v, (state, message) in zip(todo, _map([(str(v.run_dir), report) for v in todo], _post_task, jobs)):
            if state != "ok":
                errors[v.name] = message
    return errors


def variant_status(run_dir: Path, scenario: dict | None = None, error: str = "") -> str:
    """done (every stage and post) / failed / partial (some stages) / pending (none)."""
    if error:
        return "failed"
    run_dir = Path(run_dir)
    if not (run_dir / "scenario.toml").is_file():
        return "pending"
    scenario = scenario or load_scenario(run_dir / "scenario.toml")
    done = [s for s in STAGES if stage_done(run_dir, scenario, s)]
    if len(done) == len(STAGES) and post_done(run_dir, STAGES[-1]):
        return "done"
    return "partial" if done or (run_dir / "summary.json").is_file() else "pending"


def run_sweep(study: Study, jobs: int | None = None, force: bool = False, log: Callable[[str], None] = print,
              report: bool = True, stages: tuple = STAGES, post: bool = True) -> dict:
    """Run (or resume) a sweep, then write sweep.csv, the plots and the sweep report. Returns the sweep's record.
    `stages`/`post` limit what runs (a Slurm wave job runs one stage of every variant)."""
    from demspec.postprocess.study import write_sweep_outputs

    check_out_dir(study, force)
    jobs = jobs or min(default_jobs(study.base["engine"]["ranks"]), len(study.variants))
    write_record(study)
    log(f"sweep {study.out}: {len(study.variants)} variant(s) of {study.scenario_path} "
        f"({', '.join(study.keys)}), {jobs} at a time")
    start = time.monotonic()
    errors = run_variants(study.variants, study.store, stages=stages, jobs=jobs, post=post, report=report, log=log)
    wall = time.monotonic() - start
    statuses = {v.name: variant_status(v.run_dir, v.scenario, errors[v.name]) for v in study.variants}
    write_record(study, {"last_run": {"wall_time_s": round(wall, 3), "jobs": jobs, "errors": errors,
                                      "status": statuses}})
    table = write_sweep_outputs(study.out)
    log(f"sweep {study.out}: {sum(s == 'done' for s in statuses.values())}/{len(statuses)} variant(s) done in "
        f"{wall:.1f} s; {study.out / 'sweep.csv'} ({len(table)} rows)")
    failed = {n: e for n, e in errors.items() if e}
    if failed:
        raise StudyError(f"{len(failed)} variant(s) failed: " + "; ".join(f"{n}: {e}" for n, e in failed.items()))
    return read_record(study.out)


# ---- calibration: METRIC(KEY) = TARGET with a bracketing root finder ---------------------------------------------

class _Converged(Exception):
    """Raised inside the objective to stop brentq as soon as the metric is within the tolerance."""


class _Exhausted(Exception):
    """Raised inside the objective when the evaluation budget is spent."""


def parse_target(text: str) -> tuple[str, float]:
    metric, sep, value = text.partition("=")
    metric = metric.strip()
    if not sep or not metric:
        raise ScenarioError("--target", text, "is written METRIC=VALUE, e.g. Z_after_bonding=10.3")
    if metric not in METRIC_STAGE:
        raise ScenarioError("--target", metric, "must be a scalar metric of summary.json: "
                            + ", ".join(sorted(METRIC_STAGE)))
    target = _number(value.strip(), "--target", text, "VALUE", "METRIC=VALUE")
    if target == 0:
        raise ScenarioError("--target", text, "VALUE must be non-zero (the tolerance is relative)")
    return metric, target


class _Solved(Exception):
    """Raised inside a one-key solve when that key's target is met (the other targets not yet)."""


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


def calibrate_keys(scenario_path: Path, keys: list[tuple[str, float, float]], targets: list[tuple[str, float]],
                   tol: float = 0.02, out: Path | None = None, base_overrides: list[str] = (),
                   max_evaluations: int = 12, log: Callable[[str], None] = print, max_rounds: int = 4) -> dict:
    """One target per key (the i-th target is met by the i-th key), one or two of them.

    One key: brentq on [lo, hi]. Two keys (e.g. E from material.youngs_modulus and nu from
    fragmentation.overlap_factor_alpha): block Gauss-Seidel: from the middle of both intervals, each key in turn is
    solved for its own target by brentq with the other key fixed, until every target is within tol (at most
    max_rounds rounds); this converges when each metric depends mostly on its own key. The record holds lists
    (keys, values, metrics, targets, achieved) for two keys, scalars for one.
    """
    import pandas as pd
    from scipy.optimize import brentq

    if not (0 < tol < 1):
        raise ScenarioError("--tol", tol, "must be in (0, 1) (relative to the target)")
    if len(keys) != len(targets) or len(keys) not in (1, 2):
        raise ScenarioError("--target", ", ".join(m for m, _ in targets),
                            f"give one --target per --vary KEY=LO:HI (one or two of each; got {len(keys)} --vary)")
    if len({k for k, _, _ in keys}) != len(keys) or len({m for m, _ in targets}) != len(targets):
        raise ScenarioError("--vary", ", ".join(k for k, _, _ in keys), "two different keys and two different metrics")
    for metric, _ in targets:
        if metric not in METRIC_STAGE:
            raise ScenarioError("--target", metric, "must be among " + ", ".join(sorted(METRIC_STAGE)))
    # validate every corner of the intervals before anything is written
    corners = make_study(scenario_path, [Vary(k, (rounded(lo), rounded(hi))) for k, lo, hi in keys], base_overrides,
                         out=out)
    base = corners.base
    out = Path(out) if out is not None else Path("runs") / f"{base['name']}-calibrate"
    corners.out = out
    check_out_dir(corners)
    out.mkdir(parents=True, exist_ok=True)
    last = max(STAGES.index(METRIC_STAGE[m]) for m, _ in targets)
    stages = STAGES[:last + 1]
    names = [k for k, _, _ in keys]
    metrics = [m for m, _ in targets]
    goals = [v for _, v in targets]
    one = len(keys) == 1
    evaluations: list[dict] = []
    cache: dict[tuple, tuple] = {}

    def errors_of(achieved) -> list[float]:
        return [(a - g) / abs(g) for a, g in zip(achieved, goals)]

    def write_outputs(extra: dict | None = None) -> dict:
        pd.DataFrame(evaluations).to_csv(out / "calibration.csv", index=False, float_format="%.10g")
        fields = {"key": names, "interval": [[lo, hi] for _, lo, hi in keys], "metric": metrics, "target": goals}
        if one:
            fields = {k: v[0] for k, v in fields.items()}
        record = {"kind": "calibration", "scenario_path": str(scenario_path), "scenario_name": base["name"],
                  "base_scenario_sha256": scenario_hash(base), "set": list(base_overrides), **fields, "tol": tol,
                  "stages_run": list(stages), "evaluations": len(evaluations), **(extra or {})}
        (out / "calibration.json").write_text(json.dumps(record, indent=2) + "\n")
        return record

    def run_point(xs) -> tuple:
        xs = tuple(float(f"{x:.8g}") for x in xs)          # the values as named and run (8 significant digits)
        if xs in cache:
            return cache[xs]
        if len(evaluations) >= max_evaluations:
            raise _Exhausted()
        v = make_study(scenario_path, [Vary(k, (x,)) for k, x in zip(names, xs)], base_overrides, out=out).variants[0]
        start = time.monotonic()
        failed = run_variants([v], out / STORE, stages=stages, jobs=1, report=False, log=log)[v.name]
        where = ", ".join(f"{k} = {x:g}" for k, x in zip(names, xs))
        if failed:
            raise StudyError(f"calibrate: the evaluation at {where} failed: {failed}")
        summary = json.loads((v.run_dir / "summary.json").read_text())
        achieved = tuple(summary.get(m) for m in metrics)
        for m, a in zip(metrics, achieved):
            if not isinstance(a, (int, float)) or not math.isfinite(a):
                raise StudyError(f"calibrate: {m} is missing from {v.run_dir / 'summary.json'} (got {a!r})")
        row = {"evaluation": len(evaluations) + 1, **dict(zip(names, xs)), **dict(zip(metrics, achieved))}
        row.update({f"target_{m}" if not one else "target": g for m, g in zip(metrics, goals)})
        row.update({f"relative_error_{m}" if not one else "relative_error": e
                    for m, e in zip(metrics, errors_of(achieved))})
        row.update({"run_dir": v.name, "wall_time_s": round(time.monotonic() - start, 3)})
        evaluations.append(row)
        write_outputs()
        log(f"calibrate: evaluation {len(evaluations)}: {where} -> "
            + ", ".join(f"{m} = {a:.6g} (target {g:g}, {100 * e:+.2f} %)"
                        for m, a, g, e in zip(metrics, achieved, goals, errors_of(achieved))))
        cache[xs] = achieved
        return achieved

    def within(achieved) -> bool:
        return all(abs(e) <= tol for e in errors_of(achieved))

    def solve_one(i: int, xs: list) -> float:
        """brentq for key i's own target, the other keys fixed at xs."""
        _, lo, hi = keys[i]

        def f(x: float) -> float:
            point = list(xs)
            point[i] = x
            achieved = run_point(point)
            if within(achieved):
                raise _Converged(point)
            if abs(errors_of(achieved)[i]) <= tol:
                raise _Solved(x)
            return achieved[i] - goals[i]

        f_lo, f_hi = f(lo), f(hi)
        if f_lo * f_hi > 0:
            fixed = "".join(f" with {k} = {x:g}" for j, (k, x) in enumerate(zip(names, xs)) if j != i)
            write_outputs({"value": None, "achieved": None, "converged": False,
                           "reason": "interval does not bracket the target"})
            raise StudyError(f"calibrate: [{lo:g}, {hi:g}] does not bracket {metrics[i]} = {goals[i]:g}{fixed}: "
                             f"{metrics[i]}({names[i]} = {lo:g}) = {f_lo + goals[i]:.6g}, "
                             f"{metrics[i]}({names[i]} = {hi:g}) = {f_hi + goals[i]:.6g}; widen --vary {names[i]}=LO:HI")
        try:
            return brentq(f, lo, hi, xtol=1e-9 * (hi - lo), rtol=4 * np.finfo(float).eps, maxiter=max_evaluations)
        except _Solved as solved:
            return solved.args[0]

    xs = [(lo + hi) / 2 for _, lo, hi in keys]
    converged = False
    try:
        for _ in range(1 if one else max_rounds):
            for i in range(len(keys)):
                xs[i] = solve_one(i, xs)
            if within(run_point(xs)):
                raise _Converged(xs)
    except _Converged as hit:
        xs, converged = list(hit.args[0]), True
    except (_Exhausted, RuntimeError):      # budget spent / brentq's own maxiter: the best evaluation is reported
        pass
    if not evaluations:
        raise StudyError("calibrate: no evaluation ran")
    if converged:
        key_of = tuple(float(f"{x:.8g}") for x in xs)
        best = next(e for e in evaluations if tuple(e[k] for k in names) == key_of)
    else:
        best = min(evaluations, key=lambda e: max(abs(x) for x in errors_of([e[m] for m in metrics])))
    achieved = [best[m] for m in metrics]
    result = {"value": [best[k] for k in names], "achieved": achieved, "relative_error": errors_of(achieved)}
    if one:
        result = {k: v[0] for k, v in result.items()}
    return write_outputs({**result, "converged": converged, "run_dir": str(out / best["run_dir"])})


def calibration_answer(record: dict) -> str:
    """The last line `demspec calibrate` prints."""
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


# ---- a sweep directory: resume, status, cancel, compare, Slurm ---------------------------------------------------

def study_from_dir(out: Path) -> Study:
    """The study recorded in SWEEP_DIR/sweep.json, each variant with its run directory's own scenario.toml."""
    out = Path(out)
    record = read_record(out)
    if record is None:
        raise ScenarioError("SWEEP_DIR", str(out), "is not a sweep directory (no sweep.json)")
    varies = [Vary(v["key"], tuple(v["values"])) for v in record["vary"]]
    variants = []
    for v in record["variants"]:
        run_dir = out / v["name"]
        toml = run_dir / "scenario.toml"
        s = load_scenario(toml) if toml.is_file() else load_scenario(record["scenario_path"], v["overrides"])
        variants.append(Variant(v["name"], v["values"], v["overrides"], s, run_dir))
    try:
        base = load_scenario(record["scenario_path"], record["set"])
    except ScenarioError:
        base = variants[0].scenario
    return Study(Path(record["scenario_path"]), record["set"], varies, record["zip"], out, variants, base)


def status(sweep_dir: Path) -> int:
    """Each variant's state and stages; the sweep's Slurm jobs when it was submitted. Exit 1 when one failed."""
    from demspec.runner import hpc

    sweep_dir = Path(sweep_dir)
    study = study_from_dir(sweep_dir)
    record = read_record(sweep_dir)
    errors = record.get("last_run", {}).get("errors", {})
    jobs = hpc.read_jobs(sweep_dir)
    print(f"{sweep_dir}: sweep of {record['scenario_name']} over {', '.join(study.keys)}, "
          f"{len(study.variants)} variant(s)" + (f"; submitted {jobs['submitted_at']}" if jobs else ""))
    width = max(len(v.name) for v in study.variants)
    print(f"  {'variant':<{width}} {'state':<8} stages done")
    failed = []
    for v in study.variants:
        state = variant_status(v.run_dir, v.scenario, errors.get(v.name, ""))
        done = [s for s in STAGES if (v.run_dir / "scenario.toml").is_file() and stage_done(v.run_dir, v.scenario, s)]
        print(f"  {v.name:<{width}} {state:<8} {', '.join(done) or '-'}"
              + (f"  ({errors[v.name]})" if errors.get(v.name) else ""))
        if state == "failed":
            failed.append(v.name)
    if jobs:
        states = array_states([j["job_id"] for j in jobs["jobs"]]) or {}
        print(f"  {'array':<8} {'stage':<14} tasks")
        for j in jobs["jobs"]:
            tasks = states.get(j["job_id"], {})
            counts: dict[str, int] = {}
            for fields in tasks.values():
                counts[fields.get("JobState", "?").lower()] = counts.get(fields.get("JobState", "?").lower(), 0) + 1
            line = _array_error(j)
            bad = [i for i, f in tasks.items() if f.get("JobState") in hpc.FAILED_STATES]
            if bad or (not tasks and line):
                failed.append(f"{j['stage']} (array {j['job_id']}, task(s) {', '.join(map(str, bad)) or '?'})")
            summary = ", ".join(f"{c} {s}" for s, c in sorted(counts.items())) or "finished (not in the queue)"
            print(f"  {j['job_id']:<8} {j['stage']:<14} {summary}" + (f": {line}" if line and bad else ""))
    for name in failed:
        print(f"failed: {name}")
    return 1 if failed else 0


def cancel(sweep_dir: Path) -> int:
    """scancel every array of the submitted sweep that still has a pending or running task."""
    from datetime import datetime, timezone

    from demspec.runner import hpc

    sweep_dir = Path(sweep_dir)
    record = hpc.read_jobs(sweep_dir)
    if not record or not record.get("jobs"):
        raise ScenarioError("SWEEP_DIR", str(sweep_dir), "has no submitted jobs (no jobs/jobs.json)")
    if array_states([]) is None:
        raise hpc.SchedulerError("cancel: scontrol not found or not answering (is the Slurm client installed?)")
    active = _active_arrays(record)
    if not active:
        print(f"{sweep_dir}: no job of the sweep is pending or running; nothing to cancel")
        return 0
    ids = [j["job_id"] for j in active]
    proc = hpc._run(["scancel", *ids], "cancel")
    if proc.returncode != 0:
        raise hpc.SchedulerError(f"cancel: scancel {' '.join(ids)} failed: {proc.stderr.strip()}")
    record["cancelled_at"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
    record["cancelled"] = ids
    hpc._write_record(sweep_dir, record)
    print("cancelled " + ", ".join(f"{j['job_id']} ({j['stage']})" for j in active))
    return 0


def compare(a: Path, b: Path | None, out: Path | None) -> int:
    """One sweep directory: its variants side by side (sweep.csv, plots, report; the table printed). Two sweep
    directories: every variant they share compared as two runs (postprocess.compare) into OUT/<variant>/."""
    from demspec.postprocess import compare as run_compare
    from demspec.postprocess.study import HEADLINE, write_sweep_outputs

    a = Path(a)
    if b is None:
        if not is_study_dir(a):
            raise ScenarioError("RUN_A", str(a), "is not a sweep directory (no sweep.json)")
        table = write_sweep_outputs(a)
        keys = read_record(a)["keys"]
        columns = ["variant", *keys, "status", *[m for m in HEADLINE if m in table]]
        print(table[columns].to_string(index=False))
        print(f"compare: {len(table)} variants of {a} in {a / 'sweep.csv'}, {a / 'report.html'}")
        return 0
    b = Path(b)
    if not (is_study_dir(a) and is_study_dir(b)):
        raise ScenarioError("RUN_B", str(b), "a sweep directory is compared alone (its variants) or with another "
                                             "sweep directory (variant by variant), not with a run directory")
    names_b = {v["name"] for v in read_record(b)["variants"]}
    common = [v["name"] for v in read_record(a)["variants"] if v["name"] in names_b]
    if not common:
        raise ScenarioError("RUN_B", str(b), f"has no variant in common with {a}")
    out = Path(out) if out is not None else a / f"compare-{b.name}"
    for name in common:
        run_compare.compare(a / name, b / name, out / name)
    print(f"compare: {len(common)} common variant(s) of {a} and {b} in {out}/<variant>/")
    return 0


# ---- on Slurm: one job array per stage, task i = variant i, chained task by task (aftercorr) ---------------------

COLLECT = "collect"


def run_variant_task(out: Path, index: int, stages: tuple = STAGES, post: bool = True,
                     log: Callable[[str], None] = print) -> int:
    """One variant of a recorded sweep (`demspec sweep SWEEP_DIR --variant I`, a Slurm array task): its stages with
    the shared store (a stage another variant is running is waited for, then linked), then post. Writes nothing
    outside the variant's run directory and the store."""
    study = study_from_dir(out)
    if not 0 <= index < len(study.variants):
        raise ScenarioError("--variant", index, f"must be an index of SWEEP_DIR/sweep.json's variants, "
                                                f"0..{len(study.variants) - 1}")
    v = study.variants[index]
    failed = run_variants([v], study.store, stages=stages, jobs=1, post=post, report=True, log=log)[v.name]
    if failed:
        raise StudyError(f"{v.name}: {failed}")
    return 0


def array_states(array_ids: list[str]) -> dict[str, dict[int, dict]] | None:
    """{array job id: {task index: scontrol fields}} for the tasks the controller knows; None without scontrol."""
    if shutil.which("scontrol") is None:
        return None
    import subprocess

    proc = subprocess.run(["scontrol", "-o", "show", "job"], capture_output=True, text=True, timeout=60)
    if proc.returncode != 0:
        return None
    wanted = set(map(str, array_ids))
    out: dict[str, dict[int, dict]] = {a: {} for a in wanted}
    for line in proc.stdout.splitlines():
        fields = dict(m.groups() for m in re.finditer(r"(\w+)=(\S*)", line))
        array = fields.get("ArrayJobId")
        if array not in wanted:
            continue
        for part in fields.get("ArrayTaskId", "").split("%")[0].strip("[]").split(","):
            if "-" in part:
                lo, hi = part.split("-")
                indices = range(int(lo), int(hi) + 1)
            elif part.isdigit():
                indices = [int(part)]
            else:
                indices = []
            for i in indices:
                out[array][i] = fields
    return out


def _active_arrays(record: dict | None) -> list[dict]:
    from demspec.runner.hpc import ACTIVE_STATES

    if not record or not record.get("jobs"):
        return []
    states = array_states([j["job_id"] for j in record["jobs"]]) or {}
    return [j for j in record["jobs"]
            if any(f.get("JobState") in ACTIVE_STATES for f in states.get(j["job_id"], {}).values())]


def _array_error(job: dict) -> str | None:
    from demspec.runner.hpc import last_error_line

    folder = Path(job["script"]).parent
    stem = Path(job["script"]).stem
    files = sorted(folder.glob(f"{stem}.{job['job_id']}_*.err")) + sorted(folder.glob(f"{stem}.{job['job_id']}_*.out"))
    return last_error_line(*files)


def submit_sweep(study: Study, profile: Path | None = None, jobs: int | None = None, dry_run: bool = False,
                 force: bool = False) -> int:
    """Submit a sweep to Slurm: one job array per stage, task i running variant i's stage
    (`demspec sweep SWEEP_DIR --variant i --stages <stage>`), each array `aftercorr` on the one before, so a
    variant's next stage starts as soon as its own previous stage is done. A stage shared by several variants runs
    once: the first task takes the store entry's lock and runs it, the others wait for it and link it. The
    compression tasks also post-process their variant; a last job (afterany) writes sweep.csv, the plots and the
    report. SWEEP_DIR/jobs/jobs.json records the arrays (`demspec status/cancel SWEEP_DIR`)."""
    from datetime import datetime, timezone

    from demspec.runner import hpc
    from demspec.runner.engine import resolve_ranks

    prof = hpc.load_profile(profile)
    if prof["scheduler"] != "slurm":
        raise ScenarioError("scheduler", prof["scheduler"], "only 'slurm' has a template")
    for v in study.variants:
        v.scenario = hpc.apply_profile(v.scenario, prof)
    study.base = hpc.apply_profile(study.base, prof)
    study.out = Path(study.out).resolve()
    for v in study.variants:
        v.run_dir = study.out / v.name
    check_out_dir(study, force)
    if not dry_run and shutil.which("sbatch") is None:
        raise hpc.SchedulerError("submit: sbatch not found (is the Slurm client installed and on PATH?)")
    active = _active_arrays(hpc.read_jobs(study.out)) if not dry_run else []
    if active:
        raise hpc.SchedulerError(f"submit: {study.out} has jobs still in the queue ("
                                 + ", ".join(j["job_id"] for j in active) + f"); `demspec cancel {study.out}` first")
    first, n = study.variants[0], len(study.variants)
    if not dry_run:
        write_record(study, {"profile": prof.get("path")})       # the study's variants first: task i = variant i
        for v in study.variants:
            ensure_generated(v.scenario, v.run_dir)
        physics = json.loads((first.run_dir / "generate.json").read_text())["physics"]
    else:
        physics = hpc._physics(first.scenario, first.run_dir, generated=False)
    ranks = resolve_ranks(first.scenario["engine"]["ranks"])
    times = hpc.walltimes(prof, physics, ranks, first.run_dir)
    template = hpc._environment().get_template(f"{prof['scheduler']}.sh.j2")
    demspec = hpc.demspec_command(prof)
    jobs_dir = study.out / "jobs"
    generated_at = datetime.now(timezone.utc).isoformat(timespec="seconds")
    rendered = []
    for i, wave in enumerate(STAGES + (COLLECT,)):
        name = f"{i + 1:02d}-{wave}.sh"
        engine = wave in ENGINE_STAGES
        if wave == COLLECT:
            command = f"{demspec} compare {study.out}"
            seconds, reason = hpc.parse_walltime(times["post"][0]), times["post"][1]
            what = "sweep.csv, plots and sweep report of every variant"
        else:
            post = "" if wave == STAGES[-1] else " --no-post"
            command = f"{demspec} sweep {study.out} --variant $SLURM_ARRAY_TASK_ID --stages {wave}{post}"
            # a task may first wait for another variant running the same (shared) stage: twice the estimate
            seconds = 2 * hpc.parse_walltime(times[wave][0]) + (hpc.parse_walltime(times["post"][0])
                                                                if wave == STAGES[-1] else 0)
            reason = f"2 x ({times[wave][1]})" + (" + post" if wave == STAGES[-1] else "")
            what = (f"variant $SLURM_ARRAY_TASK_ID's {wave} (a stage another variant shares runs once, through "
                    "SWEEP_DIR/.stages)" + (", then its post" if wave == STAGES[-1] else ""))
        output, error = str(jobs_dir / f"{name[:-3]}.%A_%a.out"), str(jobs_dir / f"{name[:-3]}.%A_%a.err")
        context = {
            "scenario_name": f"{study.base['name']} sweep ({n} variants)", "stage": wave,
            "index": i + 1, "count": len(STAGES) + 1,
            "kind": f"array of {n if wave != COLLECT else 1}, " + (f"{ranks} MPI rank(s) each" if engine else "Python"),
            "description": what, "generated_at": generated_at, "profile_name": prof.get("path") or "(defaults)",
            "walltime": hpc.format_walltime(seconds), "walltime_reason": reason,
            "script": str(jobs_dir / name), "run_dir": str(study.out),
            "job_name": f"demspec-{study.base['name']}-sweep-{wave}", "output": output, "error": error,
            **hpc.allocation_context(prof, engine, ranks), "command": command,
        }
        rendered.append(hpc.Job(i + 1, wave, jobs_dir / name, template.render(**context), output, error))

    def sbatch(job, previous: str | None) -> list[str]:
        command = ["sbatch", "--parsable", f"--array=0-{n - 1}" if job.stage != COLLECT else "--array=0"]
        if previous:
            kind = "afterany" if job.stage == COLLECT else "aftercorr"
            command += [f"--dependency={kind}:{previous}", "--kill-on-invalid-dep=yes"]
        return command + [str(job.script)]

    if dry_run:
        return hpc.print_dry_run(rendered, sbatch)
    jobs_dir.mkdir(parents=True, exist_ok=True)
    record = {"scheduler": "slurm", "kind": "sweep", "scenario": study.base["name"], "run_dir": str(study.out),
              "profile": prof.get("path"), "submitted_at": generated_at, "variants": n, "jobs": []}
    previous = None
    for job in rendered:
        job.script.write_text(job.text)
        job.script.chmod(0o755)
        command = sbatch(job, previous)
        proc = hpc._run(command, "submit")
        if proc.returncode != 0:
            submitted = [j["job_id"] for j in record["jobs"]]
            if submitted:
                hpc._run(["scancel", *submitted], "submit")
            hpc._write_record(study.out, record)
            raise hpc.SchedulerError(f"submit: sbatch {job.script.name} failed (exit {proc.returncode}): "
                                     + ((proc.stderr or proc.stdout).strip().splitlines() or [""])[-1])
        job_id = proc.stdout.strip().split(";")[0]
        record["jobs"].append({"stage": job.stage, "script": str(job.script), "job_id": job_id, "array": True,
                               "dependency": previous, "command": command,
                               "output": job.output.replace("%A", job_id), "error": job.error.replace("%A", job_id)})
        print(f"submitted {job.script.name}: array job {job_id}"
              + (f" ({command[3].split('=')[1]})" if previous else ""))
        previous = job_id
    hpc._write_record(study.out, record)
    print(f"job ids in {jobs_dir / 'jobs.json'}; follow with `demspec status {study.out}`")
    return 0
