"""A cluster profile (decks/cluster-*.toml): where and how the jobs of a run or a sweep are submitted, and how
long each may take (the [walltime] given, or estimated from the measured or default particle-steps/s per rank).

    load_profile(path) -> the validated profile (every key present)   ScenarioError naming the key
    apply_profile(scenario, profile) -> the scenario with the profile's engine settings (tasks, launcher, executable)
    walltimes(profile, physics, ranks, run_dir) -> {job step: (Slurm time, how it was chosen)}
"""
from __future__ import annotations

import copy
import difflib
import math
import re
import shlex
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from demspec.errors import ScenarioError
from demspec.generator.scenario import dumps_scenario, read_toml, validate
from demspec.pipeline import ENGINE_STAGES, JOB_STEPS, PYTHON_STAGES, POST
from demspec.runner import rundir

DEFAULT_RATE_PER_TASK = 4.0e6   # particle-steps/s of one LIGGGHTS rank (measured 4.8e6, dense, 1 rank: docs/engines.md)
PYTHON_STEPS = PYTHON_STAGES + (POST,)    # the job steps that run Python (one task, estimate.python_walltime)

# ---- the cluster profile -------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class PKey:
    kind: str               # "str", "int", "float", "strlist", "walltime"
    default: Any
    allowed: str = ""
    choices: tuple[str, ...] = ()
    minimum: float | None = None


PROFILE_SCHEMA: dict[str, dict[str, PKey]] = {
    "": {
        "name": PKey("str", ""),
        "description": PKey("str", ""),
        "scheduler": PKey("str", "slurm", choices=("slurm",)),
        "partition": PKey("str", ""),
        "account": PKey("str", ""),
        "qos": PKey("str", ""),
        "nodes": PKey("int", 1, minimum=1),
        "tasks": PKey("int", 0, minimum=0),              # MPI ranks of the engine stages; 0 = scenario engine.ranks
        "cpus_per_task": PKey("int", 1, minimum=1),
        "launcher": PKey("str", "", choices=("", "srun", "mpirun")),   # "" = scenario engine.mpi_launcher
        "launcher_args": PKey("str", ""),                # e.g. "--mpi=pmix" (srun) or "--bind-to core" (mpirun)
        "executable": PKey("str", ""),                   # "" = scenario engine.executable
        "demspec": PKey("str", ""),                      # how a job calls demspec; "" = this installation's path
        "modules": PKey("strlist", []),                  # `module load <m>` lines
        "preamble": PKey("strlist", []),                 # shell lines after the modules (venv activation, exports)
        "sbatch": PKey("strlist", []),                   # extra #SBATCH options, e.g. "--mem=8G"
    },
    "walltime": {stage: PKey("walltime", "") for stage in JOB_STEPS},   # "" = estimated
    "estimate": {
        "rate_per_task": PKey("float", 0.0, minimum=0.0),  # particle-steps/s of one rank; 0 = measured or 4e6
        "measured_runs": PKey("strlist", []),             # earlier run dirs whose stage.json give measured rates
        "safety_factor": PKey("float", 3.0, minimum=1.0),
        "overhead_s": PKey("float", 300.0, minimum=0.0),   # start-up, reading, writing
        "min_walltime": PKey("walltime", "00:10:00"),
        "python_walltime": PKey("walltime", "00:30:00"),   # fragmentation and post when not given in [walltime]
    },
}


def parse_walltime(value) -> int:
    """Seconds of a Slurm time: minutes (int), "MM", "MM:SS", "HH:MM:SS", "D-HH", "D-HH:MM", "D-HH:MM:SS"."""
    if isinstance(value, bool):
        raise ValueError(value)
    if isinstance(value, int):
        if value <= 0:
            raise ValueError(value)
        return value * 60
    text = str(value).strip()
    m = re.fullmatch(r"(?:(\d+)-)?(\d+)(?::(\d+))?(?::(\d+))?", text)
    if not m:
        raise ValueError(value)
    days, a, b, c = m.groups()
    if days is not None:
        h, mi, s = int(a), int(b or 0), int(c or 0)
        seconds = int(days) * 86400 + h * 3600 + mi * 60 + s
    elif c is not None:
        seconds = int(a) * 3600 + int(b) * 60 + int(c)
    elif b is not None:
        seconds = int(a) * 60 + int(b)
    else:
        seconds = int(a) * 60
    if seconds <= 0:
        raise ValueError(value)
    return seconds


def format_walltime(seconds: float) -> str:
    seconds = int(math.ceil(seconds / 60.0)) * 60          # whole minutes
    days, rest = divmod(seconds, 86400)
    h, rest = divmod(rest, 3600)
    mi, s = divmod(rest, 60)
    hms = f"{h:02d}:{mi:02d}:{s:02d}"
    return f"{days}-{hms}" if days else hms


def _profile_key(section: str, key: str) -> str:
    return f"{section}.{key}" if section else key


def _coerce_profile(section: str, key: str, spec: PKey, value: Any) -> Any:
    name = _profile_key(section, key)
    if spec.kind == "str":
        if not isinstance(value, str):
            raise ScenarioError(name, value, "must be a string")
        if spec.choices and value not in spec.choices:
            raise ScenarioError(name, value, "must be one of " + ", ".join(repr(c) for c in spec.choices))
        if "\n" in value:
            raise ScenarioError(name, value, "must be one line")
    elif spec.kind in ("int", "float"):
        ok = (not isinstance(value, bool)) and isinstance(value, int if spec.kind == "int" else (int, float))
        if not ok or (spec.kind == "float" and not math.isfinite(value)):
            raise ScenarioError(name, value, "must be an integer" if spec.kind == "int" else "must be a finite number")
        value = float(value) if spec.kind == "float" else value
        if spec.minimum is not None and value < spec.minimum:
            raise ScenarioError(name, value, f"must be >= {spec.minimum:g}")
    elif spec.kind == "strlist":
        if not isinstance(value, list) or not all(isinstance(v, str) and "\n" not in v for v in value):
            raise ScenarioError(name, value, "must be a list of one-line strings")
    elif spec.kind == "walltime":
        if value == "":
            return ""
        try:
            parse_walltime(value)
        except ValueError:
            raise ScenarioError(name, value, 'must be a wall time: minutes (integer) or "HH:MM:SS" or '
                                             '"D-HH:MM:SS" (or "" to estimate)') from None
    return value


def validate_profile(raw: dict, source: str = "profile") -> dict:
    """Check every key of a raw profile dict; return it with all keys present (defaults filled in)."""
    resolved: dict[str, Any] = {}
    sections = [s for s in PROFILE_SCHEMA if s]
    for key, value in raw.items():
        if isinstance(value, dict):
            if key not in sections:
                close = difflib.get_close_matches(key, sections, n=1, cutoff=0.6)
                hint = f" (did you mean '{close[0]}'?)" if close else ""
                raise ScenarioError(key, "[section]", f"unknown section of the cluster profile {source}{hint}; "
                                                      "sections: " + ", ".join(sections))
    for section, keys in PROFILE_SCHEMA.items():
        given = {k: v for k, v in raw.items() if not isinstance(v, dict)} if section == "" else raw.get(section, {})
        out = resolved if section == "" else resolved.setdefault(section, {})
        for key, value in given.items():
            if key not in keys:
                close = difflib.get_close_matches(key, list(keys), n=1, cutoff=0.6)
                hint = f" (did you mean '{close[0]}'?)" if close else ""
                where = f"[{section}]" if section else "the top level"
                raise ScenarioError(_profile_key(section, key), value,
                                    f"unknown key at {where} of the cluster profile {source}{hint}")
            out[key] = _coerce_profile(section, key, keys[key], value)
        for key, spec in keys.items():
            out.setdefault(key, copy.deepcopy(spec.default))
    if resolved["launcher"] == "srun" and "--allow-run-as-root" in resolved["launcher_args"]:
        raise ScenarioError("launcher_args", resolved["launcher_args"], "--allow-run-as-root is an mpirun option")
    return resolved


def load_profile(path: Path | None) -> dict:
    """Read and validate a cluster profile (TOML); None gives the defaults (no partition, account or QoS)."""
    if path is None:
        profile = validate_profile({}, "(defaults)")
        profile["path"] = None
        return profile
    path = Path(path)
    profile = validate_profile(read_toml(path, "--profile"), str(path))
    profile["path"] = str(path.resolve())
    profile["estimate"]["measured_runs"] = [str((path.parent / p).resolve()) if not Path(p).is_absolute() else p
                                            for p in profile["estimate"]["measured_runs"]]
    return profile


def apply_profile(scenario: dict, profile: dict) -> dict:
    """The scenario with the profile's engine settings (tasks, launcher, executable), validated again."""
    raw = tomllib.loads(dumps_scenario(scenario))
    engine = raw["engine"]
    if profile["tasks"]:
        engine["ranks"] = profile["tasks"]
    if profile["executable"]:
        engine["executable"] = profile["executable"]
    launcher = profile["launcher"] or Path(shlex.split(engine["mpi_launcher"])[0]).name
    if profile["launcher"] or profile["launcher_args"]:
        engine["mpi_launcher"] = launcher_command(launcher, profile["launcher_args"])
    return validate(raw)


def launcher_command(launcher: str, args: str = "") -> str:
    """engine.mpi_launcher for a profile launcher (runner.engine.engine_command appends `-n <ranks>`, which
    mpirun, mpiexec and srun all take)."""
    extra = f" {args.strip()}" if args.strip() else ""
    return f"{launcher}{extra}"


# ---- wall times ----------------------------------------------------------------------------------------------------

def _measured_rates(run_dirs: list[Path]) -> dict[str, float]:
    """Measured particle-steps/s per rank, by stage, from stage.json files (the slowest seen for each stage)."""
    rates: dict[str, float] = {}
    for run_dir in run_dirs:
        for stage in ENGINE_STAGES:
            info = rundir.read_stage_record(Path(run_dir), stage)
            if info and info.get("particle_steps_per_s") and info.get("ranks"):
                per_rank = float(info["particle_steps_per_s"]) / int(info["ranks"])
                rates[stage] = min(rates.get(stage, per_rank), per_rank)
    return rates


def walltimes(profile: dict, physics: dict, ranks: int, run_dir: Path) -> dict[str, tuple[str, str]]:
    """{stage: (Slurm time, how it was chosen)}: the profile's [walltime] value, else the estimate
    steps x particles / (rate per rank x ranks) x safety factor + overhead, at least min_walltime."""
    est = profile["estimate"]
    measured = _measured_rates([run_dir, *map(Path, est["measured_runs"])])
    minimum = parse_walltime(est["min_walltime"])
    out = {}
    for stage in JOB_STEPS:
        given = profile["walltime"][stage]
        if given != "":
            out[stage] = (format_walltime(parse_walltime(given)), "from the profile's [walltime]")
            continue
        if stage in PYTHON_STEPS:
            out[stage] = (format_walltime(parse_walltime(est["python_walltime"])), "estimate.python_walltime")
            continue
        if stage not in physics["stage_steps"]:
            continue                        # a loading stage of another test kind (demspec.pipeline.TEST_KINDS)
        steps, n = int(physics["stage_steps"][stage]), int(physics["n_particles"])
        if est["rate_per_task"] > 0:
            rate, source = est["rate_per_task"], "estimate.rate_per_task"
        elif stage in measured:
            rate, source = measured[stage], "measured (stage.json)"
        elif measured:
            rate, source = min(measured.values()), "measured in another stage (stage.json)"
        else:
            rate, source = DEFAULT_RATE_PER_TASK, "default"
        seconds = steps * n / (rate * ranks) * est["safety_factor"] + est["overhead_s"]
        chosen = max(seconds, minimum)
        out[stage] = (format_walltime(chosen),
                      f"estimated {steps} steps x {n} particles / ({rate:.3g} particle-steps/s per rank, {source}, "
                      f"x {ranks} rank(s)) x safety {est['safety_factor']:g} + {est['overhead_s']:g} s"
                      + (f" = {seconds:.0f} s, raised to min_walltime" if chosen > seconds else f" = {seconds:.0f} s"))
    return out
