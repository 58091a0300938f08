"""Load, override and validate a scenario file (decks/*.toml).

The scenario is the single source of truth of a run. `load_scenario` returns a plain nested dict with every key of
SCHEMA present (defaults filled in), after checking names, types and ranges. Every problem is reported as one
ScenarioError line naming the key, the value and what is allowed; the CLI turns it into exit code 2.
"""
from __future__ import annotations

import difflib
import hashlib
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from demspec.generator.physics import FAST_CRITERIA, apply_speed_preset


class ScenarioError(ValueError):
    """One-line validation error: '<key> = <value>: <what is allowed>'."""

    def __init__(self, key: str, value: Any, allowed: str):
        self.key, self.value, self.allowed = key, value, allowed
        super().__init__(f"{key} = {value!r}: {allowed}")


@dataclass(frozen=True)
class Key:
    kind: str                      # "float", "int", "str", "vec3", "ivec3", "table"
    default: Any
    check: Callable[[Any], bool] | None = None
    allowed: str = ""              # what the check allows, in words
    choices: tuple[str, ...] = ()


def _positive(v): return v > 0
def _non_negative(v): return v >= 0


POS = dict(check=_positive, allowed="must be > 0")
NONNEG = dict(check=_non_negative, allowed="must be >= 0")

SCHEMA: dict[str, dict[str, Key]] = {
    "": {
        "name": Key("str", None, lambda v: bool(v) and all(c.isalnum() or c in "-_." for c in v),
                    "a non-empty name of letters, digits, '-', '_' or '.'"),
        "description": Key("str", ""),
        "seed": Key("int", 10007, lambda v: v > 10000, "must be an integer > 10000 (LIGGGHTS seeds are primes > 10000)"),
    },
    "reading": {},  # free-form: how the scenario reads the paper's ambiguous points (strings)
    "box": {
        "x": Key("float", 0.040, **POS),
        "y": Key("float", 0.040, **POS),
        "z": Key("float", 0.160, **POS),
    },
    "packing": {
        "kind": Key("str", "lattice", choices=("lattice", "jiang", "file")),
        # lattice
        "cells": Key("ivec3", [10, 10, 40], lambda v: all(c >= 1 for c in v), "three integers >= 1"),
        "n_particles": Key("int", 0, **NONNEG),
        "radius": Key("float", 0.0019, **POS),
        "fill_order": Key("str", "bottom-up", choices=("bottom-up", "random", "centred")),
        # jiang
        "radius_min": Key("float", 0.000918, **POS),
        "radius_max": Key("float", 0.003925, **POS),
        "size_law": Key("str", "normal", choices=("normal",)),
        "size_std": Key("float", 0.0, **NONNEG),
        "size_basis": Key("str", "number", choices=("number", "mass")),
        "target_density": Key("float", 0.0, lambda v: 0 <= v < 0.74, "must be in [0, 0.74) (0 = use n_particles)"),
        "n_layers": Key("int", 8, lambda v: v >= 1, "must be an integer >= 1"),
        "undercompaction_first": Key("float", 0.02, lambda v: 0 <= v < 1, "must be in [0, 1)"),
        "undercompaction_last": Key("float", 0.0, lambda v: 0 <= v < 1, "must be in [0, 1)"),
        "undercompaction_profile": Key("str", "linear", choices=("linear", "uniform")),
        "gap": Key("float", 0.001, lambda v: 0 <= v < 0.5, "must be in [0, 0.5)"),
        # file
        "path": Key("str", ""),
    },
    "material": {
        "density": Key("float", 2300.0, **POS),
        "youngs_modulus": Key("float", 13.0e9, **POS),
        "poisson_ratio": Key("float", 0.2, lambda v: -1 < v < 0.5, "must be in (-1, 0.5)"),
        "damping_normal": Key("float", 150.0, **NONNEG),
        "damping_tangential": Key("float", 100.0, **NONNEG),
        "friction": Key("float", 0.3, **NONNEG),
        "friction_wall": Key("float", 0.0, **NONNEG),
        "tangential_overlap_ratio": Key("float", 0.001, lambda v: 0 < v < 1, "must be in (0, 1)"),
    },
    "timestep": {
        "beta": Key("float", 20.0, **POS),
        "dt": Key("float", 0.0, **NONNEG),
        "size_class_tolerance": Key("float", 0.05, lambda v: 0 < v < 1, "must be in (0, 1)"),
    },
    "compaction": {
        "wall_velocity": Key("vec3", [0.01, 0.01, 0.01], lambda v: all(c >= 0 for c in v) and any(c > 0 for c in v),
                             "three speeds >= 0 in m/s, at least one > 0"),
        "stop": Key("str", "time", choices=("time", "density", "pressure")),
        "time": Key("float", 0.237, **NONNEG),
        "target_density": Key("float", 0.0, lambda v: 0 <= v < 1, "must be in [0, 1)"),
        "target_pressure": Key("float", 0.0, **NONNEG),
        "max_time": Key("float", 0.0, **NONNEG),
    },
    "fragmentation": {
        "overlap_factor_alpha": Key("float", 1.4, lambda v: v >= 1, "must be >= 1 (Eq. 5: alpha >= 1)"),
        "rest_length": Key("str", "current", choices=("current", "contact")),
        "contacts": Key("str", "exclude", choices=("exclude", "keep")),
        "bond_damping": Key("str", "viscous", choices=("viscous", "none")),
        "bond_damping_rate": Key("float", 0.0, **NONNEG),
        "remove_rigid_motion": Key("str", "yes", choices=("yes", "no")),
        "stabilisation_time": Key("float", 0.06, **NONNEG),
        "trajectory_particles": Key("int", 100, **NONNEG),
    },
    "compression": {
        "wall_velocity": Key("float", 0.1, **POS),
        "final_strain": Key("float", 0.005, lambda v: 0 < v < 0.5, "must be in (0, 0.5)"),
    },
    "speed": {
        # "paper": the scenario's own wall speeds and dt; "fast": set by the criteria below (physics.fast_speed)
        "preset": Key("str", "paper", choices=("paper", "fast")),
        "inertial_number_max": Key("float", FAST_CRITERIA["inertial_number_max"], lambda v: 0 < v < 0.1,
                                   "must be in (0, 0.1) (quasi-static below ~1e-3)"),
        "compression_inertial_number_max": Key("float", FAST_CRITERIA["compression_inertial_number_max"],
                                               lambda v: 0 < v < 0.1, "must be in (0, 0.1) (quasi-static below ~1e-3)"),
        "stiffness_level": Key("float", FAST_CRITERIA["stiffness_level"], lambda v: v >= 10,
                               "must be >= 10 (kappa = k_n/(d p): overlaps ~ d/kappa must be small)"),
        "dt_fraction": Key("float", FAST_CRITERIA["dt_fraction"], lambda v: 0 < v <= 0.5,
                           "must be in (0, 0.5] (a fraction of the critical time step)"),
    },
    "output": {
        "thermo_interval": Key("int", 1000, lambda v: v >= 1, "must be an integer >= 1"),
        "dump_interval": Key("int", 50000, lambda v: v >= 1, "must be an integer >= 1"),
    },
    "engine": {
        "name": Key("str", "liggghts", choices=("liggghts", "lammps")),
        "executable": Key("str", "liggghts", lambda v: bool(v.strip()), "a non-empty command"),
        "mpi_launcher": Key("str", "mpirun", lambda v: bool(v.strip()), "a non-empty command"),
        # "auto": the cores this process may use, or the Slurm allocation (runner.engine.resolve_ranks)
        "ranks": Key("ranks", "auto"),
    },
    "gravity": {
        "acceleration": Key("vec3", [0.0, 0.0, 0.0]),
    },
}


def _qualified(section: str, key: str) -> str:
    return f"{section}.{key}" if section else key


def _coerce(section: str, key: str, spec: Key, value: Any) -> Any:
    """Check the type of one value and return it in canonical form (ints accepted for floats)."""
    name = _qualified(section, key)
    if spec.kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ScenarioError(name, value, "must be a finite number")
        value = float(value)
    elif spec.kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(name, value, "must be an integer")
    elif spec.kind == "str":
        if not isinstance(value, str):
            raise ScenarioError(name, value, "must be a string")
        if spec.choices and value not in spec.choices:
            raise ScenarioError(name, value, "must be one of " + ", ".join(repr(c) for c in spec.choices))
    elif spec.kind == "ranks":
        if value != "auto" and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise ScenarioError(name, value, 'must be an integer >= 1 or "auto" (the cores available)')
    elif spec.kind in ("vec3", "ivec3"):
        element = int if spec.kind == "ivec3" else (int, float)
        if (not isinstance(value, list) or len(value) != 3
                or any(isinstance(c, bool) or not isinstance(c, element) for c in value)):
            what = "integers" if spec.kind == "ivec3" else "numbers"
            raise ScenarioError(name, value, f"must be a list of three {what}")
        value = [int(c) for c in value] if spec.kind == "ivec3" else [float(c) for c in value]
    if spec.check is not None and not spec.check(value):
        raise ScenarioError(name, value, spec.allowed)
    return value


def _did_you_mean(word: str, candidates) -> str:
    close = difflib.get_close_matches(word, list(candidates), n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""


def parse_override(text: str) -> tuple[str, str, Any]:
    """Parse '--set section.key=value' into (section, key, value); value is read as TOML, else as a string."""
    if "=" not in text:
        raise ScenarioError(text, text, "an override is written section.key=value")
    dotted, raw = text.split("=", 1)
    dotted = dotted.strip()
    section, _, key = dotted.rpartition(".")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return section, key, value


def _apply_override(raw: dict, section: str, key: str, value: Any) -> None:
    if section not in SCHEMA:
        raise ScenarioError(f"{section}.{key}", value, "unknown section" + _did_you_mean(section, SCHEMA))
    target = raw.setdefault(section, {}) if section else raw
    target[key] = value


def validate(raw: dict, base_dir: Path | None = None) -> dict:
    """Check every key of a raw scenario dict and return the resolved scenario (all keys present)."""
    resolved: dict[str, Any] = {}
    top_keys = set(SCHEMA[""])
    for key, value in raw.items():
        if isinstance(value, dict):
            if key not in SCHEMA or key == "":
                raise ScenarioError(key, "[section]", "unknown section" + _did_you_mean(key, [s for s in SCHEMA if s]))
        elif key not in top_keys:
            raise ScenarioError(key, value, "unknown key" + _did_you_mean(key, list(top_keys) + [s for s in SCHEMA if s]))
    for section, keys in SCHEMA.items():
        given = raw if section == "" else raw.get(section, {})
        if section == "reading":
            for key, value in given.items():
                if not isinstance(value, str):
                    raise ScenarioError(f"reading.{key}", value, "readings are strings that say which reading is used")
            resolved["reading"] = dict(given)
            continue
        out = resolved if section == "" else resolved.setdefault(section, {})
        for key, value in given.items():
            if section == "" and isinstance(value, dict):
                continue
            if key not in keys:
                raise ScenarioError(_qualified(section, key), value,
                                    f"unknown key in [{section}]" + _did_you_mean(key, keys))
            out[key] = _coerce(section, key, keys[key], value)
        for key, spec in keys.items():
            if key not in out:
                if spec.default is None:
                    raise ScenarioError(_qualified(section, key), None, "is required")
                out[key] = list(spec.default) if isinstance(spec.default, list) else spec.default
    _cross_checks(resolved, base_dir)
    apply_speed_preset(resolved)   # speed.preset = "fast": wall speeds and dt from the criteria (physics.py)
    return resolved


def _cross_checks(s: dict, base_dir: Path | None) -> None:
    """Checks that involve more than one key (geometry, size bounds, time step)."""
    from demspec.generator import physics  # local import: physics depends on nothing here

    box = s["box"]
    p = s["packing"]
    smallest_side = min(box["x"], box["y"], box["z"])
    if p["kind"] == "lattice":
        cells = p["cells"]
        n_cells = cells[0] * cells[1] * cells[2]
        if p["n_particles"] < 1:
            raise ScenarioError("packing.n_particles", p["n_particles"], "a lattice packing needs n_particles >= 1")
        if p["n_particles"] > n_cells:
            raise ScenarioError("packing.n_particles", p["n_particles"],
                                f"more than the {n_cells} lattice cells of packing.cells = {cells}")
        half_cell = min(box["x"] / cells[0], box["y"] / cells[1], box["z"] / cells[2]) / 2
        if p["radius"] >= half_cell:
            raise ScenarioError("packing.radius", p["radius"],
                                f"must be < half the smallest cell ({half_cell:g} m) so that spheres fit contact-free")
    elif p["kind"] == "jiang":
        if p["radius_min"] >= p["radius_max"]:
            raise ScenarioError("packing.radius_min", p["radius_min"],
                                f"must be < packing.radius_max = {p['radius_max']}")
        if 2 * p["radius_max"] >= smallest_side:
            raise ScenarioError("packing.radius_max", p["radius_max"],
                                f"must be < half the smallest box side ({smallest_side / 2:g} m): the particle cannot fit")
        if p["n_particles"] <= 0 and p["target_density"] <= 0:
            raise ScenarioError("packing.n_particles", p["n_particles"],
                                "give packing.n_particles > 0 or packing.target_density > 0 (or both, with "
                                "size_std = 0: the spread is then solved for)")
        if p["n_particles"] > 0 and p["target_density"] > 0 and p["size_std"] > 0:
            raise ScenarioError("packing.size_std", p["size_std"],
                                "must be 0 when both packing.n_particles and packing.target_density are given "
                                "(the spread that honours both is solved for)")
        if p["n_particles"] > 0:
            smallest_volume = p["n_particles"] * 4.0 / 3.0 * math.pi * p["radius_min"] ** 3
            if smallest_volume > 0.74 * box["x"] * box["y"] * box["z"]:
                raise ScenarioError("packing.n_particles", p["n_particles"],
                                    "even at radius_min these particles exceed the densest packing (0.74) of the box")
    elif p["kind"] == "file":
        if not p["path"]:
            raise ScenarioError("packing.path", p["path"], "a CSV path (x,y,z,radius) is required for kind = 'file'")
        path = Path(p["path"])
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        if not path.is_file():
            raise ScenarioError("packing.path", p["path"], f"no such file ({path})")
        p["path"] = str(path.resolve())

    c = s["compaction"]
    if c["stop"] == "time" and c["time"] <= 0:
        raise ScenarioError("compaction.time", c["time"], "must be > 0 when compaction.stop = 'time'")
    if c["stop"] == "density" and c["target_density"] <= 0:
        raise ScenarioError("compaction.target_density", c["target_density"], "must be > 0 when compaction.stop = 'density'")
    if c["stop"] == "pressure":
        if c["target_pressure"] <= 0:
            raise ScenarioError("compaction.target_pressure", c["target_pressure"],
                                "must be > 0 when compaction.stop = 'pressure'")
        if c["max_time"] <= 0:
            raise ScenarioError("compaction.max_time", c["max_time"],
                                "must be > 0 when compaction.stop = 'pressure' (the run ends there if p is never reached)")
    for axis, v in zip("xyz", c["wall_velocity"]):
        travel = 2 * v * physics.compaction_duration_upper_bound(s)
        if travel >= box[axis]:
            raise ScenarioError("compaction.wall_velocity", c["wall_velocity"],
                                f"the {axis} walls would meet (travel {travel:g} m >= box.{axis} = {box[axis]:g} m)")

    if s["engine"]["name"] == "lammps" and s["fragmentation"]["rest_length"] == "contact":
        # LAMMPS BPM bonds take their rest length from the distance at the first force computation
        raise ScenarioError("fragmentation.rest_length", "contact",
                            "not supported with engine.name = 'lammps' (BPM bonds are stress-free at bonding: "
                            "use rest_length = 'current', or engine.name = 'liggghts' for Eq. 19's R_i + R_j)")

    r_min = physics.smallest_radius(s)
    dt_eq14 = physics.time_step(s["material"]["density"], s["material"]["youngs_modulus"],
                                s["material"]["poisson_ratio"], r_min, s["timestep"]["beta"])
    dt_crit = physics.critical_time_step(s["material"]["density"], s["material"]["youngs_modulus"],
                                         s["material"]["poisson_ratio"], r_min)
    if s["timestep"]["dt"] == 0 and dt_eq14 > dt_crit:
        raise ScenarioError("timestep.beta", s["timestep"]["beta"],
                            f"gives dt = {dt_eq14:.3g} s (Eq. 14) above the critical step {dt_crit:.3g} s; "
                            f"beta must be >= {s['timestep']['beta'] * dt_eq14 / dt_crit:.3g}")
    if s["timestep"]["dt"] > dt_crit:
        raise ScenarioError("timestep.dt", s["timestep"]["dt"], f"must be <= the critical step {dt_crit:.3g} s")


def read_toml(path: str | Path, what: str) -> dict:
    """A TOML file as a dict; a missing or invalid file is a ScenarioError naming `what` (e.g. "scenario")."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(what, str(path), "no such file")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(what, str(path), f"is not valid TOML ({exc})") from None


def load_scenario(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> dict:
    """Read a scenario TOML file, apply `section.key=value` overrides and validate."""
    path = Path(path)
    raw = read_toml(path, "scenario")
    for text in overrides:
        _apply_override(raw, *parse_override(text))
    return validate(raw, base_dir=path.parent)


# ---- writing the resolved scenario ---------------------------------------------------------------------------------

def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")


def dumps_scenario(s: dict) -> str:
    """The resolved scenario as TOML text (deterministic key order: the SCHEMA's)."""
    # a speed preset's resolved keys are written as the scenario gave them, so the file resolves the same again
    given = s.get("speed_resolution", {}).get("given", {})
    lines = [f"{k} = {_toml_value(s[k])}" for k in SCHEMA[""]]
    for section in SCHEMA:
        if not section:
            continue
        lines += ["", f"[{section}]"]
        keys = s[section].keys() if section == "reading" else SCHEMA[section].keys()
        lines += [f"{k} = {_toml_value(given.get(f'{section}.{k}', s[section][k]))}" for k in keys]
    return "\n".join(lines) + "\n"


def scenario_hash(s: dict) -> str:
    return hashlib.sha256(dumps_scenario(s).encode()).hexdigest()


def section_hash(s: dict, *sections: str) -> str:
    """Hash of some sections only (a stage's inputs), so that a change elsewhere does not invalidate it."""
    parts = []
    for sec in sections:
        items = [(k, s[k]) for k in SCHEMA[""]] if sec == "" else sorted(s[sec].items())
        parts.append(f"[{sec}]\n{items!r}")
    text = "\n".join(parts)
    return hashlib.sha256(text.encode()).hexdigest()
