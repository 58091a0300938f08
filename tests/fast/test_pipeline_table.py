"""The stage table (demspec/pipeline.py) is the one description of a stage: every stage named anywhere comes from
it. And the layers import downwards only: generator nothing of runner or postprocess, runner nothing of
postprocess (checked in a fresh interpreter, by the modules an import loads)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import DECKS
from demspec import cli, pipeline
from demspec.pipeline import ENGINE_STAGES, JOB_STEPS, METRIC_STAGE, POST, STAGE, STAGES, TABLE


def test_the_cli_stages_come_from_the_table():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for command in ("run", "sweep"):
        help_text = next(a.help for a in sub.choices[command]._actions if a.dest == "stages")
        assert ",".join(STAGES) in help_text
    assert cli.parse_stages("all") == STAGES
    assert cli.parse_stages(",".join(reversed(STAGES))) == tuple(reversed(STAGES))
    with pytest.raises(cli.UsageError, match="must be among " + ", ".join(STAGES)):
        cli.parse_stages("loading")


def test_the_slurm_job_steps_come_from_the_table():
    from demspec.runner import chain
    from demspec.runner.profile import load_profile

    assert JOB_STEPS == STAGES + (POST,)
    assert list(load_profile(None)["walltime"]) == list(JOB_STEPS)
    for scenario in ({}, {"test": {"kind": "direct_tension"}}):
        steps = pipeline.job_steps(scenario)
        assert set(steps) <= set(JOB_STEPS)
        assert [chain.script_name(s, scenario) for s in steps] == [f"{i + 1:02d}-{s}.sh" for i, s in enumerate(steps)]
    assert set(chain.STEP_DESCRIPTIONS) == set(JOB_STEPS)
    assert all(chain.STEP_DESCRIPTIONS[s.name] == s.description for s in TABLE)


def test_the_runner_registries_are_keyed_by_the_table():
    from demspec.runner import stages

    assert tuple(stages.PREPARE) == STAGES
    assert stages.ENGINE_OUTPUTS == {s: STAGE[s].outputs for s in ENGINE_STAGES}


def test_the_post_registry_is_keyed_by_the_table():
    from demspec.postprocess import pipeline as post

    assert set(post.POST) == set(STAGES)
    assert post.HEADLINES is pipeline.HEADLINES
    assert all(STAGE[stage] and metric in STAGE[stage].metrics for metric, stage in post.HEADLINES.items())


def test_studies_read_which_stage_a_metric_needs_from_the_table():
    from demspec.runner import vary

    first = {}
    for s in TABLE:
        for m in s.metrics:
            first.setdefault(m, s.name)
    assert METRIC_STAGE == first
    assert pipeline.last_stage(["Z_after_bonding"]) == "fragmentation"
    assert pipeline.last_stage(["E_macro_Pa", "D_transition"]) == "compression"
    # a loading metric comes from the scenario's test kind's loading stage
    tension = {"test": {"kind": "direct_tension"}}
    assert pipeline.metric_stage("strength_Pa", tension) == "tension"
    assert pipeline.metric_stage("strength_Pa", {}) == "compression"
    assert pipeline.metric_stage("Z_after_bonding", tension) == "fragmentation"
    assert pipeline.last_stage(["E_macro_Pa", "D_transition"], tension) == "tension"
    assert all(set(k.loading) <= set(STAGES) for k in pipeline.TEST_KINDS.values())
    assert pipeline.stages_for(tension) == ("compaction", "fragmentation", "stabilisation", "tension")
    assert pipeline.job_steps({}) == ("compaction", "fragmentation", "stabilisation", "compression", POST)
    assert vary.parse_target("Z_after_bonding=10")[0] in METRIC_STAGE
    with pytest.raises(vary.UsageError, match="must be a scalar metric"):
        vary.parse_target("not_a_metric=1")


def test_the_sweep_arrays_are_the_table_stages_then_collect(tmp_path):
    from demspec.runner import arrays, scheduler, sweep, vary
    from demspec.runner.jobs import physics_of
    from demspec.runner.profile import load_profile
    from demspec.runner.scheduler.fake import FakeScheduler

    study = sweep.make_study(DECKS / "tiny.toml", [vary.parse_vary("compression.wall_velocity=0.4,0.5")],
                             out=tmp_path / "s")
    with scheduler.use(FakeScheduler(echo=False)):
        arrays.submit_sweep(study, profile=None, dry_run=True, log=lambda m: None)
    physics = physics_of(study.variants[0].scenario, study.variants[0].run_dir, generated=False)
    jobs = arrays.render_arrays(study, load_profile(None), physics, 1, "now")
    assert [j.stage for j in jobs] == [*pipeline.stages_for(study.base), arrays.COLLECT]


# ---- the import graph --------------------------------------------------------------------------------------------

def _loaded(module: str) -> list[str]:
    """The demspec modules a fresh interpreter has loaded after `import module`."""
    code = (f"import sys, json; import {module}; "
            "print(json.dumps(sorted(m for m in sys.modules if m.startswith('demspec'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    return json.loads(out)


@pytest.mark.parametrize("module", ["demspec.generator.generate", "demspec.generator.decks",
                                    "demspec.generator.scenario", "demspec.generator.walls"])
def test_generator_imports_nothing_from_runner_or_postprocess(module):
    above = [m for m in _loaded(module) if m.startswith(("demspec.runner", "demspec.postprocess"))]
    assert above == [], f"{module} loads {above}"


@pytest.mark.parametrize("module", ["demspec.runner.stages", "demspec.runner.rundir", "demspec.runner.chain",
                                    "demspec.runner.arrays", "demspec.runner.sweep", "demspec.runner.current",
                                    "demspec.runner.scheduler.fake"])
def test_runner_imports_nothing_from_postprocess(module):
    above = [m for m in _loaded(module) if m.startswith("demspec.postprocess")]
    assert above == [], f"{module} loads {above}"


@pytest.mark.parametrize("folder, above", [("generator", ("demspec.runner", "demspec.postprocess")),
                                           ("runner", ("demspec.postprocess",))])
def test_no_import_upwards_even_inside_a_function(folder, above):
    """The source of each module (imports inside functions too) names no module of a layer above it."""
    root = Path(__file__).resolve().parents[2] / folder
    offenders = [f"{path.relative_to(root.parent)}:{n}: {line.strip()}" for path in sorted(root.rglob("*.py"))
                 for n, line in enumerate(path.read_text().splitlines(), 1)
                 if line.strip().startswith(("from ", "import ")) and any(a in line for a in above)]
    assert offenders == []


@pytest.mark.parametrize("module", ["demspec.layout", "demspec.pipeline", "demspec.errors"])
def test_the_bottom_modules_import_nothing_of_demspec_but_each_other(module):
    others = [m for m in _loaded(module) if m not in ("demspec", "demspec.layout", "demspec.pipeline",
                                                        "demspec.errors")]
    assert others == []


def test_no_module_of_the_demspec_package_shadows_an_api_function():
    """demspec.calibrate, demspec.sweep ... stay the API's functions once every top-level module is imported."""
    import importlib

    import demspec

    root = Path(demspec.__file__).parent
    for path in root.glob("*.py"):
        if path.stem != "__init__":
            importlib.import_module(f"demspec.{path.stem}")
    assert all(callable(getattr(demspec, name)) for name in demspec.API)
