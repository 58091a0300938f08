"""Is this run directory current for this scenario? The one answer, used by `demspec run / generate / submit`,
the sweeps, the calibration and the API.

A run directory is current for a resolved scenario when its scenario.toml holds that scenario (compared as parsed
TOML: another writer's formatting does not count; generator.scenario.same_scenario) and what `demspec generate`
writes for the stages is there (inputs/in.compaction, generate.json). A current run directory is not generated
again; whether its stages are done is the stages' own identities' business (runner.stages).
"""
from __future__ import annotations

from pathlib import Path

from demspec.layout import COMPACTION_DECK, GENERATE_JSON, scenario_path


def recorded_same(run_dir: Path, scenario: dict) -> bool:
    """RUN_DIR/scenario.toml holds `scenario` (False when it is absent or cannot be read as TOML)."""
    from demspec.generator.scenario import same_scenario

    return same_scenario(scenario_path(run_dir), scenario)


def holds_other(run_dir: Path, scenario: dict) -> bool:
    """RUN_DIR/scenario.toml exists and holds another scenario (a run that --force would overwrite)."""
    return scenario_path(run_dir).is_file() and not recorded_same(run_dir, scenario)


def why_not_current(run_dir: Path, scenario: dict) -> str | None:
    """None when RUN_DIR is current for `scenario`, else why not (one phrase)."""
    run_dir = Path(run_dir)
    if not scenario_path(run_dir).is_file():
        return "no scenario.toml"
    if not recorded_same(run_dir, scenario):
        return "its scenario.toml holds a different scenario"
    for name in (COMPACTION_DECK, GENERATE_JSON):
        if not (run_dir / name).is_file():
            return f"{name} missing"
    return None


def is_current(run_dir: Path, scenario: dict) -> bool:
    """RUN_DIR holds `scenario` and its generated inputs (see the module docstring)."""
    return why_not_current(run_dir, scenario) is None


def ensure_generated(scenario: dict, run_dir: Path) -> bool:
    """Generate RUN_DIR unless it is current for `scenario`; True when it generated."""
    if is_current(run_dir, scenario):
        return False
    from demspec.generator.generate import generate

    generate(scenario, Path(run_dir))
    return True
