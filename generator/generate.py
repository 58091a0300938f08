"""`demspec generate`: scenario -> packing, engine data file, wall meshes and the compaction deck in RUN_DIR.

RUN_DIR/
  scenario.toml        the resolved scenario (every key, defaults filled in)
  packing.csv          id,x,y,z,radius (SI)
  generate.json        what the generator reported (density overall and per layer, sizes, classes, dt)
  inputs/packing.data  the engine data file (atom type = size class)
  inputs/meshes/       wall_<xlo..zhi>.stl
  inputs/in.compaction the rendered compaction deck (runs with RUN_DIR/compaction/ as working directory)

Everything is written to a temporary folder first and moved in place only when complete, so a validation or
packing error writes nothing. Same scenario and seed -> byte-identical files.
"""
from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

import numpy as np

from demspec.generator import estimates, physics, shapes
from demspec.generator.datafile import write_granular_data
from demspec.generator.decks import compaction_deck, dt_source
from demspec.generator.packing import Packing, build_packing
from demspec.generator.packing_csv import write_packing_csv
from demspec.generator.scenario import dumps_scenario, scenario_hash
from demspec.generator.walls import write_wall_meshes
from demspec import layout

GENERATED = layout.GENERATED      # what generate writes (the run directory's vocabulary, demspec/layout.py, names it)


def box_bounds(scenario: dict, margin_fraction: float = 0.05):
    """Simulation box of the engine: the walls' box plus a margin on every side (boundary f f f)."""
    box = scenario["box"]
    size = np.array([box["x"], box["y"], box["z"]])
    margin = margin_fraction * size.max()
    return (-margin * np.ones(3)).tolist(), (size + margin).tolist()


def derived_physics(scenario: dict, radii, positions) -> dict:
    """The numbers `demspec info` prints and generate.json records (radii [m], positions N x 3 [m] of the packing)."""
    radii = np.asarray(radii, float)
    m = scenario["material"]
    classes = physics.classes_for_radii(radii, scenario["timestep"]["size_class_tolerance"])
    dt = estimates.stage_time_step(scenario, float(radii.min()))
    box = scenario["box"]
    solid = float(np.sum(physics.sphere_volume(radii)))
    compaction_time = physics.compaction_duration(scenario, solid)
    # the compression deck measures the body after stabilisation; before the run it is estimated from the packing
    length_after = physics.estimated_specimen_length(scenario, positions, radii, compaction_time)
    length_after = shapes.loading_length(scenario, length_after, float(radii.max()))   # a carved shape's own
    stages = {
        "compaction": compaction_time,
        "stabilisation": scenario["fragmentation"]["stabilisation_time"],
    }
    if scenario["test"]["kind"] == "direct_tension":     # the loading stage: tension, over the free length
        free = length_after - 2.0 * physics.grip_thickness(float(radii.max()))
        stages["tension"] = physics.tension_duration(scenario, max(free, 0.0))
    elif scenario["test"]["kind"] == "confined_compression":   # the consolidation's cap and the loading
        from demspec.generator.servo import consolidation_cap_time, loading_time_factor
        stages["confined"] = (consolidation_cap_time(scenario, (box["x"], box["y"], length_after))
                              + loading_time_factor(scenario) * physics.compression_duration(scenario, length_after, 0.0))
    else:                                                # compression, or the Brazilian test's end walls
        stages["brazilian" if scenario["test"]["kind"] == "brazilian" else "compression"] = \
            physics.compression_duration(scenario, length_after, physics.compression_wall_gap(float(radii.min())))
    table = physics.stiffness_table(classes, m)
    return {
        "n_particles": int(len(radii)),
        "initial_packing_density": solid / (box["x"] * box["y"] * box["z"]),
        "solid_volume_m3": solid,
        "size_classes": {
            "count": classes.count,
            "radii_m": classes.radii.tolist(),
            "edges_m": classes.edges.tolist(),
            "kn_bound": classes.bound,
            "tolerance": scenario["timestep"]["size_class_tolerance"],
            "kn_N_per_m": [table["kn"][i][i] for i in range(classes.count)],
            "kt_N_per_m": [table["kt"][i][i] for i in range(classes.count)],
            "kn_wall_N_per_m": [table["kn"][i][classes.count] for i in range(classes.count)],
        },
        "dt_s": dt,
        "dt_source": ("Eq. (14)" if scenario["timestep"]["dt"] == 0 else
                      "timestep.dt" if scenario["speed"]["preset"] == "paper" else dt_source(scenario)),
        "speed": scenario.get("speed_resolution", {"preset": scenario["speed"]["preset"]}),
        "dt_eq14_s": physics.time_step(m["density"], m["youngs_modulus"], m["poisson_ratio"], float(radii.min()),
                                       scenario["timestep"]["beta"]),
        "dt_critical_s": physics.scenario_critical_time_step(scenario, float(radii.min())),
        "stage_time_s": stages,
        "stage_steps": {k: physics.steps(v, dt) for k, v in stages.items()},
    }


def generate(scenario: dict, run_dir: Path) -> dict:
    """Build the packing and every input of the compaction stage into run_dir (atomically)."""
    run_dir = Path(run_dir)
    packing: Packing = build_packing(scenario["packing"], (scenario["box"]["x"], scenario["box"]["y"],
                                                          scenario["box"]["z"]), scenario["seed"])
    info = derived_physics(scenario, packing.radii, packing.positions)
    classes = physics.classes_for_radii(packing.radii, scenario["timestep"]["size_class_tolerance"])
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".generate-", dir=run_dir.parent))
    try:
        (tmp / layout.SCENARIO).write_text(dumps_scenario(scenario))
        write_packing_csv(packing, tmp / layout.PACKING_CSV)
        write_wall_meshes(tmp / layout.INPUT_MESHES, [0.0, 0.0, 0.0],
                          [scenario["box"]["x"], scenario["box"]["y"], scenario["box"]["z"]])
        lo, hi = box_bounds(scenario)
        write_granular_data(tmp / layout.PACKING_DATA, packing.positions, packing.radii, classes.assign(packing.radii),
                            scenario["material"]["density"], lo, hi, classes.count + 1,
                            title=f"demspec {scenario['name']} packing ({packing.info.get('kind', '')})")
        compaction_deck(scenario, classes, packing.radii, info["solid_volume_m3"], tmp / layout.COMPACTION_DECK,
                        data_file=f"../{layout.PACKING_DATA}", mesh_dir=f"../{layout.INPUT_MESHES}")
        # generate.json must be byte-identical for the same scenario: the generator's timing is left out of it
        packing_info = {k: v for k, v in packing.info.items() if k != "seconds"}
        report = {"scenario": scenario["name"], "scenario_hash": scenario_hash(scenario),
                  "packing": packing_info, "physics": info}
        (tmp / layout.GENERATE_JSON).write_text(json.dumps(report, indent=2, sort_keys=True, default=float) + "\n")
        report = dict(report, packing=packing.info)
        run_dir.mkdir(parents=True, exist_ok=True)
        for name in GENERATED:
            target = run_dir / name
            if target.is_dir():
                shutil.rmtree(target)
            elif target.exists():
                target.unlink()
            (tmp / name).rename(target)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return report
