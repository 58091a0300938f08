"""The `demspec` command. Thin: each subcommand calls one function of generator/, runner/ or postprocess/.

    demspec info SCENARIO                 derived physics: k_n, k_t per size class, dt, steps per stage, D0
    demspec generate SCENARIO [-o DIR]    packing, data file, wall meshes, compaction deck
    demspec run SCENARIO [-o DIR]         generate (if needed) and run the stages in order, then post
    demspec submit SCENARIO [--profile P] one Slurm job per stage, chained (afterok), the last runs post
    demspec status RUN_DIR / cancel RUN_DIR
    demspec post RUN_DIR                  metrics, fits, plots, summary.json, report

Exit codes: 0 success, 1 engine or stage failure, 2 bad input (nothing written).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from demspec.generator.scenario import ScenarioError, dumps_scenario, load_scenario

EXIT_FAILURE, EXIT_BAD_INPUT = 1, 2


def _fail(message: str, code: int) -> int:
    print(f"demspec: error: {message}", file=sys.stderr)
    return code


def default_run_dir(scenario: dict) -> Path:
    return Path("runs") / scenario["name"]


def _add_scenario_args(p: argparse.ArgumentParser, writes: bool) -> None:
    p.add_argument("scenario", type=Path, help="scenario file (decks/*.toml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a scenario key (repeatable), validated like the file")
    if writes:
        p.add_argument("-o", "--output", type=Path, default=None, metavar="RUN_DIR",
                       help="run directory (default runs/<scenario name>/)")
        p.add_argument("--force", action="store_true",
                       help="overwrite a run directory made from a different scenario")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="demspec", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("info", help="print the derived physics of a scenario")
    _add_scenario_args(p, writes=False)
    p.add_argument("--rate", action="store_true",
                   help="also measure the engine's particle-steps/s on 2000 compaction steps and estimate run times")
    p = sub.add_parser("generate", help="write packing, data file, meshes and the compaction deck")
    _add_scenario_args(p, writes=True)
    p = sub.add_parser("run", help="run the stages in order (resumable)")
    _add_scenario_args(p, writes=True)
    p.add_argument("--stages", default="all",
                   help="comma-separated stages: compaction,fragmentation,stabilisation,compression (default all)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--no-post", action="store_true", help="do not run `demspec post` after the last stage")
    p = sub.add_parser("submit", help="submit the stages as chained Slurm jobs (one job per stage)")
    _add_scenario_args(p, writes=True)
    p.add_argument("--profile", type=Path, default=None, metavar="CLUSTER.toml",
                   help="cluster profile (partition, account, tasks, wall times, modules, launcher)")
    p.add_argument("--dry-run", action="store_true", help="print the job scripts and sbatch commands only")
    p = sub.add_parser("status", help="state of each stage of a run (pending / running / done / failed)")
    p.add_argument("run_dir", type=Path)
    p = sub.add_parser("cancel", help="cancel the submitted job chain of a run")
    p.add_argument("run_dir", type=Path)
    p = sub.add_parser("compare", help="table and overlaid plots of two runs' metrics (e.g. LIGGGHTS vs LAMMPS)")
    p.add_argument("run_a", type=Path)
    p.add_argument("run_b", type=Path)
    p.add_argument("-o", "--output", type=Path, default=None, metavar="DIR",
                   help="where to write the comparison (default RUN_A/compare-<name of RUN_B>/)")
    p = sub.add_parser("post", help="metrics, fits, plots and report of a run directory")
    p.add_argument("run_dir", type=Path)
    p.add_argument("--e-window", nargs=2, type=float, default=None, metavar=("STRAIN_LO", "STRAIN_HI"),
                   help="fit E on this axial-strain window instead of the automatic linear segment")
    return parser


def cmd_info(args) -> int:
    from demspec.generator.generate import derived_physics
    from demspec.generator.packing import build_packing

    s = load_scenario(args.scenario, args.overrides)
    packing = build_packing(s["packing"], (s["box"]["x"], s["box"]["y"], s["box"]["z"]), s["seed"],
                            base_dir=args.scenario.parent)
    d = derived_physics(s, packing.radii)
    c = d["size_classes"]
    print(f"scenario            {s['name']}: {s['description']}")
    print(f"particles           {d['n_particles']} ({s['packing']['kind']})")
    print(f"initial density     D0 = {d['initial_packing_density']:.4f} (solid volume / box volume)")
    print(f"size classes        {c['count']} (atom types 1..{c['count']}; walls type {c['count'] + 1}); "
          f"k_n of any pair within {100 * c['kn_bound']:.2f} % of its exact Eq. (9) value "
          f"(tolerance {100 * c['tolerance']:.1f} %)")
    print(f"  {'class':>5} {'radius [m]':>12} {'k_n [N/m] Eq.9':>15} {'k_t [N/m] Eq.10':>16} {'k_n wall [N/m]':>15}")
    for i in range(c["count"]):
        print(f"  {i + 1:>5} {c['radii_m'][i]:>12.5g} {c['kn_N_per_m'][i]:>15.5g} {c['kt_N_per_m'][i]:>16.5g} "
              f"{c['kn_wall_N_per_m'][i]:>15.5g}")
    print(f"time step           dt = {d['dt_s']:.5g} s ({d['dt_source']}; Eq. (14) gives {d['dt_eq14_s']:.5g} s, "
          f"critical {d['dt_critical_s']:.5g} s)")
    for stage, steps in d["stage_steps"].items():
        print(f"  {stage:<17} {d['stage_time_s'][stage]:.6g} s = {steps} steps")
    if args.rate:
        rate = measure_rate(args.scenario, args.overrides, d["dt_s"])
        print(f"measured rate       {rate:.3g} particle-steps/s ({s['engine']['name']}, {s['engine']['ranks']} rank(s), "
              f"first 2000 steps of compaction: the gas phase, dense stages run slower)")
        for stage, steps in d["stage_steps"].items():
            print(f"  {stage:<17} ~{steps * d['n_particles'] / rate / 60:.1f} min at that rate")
    return 0


def measure_rate(scenario_path: Path, overrides: list[str], dt: float, steps: int = 2000) -> float:
    """particle-steps/s of the scenario's compaction deck over its first `steps` steps, in a throw-away run."""
    import tempfile

    from demspec.generator.generate import generate
    from demspec.runner.stages import RunContext, run_stages

    s = load_scenario(scenario_path, list(overrides) + ["compaction.stop='time'", f"compaction.time={steps * dt!r}"])
    with tempfile.TemporaryDirectory(prefix="demspec-rate-") as tmp:
        run_dir = Path(tmp) / "run"
        generate(s, run_dir)
        ctx = RunContext(run_dir=run_dir, scenario=s, progress=False, log=lambda message: None)
        return run_stages(ctx, ("compaction",))["compaction"]["particle_steps_per_s"]


def _prepare_run_dir(args, s: dict) -> Path:
    """Refuse to overwrite a run directory made from a different scenario (unless --force)."""
    run_dir = args.output or default_run_dir(s)
    existing = run_dir / "scenario.toml"
    if existing.is_file() and existing.read_text() != dumps_scenario(s) and not args.force:
        raise ScenarioError("-o", str(run_dir), "holds a run of a different scenario; use --force to overwrite it "
                                                "or -o another directory")
    return run_dir


def cmd_generate(args) -> int:
    from demspec.generator.generate import generate

    s = load_scenario(args.scenario, args.overrides)
    run_dir = _prepare_run_dir(args, s)
    report = generate(s, run_dir)
    p, d = report["packing"], report["physics"]
    print(f"generated {run_dir}: {d['n_particles']} particles, D0 = {d['initial_packing_density']:.4f}, "
          f"{d['size_classes']['count']} size class(es), dt = {d['dt_s']:.4g} s")
    if "radius_mean" in p:
        print(f"  radii: mean {p['radius_mean']:.4g} m, std {p['radius_std']:.3g} m, size ratio "
              f"{p.get('size_ratio', 1.0):.3f}" + (f"; honoured: {p['honoured']}" if p.get("honoured") else ""))
    if "layer_densities" in p:
        print("  per-layer density: " + " ".join(f"{x:.3f}" for x in p["layer_densities"]))
    return 0


def cmd_run(args) -> int:
    from demspec.generator.generate import generate
    from demspec.runner.stages import STAGES, RunContext, run_stages

    s = load_scenario(args.scenario, args.overrides)
    stages = STAGES if args.stages == "all" else tuple(x.strip() for x in args.stages.split(","))
    for stage in stages:
        if stage not in STAGES:
            raise ScenarioError("--stages", stage, "must be among " + ", ".join(STAGES))
    run_dir = _prepare_run_dir(args, s)
    existing = run_dir / "scenario.toml"
    if not (existing.is_file() and existing.read_text() == dumps_scenario(s)
            and (run_dir / "inputs" / "in.compaction").is_file()):
        generate(s, run_dir)
    ctx = RunContext(run_dir=run_dir, scenario=s, progress=not args.no_progress)
    run_stages(ctx, stages)
    if not args.no_post:
        try:
            from demspec import postprocess
        except ImportError:
            return 0
        postprocess.post(run_dir)
    return 0


def cmd_post(args) -> int:
    from demspec import postprocess

    if not (args.run_dir / "scenario.toml").is_file():
        raise ScenarioError("RUN_DIR", str(args.run_dir), "is not a demspec run directory (no scenario.toml)")
    summary = postprocess.post(args.run_dir, e_window=tuple(args.e_window) if args.e_window else None)
    print(json.dumps(summary, indent=2, default=str)[:4000])
    return 0


def cmd_submit(args) -> int:
    from demspec.runner import hpc

    s = load_scenario(args.scenario, args.overrides)
    run_dir = args.output or default_run_dir(s)   # hpc.submit checks it against the scenario with the profile applied
    return hpc.submit(s, run_dir, profile=args.profile, dry_run=args.dry_run, scenario_path=args.scenario,
                      overrides=args.overrides, force=args.force)


def cmd_status(args) -> int:
    from demspec.runner import hpc

    return hpc.status(args.run_dir)


def cmd_cancel(args) -> int:
    from demspec.runner import hpc

    return hpc.cancel(args.run_dir)


def cmd_compare(args) -> int:
    from demspec.postprocess import compare

    for run_dir in (args.run_a, args.run_b):
        if not (run_dir / "scenario.toml").is_file():
            raise ScenarioError("RUN_DIR", str(run_dir), "is not a demspec run directory (no scenario.toml)")
    out = args.output or args.run_a / f"compare-{args.run_b.name}"
    return compare.compare(args.run_a, args.run_b, out)


COMMANDS = {"info": cmd_info, "generate": cmd_generate, "run": cmd_run, "submit": cmd_submit, "status": cmd_status,
            "cancel": cmd_cancel, "compare": cmd_compare, "post": cmd_post}


def main(argv=None) -> int:
    from demspec.generator.packing import PackingError
    from demspec.runner.engine import EngineError
    from demspec.runner.stages import StageError

    args = build_parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except (ScenarioError, PackingError) as exc:
        return _fail(str(exc), EXIT_BAD_INPUT)
    except (EngineError, StageError) as exc:
        return _fail(str(exc), EXIT_FAILURE)
    except KeyboardInterrupt:
        return _fail("interrupted; completed stages are kept, rerun to finish", 130)


if __name__ == "__main__":
    sys.exit(main())
