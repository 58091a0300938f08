"""The run directory: the one owner of its layout, its records, its readers, its identities and its lock.

Everything that reads or writes a run directory (runner.stages, runner.chain, postprocess, the CLI) takes the names
below from here (or from demspec.layout, where they are defined); no other module spells a path of the run directory.

The layout itself (every file of RUN_DIR and who writes it) is drawn once, in demspec/layout.py's docstring, and
described in docs/run-directory.md.

Stages: the table demspec.pipeline.TABLE (name, kind, upstream stages, walls, outputs, template, metrics) is the
one description; the names are re-exported here (STAGES, STAGE_KINDS, ENGINE_STAGES, UPSTREAM, ...).

Stage identity: a stage is what it really consumes. `identity(parts)` hashes a dict {what: digest} built by
runner.stages from the rendered deck (comments stripped, `deck_digest`), every existing file the deck names
(`deck_files`; a data file without its title line, `file_digest`), the code version of a Python stage
(`code_digest`) and the identities of its upstream stages (UPSTREAM). stage.json keeps the parts, so what changed
between two runs can be read off.

Stage store (sweeps, and runs and calibrations given --stage-store): a finished stage may live in
STORE/<stage>/<identity>/ (`store_entry`); a run directory then holds RUN_DIR/<stage> as a relative symbolic link to
it. Later decks name files as ../<stage>/<file>, which resolve through the link. A stage store entry is written by
one writer (a lock STORE/<stage>/<identity>.lock). Every run directory linked to an entry is listed in
STORE/.users/<stage>/<identity> (one absolute path a line, `place`), so that `demspec clean --stages STORE` can drop
the entries no run directory links to any more (runner/store.py).

Size: a little over ~500 lines: the records, identities, store placement and lock of one run directory.
"""
from __future__ import annotations

import ast
import hashlib
import inspect
import json
import marshal
import os
import re
import shutil
import socket
import sys
import time
import uuid
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

# the vocabulary (walls, file names) is demspec.layout's and the stage table demspec.pipeline's; the engine readers
# (dump, thermo) live in runner/readers.py. Re-exported here: the run directory's readers and writers in one place.
from demspec.errors import LockError, StageError  # noqa: F401
from demspec.layout import (COMPACTION_DECK, END_WALLS, GENERATE_JSON, GENERATED, INPUT_MESHES, INPUTS,  # noqa: F401
                            JOBS, JOBS_JSON, LOCK, PACKING_CSV, PACKING_DATA, SCENARIO, SIDE_WALLS, STAGE_JSON,
                            SUMMARY_JSON, WALLS, deck_name, mesh_name, partial_dir, scenario_path, stage_dir,
                            stage_json, summary_path)
from demspec.pipeline import (DESCRIPTIONS, ENGINE_STAGES, PYTHON_STAGES, STAGE_KINDS, STAGE_WALLS,  # noqa: F401
                              STAGES, UPSTREAM)
from demspec.runner.readers import (THERMO_REQUIREMENTS, DumpFormatError, Frame, MissingColumnsError,  # noqa: F401
                                    NonFiniteWarning, ThermoError, TruncatedFrameWarning, has_columns, iter_dump,
                                    read_last_frame, read_thermo, require_columns)

def stage_folder(run_dir: Path, stage: str) -> tuple[Path | None, str | None]:
    """(folder, status): RUN_DIR/<stage>/ is "complete", RUN_DIR/<stage>.partial/ "partial" (running or aborted),
    (None, None) when the stage has not started."""
    for d, status in ((stage_dir(run_dir, stage), "complete"), (partial_dir(run_dir, stage), "partial")):
        if d.is_dir():
            return d, status
    return None, None


# ---- JSON records -------------------------------------------------------------------------------------------------

def read_json(path: Path) -> dict | None:
    """A JSON record as a dict, or None when it is missing, unreadable or not an object (a record being written)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) else None


def write_json(path: Path, data: dict) -> Path:
    """Write a JSON record atomically (temporary file, then rename): a reader sees the old record or the new."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True, default=_json_default) + "\n")
    tmp.rename(path)
    return path


def _json_default(value):
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {value!r}")


def read_stage_record(run_dir: Path, stage: str) -> dict | None:
    """RUN_DIR/<stage>/stage.json (None when the stage is not complete)."""
    return read_json(stage_json(run_dir, stage))


def read_generate(run_dir: Path) -> dict | None:
    return read_json(Path(run_dir) / GENERATE_JSON)


def generate_summary(run_dir: Path) -> dict:
    """What summary.json["generate"] carries: the achieved initial packing density, N, the packing kind and the
    keys the generator honoured (generate.json keeps them under "packing" and "physics")."""
    g = read_generate(run_dir)
    if not g:
        return {}
    p, d = g.get("packing") or {}, g.get("physics") or {}
    out = {"achieved_density": p.get("packing_density", d.get("initial_packing_density")),
           "n_particles": p.get("n_particles", d.get("n_particles")),
           "kind": p.get("kind"), "honoured": p.get("honoured")}
    for key in ("target_density", "layer_densities", "radius_mean", "radius_std", "size_ratio"):
        if key in p:
            out[key] = p[key]
    return {k: v for k, v in out.items() if v is not None}


def read_packing(run_dir: Path) -> pd.DataFrame:
    """RUN_DIR/packing.csv as a DataFrame id,x,y,z,radius sorted by id, read by the one checked packing reader
    (generator.packing_csv.read_packing_csv; its errors name the file and line)."""
    from demspec.generator.packing_csv import read_packing_csv

    packing = read_packing_csv(Path(run_dir) / PACKING_CSV)
    frame = pd.DataFrame(packing.positions, columns=["x", "y", "z"])
    frame.insert(0, "id", np.arange(1, len(packing.radii) + 1, dtype=np.int64))
    frame["radius"] = packing.radii
    return frame


def packing_radii(run_dir: Path) -> np.ndarray:
    """Radii [m] of the generated packing, by atom id."""
    from demspec.generator.packing_csv import read_packing_csv

    return read_packing_csv(Path(run_dir) / PACKING_CSV).radii


# ---- identities -------------------------------------------------------------------------------------------------

_QUOTED_OR_COMMENT = re.compile(r'"[^"]*"|\'[^\']*\'|#.*')


def strip_comments(deck: str) -> str:
    """A deck without comments (from # to the end of a line, outside quotes), blank lines and trailing spaces: the
    header's dates and scenario hash, and the explanations, do not change what the engine does."""
    lines = []
    for line in deck.splitlines():
        line = _QUOTED_OR_COMMENT.sub(lambda m: "" if m.group(0).startswith("#") else m.group(0), line).rstrip()
        if line.strip():
            lines.append(line)
    return "\n".join(lines) + "\n"


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def deck_digest(deck_text: str) -> str:
    return _sha(strip_comments(deck_text).encode())


def file_digest(path: Path) -> str:
    """Digest of a file a stage reads: a deck without comments, an engine data file without its first line (the
    title, which the engine skips), any other file byte for byte."""
    path = Path(path)
    if path.name.startswith("in.") or path.suffix == ".in":
        return deck_digest(path.read_text(errors="replace"))
    data = path.read_bytes()
    if path.suffix == ".data":
        data = data.split(b"\n", 1)[1] if b"\n" in data else b""
    return _sha(data)


def deck_files(deck_text: str, run_dir: Path, stage: str, workdir: Path) -> dict[str, Path]:
    """{name as the deck writes it: path} of every existing file the deck names (tokens of its commands, comments
    aside). Names are relative to the stage folder RUN_DIR/<stage>/; names inside it are looked up in `workdir`
    (where the deck was rendered), names outside it (../inputs/packing.data) in the run directory."""
    logical = Path(os.path.abspath(stage_dir(run_dir, stage)))      # lexical: RUN_DIR/<stage> may be a link
    found: dict[str, Path] = {}
    for line in strip_comments(deck_text).splitlines():
        for token in line.split():
            name = token.strip("\"'")
            if not name or "*" in name or "$" in name or name.startswith("-"):
                continue
            target = Path(os.path.normpath(logical / name))
            try:
                inside = target.relative_to(logical)
            except ValueError:
                path = target
            else:
                path = Path(workdir) / inside
            if path.is_file():
                found[name] = path
    return found


def code_digest(*objects) -> str:
    """Digest of the source of modules and functions/classes: the code version of a Python stage. Each is read from
    its file on disk and compared as its syntax tree (ast.dump: comments, formatting and line numbers aside), so
    every process, however long it has run, gives the digest of the code a fresh run would execute."""
    h = hashlib.sha256()
    for obj in objects:
        h.update(getattr(obj, "__qualname__", getattr(obj, "__name__", "")).encode())
        h.update(_syntax_digest(obj).encode())
    return h.hexdigest()


def _syntax_digest(obj) -> str:
    path = Path(obj.__file__ if inspect.ismodule(obj) else inspect.getsourcefile(obj))
    tree = ast.parse(path.read_text())
    if inspect.ismodule(obj):
        return ast.dump(tree)
    node = tree
    for name in obj.__qualname__.split("."):
        node = next((n for n in getattr(node, "body", []) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                                          ast.ClassDef)) and n.name == name), None)
        if node is None:                          # a nested function: its compiled code stands in
            return hashlib.sha256(marshal.dumps(obj.__code__)).hexdigest()
    return ast.dump(node)


def identity(parts: dict[str, str]) -> str:
    """The identity of a stage: the hash of what it consumes ({what: digest}, order-free)."""
    return _sha(json.dumps(parts, sort_keys=True).encode())


def changed_parts(old: dict | None, new: dict) -> list[str]:
    """Names of the parts that differ between two stage records' inputs (for messages)."""
    old = old or {}
    return sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))


# ---- the stage store (sweeps) -------------------------------------------------------------------------------------

def store_entry(store: Path, stage: str, ident: str) -> Path:
    """STORE/<stage>/<identity>/: where a finished stage of that identity is kept."""
    return Path(store) / stage / ident


def store_lock(store: Path, stage: str, ident: str) -> Path:
    return Path(store) / stage / f"{ident}.lock"


def entry_complete(entry: Path, ident: str) -> bool:
    record = read_json(Path(entry) / STAGE_JSON)
    return record is not None and record.get("identity") == ident


STORE_USERS = ".users"


def store_users(store: Path, stage: str, ident: str) -> Path:
    """STORE/.users/<stage>/<identity>: the run directories that linked that entry (absolute paths, one a line)."""
    return Path(store) / STORE_USERS / stage / ident


def _record_user(entry: Path, run_dir: Path) -> None:
    entry = Path(entry)
    users = store_users(entry.parent.parent, entry.parent.name, entry.name)
    me = str(Path(run_dir).resolve())
    try:
        users.parent.mkdir(parents=True, exist_ok=True)
        known = users.read_text().splitlines() if users.is_file() else []
        if me not in known:
            with open(users, "a") as fh:
                fh.write(me + "\n")
    except OSError:
        pass                               # the record helps `clean --stages`; the stage itself is in place


def stage_source(run_dir: Path, stage: str) -> str | None:
    """"local" (a folder of the run directory), "store" (a link into a stage store) or None (not complete)."""
    d = stage_dir(run_dir, stage)
    if d.is_symlink():
        return "store" if d.is_dir() else None
    return "local" if d.is_dir() else None


def remove_path(path: Path) -> None:
    """Remove a stage folder or a link to one (never what a link points to)."""
    path = Path(path)
    if path.is_symlink() or path.is_file():
        path.unlink()
    elif path.is_dir():
        shutil.rmtree(path)


def place(run_dir: Path, stage: str, source: Path, link: bool) -> Path:
    """Put a finished stage at RUN_DIR/<stage>: rename the folder `source` there, or (link=True) make RUN_DIR/<stage>
    a relative symbolic link to `source`. An old RUN_DIR/<stage> is moved aside first and removed last, so the
    stage folder is never half-written."""
    final = stage_dir(run_dir, stage)
    stale = Path(run_dir) / f".{stage}.stale"
    remove_path(stale)
    if link:
        tmp = Path(run_dir) / f".{stage}.link"
        remove_path(tmp)
        os.symlink(os.path.relpath(Path(source).resolve(), Path(run_dir).resolve()), tmp)
        _record_user(source, run_dir)
        if final.is_symlink():
            os.replace(tmp, final)
            return final
        if final.exists():
            final.rename(stale)
        os.replace(tmp, final)
    else:
        if final.is_symlink() or final.exists():
            final.rename(stale)
        Path(source).rename(final)
    remove_path(stale)
    return final


# ---- the lock: one writer per run directory and per shared stage ----------------------------------------------------

STALE_EMPTY_LOCK_S = 30.0       # a lock file left empty (its writer died between create and write) for this long


def _process_start(pid: int) -> str | None:
    """The start time of a process (clock ticks since boot, /proc/<pid>/stat field 22): tells a reused pid apart."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[1].split()[19]


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _slurm_job_active(job_id: str) -> bool | None:
    """True/False from the scheduler (runner.scheduler: the one list of active states), None when it cannot tell."""
    from demspec.runner import scheduler

    return scheduler.current().is_active(str(job_id))


def holder_record() -> dict:
    pid = os.getpid()
    return {"pid": pid, "host": socket.gethostname(), "process_start": _process_start(pid),
            "started_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "slurm_job_id": os.environ.get("SLURM_JOB_ID"), "command": " ".join(sys.argv)[:300],
            "token": uuid.uuid4().hex}


def describe_holder(holder: dict | None) -> str:
    if not holder:
        return "a writer that is still writing its lock record"
    who = f"pid {holder.get('pid')} on {holder.get('host')}"
    if holder.get("slurm_job_id"):
        who = f"Slurm job {holder['slurm_job_id']} ({who})"
    return f"{who}, since {holder.get('started_at')}" + (f" ({holder['command']})" if holder.get("command") else "")


def stale_reason(holder: dict | None, path: Path) -> str | None:
    """Why a lock is stale (its holder is gone), or None when it may be alive."""
    if not holder:
        try:
            age = time.time() - Path(path).stat().st_mtime
        except OSError:
            return None
        return f"empty lock file for {age:.0f} s" if age > STALE_EMPTY_LOCK_S else None
    if holder.get("host") == socket.gethostname():
        pid = int(holder.get("pid", 0))
        if pid <= 0 or not _pid_alive(pid):
            return f"pid {pid} on {holder.get('host')} is not running"
        start = _process_start(pid)
        if holder.get("process_start") and start and start != holder["process_start"]:
            return f"pid {pid} on {holder.get('host')} is another process now"
        return None
    if holder.get("slurm_job_id") and _slurm_job_active(holder["slurm_job_id"]) is False:
        return f"Slurm job {holder['slurm_job_id']} is no longer running"
    return None


_HELD: dict[str, list] = {}      # path -> [token, depth]: locks this process holds (re-entrant)


class Lock:
    """An exclusive lock file, created atomically (O_CREAT | O_EXCL) with the holder's pid, host, process start,
    start time and Slurm job id. A lock whose holder is gone (same host and pid not running or reused; another host
    and its Slurm job no longer running) is taken over, one taker at a time (a `.takeover` guard file). Re-entrant
    in one process. `wait=False`: refuse with LockError naming the holder; `wait=True`: poll until free."""

    def __init__(self, path: Path, what: str, wait: bool = False, poll_s: float = 0.5,
                 log: Callable[[str], None] | None = None, remove_empty_parent: bool = False):
        self.path, self.what, self.wait, self.poll_s = Path(path), what, wait, poll_s
        self.log = log or (lambda message: print(message, file=sys.stderr))
        self.remove_empty_parent = remove_empty_parent
        self._created_parent = False

    @property
    def key(self) -> str:
        return os.path.abspath(self.path)

    def acquire(self) -> "Lock":
        if self.key in _HELD:
            _HELD[self.key][1] += 1
            return self
        try:
            if not self.path.parent.exists():
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._created_parent = True
        except OSError as exc:
            raise LockError(f"{self.what}: cannot create {self.path.parent} for its lock: {exc.strerror}") from None
        waiting = False
        while True:
            record = holder_record()
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except OSError as exc:
                if not isinstance(exc, FileExistsError):
                    raise LockError(f"{self.what}: cannot write its lock {self.path}: {exc.strerror}") from None
                holder = read_json(self.path)
                reason = stale_reason(holder, self.path)
                if reason:
                    if self._take_over(holder):
                        self.log(f"{self.what}: took over a stale lock ({reason}): {describe_holder(holder)}")
                    else:
                        time.sleep(0.05)
                    continue
                if not self.wait:
                    raise LockError(f"{self.what} is in use by {describe_holder(holder)}; lock {self.path}. "
                                    "Wait for it (--wait-lock) or use another directory (remove the lock only if "
                                    "that writer is gone)") from None
                if not waiting:
                    self.log(f"{self.what}: waiting for {describe_holder(holder)} (lock {self.path})")
                    waiting = True
                time.sleep(self.poll_s)
                continue
            with os.fdopen(fd, "w") as fh:
                fh.write(json.dumps(record, indent=2) + "\n")
                fh.flush()
                os.fsync(fh.fileno())
            _HELD[self.key] = [record["token"], 1]
            return self

    def _take_over(self, seen: dict | None) -> bool:
        """Remove the stale lock `seen`, if it is still that one; one taker at a time."""
        guard = self.path.with_name(self.path.name + ".takeover")
        try:
            fd = os.open(guard, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                if time.time() - guard.stat().st_mtime > STALE_EMPTY_LOCK_S:
                    guard.unlink()
            except OSError:
                pass
            return False
        try:
            if read_json(self.path) == seen:
                try:
                    self.path.unlink()
                except FileNotFoundError:
                    pass
                return True
            return False
        finally:
            os.close(fd)
            guard.unlink()

    def release(self) -> None:
        held = _HELD.get(self.key)
        if held is None:
            return
        held[1] -= 1
        if held[1] > 0:
            return
        del _HELD[self.key]
        current = read_json(self.path)
        if current is not None and current.get("token") == held[0]:
            self.path.unlink()
        if self.remove_empty_parent and self._created_parent:
            try:
                self.path.parent.rmdir()          # the lock made the directory and nothing else was written
            except OSError:
                pass

    def __enter__(self) -> "Lock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def run_lock(run_dir: Path, wait: bool = False, log: Callable[[str], None] | None = None) -> Lock:
    """The lock of a run directory (RUN_DIR/.lock): held by `demspec run` / `generate` / `submit` while they write.
    Creating it makes RUN_DIR; releasing it removes RUN_DIR again when nothing else was written there."""
    return Lock(Path(run_dir) / LOCK, f"run directory {run_dir}", wait=wait, log=log, remove_empty_parent=True)


def held_by_me(path: Path) -> bool:
    return os.path.abspath(path) in _HELD
