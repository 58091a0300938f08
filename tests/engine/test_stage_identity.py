"""A stage is what its engine reads (runner.stages, runner.rundir): identities, the stage store and the lock.

Real LIGGGHTS on decks/tiny.toml (a whole run takes ~5 s). A stage counts as rerun when its stage.json changed
(it holds finished_at and the wall time of the run), as kept when its stage.json is byte-identical.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path

import pytest

from conftest import DECKS, DEMSPEC, ROOT, demspec

from demspec.generator import render
from demspec.generator.scenario import load_scenario
from demspec.pipeline import stages_for
from demspec.runner import rundir
from demspec.runner.stages import RunContext, run_stages, stage_states

STAGES = stages_for({})        # the stages of the default test kind (uniaxial compression), as tiny runs them
QUIET = ("--no-progress", "--no-post")


def records(run_dir: Path) -> dict[str, str]:
    return {s: rundir.stage_json(run_dir, s).read_text() for s in STAGES}


def rerun(before: dict, after: dict) -> set[str]:
    return {s for s in STAGES if before[s] != after[s]}


@pytest.fixture(scope="module")
def base_run(tmp_path_factory, liggghts):
    run_dir = tmp_path_factory.mktemp("identity") / "tiny"
    demspec("run", DECKS / "tiny.toml", "-o", run_dir, *QUIET, check=True)
    return run_dir


@pytest.fixture
def run_copy(base_run, tmp_path):
    copy = tmp_path / "tiny"
    shutil.copytree(base_run, copy, symlinks=True)
    return copy


def test_identical_rerun_skips_everything(run_copy):
    before = records(run_copy)
    proc = demspec("run", DECKS / "tiny.toml", "-o", run_copy, *QUIET, check=True)
    assert proc.stdout.count("already complete with the same inputs, skipped") == 4, proc.stdout
    assert records(run_copy) == before
    assert not any(p.name.endswith(".partial") for p in run_copy.iterdir())     # scratch folders removed


def test_key_only_the_compression_deck_reads_reruns_only_compression(run_copy):
    before = records(run_copy)
    demspec("run", DECKS / "tiny.toml", "-o", run_copy, "--force", "--set", "compression.final_strain=0.008", *QUIET,
            check=True)
    after = records(run_copy)
    assert rerun(before, after) == {"compression"}
    changed = json.loads(after["compression"])["inputs"]
    assert changed["deck:in.compression"] != json.loads(before["compression"])["inputs"]["deck:in.compression"]


def test_stabilisation_time_does_not_rerun_fragmentation(run_copy):
    before = records(run_copy)
    demspec("run", DECKS / "tiny.toml", "-o", run_copy, "--force", "--set", "fragmentation.stabilisation_time=0.002",
            *QUIET, check=True)
    assert rerun(before, records(run_copy)) == {"stabilisation", "compression"}


def test_changed_stabilisation_template_reruns_stabilisation_and_compression(run_copy, tmp_path, monkeypatch):
    """The engine is real; only the templates folder is a copy with one changed line in the stabilisation deck."""
    templates = tmp_path / "templates"
    shutil.copytree(render.TEMPLATES, templates)
    deck = templates / "liggghts" / "stabilisation.in.j2"
    text = deck.read_text()
    assert "velocity        all zero angular" in text
    deck.write_text(text.replace("velocity        all zero angular",
                                 "velocity        all zero angular\nneigh_modify    every 1 delay 0 check yes"))
    monkeypatch.setattr(render, "TEMPLATES", templates)
    scenario = load_scenario(DECKS / "tiny.toml")
    before = records(run_copy)
    states = stage_states(run_copy, scenario)
    assert [states[s]["state"] for s in STAGES] == ["done", "done", "changed", "changed"]
    assert "deck:in.stabilisation" in states["stabilisation"]["detail"]
    run_stages(RunContext(run_copy, scenario, progress=False, log=lambda _: None))
    after = records(run_copy)
    assert rerun(before, after) == {"stabilisation", "compression"}
    assert "neigh_modify    every 1 delay 0 check yes" in (run_copy / "stabilisation" / "in.stabilisation").read_text()
    assert json.loads(after["compression"])["inputs"]["upstream:stabilisation"] == \
        json.loads(after["stabilisation"])["identity"]
    # and with the original templates again: both rerun once more, never a stale reuse
    monkeypatch.setattr(render, "TEMPLATES", ROOT / "templates")
    run_stages(RunContext(run_copy, scenario, progress=False, log=lambda _: None))
    assert json.loads(records(run_copy)["stabilisation"])["identity"] == json.loads(before["stabilisation"])["identity"]


def test_status_reads_the_identities(run_copy):
    states = stage_states(run_copy)
    assert all(states[s]["state"] == "done" and states[s]["identity"] == states[s]["recorded"] for s in STAGES)
    shutil.rmtree(run_copy / "stabilisation")
    states = stage_states(run_copy)
    assert states["stabilisation"]["state"] == "ready" and states["stabilisation"]["identity"]
    assert states["compression"]["state"] == "changed" and states["compression"]["identity"] is None


def test_summary_generate_carries_density_and_honoured_keys(run_copy):
    from demspec import postprocess

    summary = postprocess.post(run_copy, vtk=False, report=False)
    generated = json.loads((run_copy / "generate.json").read_text())
    g = summary["generate"]
    assert g["achieved_density"] == pytest.approx(generated["packing"]["packing_density"], rel=1e-12)
    # 200 spheres of R = 1.9 mm in the 20 x 20 x 40 mm box: D0 = 200 (4/3) pi R^3 / V
    assert g["achieved_density"] == pytest.approx(200 * 4 / 3 * 3.141592653589793 * 0.0019 ** 3 / 1.6e-5, rel=1e-9)
    assert g["honoured"] == ["n_particles"] and g["n_particles"] == 200


# ---- the stage store (sweeps share stages) ----------------------------------------------------------------------------

def test_store_shares_compaction_between_alpha_variants(tmp_path, liggghts):
    store = tmp_path / ".stages"
    made = {}
    for alpha in (1.3, 1.4):
        run_dir = tmp_path / f"alpha={alpha}"
        proc = demspec("run", DECKS / "tiny.toml", "-o", run_dir, "--set", f"fragmentation.overlap_factor_alpha={alpha}",
                       "--stage-store", store, *QUIET, check=True)
        made[alpha] = proc.stdout
        for stage in STAGES:
            assert (run_dir / stage).is_symlink() and not os.path.isabs(os.readlink(run_dir / stage))
    assert "compaction: reused from the stage store" in made[1.4]
    assert len(list((store / "compaction").iterdir())) == 1
    assert len(list((store / "fragmentation").iterdir())) == 2
    a, b = (rundir.read_stage_record(tmp_path / f"alpha={x}", "compaction") for x in (1.3, 1.4))
    assert a == b and a["made_in"] == str((tmp_path / "alpha=1.3").resolve())
    n_bonds = [json.loads((tmp_path / f"alpha={x}" / "fragmentation" / "fragmentation.json").read_text())["n_bonds"]
               for x in (1.3, 1.4)]
    assert n_bonds[0] < n_bonds[1]
    # a rerun of a variant changes nothing; a variant that leaves the store gets a folder of its own
    assert "skipped" in demspec("run", DECKS / "tiny.toml", "-o", tmp_path / "alpha=1.4", "--set",
                                "fragmentation.overlap_factor_alpha=1.4", "--stage-store", store, *QUIET,
                                check=True).stdout
    states = stage_states(tmp_path / "alpha=1.4", stage_store=store)
    assert all(states[s]["state"] == "done" and states[s]["source"] == "store" and states[s]["in_store"]
               for s in STAGES)


def test_two_runs_sharing_a_store_entry_run_it_once(tmp_path, liggghts):
    """Two variants started at once need the same compaction: one runs it, the other waits on the entry's lock and
    then links it."""
    store = tmp_path / ".stages"
    procs = [subprocess.Popen([str(DEMSPEC), "run", str(DECKS / "tiny.toml"), "-o", str(tmp_path / f"v{alpha}"),
                               "--set", f"fragmentation.overlap_factor_alpha={alpha}", "--stage-store", str(store),
                               *QUIET], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for alpha in (1.3, 1.4)]
    outs = [p.communicate(timeout=300)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    assert len(list((store / "compaction").iterdir())) == 1, list((store / "compaction").iterdir())
    assert sum("compaction: reused from the stage store" in out for out in outs) == 1, outs
    assert sum("compaction: done in" in out for out in outs) == 1, outs


# ---- one writer per run directory -----------------------------------------------------------------------------------

def _wait_for(path: Path, proc: subprocess.Popen, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.05)


@pytest.mark.slow
def test_second_writer_is_refused_and_the_first_completes(tmp_path, liggghts):
    run_dir = tmp_path / "busy"
    slow = ("--set", "fragmentation.stabilisation_time=0.02")
    first = subprocess.Popen([str(DEMSPEC), "run", str(DECKS / "tiny.toml"), "-o", str(run_dir), *QUIET, *slow],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for(run_dir / "compaction.partial" / "log.liggghts", first)
    second = demspec("run", DECKS / "tiny.toml", "-o", run_dir, *QUIET, *slow)
    assert second.returncode == 1, second
    lines = second.stderr.strip().splitlines()
    assert len(lines) == 1 and f"is in use by pid {first.pid} on {socket.gethostname()}" in lines[0], lines
    assert "--wait-lock" in lines[0]
    out, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    assert rundir.read_stage_record(run_dir, "compression") is not None
    assert not (run_dir / rundir.LOCK).exists()
    # asked to wait, a second writer waits for the first and then finds everything done
    first = subprocess.Popen([str(DEMSPEC), "run", str(DECKS / "tiny.toml"), "-o", str(run_dir), "--force", *QUIET,
                              "--set", "fragmentation.stabilisation_time=0.04"], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    _wait_for(run_dir / "stabilisation.partial" / "log.liggghts", first)
    waited = demspec("run", DECKS / "tiny.toml", "-o", run_dir, *QUIET, "--set",
                     "fragmentation.stabilisation_time=0.04", "--wait-lock", check=True)
    assert first.wait(timeout=300) == 0
    assert "waiting for pid" in waited.stderr and waited.stdout.count("with the same inputs, skipped") == 4, waited


def test_stale_lock_of_a_killed_run_is_taken_over(tmp_path, liggghts):
    run_dir = tmp_path / "killed"
    proc = subprocess.Popen([str(DEMSPEC), "run", str(DECKS / "tiny.toml"), "-o", str(run_dir), *QUIET],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for(run_dir / "compaction.partial" / "log.liggghts", proc)
    children = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()
    os.kill(proc.pid, signal.SIGKILL)                 # the demspec process itself: its lock stays behind
    for pid in children:
        try:
            os.kill(int(pid), signal.SIGKILL)
        except ProcessLookupError:
            pass
    proc.wait(timeout=30)
    holder = rundir.read_json(run_dir / rundir.LOCK)
    assert holder["pid"] == proc.pid
    again = demspec("run", DECKS / "tiny.toml", "-o", run_dir, *QUIET, check=True)
    assert f"took over a stale lock (pid {proc.pid} on {socket.gethostname()} is not running)" in again.stderr
    assert rundir.read_stage_record(run_dir, "compression") is not None
    assert not (run_dir / rundir.LOCK).exists()


def test_lock_refusal_names_a_slurm_holder_and_release_keeps_a_foreign_lock(tmp_path):
    lock = tmp_path / "x.lock"
    record = dict(rundir.holder_record(), pid=os.getppid(), process_start=rundir._process_start(os.getppid()),
                  slurm_job_id="4242", host=socket.gethostname())
    lock.write_text(json.dumps(record))
    with pytest.raises(rundir.LockError, match=r"in use by Slurm job 4242 \(pid \d+ on "):
        rundir.Lock(lock, "run directory X").acquire()
    assert json.loads(lock.read_text()) == record


def _hold_lock(path: str, out: str) -> None:
    """One of several processes: take the lock (waiting), note when it held it."""
    with rundir.Lock(Path(path), "shared", wait=True, poll_s=0.01, log=lambda _: None):
        start = time.time()
        time.sleep(0.2)
        Path(out).write_text(f"{start} {time.time()}")


def test_one_holder_at_a_time_when_several_take_over_a_stale_lock(tmp_path):
    """Four processes start on a lock left by a dead pid: it is taken over once, and the holds never overlap."""
    import multiprocessing

    dead = subprocess.Popen(["true"])
    dead.wait()
    lock = tmp_path / "stage.lock"
    lock.write_text(json.dumps(dict(rundir.holder_record(), pid=dead.pid, process_start="0")))
    ctx = multiprocessing.get_context("fork")
    procs = [ctx.Process(target=_hold_lock, args=(str(lock), str(tmp_path / f"held{i}"))) for i in range(4)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=60)
        assert p.exitcode == 0
    spans = sorted(tuple(map(float, (tmp_path / f"held{i}").read_text().split())) for i in range(4))
    assert all(a[1] <= b[0] for a, b in zip(spans, spans[1:])), spans
    assert not lock.exists()


def test_code_digest_follows_the_code_not_its_lines(tmp_path, monkeypatch):
    """The code version of a Python stage: the same in a process that imported the module before an unrelated edit
    moved its lines (a long sweep); different when the function's code changes."""
    import importlib

    module = tmp_path / "stagecode.py"
    module.write_text("def bond(x):\n    return 2 * x  # Eq. (9)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    stagecode = importlib.import_module("stagecode")
    before = rundir.code_digest(stagecode.bond)
    module.write_text("import math\n\n\ndef other():\n    pass\n\n\ndef bond(x):\n    return 2 * x\n")
    assert rundir.code_digest(stagecode.bond) == before          # lines moved, comment gone: same code
    module.write_text("def bond(x):\n    return 3 * x\n")
    assert rundir.code_digest(stagecode.bond) != before
