"""The verify-speed verdict that applies to a run at the fast speed preset: one owner of where it is looked up,
whether it is about this scenario, and the sentence that names it (the headline of `demspec run`/`post` and
report.html both show that sentence, from summary.json's "speed_verdict").

`demspec verify-speed` (demspec.verify_speed) writes SWEEP_DIR/verdict.json, SWEEP_DIR = runs/<name>-verify-speed/
by default. A run's verdict is the first of RUN_DIR/../<name>-verify-speed/verdict.json and
./runs/<name>-verify-speed/verdict.json that reads; it is about the run's scenario when the scenario apart from its
seed and [speed] (identity) is the same, otherwise it is still named, "for another version of this scenario".
"""
from __future__ import annotations

import hashlib
import json
import warnings
from pathlib import Path

from demspec.layout import VERDICT, scenario_path, verify_speed_dir


def identity(s: dict) -> str:
    """sha256 of the resolved scenario apart from its seed and [speed]: what a verdict is about."""
    from demspec.generator.scenario import scenario_document

    doc = {k: v for k, v in scenario_document(s).items() if k not in ("seed", "speed")}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


def find_verdict(scenario: dict, run_dir: Path) -> dict | None:
    """{"path", "holds", "failing", "seeds", "same_scenario"} of the verdict for this scenario (module docstring),
    None when there is none."""
    name = verify_speed_dir(scenario["name"])
    for folder in (Path(run_dir).resolve().parent / name, Path("runs") / name):
        path = folder / VERDICT
        if path.is_file():
            try:
                v = json.loads(path.read_text())
            except (OSError, json.JSONDecodeError):
                continue
            return {"path": str(path), "holds": v.get("holds"), "failing": v.get("failing", []),
                    "seeds": v.get("seeds"), "same_scenario": v.get("scenario_identity") == identity(scenario)}
    return None


def for_run(run_dir: Path) -> dict | None:
    """The verdict of RUN_DIR's resolved scenario, {"path": None} when the scenario has none (not verified), None
    (with a warning) when RUN_DIR/scenario.toml does not load."""
    from demspec.errors import BadInput
    from demspec.generator.scenario import load_scenario

    path = scenario_path(Path(run_dir))
    try:
        scenario = load_scenario(path)
    except (OSError, BadInput) as exc:
        warnings.warn(f"{path}: {exc}; the speed preset's verify-speed verdict was not looked up")
        return None
    return find_verdict(scenario, run_dir) or {"path": None}


def sentence(v: dict) -> str:
    """"fast: verify-speed says it holds over seeds [...] (PATH)" or "fast, not verified for this scenario ..."."""
    if not v.get("path"):
        return "fast, not verified for this scenario (demspec verify-speed)"
    state = "holds" if v["holds"] else f"does NOT hold ({', '.join(v['failing'])})"
    other = "" if v["same_scenario"] else " -- for another version of this scenario"
    return f"fast: verify-speed says it {state} over seeds {v['seeds']} ({v['path']}){other}"
