"""The Slurm logic against the fake scheduler (runner/scheduler/fake.py): a run's chain, a sweep's arrays, status,
cancel and the run-directory lock, with no cluster. tests/slurm/test_slurm.py runs the same commands on a real Slurm."""
from __future__ import annotations

import json
import socket

import pytest

from conftest import DECKS
from demspec import cli
from demspec.errors import LockError, SchedulerError, UsageError
from demspec.generator.scenario import load_scenario
from demspec.pipeline import POST, SPECIMEN_STAGES, TEST_KINDS

STAGES = SPECIMEN_STAGES + TEST_KINDS["uniaxial_compression"].loading   # the stages of the decks used here
from demspec.runner import chain, rundir, scheduler
from demspec.runner.scheduler import JobState
from demspec.runner.scheduler.fake import FakeScheduler
from demspec.runner.scheduler.slurm import parse_show_job

PROFILE = DECKS / "cluster-local.toml"


@pytest.fixture
def fake():
    with scheduler.use(FakeScheduler(echo=False)) as f:
        yield f


@pytest.fixture
def submitted(fake, tmp_path):
    """tiny generated in tmp_path/run and its five-job chain submitted to the fake scheduler."""
    run_dir = tmp_path / "run"
    s = load_scenario(DECKS / "tiny.toml")
    assert chain.submit(s, run_dir, profile=PROFILE, log=lambda m: None) == 0
    return run_dir.resolve()


# ---- the job states: one classification ------------------------------------------------------------------------

def test_one_list_of_active_and_failed_states():
    assert JobState.REQUEUE_HOLD.active and JobState.PENDING.active and JobState.RUNNING.active
    assert not JobState.COMPLETED.active and not JobState.CANCELLED.active and not JobState.UNKNOWN.active
    assert JobState.TIMEOUT.failed and JobState.OUT_OF_MEMORY.failed and not JobState.CANCELLED.failed
    assert JobState.parse("CANCELLED+") is JobState.CANCELLED and JobState.parse("SOMETHING_NEW") is JobState.UNKNOWN


def test_scontrol_lines_parse_into_jobs_and_array_tasks():
    text = ("JobId=7 JobName=a JobState=RUNNING Reason=None NodeList=n1 RunTime=00:01:00\n"
            "JobId=9 ArrayJobId=9 ArrayTaskId=2-4 JobState=PENDING Reason=Dependency\n"
            "JobId=10 ArrayJobId=9 ArrayTaskId=1 JobState=FAILED ExitCode=1:0\n"
            "JobId=8 JobState=COMPLETED\n")
    states = parse_show_job(text, ["7", "9"])
    assert set(states) == {"7", "9"}
    assert states["7"].state is JobState.RUNNING and states["7"].fields["NodeList"] == "n1"
    assert sorted(states["9"].tasks) == [1, 2, 3, 4] and states["9"].active
    assert states["9"].tasks[1].state.failed and states["9"].tasks[3].reason == "Dependency"


# ---- a run's chain -----------------------------------------------------------------------------------------------

def test_submit_chains_one_job_per_step_with_afterok(fake, submitted):
    record = json.loads((submitted / "jobs" / "jobs.json").read_text())
    assert [j["stage"] for j in record["jobs"]] == list(STAGES) + [POST]
    assert [s.dependency for s in fake.submitted] == [None] + [f"afterok:{j.job_id}" for j in fake.submitted[:-1]]
    for job, sub in zip(record["jobs"], fake.submitted):
        assert job["job_id"] == sub.job_id and job["command"] == sub.command
        assert job["command"][:2] == ["sbatch", "--parsable"] and job["command"][-1] == job["script"]
        assert sub.job_id in job["output"] and (submitted / "jobs" / chain.script_name(job["stage"])).is_file()


def test_status_reads_the_states_through_the_adapter(fake, submitted, capsys):
    jobs = {j["stage"]: j["job_id"] for j in chain.read_jobs(submitted)["jobs"]}
    fake.set_state(jobs["compaction"], "RUNNING", NodeList="node1", RunTime="00:00:05")
    fake.set_state(jobs["fragmentation"], "PENDING", Reason="Dependency")
    fake.set_state(jobs["stabilisation"], "REQUEUE_HOLD")
    rows = {r["stage"]: r for r in chain.status_rows(submitted)}
    assert rows["compaction"]["state"] == "running" and "node1" in rows["compaction"]["detail"]
    assert rows["fragmentation"]["state"] == "pending" and rows["fragmentation"]["detail"] == "waiting: Dependency"
    assert rows["stabilisation"]["state"] == "running"       # held for a requeue: still active
    assert cli.print_chain_status(submitted) == 0
    fake.set_state(jobs["compaction"], "FAILED", ExitCode="1:0", Reason="NonZeroExitCode")
    fake.set_state(jobs["fragmentation"], "CANCELLED", Reason="DependencyNeverSatisfied")
    rows = {r["stage"]: r for r in chain.status_rows(submitted)}
    assert rows["compaction"]["state"] == "failed" and "exit code 1:0" in rows["compaction"]["detail"]
    assert rows["fragmentation"] == dict(rows["fragmentation"], state="cancelled",
                                         detail="never ran: an earlier stage failed")
    fake.forget(jobs["compression"])
    assert {r["stage"]: r for r in chain.status_rows(submitted)}["compression"]["detail"] == \
        "not in the queue and no output: never ran"
    capsys.readouterr()
    assert cli.print_chain_status(submitted) == 1
    assert f"failed: compaction (job {jobs['compaction']})" in capsys.readouterr().out


def test_a_chain_in_the_queue_refuses_a_second_submit_and_a_local_run(fake, submitted):
    s = load_scenario(DECKS / "tiny.toml")
    with pytest.raises(SchedulerError, match="has a chain still in the queue"):
        chain.submit(s, submitted, profile=PROFILE, log=lambda m: None)
    with pytest.raises(LockError, match="belongs to a Slurm chain still in the queue"):
        chain.refuse_foreign_chain(submitted)
    for job in chain.read_jobs(submitted)["jobs"]:
        fake.set_state(job["job_id"], "COMPLETED")
    chain.refuse_foreign_chain(submitted)                   # nothing active: a local run may write


def test_cancel_cancels_only_the_active_jobs(fake, submitted):
    jobs = [j["job_id"] for j in chain.read_jobs(submitted)["jobs"]]
    fake.set_state(jobs[0], "COMPLETED")
    cancelled = chain.cancel(submitted)
    assert [j["job_id"] for j in cancelled] == jobs[1:] and fake.cancelled == jobs[1:]
    assert chain.read_jobs(submitted)["cancelled"] == jobs[1:]
    assert chain.cancel(submitted) == []                    # nothing left to cancel


def test_a_refused_sbatch_cancels_the_jobs_already_submitted(fake, tmp_path):
    fake.fail_submit = 3
    s = load_scenario(DECKS / "tiny.toml")
    with pytest.raises(SchedulerError) as err:
        chain.submit(s, tmp_path / "run", profile=PROFILE, log=lambda m: None)
    first_two = [j.job_id for j in fake.submitted]
    assert str(err.value) == ("submit: sbatch 03-stabilisation.sh failed (exit 1): fake refusal; cancelled the jobs "
                              f"already submitted ({', '.join(first_two)})")
    assert fake.cancelled == first_two


def test_cancel_without_jobs_is_bad_input(fake, tmp_path):
    with pytest.raises(UsageError, match="RUN_DIR"):
        chain.cancel(tmp_path)


# ---- a sweep's arrays --------------------------------------------------------------------------------------------

def test_sweep_arrays_chain_task_by_task_and_report_failed_tasks(fake, tmp_path, capsys):
    from demspec.runner import arrays, sweep, vary

    study = sweep.make_study(DECKS / "tiny.toml", [vary.parse_vary("compression.wall_velocity=0.4,0.5")],
                             out=tmp_path / "speed")
    assert arrays.submit_sweep(study, profile=PROFILE, log=lambda m: None) == 0
    record = chain.read_jobs(study.out)
    assert [j["stage"] for j in record["jobs"]] == [*STAGES, arrays.COLLECT]
    subs = fake.submitted
    assert [s.array for s in subs] == ["0-1"] * len(STAGES) + ["0"]
    assert [s.dependency for s in subs] == ([None] + [f"aftercorr:{s.job_id}" for s in subs[:len(STAGES) - 1]]
                                            + [f"afterany:{subs[len(STAGES) - 1].job_id}"])
    assert all(j["array"] for j in record["jobs"])
    ids = [j["job_id"] for j in record["jobs"]]
    fake.set_state(ids[0], "COMPLETED")
    fake.set_state(ids[1], "FAILED", task=1)
    rows, failed = arrays.array_rows(study.out)
    assert rows[0]["counts"] == {"completed": 2} and rows[1]["bad"] == [1]
    assert failed == [f"fragmentation (array {ids[1]}, task(s) 1)"]
    assert cli.print_sweep_status(study.out) == 1
    assert f"failed: fragmentation (array {ids[1]}, task(s) 1)" in capsys.readouterr().out
    cancelled = chain.cancel(study.out, key="SWEEP_DIR")
    assert [j["job_id"] for j in cancelled] == ids[1:]       # the fragmentation array still has a pending task


# ---- the lock of a run directory held by a Slurm job on another host -------------------------------------------

@pytest.mark.parametrize("state, stale", [("RUNNING", False), ("REQUEUE_HOLD", False), ("COMPLETED", True)])
def test_a_lock_held_by_a_job_elsewhere_is_stale_only_when_the_job_ended(fake, tmp_path, state, stale):
    fake.set_state("4242", state)
    holder = dict(rundir.holder_record(), host="not-" + socket.gethostname(), slurm_job_id="4242")
    (tmp_path / ".lock").write_text(json.dumps(holder))
    lock = rundir.run_lock(tmp_path, log=lambda m: None)
    if stale:
        with lock:
            assert rundir.read_json(tmp_path / ".lock")["host"] == socket.gethostname()
    else:
        with pytest.raises(LockError, match="Slurm job 4242"):
            lock.acquire()


def test_a_lock_held_by_a_job_the_scheduler_cannot_be_asked_about_is_kept(fake, tmp_path):
    fake.queryable = False
    holder = dict(rundir.holder_record(), host="not-" + socket.gethostname(), slurm_job_id="4242")
    (tmp_path / ".lock").write_text(json.dumps(holder))
    with pytest.raises(LockError):
        rundir.run_lock(tmp_path).acquire()
