"""Load, override and validate a scenario file (decks/*.toml).

The scenario is the single source of truth of a run. `load_scenario` returns a plain nested dict with every key of
SCHEMA present (defaults filled in), after checking names, types and ranges. Every problem is reported as one
ScenarioError line naming the key, the value and what is allowed; the CLI turns it into exit code 2.

Size: ~710 lines, over the project's ~500: SCHEMA (one table of every key) and the cross-checks that read it share
their helpers; a module of checks apart would import scenario and be imported by it (the plausibility bounds
already live in generator/plausibility.py).
"""
from __future__ import annotations

import difflib
import hashlib
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import tomli_w

from demspec.generator import estimates, limits, physics, plausibility, shapes
from demspec.generator.shapes import SHAPES
from demspec.generator.packing_types import FILL_ORDERS, PACKING_KINDS, PROFILES, SCENARIO_SIZE_LAWS, SIZE_BASES
from demspec.generator.speed import FAST_CRITERIA, apply_speed_preset
from demspec.pipeline import DEFAULT_TEST_KIND, TEST_KINDS


from demspec.errors import ScenarioError  # noqa: E402,F401  (the error kinds: demspec.errors)


@dataclass(frozen=True)
class Key:
    kind: str                      # "float", "int", "str", "vec3", "ivec3", "table"
    default: Any
    check: Callable[[Any], bool] | None = None
    allowed: str = ""              # what the check allows, in words
    choices: tuple[str, ...] = ()


def _positive(v): return v > 0
def _non_negative(v): return v >= 0


# LIGGGHTS reads its random seeds as a C int and wants primes > 10000 (ERROR otherwise; docs/engines.md); numpy
# takes any such seed, so one rule serves both.
SEED_MAX = 2**31 - 1


def _is_prime(n: int) -> bool:
    """Trial division by 2 and the odd numbers up to sqrt(n) (numpy, < 0.1 ms for n < 2^31)."""
    import numpy as np

    if n < 2 or n % 2 == 0:
        return n == 2
    divisors = np.arange(3, math.isqrt(n) + 1, 2, dtype=np.int64)
    return not np.any(n % divisors == 0)


def _is_seed(v: int) -> bool:
    return 10000 < v <= SEED_MAX and _is_prime(v)


def _is_name(v: str) -> bool:
    return bool(v) and set(v) != {"."} and all(c.isascii() and (c.isalnum() or c in "-_.") for c in v)


def _control_characters(text: str) -> list[str]:
    """The characters of `text` that could break a line of a deck or job script (C0/C1 controls, line and
    paragraph separators, other Unicode controls and format characters)."""
    import unicodedata

    return [c for c in text if unicodedata.category(c) in ("Cc", "Cf", "Zl", "Zp")]


def _is_command(v: str) -> bool:
    """A command line: non-empty, no control characters (a line break would start another command), and it
    parses as shell words (shlex: balanced quotes)."""
    import shlex

    if not v.strip() or _control_characters(v):
        return False
    try:
        return bool(shlex.split(v))
    except ValueError:
        return False


POS = dict(check=_positive, allowed="must be > 0")
NONNEG = dict(check=_non_negative, allowed="must be >= 0")

SCHEMA: dict[str, dict[str, Key]] = {
    "": {
        "name": Key("str", None, _is_name,
                    "a non-empty name of ASCII letters, digits, '-', '_' or '.' (not only dots)"),
        "description": Key("str", ""),
        "seed": Key("int", 10007, _is_seed,
                    f"must be a prime > 10000 and <= {SEED_MAX} (LIGGGHTS seeds are primes > 10000, read as a C int), "
                    "e.g. 10007, 10009, 15485863"),
        # "check": refuse values a unit slip gives (generator/plausibility.py) | "off": the rare real case.
        # Written to scenario.toml (and hashed) only when "off", so the default changes no deck and no identity.
        "plausibility": Key("str", "check", choices=plausibility.PLAUSIBILITY_CHOICES),
    },
    "reading": {},  # free-form: how the scenario reads the paper's ambiguous points (strings)
    "box": {
        "x": Key("float", 0.040, **POS),
        "y": Key("float", 0.040, **POS),
        "z": Key("float", 0.160, **POS),
    },
    # the specimen carved from the compacted packing at fragmentation (generator/shapes.py, docs/shapes.md)
    "specimen": {
        "shape": Key("str", "prism", choices=SHAPES),
        "diameter": Key("float", 0.0, **NONNEG),      # m, cylinder and disc
        "height": Key("float", 0.0, **NONNEG),        # m, cylinder (along z)
        "thickness": Key("float", 0.0, **NONNEG),     # m, disc (along y)
    },
    "packing": {
        "kind": Key("str", "lattice", choices=PACKING_KINDS),
        # lattice
        "cells": Key("ivec3", [10, 10, 40], lambda v: all(c >= 1 for c in v), "three integers >= 1"),
        "n_particles": Key("int", 0, **NONNEG),
        "radius": Key("float", 0.0019, **POS),
        "fill_order": Key("str", "bottom-up", choices=FILL_ORDERS),
        # jiang
        "radius_min": Key("float", 0.000918, **POS),
        "radius_max": Key("float", 0.003925, **POS),
        "size_law": Key("str", "normal", choices=SCENARIO_SIZE_LAWS),
        "size_std": Key("float", 0.0, **NONNEG),
        "size_basis": Key("str", "number", choices=SIZE_BASES),
        "target_density": Key("float", 0.0, lambda v: 0 <= v < 0.74, "must be in [0, 0.74) (0 = use n_particles)"),
        "n_layers": Key("int", 8, lambda v: v >= 1, "must be an integer >= 1"),
        "undercompaction_first": Key("float", 0.02, lambda v: 0 <= v < 1, "must be in [0, 1)"),
        "undercompaction_last": Key("float", 0.0, lambda v: 0 <= v < 1, "must be in [0, 1)"),
        "undercompaction_profile": Key("str", "linear", choices=PROFILES),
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
        # Eq. (8): "linearised" k_t sqrt(h_ref) (both engines) | "mindlin" k_t sqrt(h) exactly (LAMMPS only)
        "tangential_model": Key("str", "linearised", choices=("linearised", "mindlin")),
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
        # "none": the packing is bonded as compacted (the paper) | "pressure": after the stop the walls back off at
        # their compaction speeds until the mean wall pressure is <= unload_pressure, then it is bonded (PFC's
        # reduction of the locked-in stress before bonds are installed; docs/breakage.md)
        "unload": Key("str", "none", choices=("none", "pressure")),
        "unload_pressure": Key("float", 0.0, **NONNEG),
    },
    "fragmentation": {
        "overlap_factor_alpha": Key("float", 1.4, lambda v: v >= 1, "must be >= 1 (Eq. 5: alpha >= 1)"),
        "rest_length": Key("str", "current", choices=("current", "contact")),
        "contacts": Key("str", "exclude", choices=("exclude", "keep")),
        # "central": normal springs only (both engines) | "rotational": LAMMPS bpm/rotational (docs/lammps.md)
        "bond_model": Key("str", "central", choices=("central", "rotational")),
        "bond_damping": Key("str", "viscous", choices=("viscous", "none")),
        "bond_damping_rate": Key("float", 0.0, **NONNEG),
        "remove_rigid_motion": Key("str", "yes", choices=("yes", "no")),
        # "compaction": the bonded body keeps the compaction's velocities | "zero": it is released at rest (every
        # velocity and spin zeroed at bonding; with rest_length "current" it is then at its reference state)
        "release_velocities": Key("str", "compaction", choices=("compaction", "zero")),
        "stabilisation_time": Key("float", 0.06, **NONNEG),
        # "keep": the paper's literal recipe (every pair closer than alpha (Ri+Rj) bonded, nothing removed);
        # "remove": the particles the bonds do not hold rigidly (generator.loose) leave the body before stabilisation
        "loose_particles": Key("str", "keep", choices=("keep", "remove")),
        # "time": the stabilisation lasts stabilisation_time; "settled": it stops once the body's vibration energy
        # (kinetic + bond elastic) is below settled_fraction x the bond energy scale
        # (generator.physics.bond_energy_scale), stabilisation_time the cap
        "stabilisation_stop": Key("str", "time", choices=("time", "settled")),
        "settled_fraction": Key("float", 1e-5, lambda v: 0 < v < 1, "must be in (0, 1)"),
        "trajectory_particles": Key("int", 100, **NONNEG),
        # "none": bonds never break (the paper) | "strength": LAMMPS bpm/rotational breaks a bond on
        # F_r/f_rc + |F_s|/f_sc + |T_b|/tau_bc + |T_t|/tau_tc >= 1 with the limits of these keys (generator/bonds.py)
        "breakage": Key("str", "none", choices=("none", "strength")),
        "bond_tensile_strength": Key("float", 0.0, **NONNEG),   # sigma_t [Pa] of the bond's cross-section
        "bond_shear_strength": Key("float", 0.0, **NONNEG),     # tau_s [Pa]
        "bond_radius_ratio": Key("float", 1.0, lambda v: 0 < v <= 1,
                                 "must be in (0, 1] (bond radius = ratio x min(R_i, R_j))"),
        # the bonds' own elasticity, apart from the contacts' (PFC's parallel-bond emod and kratio): E_b [Pa] of
        # Eq. (9)-(10) in the bond springs, 0 = material.youngs_modulus; k_n / k_s [1] of rotational bonds, 0 = from
        # Eq. (8)-(10) with material.poisson_ratio (physics.bond_youngs_modulus, datafile.rotational_bond_coefficients).
        # Neither changes the compaction, so a calibration of them shares it
        "bond_youngs_modulus": Key("float", 0.0, **NONNEG),
        "bond_stiffness_ratio": Key("float", 0.0, lambda v: v == 0 or v >= 1,
                                    "must be 0 (from Eq. 8-10) or >= 1 (k_n / k_s: a shear spring no stiffer than "
                                    "the normal one, so that the time step of Eq. 14 still holds)"),
    },
    "test": {
        # the loading test after the specimen stages (demspec.pipeline.TEST_KINDS)
        "kind": Key("str", DEFAULT_TEST_KIND, choices=tuple(TEST_KINDS)),
        # sigma_3 [Pa] on the four side faces (test.kind = "confined_compression"; 0 = the uniaxial test)
        "confining_stress": Key("float", 0.0, check=_non_negative, allowed="must be >= 0 (Pa, compressive)"),
    },
    "compression": {
        "wall_velocity": Key("float", 0.1, **POS),
        "final_strain": Key("float", 0.005, lambda v: 0 < v < 0.5, "must be in (0, 0.5)"),
        # axial strain between particle dumps (nu's fit frames), or output.dump_interval steps if more often
        "strain_per_dump": Key("float", 5e-4, lambda v: 1e-6 <= v < 0.5, "must be in [1e-6, 0.5)"),
        # "strain": run to final_strain | "post_peak": stop once the axial stress < post_peak_ratio x its peak
        # (LAMMPS fix halt, after a bond has broken), final_strain the cap
        "stop": Key("str", "strain", choices=("strain", "post_peak")),
        "post_peak_ratio": Key("float", 0.7, lambda v: 0 < v < 1, "must be in (0, 1)"),
        # friction of the Brazilian test's loading walls, the platens (the other walls: material.friction_wall)
        "platen_friction": Key("float", 0.0, **NONNEG),
        # 2 alpha [deg] of the Brazilian test's curved jaws (0: planar walls; generator/brazilian.py)
        "jaw_angle": Key("float", 0.0, lambda v: 0 <= v <= 60, "must be in [0, 60] (deg)"),
    },
    "speed": {
        # "paper": the scenario's own wall speeds and dt; "fast": set by the criteria below (speed.fast_speed)
        "preset": Key("str", "paper", choices=("paper", "fast")),
        "inertial_number_max": Key("float", FAST_CRITERIA["inertial_number_max"], lambda v: 0 < v < 0.1,
                                   "must be in (0, 0.1) (quasi-static below ~1e-3)"),
        "compression_inertial_number_max": Key("float", FAST_CRITERIA["compression_inertial_number_max"],
                                               lambda v: 0 < v < 0.1, "must be in (0, 0.1) (quasi-static below ~1e-3)"),
        "stiffness_level": Key("float", FAST_CRITERIA["stiffness_level"], lambda v: v >= 10,
                               "must be >= 10 (kappa = k_n/(d p): overlaps ~ d/kappa must be small)"),
        "dt_fraction": Key("float", FAST_CRITERIA["dt_fraction"], lambda v: 0 < v <= 0.5,
                           "must be in (0, 0.5] (a fraction of the critical time step)"),
        "failure_round_trips": Key("float", FAST_CRITERIA["failure_round_trips"], lambda v: v >= 1,
                                   "must be >= 1 (elastic wave round trips per bond failure strain)"),
    },
    "output": {
        "thermo_interval": Key("int", 1000, lambda v: v >= 1, "must be an integer >= 1"),
        "dump_interval": Key("int", 50000, lambda v: v >= 1, "must be an integer >= 1"),
    },
    "engine": {
        "name": Key("str", "liggghts", choices=("liggghts", "lammps")),
        "executable": Key("str", "liggghts", _is_command,
                          "a non-empty command on one line with balanced quotes (e.g. 'liggghts' or '/opt/bin/lmp')"),
        "mpi_launcher": Key("str", "mpirun", _is_command,
                            "a non-empty command on one line with balanced quotes (e.g. 'mpirun' or 'srun --mpi=pmix')"),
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
        _check_text(name, value)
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
        if not all(math.isfinite(c) for c in value):
            raise ScenarioError(name, value, "must be a list of three finite numbers (no nan or inf)")
    if spec.check is not None and not spec.check(value):
        raise ScenarioError(name, value, spec.allowed)
    return value


def _check_text(name: str, value: str) -> None:
    """A string must be Unicode text that UTF-8 (and so TOML) can hold: no lone surrogates, which is what an
    undecodable byte of a command-line argument becomes."""
    if any("\ud800" <= c <= "\udfff" for c in value):
        raise ScenarioError(name, value.encode("utf-8", "surrogateescape").decode("utf-8", "replace"),
                            "must be valid UTF-8 text")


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
    dotted = _qualified(section, key)
    if isinstance(value, dict) or (section == "" and key in SCHEMA and key):
        raise ScenarioError(f"--set {dotted}", value, "--set sets one key, not a whole table: "
                                                      f"write --set {key if section == '' else section}.KEY=VALUE")
    target = raw.setdefault(section, {}) if section else raw
    target[key] = value


def validate(raw: dict, base_dir: Path | None = None, set_keys: tuple[str, ...] = ()) -> dict:
    """Check every key of a raw scenario dict and return the resolved scenario (all keys present). set_keys: the
    dotted keys set by overrides (--set, --vary), in order; an error about a derived quantity names the one it
    follows from (plausibility.blame)."""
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
                _check_text(f"reading.{key}", value)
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
    plausibility.check_units(resolved)           # unit slips first: named before what they imply
    _cross_checks(resolved, base_dir, set_keys)
    plausibility.check_packing(resolved, set_keys)
    plausibility.check_reachable(resolved)
    apply_speed_preset(resolved)   # speed.preset = "fast": wall speeds and dt from the criteria (generator/speed.py)
    plausibility.check_time_step(resolved, set_keys)
    _check_time_step(resolved)
    _check_stage_sizes(resolved, set_keys)
    return resolved


def _cross_checks(s: dict, base_dir: Path | None, set_keys: tuple[str, ...] = ()) -> None:
    """Checks that involve more than one key (geometry, size bounds, time step)."""
    box = s["box"]
    p = s["packing"]
    smallest_side = min(box["x"], box["y"], box["z"])
    if p["kind"] == "lattice":
        cells = p["cells"]
        n_cells = cells[0] * cells[1] * cells[2]
        if p["n_particles"] > limits.MAX_PARTICLES:
            raise ScenarioError("packing.n_particles", p["n_particles"],
                                f"more than the limit {limits.MAX_PARTICLES} particles (memory; generator/limits.py)")
        if n_cells > limits.MAX_LATTICE_CELLS:
            raise ScenarioError("packing.cells", cells, f"{n_cells} cells, more than the limit "
                                f"{limits.MAX_LATTICE_CELLS} (memory; generator/limits.py)")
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
        n_estimate = estimates.estimated_particle_count(s)
        if n_estimate > limits.MAX_PARTICLES:
            count_key = "packing.n_particles" if p["n_particles"] > 0 else "packing.target_density"
            key, value = plausibility.blame(set_keys, count_key, p[count_key.split(".")[1]], s, ("box", "packing"))
            raise ScenarioError(key, value, f"gives ~{n_estimate:.3g} particles ({count_key} = "
                                f"{p[count_key.split('.')[1]]:g} in a {box['x']:g} x {box['y']:g} x {box['z']:g} m "
                                f"box), more than the limit {limits.MAX_PARTICLES} (memory; generator/limits.py)")
        if p["n_layers"] > max(n_estimate, 1):
            raise ScenarioError("packing.n_layers", p["n_layers"],
                                f"more layers than particles (~{n_estimate}): every layer must hold one")
        if p["n_particles"] > 0:
            smallest_volume = p["n_particles"] * float(physics.sphere_volume(p["radius_min"]))
            if smallest_volume > 0.74 * box["x"] * box["y"] * box["z"]:
                raise ScenarioError("packing.n_particles", p["n_particles"],
                                    "even at radius_min these particles exceed the densest packing (0.74) of the box")
    elif p["kind"] == "file":
        if not p["path"]:
            raise ScenarioError("packing.path", p["path"], "a CSV path (x,y,z,radius) is required for kind = 'file'")
        path = Path(p["path"])
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        _check_text("packing.path", p["path"])
        if _control_characters(p["path"]):
            raise ScenarioError("packing.path", p["path"], "a path on one line (no control characters)")
        if path.is_dir():
            raise ScenarioError("packing.path", p["path"], f"is a directory ({path}), not a CSV file")
        if not path.is_file():
            raise ScenarioError("packing.path", p["path"],
                                f"no such file ({path})" if not path.exists() else f"not a regular file ({path})")
        p["path"] = str(path.resolve())
        estimates.file_packing_radii(p["path"])   # the checked CSV reader: a bad file is refused here, by line

    r_min, r_max = estimates.radius_range(s)
    n_classes = physics.size_class_count(r_min, r_max, s["timestep"]["size_class_tolerance"])
    if n_classes > limits.MAX_SIZE_CLASSES:
        raise ScenarioError("timestep.size_class_tolerance", s["timestep"]["size_class_tolerance"],
                            f"gives {n_classes} size classes for radii {r_min:g}-{r_max:g} m, more than the limit "
                            f"{limits.MAX_SIZE_CLASSES} (one atom type each); at radius ratio {r_max / r_min:.3g} "
                            f"the tolerance must be >= {math.sqrt((r_max / r_min) ** (1 / limits.MAX_SIZE_CLASSES)) - 1:.2g}")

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
    if c["unload"] == "pressure":
        if c["unload_pressure"] <= 0:
            raise ScenarioError("compaction.unload_pressure", c["unload_pressure"],
                                "must be > 0 Pa when compaction.unload = 'pressure' (the mean wall pressure to back off to)")
        if c["stop"] == "pressure" and c["unload_pressure"] >= c["target_pressure"]:
            raise ScenarioError("compaction.unload_pressure", c["unload_pressure"],
                                f"must be below compaction.target_pressure = {c['target_pressure']:g} Pa (it unloads)")
    for axis, v in zip("xyz", c["wall_velocity"]):
        travel = 2 * v * estimates.compaction_duration_upper_bound(s)
        if travel >= box[axis]:
            raise ScenarioError("compaction.wall_velocity", c["wall_velocity"],
                                f"the {axis} walls would meet (travel {travel:g} m >= box.{axis} = {box[axis]:g} m)")

    if s["engine"]["name"] == "liggghts" and s["material"]["tangential_model"] == "mindlin":
        raise ScenarioError("material.tangential_model", "mindlin",
                            "needs engine.name = 'lammps' (LIGGGHTS's tangential spring is constant: Eq. 8 "
                            "linearised at h_ref = material.tangential_overlap_ratio R_ij; use 'linearised')")
    if s["engine"]["name"] == "liggghts" and s["fragmentation"]["bond_model"] == "rotational":
        raise ScenarioError("fragmentation.bond_model", "rotational",
                            "needs engine.name = 'lammps' (LIGGGHTS bonds are central harmonic springs; "
                            "use 'central')")
    shapes.check(s)                 # the specimen's shape, its box and its test kind
    _check_breakage(s)
    _check_confinement(s)
    if s["engine"]["name"] == "liggghts" and s["fragmentation"]["release_velocities"] == "zero":
        raise ScenarioError("fragmentation.release_velocities", "zero",
                            "needs engine.name = 'lammps' (LIGGGHTS 3.8's `set` cannot zero the spins; use 'compaction')")
    if s["engine"]["name"] == "lammps" and s["fragmentation"]["rest_length"] == "contact":
        # LAMMPS BPM bonds take their rest length from the distance at the first force computation
        raise ScenarioError("fragmentation.rest_length", "contact",
                            "not supported with engine.name = 'lammps' (BPM bonds are stress-free at bonding: "
                            "use rest_length = 'current', or engine.name = 'liggghts' for Eq. 19's R_i + R_j)")


def _check_breakage(s: dict) -> None:
    """Breakage, the test kind and the post-peak stop: what each needs of the engine and the bond model."""
    f, c, engine = s["fragmentation"], s["compression"], s["engine"]["name"]
    kind = s["test"]["kind"]
    if engine not in TEST_KINDS[kind].engines:
        raise ScenarioError("test.kind", kind, "needs engine.name = one of " + ", ".join(
            repr(e) for e in TEST_KINDS[kind].engines))
    if f["breakage"] == "strength":
        if engine == "liggghts":
            raise ScenarioError("fragmentation.breakage", "strength",
                                "needs engine.name = 'lammps' (LIGGGHTS 3.8 has no breakable bond style; "
                                "engine.name = 'lammps' runs it)")
        if f["bond_model"] == "central":
            raise ScenarioError("fragmentation.breakage", "strength",
                                "needs fragmentation.bond_model = 'rotational': LAMMPS bpm/spring breaks central "
                                "bonds on |strain|, in compression too")
        for key in ("bond_tensile_strength", "bond_shear_strength"):
            if f[key] <= 0:
                raise ScenarioError(f"fragmentation.{key}", f[key],
                                    "must be > 0 when fragmentation.breakage = 'strength' (Pa)")
    if f["bond_stiffness_ratio"] > 0 and f["bond_model"] != "rotational":
        raise ScenarioError("fragmentation.bond_stiffness_ratio", f["bond_stiffness_ratio"],
                            "needs fragmentation.bond_model = 'rotational' (central bonds have no shear spring; "
                            "0 keeps them)")
    if c["stop"] == "post_peak":
        if engine == "liggghts":
            raise ScenarioError("compression.stop", "post_peak",
                                "needs engine.name = 'lammps' (LAMMPS fix halt; LIGGGHTS bonds do not break: "
                                "use stop = 'strain')")
        if f["breakage"] != "strength":
            raise ScenarioError("compression.stop", "post_peak",
                                "needs fragmentation.breakage = 'strength' (without breakage the stress has no "
                                "peak: use stop = 'strain')")


def _check_confinement(s: dict) -> None:
    """test.confining_stress acts only in a confined compression (docs/confined.md)."""
    sigma3, kind = s["test"]["confining_stress"], s["test"]["kind"]
    if sigma3 > 0 and kind != "confined_compression":
        raise ScenarioError("test.confining_stress", sigma3, f"needs test.kind = 'confined_compression' "
                                                            f"(test.kind = {kind!r} has no side walls)")


def _check_time_step(s: dict) -> None:
    """dt (explicit, Eq. 14 or a speed preset's) must be below the critical step of a particle pressed on both
    sides (physics.critical_time_step)."""
    r_min = estimates.smallest_radius(s)
    m = s["material"]
    dt_eq14 = physics.time_step(m["density"], m["youngs_modulus"], m["poisson_ratio"], r_min, s["timestep"]["beta"])
    dt_crit = physics.scenario_critical_time_step(s, r_min)
    why = ("sqrt(m/k_n) of the smallest particle pressed on both sides"
           + (", halved in k for bonds and contacts in parallel (fragmentation.contacts = 'keep')"
              if s["fragmentation"]["contacts"] == "keep" else ""))
    given = s.get("speed_resolution", {}).get("given", {})
    if s["timestep"]["dt"] == 0 and dt_eq14 > dt_crit:
        raise ScenarioError("timestep.beta", s["timestep"]["beta"],
                            f"gives dt = {dt_eq14:.3g} s (Eq. 14) above the critical step {dt_crit:.3g} s ({why}); "
                            f"beta must be >= {s['timestep']['beta'] * dt_eq14 / dt_crit:.3g}")
    if s["timestep"]["dt"] > dt_crit:
        key = "speed.dt_fraction" if "timestep.dt" in given else "timestep.dt"
        value = s["speed"]["dt_fraction"] if "timestep.dt" in given else s["timestep"]["dt"]
        raise ScenarioError(key, value, f"gives dt = {s['timestep']['dt']:.3g} s, above the critical step "
                                        f"{dt_crit:.3g} s ({why})")


# what stage lengths, thermo rows and dump volumes follow from (an error names the key set among them)
_STAGE_SIZE_SECTIONS = ("box", "packing", "material", "timestep", "compaction", "fragmentation", "compression",
                        "output", "speed")


def _check_stage_sizes(s: dict, set_keys: tuple[str, ...] = ()) -> None:
    """Stage lengths in steps, thermo rows and dump volume within the limits of generator/limits.py, checked
    before anything is built or run."""
    dt = estimates.stage_time_step(s)
    keys = {"compaction": "compaction.max_time" if s["compaction"]["stop"] == "pressure" else "compaction.time",
            "stabilisation": "fragmentation.stabilisation_time", "compression": "compression.wall_velocity",
            "tension": "compression.wall_velocity", "confined": "compression.wall_velocity",
            "brazilian": "compression.wall_velocity"}
    if s["compaction"]["stop"] == "density":
        keys["compaction"] = "compaction.target_density"
    n = estimates.estimated_particle_count(s)
    for stage, duration in estimates.estimated_stage_durations(s).items():
        n_steps = duration / (dt if stage == "compaction" else dt * physics.bonded_time_step_factor(s))
        key = keys[stage]
        value = s[key.split(".")[0]][key.split(".")[1]]
        if n_steps > limits.MAX_STAGE_STEPS:
            key, value = plausibility.blame(set_keys, key, value, s, _STAGE_SIZE_SECTIONS)
            bound = s[keys[stage].split(".")[0]][keys[stage].split(".")[1]]
            raise ScenarioError(key, value, f"the {stage} would take {n_steps:.3g} steps of dt = {dt:.3g} s "
                                            f"({duration:.3g} s; {keys[stage]} = {bound:g}), more than the engines' "
                                            f"limit {limits.MAX_STAGE_STEPS} steps of one run")
        rows = n_steps / s["output"]["thermo_interval"]
        if rows > limits.MAX_THERMO_ROWS:
            raise ScenarioError(*plausibility.blame(set_keys, "output.thermo_interval", s["output"]["thermo_interval"],
                                                    s, _STAGE_SIZE_SECTIONS),
                                f"gives {rows:.3g} thermo rows in the {stage} ({n_steps:.3g} steps), more than the "
                                f"limit {limits.MAX_THERMO_ROWS}; output.thermo_interval must be >= "
                                f"{math.ceil(n_steps / limits.MAX_THERMO_ROWS)}")
        dumps = n_steps / s["output"]["dump_interval"]
        dump_key = ("output.dump_interval", s["output"]["dump_interval"])
        if stage in ("compression", "tension", "confined", "brazilian"):
            dumps = max(dumps, s["compression"]["final_strain"] / s["compression"]["strain_per_dump"])
            if dumps > n_steps / s["output"]["dump_interval"]:
                dump_key = ("compression.strain_per_dump", s["compression"]["strain_per_dump"])
        dump_bytes = (dumps + 1) * n * limits.DUMP_BYTES_PER_PARTICLE
        if dump_bytes > limits.MAX_DUMP_BYTES:
            raise ScenarioError(*plausibility.blame(set_keys, *dump_key, s, _STAGE_SIZE_SECTIONS),
                                f"the {stage} would dump ~{dump_bytes / 2**30:.3g} GiB ({n} particles, "
                                f"{n_steps:.3g} steps, {dump_key[0]} = {dump_key[1]:g}), "
                                f"more than the limit {limits.MAX_DUMP_BYTES / 2**30:.0f} GiB")


MAX_TOML_BYTES = 16 * 2**20   # a scenario or profile is a page of keys; 16 MiB leaves room for long readings


def read_toml(path: str | Path, what: str) -> dict:
    """A TOML file as a dict. A missing, unreadable, oversized, binary, non-UTF-8 or invalid file is one
    ScenarioError naming `what` (e.g. "scenario") and the path."""
    path = Path(path)
    if path.is_dir():
        raise ScenarioError(what, str(path), "is a directory, not a TOML file")
    if not path.exists():
        raise ScenarioError(what, str(path), "no such file")
    if not path.is_file():
        raise ScenarioError(what, str(path), "is not a regular file (a TOML file is expected)")
    try:
        size = path.stat().st_size
        if size > MAX_TOML_BYTES:
            raise ScenarioError(what, str(path), f"is {size} bytes, larger than {MAX_TOML_BYTES} bytes: not a scenario")
        data = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(what, str(path), f"cannot be read ({exc.strerror})") from None
    if b"\0" in data:
        raise ScenarioError(what, str(path), "is a binary file (it holds NUL bytes), not TOML text")
    try:
        text = data.decode("utf-8-sig")   # a byte-order mark (as some Windows editors write) is dropped
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise ScenarioError(what, str(path), f"is not UTF-8 text (byte 0x{data[exc.start]:02x} on line {line}); "
                                             "TOML files are UTF-8: re-save it as UTF-8") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(what, str(path), f"is not valid TOML ({exc})") from None


def load_scenario(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> dict:
    """Read a scenario TOML file, apply `section.key=value` overrides and validate."""
    path = Path(path)
    raw = read_toml(path, "scenario")
    set_keys = []
    for text in overrides:
        section, key, value = parse_override(text)
        _apply_override(raw, section, key, value)
        set_keys.append(_qualified(section, key))
    return validate(raw, base_dir=path.parent, set_keys=tuple(set_keys))


# ---- writing the resolved scenario ---------------------------------------------------------------------------------

def scenario_document(s: dict) -> dict:
    """The resolved scenario as the nested dict that is written: SCHEMA's key order, every key present (a speed
    preset's resolved keys as the scenario gave them, so the file resolves to the same numbers again)."""
    given = s.get("speed_resolution", {}).get("given", {})
    doc: dict[str, Any] = {k: s[k] for k in _written_top_keys(s)}
    for section in SCHEMA:
        if not section:
            continue
        keys = s[section].keys() if section == "reading" else SCHEMA[section].keys()
        doc[section] = {k: given.get(f"{section}.{k}", s[section][k]) for k in keys}
    return doc


def _written_top_keys(s: dict) -> list[str]:
    """The top-level keys written and hashed: plausibility only when "off" (its default changes no file)."""
    return [k for k in SCHEMA[""] if k != "plausibility" or s.get(k, "check") != "check"]


def dumps_scenario(s: dict) -> str:
    """The resolved scenario as TOML text (tomli-w, the writer that pairs with tomllib; SCHEMA key order)."""
    return tomli_w.dumps(scenario_document(s))


def same_scenario(path: str | Path, s: dict) -> bool:
    """True when the TOML file at `path` (a run directory's scenario.toml) holds the resolved scenario `s`:
    compared as parsed TOML, so a different writer's formatting does not count. False when the file is absent or
    cannot be read as TOML (read_toml says why)."""
    try:
        return read_toml(path, "recorded scenario") == tomllib.loads(dumps_scenario(s))
    except ScenarioError:
        return False


def scenario_hash(s: dict) -> str:
    return hashlib.sha256(dumps_scenario(s).encode()).hexdigest()


def section_hash(s: dict, *sections: str) -> str:
    """Hash of some sections only (a stage's inputs), so that a change elsewhere does not invalidate it."""
    parts = []
    for sec in sections:
        items = [(k, s[k]) for k in _written_top_keys(s)] if sec == "" else sorted(s[sec].items())
        parts.append(f"[{sec}]\n{items!r}")
    text = "\n".join(parts)
    return hashlib.sha256(text.encode()).hexdigest()
