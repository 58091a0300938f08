"""Run an engine deck: build the command line (MPI launcher, ranks), stream its output to disk, show progress from
the engine's own thermo lines, and turn failures into one clear message (the engine's ERROR line + the log path)."""
from __future__ import annotations

import importlib.util
import os
import re
import shlex
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

ERROR_PATTERNS = (
    re.compile(r"^\s*(ERROR.*)$"),
    re.compile(r"^(.*Lost atoms.*)$", re.IGNORECASE),
    re.compile(r"^(.*MPI_ABORT.*)$"),
    re.compile(r"^(.*(?:Segmentation fault|signal \d+|Killed).*)$"),
)
STEP_LINE = re.compile(r"^\s*(\d+)\s+[-+0-9.eE]")


class EngineError(RuntimeError):
    """The engine failed: `line` is the engine's own error line, `log` the path of its full output."""

    def __init__(self, stage: str, line: str, log: Path, returncode: int | None):
        self.stage, self.line, self.log, self.returncode = stage, line, log, returncode
        super().__init__(f"{stage}: engine failed: {line} (exit code {returncode}; full output: {log})")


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
    for name in ("SLURM_NTASKS", "SLURM_CPUS_ON_NODE"):
        value = environ.get(name, "").split("(")[0].strip()   # SLURM_CPUS_ON_NODE may read like "4(x2)"
        if value.isdigit() and int(value) >= 1:
            return int(value)
    return max(1, len(os.sched_getaffinity(0)))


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
    return engine


def engine_env(engine: dict) -> dict:
    """The environment of the engine process: LAMMPS needs the venv's lib/ (libmpi.so.12 of the mpich wheel)."""
    env = dict(os.environ)
    if engine.get("name") == "lammps" and (Path(sys.prefix) / "lib").is_dir():
        lib = str(Path(sys.prefix) / "lib")
        env["LD_LIBRARY_PATH"] = lib + (":" + env["LD_LIBRARY_PATH"] if env.get("LD_LIBRARY_PATH") else "")
    return env


def engine_command(engine: dict, deck: str) -> list[str]:
    """The command that runs `deck` with the scenario's [engine] settings.

    ranks > 1 goes through the MPI launcher (`--allow-run-as-root` added for mpirun when running as root).
    `stdbuf -o0` keeps the engine's stdout unbuffered so that an aborting MPI run does not lose its ERROR line.
    """
    engine = resolve(engine)
    command = shlex.split(engine["executable"]) + ["-in", deck]
    if engine["ranks"] > 1:
        launcher = shlex.split(engine["mpi_launcher"])
        if os.path.basename(launcher[0]) == "mpirun" and os.geteuid() == 0 and "--allow-run-as-root" not in launcher:
            launcher.append("--allow-run-as-root")
        command = launcher + ["-n", str(engine["ranks"])] + command  # -n: mpirun, mpiexec and srun all take it
    if shutil.which("stdbuf"):
        command = ["stdbuf", "-o0", "-e0"] + command
    return command


def find_error(lines) -> str | None:
    for line in lines:
        for pattern in ERROR_PATTERNS:
            m = pattern.match(line)
            if m:
                return m.group(1).strip()
    return None


def run_engine(engine: dict, deck: str, workdir: Path, stage: str, total_steps: int,
               progress: bool = True) -> EngineResult:
    """Run the engine in `workdir` on `deck`; the screen output goes to workdir/stdout.txt.

    Progress (percent of steps, ETA) comes from the step column of the engine's thermo lines. Raises EngineError
    with the engine's ERROR line when it reports one, loses atoms, or exits non-zero.
    """
    workdir = Path(workdir)
    stdout_path = workdir / "stdout.txt"
    command = engine_command(engine, deck)
    executable = command[3] if command[0] == "stdbuf" else command[0]
    if shutil.which(executable) is None:
        raise EngineError(stage, f"executable not found: {executable!r} (engine.executable / engine.mpi_launcher)",
                          stdout_path, None)
    start = time.monotonic()
    bar = tqdm(total=total_steps, desc=f"{stage:>13}", unit="step", disable=not progress, dynamic_ncols=True,
               mininterval=0.5, bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} steps "
                                           "[{elapsed}<{remaining}, {rate_fmt}]")
    error_line = None
    last_step = 0
    with open(stdout_path, "w", encoding="utf-8") as out:
        # errors="replace": an aborting engine can print stray non-UTF-8 bytes (seen with LIGGGHTS ERROR output)
        proc = subprocess.Popen(command, cwd=workdir, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                encoding="utf-8", errors="replace",
                                bufsize=1, start_new_session=False, env=engine_env(engine))
        try:
            for line in proc.stdout:
                out.write(line)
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
    if error_line is not None or returncode != 0:
        raise EngineError(stage, error_line or "no ERROR line in the engine output", stdout_path, returncode)
    return EngineResult(wall_time_s=wall, returncode=returncode, stdout=stdout_path)


def engine_version(engine: dict, workdir: Path) -> str:
    """The engine's version string, read from the first line of its output of the finished run."""
    stdout = Path(workdir) / "stdout.txt"
    if stdout.exists():
        for line in stdout.read_text(errors="replace").splitlines()[:5]:
            if line.startswith(("LIGGGHTS", "LAMMPS")):
                return line.strip()
    return engine["name"]
