"""`demspec submit / status / cancel` against a real one-node Slurm (tests/support/slurm_cluster.py).

The Slurm packages come from `make install` (install-system); when they are missing these tests FAIL, they do not
skip. Each chain of decks/tiny.toml takes ~15 s through the scheduler (5 jobs, ~3 s of scheduling between them).

Tolerances: 1 rank through Slurm runs the same binary on the same deck as the local `demspec run`, so the wall
forces are compared to 1e-9 relative (they are identical in practice). 2 ranks change the order of force sums
across the domain cut; the forces are compared to 1e-3 of the largest wall force of the stage (measured: identical
on this lattice specimen).
"""
from __future__ import annotations

import json
import os
import re
import tempfile
import time
from datetime import datetime
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import DECKS, demspec
from tests.support.slurm_cluster import PACKAGES, SlurmCluster, missing_binaries

ENGINE_STAGES = ("compaction", "stabilisation", "compression")
ALL = ("compaction", "fragmentation", "stabilisation", "compression", "post")
CHAIN_TIMEOUT_S = 300


@pytest.fixture(scope="session")
def slurm():
    missing = missing_binaries()
    if missing:
        pytest.fail(f"Slurm is not installed (missing {', '.join(missing)}): run `make install` "
                    f"(apt-get install --no-install-recommends {PACKAGES})")
    # munged runs as the munge user and needs to traverse every folder above its socket: not under pytest's 0700 tmp
    root = Path(tempfile.mkdtemp(prefix="demspec-slurm-", dir="/tmp"))
    cluster = SlurmCluster(root).start()
    old = os.environ.get("SLURM_CONF")
    os.environ["SLURM_CONF"] = str(cluster.conf)
    try:
        yield cluster
    finally:
        cluster.stop()
        if old is None:
            os.environ.pop("SLURM_CONF", None)
        else:
            os.environ["SLURM_CONF"] = old


@pytest.fixture(scope="module")
def local_tiny(tmp_path_factory, liggghts):
    """decks/tiny.toml run locally on 1 rank: the reference of the Slurm runs."""
    run_dir = tmp_path_factory.mktemp("local") / "tiny"
    demspec("run", DECKS / "tiny.toml", "-o", run_dir, "--no-progress", "--no-post", check=True)
    return run_dir


def jobs_of(run_dir: Path) -> list[dict]:
    return json.loads((run_dir / "jobs" / "jobs.json").read_text())["jobs"]


def wait_for_chain(cluster: SlurmCluster, run_dir: Path, timeout: float = CHAIN_TIMEOUT_S) -> dict[str, dict]:
    """Wait until no job of the run's chain is pending or running; {stage: scontrol fields}."""
    from demspec.runner.scheduler import JobState

    jobs = jobs_of(run_dir)
    deadline = time.monotonic() + timeout
    while True:
        fields = {j["stage"]: cluster.scontrol_job(j["job_id"]) for j in jobs}
        if not any(JobState.parse(f.get("JobState")).active for f in fields.values()):
            return fields
        if time.monotonic() > deadline:
            demspec("cancel", run_dir)
            raise AssertionError(f"chain of {run_dir} not finished after {timeout:.0f} s: "
                                 + ", ".join(f"{s} {f.get('JobState')}" for s, f in fields.items())
                                 + "\n" + cluster.tail_logs())
        time.sleep(1.0)


def submit(run_dir: Path, *extra) -> None:
    demspec("submit", DECKS / "tiny.toml", "-o", run_dir, *extra, check=True)


def profile(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "profile.toml"
    path.write_text('partition = "debug"\nlauncher = "mpirun"\n' + text)
    return path


def assert_forces_match(run_dir: Path, reference: Path, rtol_of_max: float) -> float:
    """Every wall force column of compaction and compression; returns the largest difference / largest force."""
    worst = 0.0
    for stage in ("compaction", "compression"):
        a = pd.read_csv(reference / stage / "thermo.csv")
        b = pd.read_csv(run_dir / stage / "thermo.csv")
        assert list(a.columns) == list(b.columns) and len(a) == len(b), stage
        assert np.array_equal(a["step"], b["step"])
        forces = [c for c in a.columns if c.startswith("wall_") and c.endswith("_force_N")]
        assert forces, stage
        scale = max(float(np.abs(a[forces]).to_numpy().max()), 1e-12)
        diff = float(np.abs(a[forces].to_numpy() - b[forces].to_numpy()).max()) / scale
        assert diff <= rtol_of_max, (stage, diff)
        worst = max(worst, diff)
    return worst


@pytest.mark.slow
def test_tiny_chain_through_slurm(slurm, local_tiny, tmp_path):
    run_dir = tmp_path / "tiny"
    start = time.monotonic()
    submit(run_dir, "--profile", DECKS / "cluster-local.toml")
    jobs = jobs_of(run_dir)
    assert [j["stage"] for j in jobs] == list(ALL)
    # chained: each job depends (afterok) on the one before, the first on nothing
    assert jobs[0]["dependency"] is None
    for before, job in zip(jobs, jobs[1:]):
        assert job["dependency"] == before["job_id"]
        assert f"--dependency=afterok:{before['job_id']}" in job["command"]
        assert "--kill-on-invalid-dep=yes" in job["command"]
    fields = wait_for_chain(slurm, run_dir)
    elapsed = time.monotonic() - start
    print(f"tiny chain through Slurm: {elapsed:.1f} s")
    assert all(f["JobState"] == "COMPLETED" for f in fields.values()), fields
    # in order: each job started after the one before ended; the stage markers finished in order
    for a, b in zip(ALL, ALL[1:]):
        assert fields[b]["StartTime"] >= fields[a]["EndTime"], (a, b)
    finished = [datetime.fromisoformat(json.loads((run_dir / s / "stage.json").read_text())["finished_at"])
                for s in ALL[:-1]]
    assert finished == sorted(finished)
    for job in jobs:                                    # every job's output file, written in RUN_DIR/jobs/
        assert Path(job["output"]).is_file() and Path(job["output"]).parent == run_dir / "jobs"
        assert f"demspec job: {job['stage']}" in Path(job["output"]).read_text()
    for script in sorted((run_dir / "jobs").glob("*.sh")):
        text = script.read_text()
        assert "--workdir" not in text and f"#SBATCH --chdir={run_dir.resolve()}" in text
        assert "set -euo pipefail" in text
    assert (run_dir / "summary.json").is_file(), (run_dir / "jobs").glob("05-post.*.err")
    for stage in ENGINE_STAGES:
        assert json.loads((run_dir / stage / "stage.json").read_text())["ranks"] == 1
    assert_forces_match(run_dir, local_tiny, 1e-9)
    proc = demspec("status", run_dir)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert all(f"{s:<14} done" in proc.stdout for s in ALL), proc.stdout
    # everything done: a resubmission submits nothing
    proc = demspec("submit", run_dir / "scenario.toml", "-o", run_dir, "--profile", DECKS / "cluster-local.toml")
    assert proc.returncode == 0 and "nothing to submit" in proc.stdout, proc.stdout + proc.stderr


def test_failed_stage_cancels_the_rest_and_status_names_it(slurm, tmp_path):
    run_dir = tmp_path / "tiny"
    submit(run_dir, "--profile", profile(tmp_path, 'executable = "liggghts-not-installed"\n'))
    fields = wait_for_chain(slurm, run_dir)
    assert fields["compaction"]["JobState"] == "FAILED", fields["compaction"]
    for stage in ALL[1:]:                               # cancelled by --kill-on-invalid-dep, not left PENDING
        assert fields[stage]["JobState"] == "CANCELLED", (stage, fields[stage])
        assert fields[stage]["Reason"] == "DependencyNeverSatisfied", (stage, fields[stage])
        assert not (run_dir / stage).exists() and not (run_dir / f"{stage}.partial").exists()
    assert not any(line for line in slurm.queue() if "PENDING" in line), slurm.queue()
    proc = demspec("status", run_dir)
    assert proc.returncode == 1, proc.stdout
    assert "failed: compaction" in proc.stdout, proc.stdout
    assert "engine.executable = 'liggghts-not-installed'" in proc.stdout, proc.stdout
    assert proc.stdout.count("never ran: an earlier stage failed") == 4, proc.stdout


@pytest.mark.slow
def test_two_mpi_ranks_through_slurm(slurm, local_tiny, tmp_path):
    run_dir = tmp_path / "tiny"
    submit(run_dir, "--profile", profile(tmp_path, "tasks = 2\n"))
    script = (run_dir / "jobs" / "01-compaction.sh").read_text()
    assert "#SBATCH --ntasks=2" in script
    assert "#SBATCH --ntasks=1" in (run_dir / "jobs" / "02-fragmentation.sh").read_text()
    fields = wait_for_chain(slurm, run_dir)
    assert all(f["JobState"] == "COMPLETED" for f in fields.values()), fields
    for stage in ENGINE_STAGES:
        info = json.loads((run_dir / stage / "stage.json").read_text())
        assert info["ranks"] == 2, info
        grid = re.search(r"(\d+) by (\d+) by (\d+) MPI processor grid", (run_dir / stage / "stdout.txt").read_text())
        assert grid and np.prod([int(g) for g in grid.groups()]) == 2, stage
    worst = assert_forces_match(run_dir, local_tiny, 1e-3)
    print(f"2 ranks vs 1 rank: largest wall-force difference {worst:.3g} of the largest force")


@pytest.mark.slow
def test_resubmission_submits_only_the_stages_not_done(slurm, tmp_path):
    run_dir = tmp_path / "tiny"
    demspec("run", DECKS / "tiny.toml", "-o", run_dir, "--stages", "compaction,fragmentation", "--no-progress",
            "--no-post", check=True)
    before = (run_dir / "compaction" / "stage.json").read_text()
    submit(run_dir)
    jobs = jobs_of(run_dir)
    assert [j["stage"] for j in jobs] == ["stabilisation", "compression", "post"]
    assert jobs[0]["dependency"] is None
    assert all((run_dir / "jobs" / n).is_file() for n in ("01-compaction.sh", "02-fragmentation.sh"))
    fields = wait_for_chain(slurm, run_dir)
    assert all(f["JobState"] == "COMPLETED" for f in fields.values()), fields
    assert (run_dir / "compaction" / "stage.json").read_text() == before


def test_cancel_cancels_the_pending_chain(slurm, tmp_path):
    run_dir = tmp_path / "tiny"
    submit(run_dir, "--profile", profile(tmp_path, 'sbatch = ["--begin=now+1hour"]\n'))
    proc = demspec("status", run_dir)
    assert proc.returncode == 0 and proc.stdout.count(" pending ") == 5, proc.stdout
    again = demspec("submit", DECKS / "tiny.toml", "-o", run_dir, "--profile", tmp_path / "profile.toml", "--force")
    assert again.returncode == 1 and "still in the queue" in again.stderr, again.stderr
    # nor does a local run write beside the queued chain (one writer per run directory)
    local = demspec("run", DECKS / "tiny.toml", "-o", run_dir, "--no-progress", "--no-post")
    assert local.returncode == 1 and "belongs to a Slurm chain still in the queue" in local.stderr, local.stderr
    assert not (run_dir / "compaction").exists()
    proc = demspec("cancel", run_dir, check=True)
    assert proc.stdout.startswith("cancelled ") and proc.stdout.count("(") == 5, proc.stdout
    for job in jobs_of(run_dir):
        assert slurm.scontrol_job(job["job_id"])["JobState"] == "CANCELLED"
    proc = demspec("status", run_dir)
    assert proc.stdout.count(" cancelled ") == 5, proc.stdout
    assert "nothing to cancel" in demspec("cancel", run_dir, check=True).stdout


def test_dry_run_prints_scripts_and_commands_and_writes_nothing(tmp_path):
    run_dir = tmp_path / "tiny"
    proc = demspec("submit", DECKS / "tiny.toml", "-o", run_dir, "--profile", DECKS / "cluster-example.toml",
                   "--dry-run", check=True)
    assert not run_dir.exists()
    assert proc.stdout.count("#!/bin/bash") == 5 and proc.stdout.count("#SBATCH --chdir=") == 5
    assert "--workdir" not in proc.stdout
    assert "sbatch --parsable --dependency=afterok:<job id of 01-compaction.sh> --kill-on-invalid-dep=yes" in proc.stdout
    assert "--stages compaction --no-progress --no-post" in proc.stdout
    assert f"post {run_dir.resolve()}" in proc.stdout


@pytest.mark.parametrize("text, key", [
    ('tasks = "two"\n', "tasks = 'two'"),
    ('partiton = "debug"\n', "did you mean 'partition'"),
    ('[walltime]\ncompaction = "ten minutes"\n', "walltime.compaction = 'ten minutes'"),
    ('launcher = "aprun"\n', "launcher = 'aprun': must be one of"),
])
def test_bad_profile_is_one_line_exit_2_and_writes_nothing(tmp_path, text, key):
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    proc = demspec("submit", DECKS / "tiny.toml", "-o", tmp_path / "run", "--profile", bad)
    assert proc.returncode == 2, proc.stderr
    assert key in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert not (tmp_path / "run").exists()


def test_done_stages_agrees_with_the_runner(local_tiny):
    """runner.chain.done_stages reads the runner's own markers: a finished local run is done but for post."""
    from demspec.runner.chain import done_stages

    assert done_stages(local_tiny) == {"compaction": True, "fragmentation": True, "stabilisation": True,
                                       "compression": True, "post": False}
