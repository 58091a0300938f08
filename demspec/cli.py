"""The `demspec` command. Thin: each subcommand calls one function of generator/, runner/ or postprocess/;
the parser below is the one description of the commands (--help, the bash completion and README follow it).
Longer than ~500 lines because the parser (every command and option, ~150 lines) lives here with the commands;
the longer output (status tables, info, completion) is demspec/console.py. Errors become exit codes in main()."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from demspec import __version__, cli_calibrate
from demspec.errors import ScenarioError, UsageError
from demspec.generator.scenario import load_scenario
from demspec.layout import scenario_path
from demspec.pipeline import ENGINE_STAGES, STAGES
from demspec.console import (bash_completion, compare_sweeps, info_lines, print_chain_status,  # noqa: F401
                             print_sweep_status, speed_lines)   # speed_lines, print_*: read here by callers

EXIT_FAILURE, EXIT_BAD_INPUT = 1, 2

DESCRIPTION = """\
demspec builds a DEM solid specimen as Maknickas, Kacianauskas & Kutas (2008) did, from one scenario file
(decks/*.toml): it checks the scenario, packs the particles, writes LIGGGHTS or LAMMPS decks, runs the four stages
(compaction, fragmentation, stabilisation, compression) and reports the numbers beside the paper's."""

EPILOG = """\
a typical session:
  demspec info decks/tiny.toml                 what the scenario implies: stiffness, dt, steps per stage
  demspec run decks/tiny.toml -o runs/tiny     generate, run every stage, post-process; ends with the
                                               headline numbers (D_1, Z, distortion, E) and the report's path
  demspec post runs/tiny --e-window 0.001 0.005   post-process again, fitting E on another strain window
  demspec run decks/tiny.toml -o runs/tiny-a12 --set fragmentation.overlap_factor_alpha=1.2
  demspec compare runs/tiny runs/tiny-a12      the two runs' numbers and curves side by side
  demspec clean runs/tiny-a12 --dry-run        what `clean` would delete

A rerun of the same command skips the completed stages (an interrupted run keeps them); a changed scenario
reruns only the stages whose inputs changed. On a Slurm cluster: `demspec submit SCENARIO --profile P`, then
`demspec status RUN_DIR`. `demspec COMMAND --help` lists a command's options; README.md has the rest.

exit codes: 0 success, 1 engine or stage failure (the engine's ERROR line and its log are printed),
2 bad input (one line naming the key or file; nothing written)."""


def _fail(message: str, code: int) -> int:
    print(f"demspec: error: {message}", file=sys.stderr)
    return code


class _Parser(argparse.ArgumentParser):
    """argparse with the promise's one-line errors: 'demspec: error: <command>: <message>', exit 2."""

    def error(self, message):
        where = self.prog.removeprefix("demspec").strip()
        self.exit(EXIT_BAD_INPUT, f"demspec: error: {where + ': ' if where else ''}{message} "
                                  f"(see `{self.prog} --help`)\n")


def _output_path(text: str) -> Path:
    """-o RUN_DIR: a non-empty path ("" would silently mean the current directory)."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"{text!r} is an empty path; give a directory, or leave -o out for the "
                                         "default")
    return Path(text)


def default_run_dir(scenario: dict) -> Path:
    return Path("runs") / scenario["name"]


STAGE_STORE_HELP = ("keep finished stages in STORE/<stage>/<identity>/ and link them from the run directories; a stage "
                    "whose identity is already there is reused. The same STORE given to run, sweep and calibrate "
                    "shares their stages (e.g. --stage-store runs/.stages); `demspec clean --stages STORE` drops the "
                    "entries no run directory links to")


def _add_stage_store(p: argparse.ArgumentParser, default: str) -> None:
    p.add_argument("--stage-store", type=Path, default=None, metavar="STORE", help=f"{STAGE_STORE_HELP} ({default})")


def _add_scenario_args(p: argparse.ArgumentParser, writes: bool, default_dir: str = "runs/<scenario name>/",
                       metavar: str = "RUN_DIR") -> None:
    p.add_argument("scenario", type=Path, help="scenario file (decks/*.toml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a scenario key (repeatable), validated like the file")
    if writes:
        p.add_argument("-o", "--output", type=_output_path, default=None, metavar=metavar,
                       help=f"output directory (default {default_dir})")
        p.add_argument("--force", action="store_true",
                       help="overwrite a run directory made from a different scenario")
        p.add_argument("--wait-lock", action="store_true",
                       help="wait while another demspec writes to RUN_DIR (default: refuse, naming that writer)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="demspec", description=DESCRIPTION, epilog=EPILOG,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"demspec {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    p = sub.add_parser("info", help="print the derived physics of a scenario")
    _add_scenario_args(p, writes=False)
    p.add_argument("--rate", action="store_true",
                   help="also measure the engine's particle-steps/s on 2000 compaction steps and estimate run times")
    p = sub.add_parser("generate", help="write packing, data file, meshes and the compaction deck")
    _add_scenario_args(p, writes=True)
    p = sub.add_parser("run", help="run the stages in order (resumable)")
    _add_scenario_args(p, writes=True)
    p.add_argument("--stages", default="all", help=f"comma-separated stages: {','.join(STAGES)} (default all)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--no-post", action="store_true", help="do not run `demspec post` after the last stage")
    _add_stage_store(p, "default: none, the stages are folders of RUN_DIR")
    p.add_argument("--json", action="store_true",
                   help="print the headline numbers as JSON on stdout (stage messages go to stderr)")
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
    p.add_argument("run_b", type=Path, nargs="?", default=None,
                   help="the second run (omit it for a sweep directory: its variants side by side)")
    p.add_argument("-o", "--output", type=_output_path, default=None, metavar="DIR",
                   help="where to write the comparison (default RUN_A/compare-<name of RUN_B>/)")
    p = sub.add_parser("sweep", help="run a scenario for every combination of --vary values (stages shared)",
                       description="Variants of one scenario, each a complete run directory SWEEP_DIR/<key=value>/; "
                                   "stages whose inputs are identical run once and are shared. SCENARIO may be a "
                                   "sweep file (decks/*.sweep.toml) holding scenario, [set], [vary], zip and jobs, or a "
                                   "sweep directory (resumed as recorded). -o default: runs/<scenario name>-sweep/.")
    _add_scenario_args(p, writes=True, default_dir="runs/<scenario name>-sweep/", metavar="SWEEP_DIR")
    _add_stage_store(p, "default: SWEEP_DIR/.stages")
    p.add_argument("--vary", action="append", default=[], metavar="KEY=V1,V2,...|KEY=LO:HI:N",
                   help="a key and its values: a list, or N evenly spaced values from LO to HI (repeatable)")
    p.add_argument("--zip", action="store_true", help="pair the --vary lists element by element (no product)")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="variant stages run at a time (default: cores // engine.ranks)")
    p.add_argument("--stages", default="all",
                   help=f"comma-separated stages to run in every variant: {','.join(STAGES)} (default all)")
    p.add_argument("--no-post", action="store_true", help="do not post-process the variants")
    p.add_argument("--variant", type=int, default=None, metavar="I",
                   help="with a sweep directory: only its I-th variant (0-based; what a Slurm array task runs)")
    p.add_argument("--submit", action="store_true", help="submit the sweep to Slurm instead of running it here")
    p.add_argument("--profile", type=Path, default=None, metavar="CLUSTER.toml", help="cluster profile (--submit)")
    p.add_argument("--dry-run", action="store_true",
                   help="list the variants and their overrides, run nothing (with --submit: print the job scripts)")
    p = sub.add_parser("verify-speed", help="does the fast speed preset hold for a scenario? (fast vs a slower "
                                            "reference over K seeds)",
                       description="Runs SCENARIO at the fast preset and at a slower reference (its own rates, or half "
                                   "the preset's inertial numbers, whichever is slower) over K seeds as one sweep "
                                   "(shared stages run once); prints for each headline metric the paired difference "
                                   "against the seed scatter and a verdict, written to SWEEP_DIR/verdict.json "
                                   "(-o default: runs/<scenario name>-verify-speed/). A later `demspec run` of the "
                                   "scenario at the fast preset names the verdict.")
    p.add_argument("scenario", type=Path, help="scenario file (decks/*.toml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a scenario key (repeatable; not seed or [speed])")
    p.add_argument("--seeds", type=int, default=3, metavar="K", help="seeds (default 3, at least 2)")
    p.add_argument("-o", "--output", type=_output_path, default=None, metavar="SWEEP_DIR",
                   help="study directory (default runs/<scenario name>-verify-speed/)")
    p.add_argument("--jobs", type=int, default=None, metavar="N", help="variant stages at a time (default: cores)")
    p.add_argument("--force", action="store_true", help="reuse a study directory of a different scenario")
    p.add_argument("--json", action="store_true", help="print the verdict as JSON")
    cli_calibrate.add_parser(sub, _add_scenario_args, _add_stage_store)
    p = sub.add_parser("post", help="metrics, fits, plots and report of a run directory")
    p.add_argument("run_dir", type=Path)
    p.add_argument("--e-window", nargs=2, type=float, default=None, metavar=("STRAIN_LO", "STRAIN_HI"),
                   help="fit E on this axial-strain window instead of the automatic linear segment")
    p.add_argument("--json", action="store_true", help="print the headline numbers as JSON")
    p = sub.add_parser("clean", help="delete a run directory (after checking that demspec made it), or --stages: "
                                     "the entries of a stage store no run directory links to")
    p.add_argument("run_dir", type=Path, nargs="?", default=None)
    p.add_argument("--stages", type=Path, default=None, metavar="STORE",
                   help="instead of a run directory: drop the entries of the stage store STORE that no run directory "
                        "links to (those listed in STORE/.users/<stage>/<identity> or found under STORE's parent)")
    p.add_argument("--dry-run", action="store_true", help="list what would be deleted, delete nothing")
    p = sub.add_parser("completion", help="print a bash completion script",
                       description="print a bash completion script; use: eval \"$(demspec completion bash)\"")
    p.add_argument("shell", choices=["bash"])
    return parser


def cmd_info(args) -> int:
    from demspec.generator.generate import derived_physics
    from demspec.generator.packing import build_packing

    s = load_scenario(args.scenario, args.overrides)
    packing = build_packing(s["packing"], (s["box"]["x"], s["box"]["y"], s["box"]["z"]), s["seed"],
                            base_dir=args.scenario.parent)
    d = derived_physics(s, packing.radii, packing.positions)
    print("\n".join(info_lines(s, d)))
    if args.rate:
        rate, startup = measure_rate(args.scenario, args.overrides, d["dt_s"])
        from demspec.console import rate_lines

        print("\n".join(rate_lines(s, d, rate, resolve_ranks(s["engine"]["ranks"]), startup)))
    return 0


def resolve_ranks(ranks) -> int:
    from demspec.runner.engine import resolve_ranks as resolve

    return resolve(ranks)


LOOP_TIME = r"Loop time of ([0-9.eE+-]+) on \d+ procs for (\d+) steps with (\d+) atoms"


def measure_rate(scenario_path: Path, overrides: list[str], dt: float, steps: int = 2000) -> tuple[float, float]:
    """(particle-steps/s of the time-step loop, start-up seconds) of the scenario's compaction deck over its first
    `steps` steps, in a throw-away run. The loop rate is the engine log's "Loop time of T ... for S steps with N
    atoms" (S N / T; both engines print it); the start-up (reading the data file and meshes, the first neighbour
    lists, writing the restart) is the stage's wall time less T, paid once per stage. Without that line: the
    stage's particle-steps/s over its wall time and no start-up."""
    import re
    import tempfile

    from demspec.generator.generate import generate
    from demspec.runner.stages import RunContext, run_stages

    # the paper preset: a fast preset would rescale compaction.time by its wall-speed factor (the rate per
    # particle-step is the same); `steps` steps of the given dt are then >= `steps` steps of the scenario's own dt
    s = load_scenario(scenario_path, list(overrides) + ["speed.preset='paper'", "compaction.stop='time'",
                                                        f"compaction.time={steps * dt!r}"])
    with tempfile.TemporaryDirectory(prefix="demspec-rate-") as tmp:
        run_dir = Path(tmp) / "run"
        generate(s, run_dir)
        ctx = RunContext(run_dir=run_dir, scenario=s, progress=False, log=lambda message: None)
        info = run_stages(ctx, ("compaction",))["compaction"]
        loops = [m for log in sorted((run_dir / "compaction").glob("log.*"))
                 for m in re.findall(LOOP_TIME, log.read_text(errors="replace"))]
        if not loops:
            return info["particle_steps_per_s"], 0.0
        loop_s, loop_steps, atoms = (float(x) for x in loops[-1])
        return loop_steps * atoms / max(loop_s, 1e-9), max(0.0, info["wall_time_s"] - loop_s)


def parse_stages(text: str) -> tuple[str, ...]:
    """--stages: "all" or comma-separated names of the stage table (demspec.pipeline.STAGES)."""
    stages = STAGES if text == "all" else tuple(x.strip() for x in text.split(","))
    for stage in stages:
        if stage not in STAGES:
            raise UsageError("--stages", stage, "must be among " + ", ".join(STAGES))
    return stages


def _hold_run_lock(args, run_dir: Path) -> None:
    """Take RUN_DIR's lock (runner.rundir.run_lock) until the command returns (released by main)."""
    from demspec.runner.rundir import run_lock

    lock = run_lock(run_dir, wait=args.wait_lock)
    stack = getattr(args, "exit_stack", None)
    if stack is None:
        import atexit

        lock.acquire()
        atexit.register(lock.release)
    else:
        stack.enter_context(lock)
    from demspec.runner.chain import refuse_foreign_chain

    refuse_foreign_chain(run_dir)             # nor beside a submitted chain (unless this is one of its jobs)


def check_creatable_dir(run_dir: Path, key: str = "-o", probe: bool = True) -> None:
    """Refuse a run directory that cannot be made before anything is written: a path with a control character
    (it would break the job scripts' lines), an existing file, a path through a file, or (probe) a place where
    no directory can be created (e.g. under /proc, a read-only file system): a temporary directory is made and
    removed at once in the nearest existing ancestor."""
    import tempfile

    from demspec.generator.scenario import _control_characters

    text = str(run_dir)
    if _control_characters(text) or any("\ud800" <= c <= "\udfff" for c in text):
        raise UsageError(key, text, "a directory path on one line of UTF-8 text (no control characters)")
    if run_dir.exists() and not run_dir.is_dir():
        raise UsageError(key, text, "is a file, not a directory")
    ancestor = run_dir.absolute()
    while not ancestor.exists():
        if ancestor.parent == ancestor:
            break
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise UsageError(key, text, f"cannot be created: {ancestor} is a file, not a directory")
    if probe:
        try:
            Path(tempfile.mkdtemp(prefix=".demspec-probe-", dir=ancestor)).rmdir()
        except OSError as exc:
            raise UsageError(key, text, f"cannot be created in {ancestor} ({exc.strerror})") from None


def _prepare_run_dir(args, s: dict) -> Path:
    """The run directory of a writing command, checked before anything is written: it can be created
    (check_creatable_dir) and does not hold a run of a different scenario (unless --force)."""
    from demspec.generator.scenario import read_toml
    from demspec.runner.current import recorded_same

    run_dir = args.output or default_run_dir(s)
    check_creatable_dir(run_dir)
    existing = scenario_path(run_dir)
    if (existing.exists() or existing.is_symlink()) and not args.force:
        try:
            read_toml(existing, "recorded scenario")
        except ScenarioError as exc:
            raise UsageError("-o", str(run_dir), f"holds a scenario.toml that cannot be read ({exc.allowed}); use "
                                                    "--force to overwrite the run or -o another directory") from None
        if not recorded_same(run_dir, s):
            raise UsageError("-o", str(run_dir), "holds a run of a different scenario; use --force to overwrite "
                                                    "it or -o another directory")
    return run_dir


def cmd_generate(args) -> int:
    from demspec.generator.generate import generate

    s = load_scenario(args.scenario, args.overrides)
    from demspec.runner.rundir import run_lock

    run_dir = _prepare_run_dir(args, s)
    with run_lock(run_dir, wait=args.wait_lock):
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


def _require_engine(s: dict, stages) -> None:
    """`run` needs the engine's programs here (generate and submit do not: decks are also made for a cluster)."""
    from demspec.runner.engine import missing_programs

    if not set(stages) & set(ENGINE_STAGES):
        return
    missing = missing_programs(s["engine"])
    if missing:
        key, program = missing[0]
        raise ScenarioError(key, program, "no such program on PATH: install the engine or set " + key
                            + " (`generate` and `submit --dry-run` work without it)")


def cmd_run(args) -> int:
    from demspec.runner.current import ensure_generated
    from demspec.runner.stages import RunContext, run_stages

    s = load_scenario(args.scenario, args.overrides)
    stages = parse_stages(args.stages)
    run_dir = _prepare_run_dir(args, s)
    _require_engine(s, stages)                # a missing engine is refused before anything is written
    _hold_run_lock(args, run_dir)             # one writer of RUN_DIR: generate, stages and post
    ensure_generated(s, run_dir)
    # with --json, stdout carries only the JSON: the stage messages go to stderr
    log = (lambda message: print(message, file=sys.stderr)) if args.json else print
    ctx = RunContext(run_dir=run_dir, scenario=s, progress=not args.no_progress, log=log,
                     stage_store=args.stage_store, wait_lock=args.wait_lock)
    run_stages(ctx, stages)
    if args.no_post:
        log(f"post-processing skipped (--no-post): demspec post {run_dir}")
        return 0
    problem = _post_problem(_post_and_print(run_dir, None, args.json))
    if problem:   # the stages ran; say clearly what post could not give
        print(f"demspec: warning: {problem}", file=sys.stderr)
    return 0


def _post_problem(summary: dict) -> str | None:
    """One line naming the damaged files (summary["errors"]) and the missing headline results with why, or None."""
    parts = list(summary.get("errors") or [])
    parts += [f"no {key}: {why}" for key, why in (summary.get("missing_headlines") or {}).items()]
    return "; ".join(parts) or None


def _post_and_print(run_dir: Path, e_window, as_json: bool) -> dict:
    """Post-process run_dir and print its headline numbers (the closing block, or JSON)."""
    import tomllib

    from demspec import postprocess
    from demspec.postprocess.report import format_headline, headline_numbers

    summary = postprocess.post(run_dir, e_window=e_window)
    scenario = tomllib.loads(scenario_path(run_dir).read_text())
    numbers = headline_numbers(summary, scenario, run_dir)
    print(json.dumps(numbers, indent=2) if as_json else format_headline(numbers))
    return summary


def _require_recorded_scenario(run_dir: Path) -> None:
    """A run directory's scenario.toml must read as TOML (not binary, UTF-8): else exit 2 naming the file."""
    from demspec.generator.scenario import read_toml

    read_toml(scenario_path(run_dir), "RUN_DIR/scenario.toml")


def cmd_post(args) -> int:
    if not scenario_path(args.run_dir).is_file():
        raise UsageError("RUN_DIR", str(args.run_dir), "is not a demspec run directory (no scenario.toml)")
    _require_recorded_scenario(args.run_dir)
    problem = _post_problem(_post_and_print(args.run_dir, tuple(args.e_window) if args.e_window else None,
                                            args.json))
    return _fail(problem, EXIT_FAILURE) if problem else 0


def _tree_size(path: Path) -> int:
    """Bytes under path (a file, a link or a folder; links are not followed)."""
    if path.is_symlink() or path.is_file():
        return path.lstat().st_size
    return sum(p.lstat().st_size for p in path.rglob("*") if p.is_symlink() or p.is_file())


def cmd_clean(args) -> int:
    """Delete a run directory, only one that demspec generated (scenario.toml and generate.json in it) and that no
    other demspec holds (its lock). A stage linked from a stage store loses its link, the store keeps the stage."""
    from demspec.runner import rundir

    if (args.run_dir is None) == (args.stages is None):
        raise UsageError("RUN_DIR", " ".join(str(x) for x in (args.run_dir, args.stages) if x is not None) or None,
                         "clean takes a RUN_DIR or --stages STORE (one of them)")
    if args.stages is not None:
        return clean_store(args.stages, args.dry_run)
    run_dir = args.run_dir
    if not ((run_dir / rundir.SCENARIO).is_file() and (run_dir / rundir.GENERATE_JSON).is_file()):
        raise UsageError("RUN_DIR", str(run_dir), f"is not a demspec run directory (no {rundir.SCENARIO} and "
                                                     f"{rundir.GENERATE_JSON} in it); nothing removed")
    with rundir.run_lock(run_dir):           # LockError (exit 1) while a run, generate or submit writes there
        entries = sorted(p for p in run_dir.iterdir() if p.name != rundir.LOCK)
        sizes = {p: _tree_size(p) for p in entries}
        verb = "would remove" if args.dry_run else "removing"
        print(f"{verb} {run_dir}/ ({sum(sizes.values()) / 1e6:.3g} MB):")
        for p in entries:
            if p.is_symlink():
                print(f"  {p.name} -> {p.readlink()}  (a link: the link goes, its target stays)")
            else:
                print(f"  {p.name}{'/' if p.is_dir() else ''}  {sizes[p] / 1e6:.3g} MB")
        if (run_dir / rundir.JOBS).is_dir():
            print(f"  note: {rundir.JOBS}/ records a submitted job chain; `demspec cancel {run_dir}` stops jobs "
                  "still queued")
        if not args.dry_run:
            for p in entries:
                rundir.remove_path(p)
    if not args.dry_run:
        run_dir.rmdir()
    return 0


def clean_store(store: Path, dry_run: bool) -> int:
    """`demspec clean --stages STORE`: drop the store entries no run directory links to (runner.store)."""
    from demspec.runner import store as stage_store

    if not store.is_dir() or not any((store / s).is_dir() for s in STAGES):
        raise UsageError("--stages", str(store), "is not a stage store (no <stage>/ folder in it)")
    drop = stage_store.unreferenced_entries(store)
    kept = len(stage_store.store_entries(store)) - len(drop)
    sizes = {entry: _tree_size(entry) for _, _, entry in drop}
    verb = "would remove" if dry_run else "removing"
    print(f"{verb} {len(drop)} entr{'y' if len(drop) == 1 else 'ies'} of {store}/ that no run directory links to "
          f"({sum(sizes.values()) / 1e6:.3g} MB); {kept} linked entr{'y' if kept == 1 else 'ies'} kept")
    for stage, ident, entry in drop:
        print(f"  {stage}/{ident}/  {sizes[entry] / 1e6:.3g} MB")
        if not dry_run:
            stage_store.drop_entry(store, stage, ident)
    return 0


def cmd_completion(args) -> int:
    print(bash_completion(build_parser()), end="")
    return 0


def cmd_submit(args) -> int:
    from demspec.runner import arrays, chain, sweep

    if sweep.is_sweep_file(args.scenario):             # a study: one job array per stage (runner/arrays.py)
        spec = sweep.load_sweep_file(args.scenario)
        st = sweep.make_study(spec["scenario"], spec["varies"], spec["overrides"] + args.overrides,
                              zipped=spec["zip"], out=args.output or spec["output"])
        return arrays.submit_sweep(st, profile=args.profile, jobs=spec["jobs"], dry_run=args.dry_run, force=args.force)
    s = load_scenario(args.scenario, args.overrides)
    run_dir = args.output or default_run_dir(s)   # chain.submit checks it against the scenario with the profile applied
    check_creatable_dir(run_dir, probe=not args.dry_run)   # a dry run writes nothing: the path may be a cluster's
    return chain.submit(s, run_dir, profile=args.profile, dry_run=args.dry_run, scenario_path=args.scenario,
                        overrides=args.overrides, force=args.force, wait_lock=args.wait_lock)


def cmd_status(args) -> int:
    from demspec.runner import sweep

    if sweep.is_study_dir(args.run_dir):
        return print_sweep_status(args.run_dir)
    return print_chain_status(args.run_dir)


def cmd_cancel(args) -> int:
    from demspec.runner import chain, sweep

    is_sweep = sweep.is_study_dir(args.run_dir)
    cancelled = chain.cancel(args.run_dir, key="SWEEP_DIR" if is_sweep else "RUN_DIR")
    if not cancelled:
        what = "the sweep" if is_sweep else "the chain"
        print(f"{args.run_dir}: no job of {what} is pending or running; nothing to cancel")
        return 0
    print("cancelled " + ", ".join(f"{j['job_id']} ({j['stage']})" for j in cancelled))
    return 0


def cmd_compare(args) -> int:
    from demspec.postprocess import compare
    from demspec.runner import sweep

    if sweep.is_study_dir(args.run_a) or sweep.is_study_dir(args.run_b):
        return compare_sweeps(args.run_a, args.run_b, args.output)
    if args.run_b is None:
        raise UsageError("RUN_B", None, "compare needs two run directories (or one sweep directory)")
    for run_dir in (args.run_a, args.run_b):
        if not scenario_path(run_dir).is_file():
            raise UsageError("RUN_DIR", str(run_dir), "is not a demspec run directory (no scenario.toml)")
        _require_recorded_scenario(run_dir)
    out = args.output or args.run_a / f"compare-{args.run_b.name}"
    return compare.compare(args.run_a, args.run_b, out)


COMMANDS = {"info": cmd_info, "generate": cmd_generate, "run": cmd_run, "submit": cmd_submit, "status": cmd_status,
            "cancel": cmd_cancel, "compare": cmd_compare, "post": cmd_post, "clean": cmd_clean,
            "completion": cmd_completion}


def cmd_sweep(args) -> int:
    from demspec import local
    from demspec.runner import arrays, sweep, vary

    if args.output is not None:
        check_creatable_dir(args.output, probe=not (args.submit and args.dry_run))

    jobs = args.jobs
    if jobs is not None and jobs < 1:
        raise UsageError("--jobs", jobs, "must be an integer >= 1")
    stages = parse_stages(args.stages)
    if args.variant is not None:
        if not args.scenario.is_dir():
            raise UsageError("--variant", args.variant, "needs a sweep directory as SCENARIO")
        return local.run_variant_task(args.scenario, args.variant, stages, post=not args.no_post)
    if args.scenario.is_dir():
        if args.vary or args.overrides:
            raise UsageError("--vary", " ".join(args.vary + args.overrides),
                             "a sweep directory is resumed as recorded (no --vary or --set)")
        st = sweep.study_from_dir(args.scenario)
        if args.stage_store is not None:
            st.stage_store = args.stage_store.resolve()
        args.force = True            # its variants are checked against their own scenario.toml
    elif sweep.is_sweep_file(args.scenario):
        spec = sweep.load_sweep_file(args.scenario)
        varies = spec["varies"] + [vary.parse_vary(v, repeats=spec["zip"] or args.zip) for v in args.vary]
        st = sweep.make_study(spec["scenario"], varies, spec["overrides"] + args.overrides,
                              zipped=spec["zip"] or args.zip, out=args.output or spec["output"],
                              stage_store=args.stage_store)
        jobs = jobs or spec["jobs"]
    else:
        st = sweep.make_study(args.scenario, [vary.parse_vary(v, repeats=args.zip) for v in args.vary],
                              args.overrides, zipped=args.zip, out=args.output, stage_store=args.stage_store)
    if args.submit:
        return arrays.submit_sweep(st, profile=args.profile, jobs=jobs, dry_run=args.dry_run, force=args.force)
    if args.dry_run:             # a local sweep: list the variants, run and write nothing
        print(sweep.plan_text(st))
        return 0
    local.run_sweep(st, jobs=jobs, force=args.force, stages=stages, post=not args.no_post)
    return 0


def cmd_verify_speed(args) -> int:
    from demspec import verify_speed

    if args.jobs is not None and args.jobs < 1:
        raise UsageError("--jobs", args.jobs, "must be an integer >= 1")
    log = (lambda message: print(message, file=sys.stderr)) if args.json else print
    v = verify_speed.run(args.scenario, args.seeds, args.overrides, out=args.output, jobs=args.jobs,
                         force=args.force, log=log)
    print(json.dumps(v, indent=2) if args.json else verify_speed.format_verdict(v))
    return 0


COMMANDS.update({"sweep": cmd_sweep, "calibrate": cli_calibrate.cmd_calibrate, "verify-speed": cmd_verify_speed})


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Python warnings (e.g. post's "nu from 2 dump frames only") as one line each, without source lines."""
    text = " ".join(str(message).split())
    print(f"demspec: warning: {text}", file=file if file is not None else sys.stderr)


def main(argv=None) -> int:
    """Run one command; every error demspec raises on purpose becomes one line and errors.exit_code (2 bad input, 1
    a failure), here and nowhere else."""
    import contextlib
    import warnings

    from demspec.errors import DemspecError, exit_code
    from demspec.generator.packing import PackingError

    args = build_parser().parse_args(argv)
    warnings.showwarning = _one_line_warning
    try:
        with contextlib.ExitStack() as args.exit_stack:     # locks a command takes are released on return
            return COMMANDS[args.command](args)
    except PackingError as exc:                              # bad input from the generator (a ValueError)
        return _fail(str(exc), EXIT_BAD_INPUT)
    except DemspecError as exc:
        return _fail(str(exc), exit_code(exc))
    except KeyboardInterrupt:
        return _fail("interrupted; completed stages are kept, rerun to finish", 130)
    except Exception as exc:   # the last resort: never a traceback, but one line that asks for a bug report
        text = " ".join(str(exc).split()) or "(no message)"
        return _fail(f"internal error {type(exc).__name__}: {text}. This is a bug in demspec: please report it "
                     f"with the command line (completed stages are kept)", EXIT_FAILURE)


if __name__ == "__main__":
    sys.exit(main())
