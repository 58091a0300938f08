"""Run an engine deck: build the command line (MPI launcher, ranks), stream its output to disk, show progress from
the engine's own thermo lines, and turn failures into one clear message (the engine's ERROR line + the log path)."""
from __future__ import annotations

import collections
import importlib.util
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from demspec.errors import StageError

ERROR_PATTERNS = (
    re.compile(r"^\s*(ERROR.*)$"),
    re.compile(r"^(.*Lost atoms.*)$", re.IGNORECASE),
    re.compile(r"^(.*MPI_ABORT.*)$"),
    re.compile(r"^(.*(?:Segmentation fault|signal \d+|Killed).*)$"),
)
STEP_LINE = re.compile(r"^\s*(\d+)\s+[-+0-9.eE]")


class EngineError(StageError):
    """The engine failed: `line` is the engine's own error line, `log` the path of its full output."""

    def __init__(self, stage: str, line: str, log: Path | None, returncode: int | None):
        self.stage, self.line, self.log, self.returncode = stage, line, log, returncode
        where = [f"exit code {returncode}"] if returncode is not None else []
        if log is not None and Path(log).exists():
            where.append(f"full output: {log}")
        super().__init__(f"{stage}: engine failed: {line}" + (f" ({'; '.join(where)})" if where else ""))


@dataclass
class EngineResult:
    wall_time_s: float
    returncode: int
    stdout: Path


VENV_BIN = Path(sys.prefix) / "bin"
LOG_NAMES = {"liggghts": "log.liggghts", "lammps": "log.lammps"}


def _lammps_binary() -> str:
    """The real `lmp` of the `lammps` wheel (site-packages/lammps/lmp), else the venv's `lmp` wrapper script."""
    spec = importlib.util.find_spec("lammps")
    for folder in (spec.submodule_search_locations or []) if spec else []:
        if (Path(folder) / "lmp").is_file():
            return str(Path(folder) / "lmp")
    return str(VENV_BIN / "lmp") if (VENV_BIN / "lmp").is_file() else "lmp"


def resolve_ranks(ranks, environ=None) -> int:
    """engine.ranks as a number of MPI ranks: an integer is kept; "auto" is the Slurm allocation inside a job
    (SLURM_NTASKS, else SLURM_CPUS_ON_NODE), else the cores this process may run on (os.sched_getaffinity)."""
    if ranks != "auto":
        return int(ranks)
    environ = os.environ if environ is None else environ
    slurm = _slurm_ranks(environ)
    return slurm if slurm is not None else max(1, len(os.sched_getaffinity(0)))


#: particles per rank below which one more MPI rank does not pay, per engine and stage kind ("granular": the
#: compaction's contacts and mesh/region walls; "bonded": the bonded stages), on a 2-core machine: engine.ranks =
#: "auto" runs a stage on floor(N / crossover) ranks, at least 1 and at most the free cores (or a sweep's share of
#: them). LIGGGHTS, measured on an idle machine (python -m bench.ranks, the poly law's box scaled; docs/results/,
#: speed): 2 ranks ran the dense granular window 1.00x at N = 247, 1.33x at 604, 1.34x at 1335, 1.40x at 1999, and
#: the bonded window 1.57x, 1.53x, 1.19x, 1.26x; 300 per rank (2 ranks from N = 600) keeps a margin above the
#: break-even at ~250. LAMMPS: bracketed only (2 ranks paid 1.8x at 3500 dense spheres, not at tiny's 200 on a
#: loaded machine; its compactions were too slow to run the sizes between here), so N >= 1500 (750 per rank)
RANK_CROSSOVER = {("liggghts", "granular"): 300, ("liggghts", "bonded"): 300,
                  ("lammps", "granular"): 750, ("lammps", "bonded"): 750}


def stage_kind(stage: str) -> str:
    """The kind of work a stage's time steps do, for the rank crossover: "granular" (contacts and walls, the
    compaction) or "bonded" (a bonded body: every other engine stage)."""
    return "granular" if stage == "compaction" else "bonded"


def _slurm_ranks(environ) -> int | None:
    for name in ("SLURM_NTASKS", "SLURM_CPUS_ON_NODE"):
        value = environ.get(name, "").split("(")[0].strip()   # SLURM_CPUS_ON_NODE may read like "4(x2)"
        if value.isdigit() and int(value) >= 1:
            return int(value)
    return None


def busy_cores(samples: int = 5, interval_s: float = 0.05) -> int:
    """Cores other processes keep busy now: the runnable tasks of /proc/loadavg (4th field, "running/total") minus
    this process, the median of a few samples; 0 where /proc/loadavg does not exist. Instantaneous, unlike the
    1-minute load average (which would still count this run's previous stage)."""
    import statistics
    import time

    counts = []
    for k in range(samples):
        try:
            running = int(Path("/proc/loadavg").read_text().split()[3].split("/")[0])
        except (OSError, IndexError, ValueError):
            return 0
        counts.append(max(0, running - 1))
        if k + 1 < samples:
            time.sleep(interval_s)
    return int(statistics.median(counts))


def stage_ranks(engine: dict, stage: str, n_particles: int, environ=None, busy: int | None = None
                ) -> tuple[int, str]:
    """The MPI ranks a stage of n_particles runs on, and the rule that chose them. An integer engine.ranks is kept;
    "auto" inside a Slurm job is the allocation (the job asked for it); else floor(N / RANK_CROSSOVER[engine,
    kind]) clipped to [1, free cores]: the cores (engine["ranks_cap"] when a sweep shares them out,
    demspec.local.run_scenario, else os.sched_getaffinity) less those other processes keep busy (busy_cores; `busy`
    overrides the measurement). An MPI rank that shares its core with another process waits for it at every
    exchange: on a loaded 2-core machine 2 ranks ran 2-20x slower than 1 (docs/speed.md, MPI)."""
    ranks = engine.get("ranks", 1)
    if ranks != "auto":
        return int(ranks), "engine.ranks"
    environ = os.environ if environ is None else environ
    slurm = _slurm_ranks(environ)
    if slurm is not None:
        return slurm, "auto: the Slurm allocation"
    cores = int(engine.get("ranks_cap") or max(1, len(os.sched_getaffinity(0))))
    kind = stage_kind(stage)
    per = RANK_CROSSOVER.get((engine.get("name", "liggghts"), kind), RANK_CROSSOVER[("liggghts", kind)])
    by_size = max(1, int(n_particles) // per)
    if by_size == 1:
        return 1, f"auto: {n_particles} particles, < 2 x {per} per rank ({engine.get('name')}, {kind} stage)"
    busy = busy_cores() if busy is None else busy
    free = max(1, cores - busy)
    chosen = min(by_size, free)
    return chosen, (f"auto: {n_particles} particles, >= {per} per rank pay on {engine.get('name')} ({kind} stage); "
                    f"{cores} core(s), {busy} busy with other processes")


def resolve(engine: dict) -> dict:
    """engine.executable / engine.mpi_launcher with per-engine defaults.

    LAMMPS (the PyPI `lammps[mpi]` wheel in this venv): an executable left at the LIGGGHTS default "liggghts" (or
    "lmp") means the wheel's `lmp`, and the default launcher "mpirun" means the venv's MPICH `mpiexec` (the wheel is
    built against MPICH; OpenMPI's mpirun cannot start it). Anything else (a cluster profile's paths) is kept.
    """
    engine = dict(engine)
    engine["ranks"] = resolve_ranks(engine.get("ranks", 1))
    if engine.get("name") == "lammps":
        if engine["executable"] in ("liggghts", "lmp"):
            engine["executable"] = _lammps_binary()
        if engine["mpi_launcher"] == "mpirun" and (VENV_BIN / "mpiexec").is_file():
            engine["mpi_launcher"] = str(VENV_BIN / "mpiexec")
    elif engine["mpi_launcher"] == "mpirun":
        engine["mpi_launcher"] = _openmpi_launcher()
    return engine


def _which_outside_venv(name: str) -> str | None:
    """`name` looked up on PATH as the shell would, with this venv's bin/ left out (an activated venv puts the
    lammps[mpi] wheel's MPICH `mpirun` first on PATH)."""
    venv = os.path.realpath(VENV_BIN)
    path = os.pathsep.join(d for d in os.environ.get("PATH", os.defpath).split(os.pathsep)
                           if d and os.path.realpath(d) != venv)
    return shutil.which(name, path=path)


def _openmpi_launcher() -> str:
    """The launcher of LIGGGHTS, which Debian builds with OpenMPI: its own `mpirun.openmpi` (or `orterun`), else the
    first `mpirun` on PATH outside this venv, whatever PATH says. MPICH's mpirun rejects `--allow-run-as-root` and
    would start the OpenMPI-built liggghts as independent copies, each computing the whole specimen."""
    for name in ("mpirun.openmpi", "orterun", "mpirun"):
        found = _which_outside_venv(name)
        if found:
            return found
    return "mpirun"


def _is_openmpi(launcher: str) -> bool:
    """An OpenMPI launcher (the one that wants `--allow-run-as-root` as root): not a file of this venv's MPICH."""
    name = os.path.basename(launcher)
    if name not in ("mpirun", "mpiexec", "mpirun.openmpi", "mpiexec.openmpi", "orterun"):
        return False
    found = shutil.which(launcher) if os.sep not in launcher else launcher
    return not (found and os.path.realpath(os.path.dirname(found)) == os.path.realpath(VENV_BIN))


def engine_env(engine: dict) -> dict:
    """The environment of the engine process: LAMMPS needs the venv's lib/ (libmpi.so.12 of the mpich wheel)."""
    env = dict(os.environ)
    if engine.get("name") == "lammps" and (Path(sys.prefix) / "lib").is_dir():
        lib = str(Path(sys.prefix) / "lib")
        env["LD_LIBRARY_PATH"] = lib + (":" + env["LD_LIBRARY_PATH"] if env.get("LD_LIBRARY_PATH") else "")
    return env


def engine_command(engine: dict, deck: str) -> list[str]:
    """The command that runs `deck` with the scenario's [engine] settings.

    ranks > 1 goes through the MPI launcher of the engine's own MPI (resolve: OpenMPI's for LIGGGHTS, the wheel's MPICH
    for LAMMPS), with `--allow-run-as-root` added for OpenMPI when running as root.
    `stdbuf -o0` keeps the engine's stdout unbuffered so that an aborting MPI run does not lose its ERROR line.
    """
    engine = resolve(engine)
    command = shlex.split(engine["executable"]) + ["-in", deck]
    if engine["ranks"] > 1:
        launcher = shlex.split(engine["mpi_launcher"])
        if _is_openmpi(launcher[0]) and os.geteuid() == 0 and "--allow-run-as-root" not in launcher:
            launcher.append("--allow-run-as-root")
        command = launcher + ["-n", str(engine["ranks"])] + command  # -n: mpirun, mpiexec and srun all take it
    if shutil.which("stdbuf"):
        command = ["stdbuf", "-o0", "-e0"] + command
    return command


def missing_programs(engine: dict) -> list[tuple[str, str]]:
    """The programs of the scenario's [engine] that cannot be started here: (key, program) for engine.executable
    and, with ranks > 1, engine.mpi_launcher (their first word, looked up on PATH like the shell does)."""
    engine = resolve(engine)
    wanted = [("engine.executable", engine["executable"])]
    if engine["ranks"] > 1:
        wanted.append(("engine.mpi_launcher", engine["mpi_launcher"]))
    missing = []
    for key, command in wanted:
        words = shlex.split(command)
        if not words or shutil.which(words[0]) is None:
            missing.append((key, words[0] if words else command))
    return missing


def _is_rule(line: str) -> bool:
    text = line.strip()
    return len(text) >= 10 and set(text) <= set("-=*#")


def last_words(lines, count: int = 3, width: int = 300) -> str:
    """What a program said last, as one line (cut to `width` characters). Launchers (OpenMPI, MPICH, srun) end
    with a block between rule lines ('-----'): its first paragraph is their message (e.g. mpirun's "There are not
    enough slots available ..."). Otherwise the last `count` non-empty lines joined by ' | '."""
    tail = [line.rstrip() for line in lines]
    while tail and (not tail[-1].strip() or _is_rule(tail[-1])):
        tail.pop()
    rules = [i for i, line in enumerate(tail) if _is_rule(line)]
    if rules:
        paragraph = []
        for line in tail[rules[-1] + 1:]:
            if not line.strip():
                if paragraph:
                    break
                continue
            paragraph.append(line.strip())
        text = " ".join(paragraph)
    else:
        text = " | ".join([line.strip() for line in tail if line.strip()][-count:])
    return text if len(text) <= width else text[:width] + "..."


def exit_description(returncode: int) -> str:
    """'exited with code N' or, for a negative code (a signal), 'was killed by SIGNAME'."""
    if returncode < 0:
        try:
            return f"was killed by {signal.Signals(-returncode).name}"
        except ValueError:
            return f"was killed by signal {-returncode}"
    return f"exited with code {returncode}"


def lost_atoms_advice(facts: dict | None) -> str:
    """What a 'Lost atoms' failure says besides the engine's line: the dt and wall speed used and the likely cause."""
    if not facts:
        return ""
    parts = [f"dt = {facts['dt_s']:.4g} s"]
    if facts.get("dt_critical_s"):
        parts[-1] += f" (critical step {facts['dt_critical_s']:.4g} s)"
    if facts.get("wall_speed_m_per_s"):
        parts.append(f"wall speed {facts['wall_speed_m_per_s']:.4g} m/s")
    if facts.get("stored_overlaps"):
        return ("; " + ", ".join(parts) + ": particles were thrown out of the body, most likely by broken bonds "
                "giving their pairs back the compaction's overlaps at once (fragmentation.json "
                "stored_force_over_f_rc: " + facts["stored_overlaps"] + "); compaction.unload = \"pressure\" "
                "lowers them before bonding (docs/breakage.md)")
    return ("; " + ", ".join(parts) + ": particles crossed a wall or left the box, most likely because the time "
            "step is too large for this packing (lower timestep.dt or raise timestep.beta) or the walls move too "
            "fast for the contact stiffness (lower the wall speed)")


def failure_facts(scenario: dict, stage: str, dt: float) -> dict:
    """The numbers a "Lost atoms" message names for `stage` of a scenario: dt [s], the critical step
    (physics.critical_time_step; bonds and contacts in parallel after fragmentation with contacts = "keep") and
    the fastest wall speed [m/s] of the stage."""
    from demspec.generator import estimates, physics

    facts = {"dt_s": dt, "wall_speed_m_per_s": {"compaction": max(scenario["compaction"]["wall_velocity"]),
                                                "compression": scenario["compression"]["wall_velocity"],
                                                "tension": scenario["compression"]["wall_velocity"],
                                                "brazilian": scenario["compression"]["wall_velocity"]}.get(stage)}
    try:
        m = scenario["material"]
        springs = 2 if stage != "compaction" and scenario["fragmentation"]["contacts"] == "keep" else 1
        facts["dt_critical_s"] = physics.critical_time_step(m["density"], m["youngs_modulus"], m["poisson_ratio"],
                                                            estimates.smallest_radius(scenario), springs)
    except (ValueError, OSError, KeyError):   # a file packing that moved: the message names dt and speed only
        pass
    return facts


def find_error(lines) -> str | None:
    for line in lines:
        for pattern in ERROR_PATTERNS:
            m = pattern.match(line)
            if m:
                return m.group(1).strip()
    return None


def run_engine(engine: dict, deck: str, workdir: Path, stage: str, total_steps: int,
               progress: bool = True, facts: dict | None = None) -> EngineResult:
    """Run the engine in `workdir` on `deck`; the screen output goes to workdir/stdout.txt.

    Progress (percent of steps, ETA) comes from the step column of the engine's thermo lines. Raises EngineError
    with the engine's ERROR line when it reports one, loses atoms, or exits non-zero (then, without an ERROR line,
    with the last lines the engine or its MPI launcher printed). `facts` (dt_s, dt_critical_s, wall_speed_m_per_s)
    are named in a "Lost atoms" message.
    """
    workdir = Path(workdir)
    stdout_path = workdir / "stdout.txt"
    missing = missing_programs(engine)
    if missing:
        raise EngineError(stage, "; ".join(f"{key}: program {program!r} not found on PATH" for key, program in missing),
                          None, None)
    command = engine_command(engine, deck)
    start = time.monotonic()
    bar = tqdm(total=total_steps, desc=f"{stage:>13}", unit="step", disable=not progress, dynamic_ncols=True,
               mininterval=0.5, bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} steps "
                                           "[{elapsed}<{remaining}, {rate_fmt}]")
    error_line = None
    last_step = 0
    tail: collections.deque[str] = collections.deque(maxlen=60)
    with open(stdout_path, "w", encoding="utf-8") as out:
        # errors="replace": an aborting engine can print stray non-UTF-8 bytes (seen with LIGGGHTS ERROR output)
        proc = subprocess.Popen(command, cwd=workdir, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                encoding="utf-8", errors="replace",
                                bufsize=1, start_new_session=False, env=engine_env(engine))
        try:
            for line in proc.stdout:
                out.write(line)
                tail.append(line)
                if error_line is None:
                    error_line = find_error([line])
                m = STEP_LINE.match(line)
                if m:
                    step = int(m.group(1))
                    if step > last_step:
                        bar.update(min(step, total_steps) - min(last_step, total_steps))
                        last_step = step
            returncode = proc.wait()
        except BaseException:
            proc.kill()
            proc.wait()
            raise
        finally:
            bar.close()
    wall = time.monotonic() - start
    if error_line is None:
        log = workdir / LOG_NAMES.get(engine.get("name"), "log.liggghts")
        if log.exists():
            error_line = find_error(log.read_text(errors="replace").splitlines())
    if error_line is not None and "lost atoms" in error_line.lower():
        error_line += lost_atoms_advice(facts)
    if error_line is None and returncode != 0:
        words = last_words(tail)
        error_line = (f"the engine {exit_description(returncode)} without an ERROR line; "
                      + (f"its last words: {words}" if words else "it printed nothing"))
    if error_line is not None or returncode != 0:
        raise EngineError(stage, error_line, stdout_path, returncode)
    return EngineResult(wall_time_s=wall, returncode=returncode, stdout=stdout_path)


def engine_version(engine: dict, workdir: Path) -> str:
    """The engine's version string, read from the first line of its output of the finished run."""
    stdout = Path(workdir) / "stdout.txt"
    if stdout.exists():
        for line in stdout.read_text(errors="replace").splitlines()[:5]:
            if line.startswith(("LIGGGHTS", "LAMMPS")):
                return line.strip()
    return engine["name"]
