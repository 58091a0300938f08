"""A stage store's housekeeping: which entries no run directory links to any more, and dropping them
(`demspec clean --stages STORE`). The store's layout and its writers are runner.rundir's (store_entry, place)."""
from __future__ import annotations

import os
from pathlib import Path

from demspec.pipeline import STAGES
from demspec.runner import rundir


def _links_to(run_dir: Path, stage: str, entry: Path) -> bool:
    link = rundir.stage_dir(run_dir, stage)
    try:
        return link.is_symlink() and link.resolve() == Path(entry).resolve()
    except OSError:
        return False


def store_entries(store: Path) -> list[tuple[str, str, Path]]:
    """(stage, identity, folder) of every entry of a stage store (complete or not)."""
    out = []
    for stage in STAGES:
        folder = Path(store) / stage
        if folder.is_dir():
            out += [(stage, p.name, p) for p in sorted(folder.iterdir()) if p.is_dir() and not p.is_symlink()
                    and not p.name.startswith(".")]
    return out


def _linked_run_dirs(root: Path, store: Path) -> set[tuple[str, Path]]:
    """(stage, resolved entry) of every stage link under `root` (run directories and study variants below it;
    stage folders and stores are not entered) that points into `store`."""
    store = Path(store).resolve()
    found = set()
    for here, dirs, _ in os.walk(root):
        for name in list(dirs):
            path = Path(here) / name
            if path.is_symlink():
                dirs.remove(name)
                if name in STAGES:
                    try:
                        target = path.resolve()
                    except OSError:
                        continue
                    if target.parent.parent == store:
                        found.add((name, target))
            elif name in STAGES or name.startswith(".") or name.endswith(".partial"):
                dirs.remove(name)          # a stage's own files, a store, a stage at work: no run directory in there
    return found


def unreferenced_entries(store: Path) -> list[tuple[str, str, Path]]:
    """The entries of `store` that no run directory links to: neither a run directory listed in the entry's record
    (STORE/.users/<stage>/<identity>) nor one found under the store's parent directory (runs/ for runs/.stages,
    SWEEP_DIR for SWEEP_DIR/.stages) holds RUN_DIR/<stage> as a link to it."""
    store = Path(store)
    linked = _linked_run_dirs(store.resolve().parent, store)
    out = []
    for stage, ident, entry in store_entries(store):
        if (stage, entry.resolve()) in linked:
            continue
        users = rundir.store_users(store, stage, ident)
        listed = users.read_text().splitlines() if users.is_file() else []
        if any(_links_to(Path(u), stage, entry) for u in listed if u.strip()):
            continue
        out.append((stage, ident, entry))
    return out


def drop_entry(store: Path, stage: str, ident: str) -> None:
    """Remove one store entry and its record of users, holding its lock (LockError while a writer is at work)."""
    with rundir.Lock(rundir.store_lock(store, stage, ident), f"stage {stage} {ident[:12]} of the store {store}"):
        rundir.remove_path(rundir.store_entry(store, stage, ident))
        rundir.remove_path(rundir.store_users(store, stage, ident))
