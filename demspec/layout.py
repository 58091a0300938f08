"""The shared vocabulary of a run directory: the walls and every file name in it. Imports nothing of demspec.

generator, runner and postprocess take these names from here (through runner.rundir, which adds the functions
that read and write the records); no other module spells a path of the run directory.

    RUN_DIR/
      scenario.toml              the resolved scenario (every key, defaults filled in)          generate
      packing.csv                id,x,y,z,radius (SI), ids 1..N = the engine atom ids             generate
      generate.json              {"scenario", "scenario_hash", "packing": {..}, "physics": {..}} generate
      inputs/packing.data        engine data file of the packing (atom type = size class)         generate
      inputs/meshes/wall_<w>.stl the six box walls, w in WALLS                                    generate
      inputs/in.compaction       the rendered compaction deck (run from RUN_DIR/compaction/)      generate
      <stage>.partial/           a stage at work (its deck rendered first, then run)              runner.stages
      <stage>/                   a completed stage (a folder, or a link into a stage store)       runner.stages
        stage.json               its record, written last: identity, inputs, steps, timing
      .lock                      the one writer of this run directory
      jobs/                      `demspec submit`: NN-<stage>.sh, their output, jobs.json         runner.chain
      metrics/ plots/ vtk/ summary.json report.md report.html compare-<run>/                     postprocess
"""
from __future__ import annotations

from pathlib import Path

# ---- walls: the six box faces; z is the long axis --------------------------------------------------------------
WALLS = ("xlo", "xhi", "ylo", "yhi", "zlo", "zhi")
SIDE_WALLS = ("xlo", "xhi", "ylo", "yhi")
END_WALLS = ("zlo", "zhi")

# ---- the run directory's files ----------------------------------------------------------------------------------
SCENARIO = "scenario.toml"
PACKING_CSV = "packing.csv"
GENERATE_JSON = "generate.json"
INPUTS = "inputs"
PACKING_DATA = "inputs/packing.data"
INPUT_MESHES = "inputs/meshes"
COMPACTION_DECK = "inputs/in.compaction"
GENERATED = (SCENARIO, PACKING_CSV, GENERATE_JSON, INPUTS)   # what `demspec generate` writes
STAGE_JSON = "stage.json"
SUMMARY_JSON = "summary.json"
REPORT_MD = "report.md"
REPORT_HTML = "report.html"
METRICS = "metrics"
PLOTS = "plots"
VTK = "vtk"
JOBS = "jobs"
JOBS_JSON = "jobs.json"
LOCK = ".lock"

# ---- a study directory (sweep or calibration) -------------------------------------------------------------------
SWEEP_RECORD = "sweep.json"
SWEEP_CSV = "sweep.csv"
CALIBRATION_JSON = "calibration.json"
CALIBRATION_CSV = "calibration.csv"
CALIBRATION_METRICS_PNG = "calibration_metrics.png"     # in DIR/plots/: each metric against each key
CALIBRATION_RESIDUAL_PNG = "calibration_residual.png"   # in DIR/plots/: the residual over the evaluations
STORE = ".stages"                     # the shared stage store of a study directory
VERDICT = "verdict.json"              # `demspec verify-speed`: the fast preset's verdict for the scenario


def verify_speed_dir(scenario_name: str) -> str:
    """The default name of a scenario's verify-speed study directory (under runs/, or beside a run directory)."""
    return f"{scenario_name}-verify-speed"


def mesh_name(wall: str) -> str:
    return f"wall_{wall}.stl"


def deck_name(stage: str) -> str:
    return f"in.{stage}"


def stage_dir(run_dir: Path, stage: str) -> Path:
    return Path(run_dir) / stage


def partial_dir(run_dir: Path, stage: str) -> Path:
    return Path(run_dir) / f"{stage}.partial"


def stage_json(run_dir: Path, stage: str) -> Path:
    return stage_dir(run_dir, stage) / STAGE_JSON


def scenario_path(run_dir: Path) -> Path:
    return Path(run_dir) / SCENARIO


def summary_path(run_dir: Path) -> Path:
    return Path(run_dir) / SUMMARY_JSON
