"""The pipeline as data: the one table of stages and of test kinds. Imports nothing of demspec but layout.

Every module that needs a fact about a stage reads it from STAGE (or the helpers below): runner.stages (what to
prepare, what makes a stage complete), runner.chain (the Slurm jobs and their descriptions), the studies (which
stage a metric needs), postprocess.pipeline (which post function reads which stage folder) and the CLI (the
--stages choices, which stages need an engine). tests/fast/test_pipeline_table.py checks that every stage named
anywhere comes from here.

A loading test is chosen by the scenario's test kind (TEST_KINDS): the first three stages make the specimen, the
test kind names the loading stage(s) that follow: uniaxial compression (`compression`, the default), direct tension
(`tension`), confined compression (`confined`) or the Brazilian test of a disc (`brazilian`). A
metric of a loading stage (E_macro_Pa, strength_Pa, ...) comes from the scenario's loading stage: metric_stage()
and last_stage() take the scenario. docs/ARCHITECTURE.md shows how to add a stage and a test kind.

Names of code (`prepare`, `post`) are registry keys, resolved by the layer that owns the code (runner.stages.PREPARE,
postprocess.pipeline.POST): this module stays at the bottom of the import graph.
"""
from __future__ import annotations

from dataclasses import dataclass

from demspec.layout import END_WALLS, WALLS


@dataclass(frozen=True)
class Stage:
    name: str
    kind: str                       # "engine" (the engine time-steps it) or "python" (demspec computes it)
    upstream: tuple[str, ...]       # stages whose outputs it reads (their identities are part of its own)
    walls: tuple[str, ...]          # the walls present in its deck (thermo columns wall_<w>_*)
    outputs: tuple[str, ...]        # the files that make it complete (besides stage.json, and thermo.csv of an
                                    # engine stage)
    template: str | None            # templates/<engine>/<template> (engine stages)
    metrics: tuple[str, ...]        # the summary.json metrics computed from it (sweeps, calibration)
    headlines: tuple[str, ...]      # of those, the ones a complete stage must give (summary["missing_headlines"])
    description: str
    section: str                    # where the paper describes it (Maknickas et al. 2008)

    @property
    def is_engine(self) -> bool:
        return self.kind == "engine"


_ENGINE_OUTPUTS = ("final.dump", "final.restart", "particles.dump")
#: the metrics of a loading test run to failure (fragmentation.breakage = "strength"; postprocess.strength): in the
#: summary only when the bonds break, so they are metrics (sweeps, calibrate) but no headlines
FAILURE_METRICS = ("strength_Pa", "strain_at_peak", "n_bonds_broken", "bonds_broken_fraction",
                   "crack_initiation_stress_Pa")
#: what a loading stage gives (the failure metrics only when fragmentation.breakage = "strength")
_LOADING_METRICS = ("E_macro_Pa", "E_r2", "nu_macro") + FAILURE_METRICS
#: what a confined compression adds (postprocess.confined): sigma_3, the servo's largest relative error after the
#: consolidation, the peak deviatoric stress and the volumetric strain at the end
CONFINED_METRICS = ("confining_stress_Pa", "servo_error_max", "deviator_peak_Pa", "volumetric_strain_final")

TABLE: tuple[Stage, ...] = (
    Stage("compaction", "engine", (), WALLS, _ENGINE_OUTPUTS, "compaction.in.j2",
          ("D_initial", "D_transition", "T_transition", "D_final", "Z_min", "Z_max"), ("D_transition",),
          "triaxial compaction: six walls move inwards (Section 4.1)", "4.1"),
    Stage("fragmentation", "python", ("compaction",), (), ("bonded.data", "bonds.csv", "fragmentation.json"), None,
          ("Z_before_bonding", "Z_after_bonding"), ("Z_after_bonding",),
          "bonds between pairs closer than alpha (R_i + R_j), bonded data file (Section 4.2)", "4.2"),
    Stage("stabilisation", "engine", ("fragmentation",), (), _ENGINE_OUTPUTS + ("trajectories.dump",),
          "stabilisation.in.j2",
          ("distortion_percent", "distortion_max_during_percent", "distortion_robust_percent",
           "ke_translational_final_J", "ke_rotational_final_J"), ("distortion_percent",),
          "load-free stabilisation of the bonded body (Section 4.2)", "4.2"),
    Stage("compression", "engine", ("stabilisation", "fragmentation", "compaction"), END_WALLS, _ENGINE_OUTPUTS,
          "compression.in.j2", _LOADING_METRICS, ("E_macro_Pa", "nu_macro"),
          "uniaxial compression between the two end walls (Section 4.3)", "4.3"),
    Stage("tension", "engine", ("stabilisation", "fragmentation", "compaction"), END_WALLS, _ENGINE_OUTPUTS,
          "tension.in.j2", _LOADING_METRICS, ("E_macro_Pa", "nu_macro"),
          "direct tension: the particle layers at both ends (grips zlo, zhi) pulled apart", "-"),
    # confined (triaxial) compression: the four side walls servo-held at test.confining_stress (docs/confined.md)
    Stage("confined", "engine", ("stabilisation", "fragmentation", "compaction"), WALLS, _ENGINE_OUTPUTS,
          "confined.in.j2", _LOADING_METRICS + CONFINED_METRICS, ("E_macro_Pa", "nu_macro"),
          "confined compression: side walls servo-held at sigma_3, end walls loading", "-"),
    # the Brazilian test: a disc ([specimen] shape = "disc", axis y) split across its diameter along z
    Stage("brazilian", "engine", ("stabilisation", "fragmentation", "compaction"), END_WALLS, _ENGINE_OUTPUTS,
          "brazilian.in.j2", ("tensile_strength_Pa",) + FAILURE_METRICS, ("tensile_strength_Pa",),
          "Brazilian test: a disc loaded across a diameter between the two end walls", "-"),
)

STAGE: dict[str, Stage] = {s.name: s for s in TABLE}
STAGES: tuple[str, ...] = tuple(s.name for s in TABLE)                 # every stage, in pipeline order
STAGE_KINDS: dict[str, str] = {s.name: s.kind for s in TABLE}
ENGINE_STAGES: tuple[str, ...] = tuple(s.name for s in TABLE if s.kind == "engine")
PYTHON_STAGES: tuple[str, ...] = tuple(s.name for s in TABLE if s.kind == "python")
UPSTREAM: dict[str, tuple[str, ...]] = {s.name: s.upstream for s in TABLE}
STAGE_WALLS: dict[str, tuple[str, ...]] = {s.name: s.walls for s in TABLE}
DESCRIPTIONS: dict[str, str] = {s.name: s.description for s in TABLE}

#: the last step of a run and of a Slurm chain: metrics, fits, plots, summary.json and the report (demspec post)
POST = "post"
POST_DESCRIPTION = "metrics, fits, plots, summary.json and report (demspec post)"
JOB_STEPS: tuple[str, ...] = STAGES + (POST,)        # the steps of a chain: every stage, then post

#: the stage each metric is computed from in the default test kind (uniaxial compression: the first stage of the
#: table that names it); a scenario's own: metric_stage(metric, scenario)
METRIC_STAGE: dict[str, str] = {}
#: the headline results and the stage each comes from (default test kind)
HEADLINES: dict[str, str] = {}
for _s in TABLE:
    for _m in _s.metrics:
        METRIC_STAGE.setdefault(_m, _s.name)
    for _m in _s.headlines:
        HEADLINES.setdefault(_m, _s.name)
del _s, _m

# ---- test kinds --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TestKind:
    name: str
    loading: tuple[str, ...]        # the stages that load the specimen, after the specimen stages
    engines: tuple[str, ...]        # the engines that can run it
    description: str

    __test__ = False                # not a pytest test class


SPECIMEN_STAGES: tuple[str, ...] = ("compaction", "fragmentation", "stabilisation")
DEFAULT_TEST_KIND = "uniaxial_compression"
TEST_KINDS: dict[str, TestKind] = {
    "uniaxial_compression": TestKind("uniaxial_compression", ("compression",), ("liggghts", "lammps"),
                                     "uniaxial compression between two planar end walls (Section 4.3)"),
    "direct_tension": TestKind("direct_tension", ("tension",), ("liggghts", "lammps"),
                               "direct tension: the end layers gripped and pulled apart (YADE uniax.py)"),
    "confined_compression": TestKind("confined_compression", ("confined",), ("liggghts", "lammps"),
                                     "confined (triaxial) compression at test.confining_stress (docs/confined.md)"),
    "brazilian": TestKind("brazilian", ("brazilian",), ("lammps",),
                          "Brazilian test: a disc split between two planar walls (sigma_t = 2 P / (pi D t))"),
}


def test_kind(scenario: dict) -> TestKind:
    """The scenario's test kind (`test.kind`; uniaxial compression when the scenario has no [test] section)."""
    return TEST_KINDS[(scenario.get("test") or {}).get("kind", DEFAULT_TEST_KIND)]


test_kind.__test__ = False          # not a pytest test function


def stages_for(scenario: dict) -> tuple[str, ...]:
    """The stages a scenario runs, in order: the specimen stages, then its test kind's loading stages."""
    return SPECIMEN_STAGES + test_kind(scenario).loading


def job_steps(scenario: dict) -> tuple[str, ...]:
    """The steps of a scenario's chain: its stages, then post."""
    return stages_for(scenario) + (POST,)


def metric_stage(metric: str, scenario: dict | None = None) -> str:
    """The stage `metric` is computed from in `scenario` (its test kind's loading stage for a loading metric;
    METRIC_STAGE without a scenario). KeyError for an unknown metric."""
    stage = METRIC_STAGE[metric]
    if scenario is None:
        return stage
    own = [s for s in stages_for(scenario) if metric in STAGE[s].metrics]
    return own[-1] if own else stage


def upstream_closure(stages) -> tuple[str, ...]:
    """`stages` and every stage upstream of them, in pipeline order."""
    need, todo = set(), list(stages)
    while todo:
        s = todo.pop()
        if s not in need:
            need.add(s)
            todo.extend(UPSTREAM[s])
    return tuple(s for s in STAGES if s in need)


def last_stage(metrics, scenario: dict | None = None) -> str:
    """The last stage, in pipeline order, that any of `metrics` needs in `scenario` (KeyError for an unknown
    metric)."""
    needed = {metric_stage(m, scenario) for m in metrics}
    return [s for s in STAGES if s in needed][-1]
