"""A study's model: the variants of one scenario (`demspec sweep`, `demspec calibrate`), their run directories and
the record of the study directory. Runs nothing (the executors: demspec.local, demspec.calibration, runner.arrays).

    SWEEP_DIR/sweep.json            the study: base scenario, --set, --vary, zip, the variants and their overrides
    SWEEP_DIR/<key=value,...>/      one complete run directory per variant (its resolved scenario.toml, stages, post)
    SWEEP_DIR/.stages/              the shared stage store: a finished stage is kept once per identity and reused by
                                    every variant whose stage has the same identity (what the stage's engine reads);
                                    or the store given by --stage-store (recorded in sweep.json), shared with other
                                    runs, sweeps and calibrations
    SWEEP_DIR/sweep.csv, plots/, report.md, report.html      (postprocess/sweep_report.py)
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from demspec.errors import ScenarioError, StudyError, UsageError  # noqa: F401  (StudyError: part of this API)
from demspec.generator.scenario import load_scenario, parse_override, read_toml, scenario_hash
from demspec.layout import STORE, SWEEP_RECORD, scenario_path, stage_json, summary_path
from demspec.pipeline import STAGES, stages_for  # noqa: F401  (STAGES: part of this API)
from demspec.runner.current import holds_other
from demspec.runner.stages import RunContext, current_identity, is_done
from demspec.runner.vary import VARY_FORMS, Vary, combinations, parse_vary, value_text, variant_name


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
    stage_store: Path | None = None              # --stage-store: a store shared with other studies and runs

    @property
    def store(self) -> Path:
        return Path(self.stage_store) if self.stage_store is not None else self.out / STORE

    @property
    def keys(self) -> list[str]:
        return [v.key for v in self.varies]


def make_study(scenario_path: Path, varies: list[Vary], base_overrides: list[str] = (), zipped: bool = False,
               out: Path | None = None, stage_store: Path | None = None) -> Study:
    """Validate every variant (ScenarioError on the first bad one) and name it; nothing is written."""
    if not varies:
        raise UsageError("--vary", "", f"at least one --vary is needed: {VARY_FORMS}")
    keys = [v.key for v in varies]
    for key in keys:
        if keys.count(key) > 1:
            raise UsageError("--vary", key, "is varied twice: give all its values in one --vary")
        if any(parse_override(o)[0:2] == tuple(key.rpartition(".")[0::2]) for o in base_overrides):
            raise UsageError("--vary", key, "is also given with --set: vary it or set it, not both")
    base = load_scenario(scenario_path, list(base_overrides))
    out = Path(out) if out is not None else Path("runs") / f"{base['name']}-sweep"
    study = Study(Path(scenario_path), list(base_overrides), list(varies), zipped, out, base=base,
                  stage_store=Path(stage_store).resolve() if stage_store is not None else None)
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
            "variants": [{"name": v.name, "values": v.values, "overrides": v.overrides} for v in study.variants],
            **({"stage_store": str(study.stage_store)} if study.stage_store is not None else {})}


def read_record(out: Path) -> dict | None:
    from demspec.runner.rundir import read_json

    return read_json(Path(out) / SWEEP_RECORD)


def is_study_dir(path: Path) -> bool:
    return (Path(path) / SWEEP_RECORD).is_file()


def check_study_dir(study: Study, force: bool = False) -> None:
    """Refuse a SWEEP_DIR that holds a study of a different base scenario (or a plain run), or a variant directory
    that holds a run of a different scenario, unless --force."""
    out = study.out
    if scenario_path(out).is_file():
        raise UsageError("-o", str(out), "is a run directory, not a sweep directory; -o another directory")
    previous = read_record(out)
    if previous and previous.get("base_scenario_sha256") != scenario_hash(study.base) and not force:
        raise UsageError("-o", str(out), "holds a sweep of a different base scenario (or --set); use --force to "
                                            "reuse it or -o another directory")
    for v in study.variants:
        if holds_other(v.run_dir, v.scenario) and not force:
            raise UsageError("-o", str(v.run_dir), "holds a run of a different scenario; use --force")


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


def study_from_dir(out: Path) -> Study:
    """The study recorded in SWEEP_DIR/sweep.json, each variant with its run directory's own scenario.toml."""
    out = Path(out)
    record = read_record(out)
    if record is None:
        raise UsageError("SWEEP_DIR", str(out), "is not a sweep directory (no sweep.json)")
    varies = [Vary(v["key"], tuple(v["values"])) for v in record["vary"]]
    variants = []
    for v in record["variants"]:
        run_dir = out / v["name"]
        toml = scenario_path(run_dir)
        s = load_scenario(toml) if toml.is_file() else load_scenario(record["scenario_path"], v["overrides"])
        variants.append(Variant(v["name"], v["values"], v["overrides"], s, run_dir))
    try:
        base = load_scenario(record["scenario_path"], record["set"])
    except ScenarioError:
        base = variants[0].scenario
    store = record.get("stage_store")
    return Study(Path(record["scenario_path"]), record["set"], varies, record["zip"], out, variants, base,
                 stage_store=Path(store) if store else None)


# ---- a variant's state (read-only) --------------------------------------------------------------------------------

def _context(run_dir: Path, scenario: dict, log: Callable[[str], None] = lambda _: None) -> RunContext:
    return RunContext(run_dir=Path(run_dir), scenario=scenario, progress=False, log=log)


def stage_identity(run_dir: Path, scenario: dict, stage: str) -> str | None:
    """The identity of `stage` in this run directory (None while its inputs do not exist)."""
    return current_identity(_context(run_dir, scenario), stage)


def stage_done(run_dir: Path, scenario: dict, stage: str) -> bool:
    identity = stage_identity(run_dir, scenario, stage)
    return identity is not None and is_done(_context(run_dir, scenario), stage, identity)


def post_done(run_dir: Path, last_stage: str) -> bool:
    summary, marker = summary_path(run_dir), stage_json(run_dir, last_stage)
    return summary.is_file() and marker.is_file() and summary.stat().st_mtime >= marker.stat().st_mtime


def variant_status(run_dir: Path, scenario: dict | None = None, error: str = "") -> str:
    """done (every stage and post) / failed / partial (some stages) / pending (none)."""
    if error:
        return "failed"
    run_dir = Path(run_dir)
    if not scenario_path(run_dir).is_file():
        return "pending"
    scenario = scenario or load_scenario(scenario_path(run_dir))
    own = stages_for(scenario)                      # the scenario's test kind's stages
    done = [s for s in own if stage_done(run_dir, scenario, s)]
    if len(done) == len(own) and post_done(run_dir, own[-1]):
        return "done"
    return "partial" if done or summary_path(run_dir).is_file() else "pending"
