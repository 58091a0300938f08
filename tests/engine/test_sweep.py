"""Studies with the real engine: `demspec sweep` (stages shared through SWEEP_DIR/.stages), kill -9 and resume,
`demspec calibrate` (scipy brentq) on a small random packing, a sweep through the local Slurm, the Python API.

Tolerances: the calibration target is met within the --tol of 2 % the issue asks for; everything else is exact
(stage identities, counts of store entries, bond counts that must grow with alpha).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import DECKS, DEMSPEC, demspec

ALPHAS = (1.2, 1.4, 1.6)
STAGE_NAMES = ("compaction", "fragmentation", "stabilisation", "compression")

# a small RANDOM packing (not the tiny lattice, whose Z(alpha) is a step function): 70 jiang spheres of radii
# 1.4-2.1 mm at D0 = 0.45 in a 12 x 12 x 24 mm box, compacted for 2.5 ms with the tiny deck's fast walls
RANDOM = ["--set", "box.x=0.012", "--set", "box.y=0.012", "--set", "box.z=0.024", "--set", "packing.kind=jiang",
          "--set", "packing.radius_min=0.0014", "--set", "packing.radius_max=0.0021", "--set", "packing.n_particles=0",
          "--set", "packing.target_density=0.45", "--set", "packing.n_layers=2", "--set", "compaction.time=0.0025"]
RANDOM_SET = RANDOM[1::2]          # the API takes "key=value" strings as well as a dict


def store_entries(sweep_dir: Path, stage: str) -> list[Path]:
    folder = sweep_dir / ".stages" / stage
    return sorted(p for p in folder.iterdir() if p.is_dir()) if folder.is_dir() else []


def records(sweep_dir: Path) -> dict[str, dict]:
    """{store entry: its stage.json} for every complete entry of the store."""
    out = {}
    for stage in STAGE_NAMES:
        for entry in store_entries(sweep_dir, stage):
            if (entry / "stage.json").is_file():
                out[str(entry)] = json.loads((entry / "stage.json").read_text())
    return out


@pytest.fixture(scope="module")
def alpha_sweep(tmp_path_factory, liggghts):
    """decks/tiny-alpha.sweep.toml (alpha 1.2, 1.4, 1.6), two variant stages at a time."""
    sweep_dir = tmp_path_factory.mktemp("sweep") / "tiny-alpha"
    proc = demspec("sweep", DECKS / "tiny-alpha.sweep.toml", "-o", sweep_dir, "--jobs", "2", check=True)
    return sweep_dir, proc


def test_alpha_sweep_runs_one_compaction_shared_by_every_variant(alpha_sweep):
    sweep_dir, _ = alpha_sweep
    names = [f"overlap_factor_alpha={a}" for a in ALPHAS]
    assert [json.loads((sweep_dir / "sweep.json").read_text())["variants"][i]["name"] for i in range(3)] == names
    (entry,) = store_entries(sweep_dir, "compaction")                   # ran once
    compaction = [json.loads((sweep_dir / n / "compaction" / "stage.json").read_text()) for n in names]
    assert len({(r["identity"], r["finished_at"]) for r in compaction}) == 1
    assert all((sweep_dir / n / "compaction").resolve() == entry.resolve() for n in names)
    for stage in STAGE_NAMES[1:]:                                        # alpha changes every later stage
        assert len(store_entries(sweep_dir, stage)) == 3, stage
    for n in names:                                                      # complete run directories
        assert (sweep_dir / n / "scenario.toml").is_file() and (sweep_dir / n / "summary.json").is_file()
        assert f"overlap_factor_alpha = {n.split('=')[1]}" in (sweep_dir / n / "scenario.toml").read_text()


def test_sweep_csv_has_a_row_per_variant_and_bonds_grow_with_alpha(alpha_sweep):
    sweep_dir, _ = alpha_sweep
    table = pd.read_csv(sweep_dir / "sweep.csv")
    assert len(table) == 3
    assert list(table["fragmentation.overlap_factor_alpha"]) == list(ALPHAS)
    assert (table["status"] == "done").all()
    assert np.isfinite(table["E_macro_Pa"]).all() and (table["E_macro_Pa"] > 0).all()
    assert np.isfinite(table["Z_after_bonding"]).all()
    bonds = [json.loads((sweep_dir / v / "fragmentation" / "fragmentation.json").read_text())["n_bonds"]
             for v in table["variant"]]
    assert bonds[0] < bonds[1] < bonds[2], bonds
    z = table["Z_after_bonding"].to_numpy()
    assert np.allclose(z, 2 * np.array(bonds) / table["n_particles"].to_numpy())   # Z = 2 bonds / N
    for metric in ("E_macro_Pa", "Z_after_bonding", "distortion_percent"):
        assert (sweep_dir / "plots" / f"{metric}_vs_fragmentation_overlap_factor_alpha.png").is_file(), metric
    # D_1 comes from the one shared compaction: flat against alpha, no plot but a line in the report
    assert not (sweep_dir / "plots" / "D_transition_vs_fragmentation_overlap_factor_alpha.png").exists()
    report = (sweep_dir / "report.md").read_text()
    assert "D_1 is flat against fragmentation.overlap_factor_alpha" in report
    assert "| compaction | 1 | 3 |" in report and (sweep_dir / "report.html").is_file()


def test_unchanged_rerun_runs_nothing_and_status_and_compare_read_the_sweep(alpha_sweep):
    sweep_dir, _ = alpha_sweep
    before = records(sweep_dir)
    proc = demspec("sweep", DECKS / "tiny-alpha.sweep.toml", "-o", sweep_dir, "--jobs", "2", check=True)
    assert "need it" not in proc.stdout and "post:" not in proc.stdout, proc.stdout
    assert records(sweep_dir) == before
    proc = demspec("status", sweep_dir)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.count(" done ") == 3, proc.stdout
    proc = demspec("compare", sweep_dir / "overlap_factor_alpha=1.2", sweep_dir / "overlap_factor_alpha=1.6",
                   "-o", sweep_dir.parent / "cmp", check=True)
    assert "A = overlap_factor_alpha=1.2, B = overlap_factor_alpha=1.6" in proc.stdout
    assert "scenario keys that differ: fragmentation.overlap_factor_alpha (A 1.2, B 1.6)" in proc.stdout
    keys = pd.read_csv(sweep_dir.parent / "cmp" / "scenario_keys.csv")
    assert list(keys["key"]) == ["fragmentation.overlap_factor_alpha"]
    proc = demspec("compare", sweep_dir, check=True)
    assert "3 variants" in proc.stdout


@pytest.mark.parametrize("vary", ["fragmentation.overlap_factor_alpha=1.2:1.6",
                                  "fragmentation.overlap_factr_alpha=1.2,1.4",
                                  "fragmentation.overlap_factor_alpha=0.5,1.4",
                                  "fragmentation.overlap_factor_alpha=1.2:1.6:x"])
def test_bad_vary_is_one_line_exit_2_and_writes_nothing(tmp_path, vary):
    proc = demspec("sweep", DECKS / "tiny.toml", "--vary", vary, "-o", tmp_path / "s")
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "overlap_fact" in lines[0] and "Traceback" not in proc.stderr
    assert not (tmp_path / "s").exists()


def test_zipped_vary_may_repeat_a_value_one_factor_at_a_time_and_dry_run_writes_nothing(tmp_path):
    """--zip pairs lists element by element, so a value may repeat (one factor at a time); a repeated row is refused;
    a local --dry-run lists the variants and writes nothing."""
    args = ["sweep", DECKS / "tiny.toml", "--zip", "-o", tmp_path / "s",
            "--vary", "fragmentation.overlap_factor_alpha=1.4,1.4,1.2",
            "--vary", "compression.wall_velocity=0.5,0.25,0.5"]
    proc = demspec(*args, "--dry-run", check=True)
    assert "3 variant(s)" in proc.stdout and "nothing run" in proc.stdout
    assert "overlap_factor_alpha=1.4,wall_velocity=0.25" in proc.stdout
    assert not (tmp_path / "s").exists()
    bad = demspec(*args[:-1], "compression.wall_velocity=0.5,0.5,0.5", "--dry-run")
    lines = bad.stderr.strip().splitlines()
    assert bad.returncode == 2 and len(lines) == 1 and "appears twice" in lines[0], bad.stderr
    unzipped = demspec("sweep", DECKS / "tiny.toml", "-o", tmp_path / "s", "--dry-run",
                       "--vary", "fragmentation.overlap_factor_alpha=1.4,1.4")
    assert unzipped.returncode == 2 and "lists a value twice" in unzipped.stderr
    assert not (tmp_path / "s").exists()


@pytest.mark.slow
def test_kill_9_mid_sweep_then_rerun_redoes_no_finished_stage(tmp_path, liggghts):
    sweep_dir = tmp_path / "killed"
    args = [str(DEMSPEC), "sweep", str(DECKS / "tiny.toml"), "--vary", "fragmentation.overlap_factor_alpha=1.3,1.5",
            "-o", str(sweep_dir), "--jobs", "1", "--no-post"]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 120
    try:
        while not any((e / "stage.json").is_file() for e in store_entries(sweep_dir, "stabilisation")):
            assert proc.poll() is None, "the sweep ended before it could be killed"
            assert time.monotonic() < deadline, "no stabilisation finished within 120 s"
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)             # the sweep and its engine (its own process group only)
        proc.wait()
    finished = records(sweep_dir)
    assert any("/compaction/" in k for k in finished) and any("/stabilisation/" in k for k in finished)
    rerun = demspec("sweep", sweep_dir, "--jobs", "1", check=True)     # resume from the directory's own record
    after = records(sweep_dir)
    for entry, record in finished.items():                       # nothing finished was redone
        assert after[entry] == record, entry
    assert "compaction: " not in rerun.stdout.replace("compaction: 0", ""), rerun.stdout
    for stage in STAGE_NAMES:                                     # and nothing ran twice
        assert len(store_entries(sweep_dir, stage)) == (1 if stage == "compaction" else 2), stage
    table = pd.read_csv(sweep_dir / "sweep.csv")
    assert (table["status"] == "done").all(), table


@pytest.mark.slow
def test_calibrate_hits_a_z_target_on_a_random_packing(tmp_path, liggghts):
    import demspec as api

    out = tmp_path / "cal"
    record = api.calibrate(DECKS / "tiny.toml", vary={"fragmentation.overlap_factor_alpha": (1.0, 1.3)},
                           target={"Z_after_bonding": 6.0}, out=out, set=RANDOM_SET, log=lambda m: None)
    assert record["converged"] and record["evaluations"] <= 8, record
    assert abs(record["achieved"] - 6.0) <= 0.02 * 6.0
    assert 1.0 < record["value"] < 1.3
    for key in ("key", "value", "metric", "target", "achieved", "evaluations", "converged"):
        assert key in json.loads((out / "calibration.json").read_text())
    evaluations = pd.read_csv(out / "calibration.csv")
    assert len(evaluations) == record["evaluations"]
    assert len(store_entries(out, "compaction")) == 1            # every evaluation shares the compaction
    assert not (out / "overlap_factor_alpha=1" / "stabilisation").exists()   # only the stages Z needs
    # the same question through the command: answered from the store, the answer as the last line
    proc = demspec("calibrate", DECKS / "tiny.toml", *RANDOM, "--vary", "fragmentation.overlap_factor_alpha=1.0:1.3",
                   "--target", "Z_after_bonding=6.0", "-o", out, check=True)
    last = proc.stdout.strip().splitlines()[-1]
    assert last.startswith(f"fragmentation.overlap_factor_alpha = {record['value']:.8g}"), last
    # another question into the same directory is refused and the answer kept
    answer = (out / "calibration.json").read_bytes()
    proc = demspec("calibrate", DECKS / "tiny.toml", *RANDOM, "--vary", "fragmentation.overlap_factor_alpha=1.0:1.3",
                   "--target", "Z_after_bonding=20", "-o", out)
    assert proc.returncode == 2 and "holds another calibration" in proc.stderr, proc.stdout + proc.stderr
    assert (out / "calibration.json").read_bytes() == answer
    # a target outside what [LO, HI] gives is refused with both end values (another DIR, the same store)
    proc = demspec("calibrate", DECKS / "tiny.toml", *RANDOM, "--vary", "fragmentation.overlap_factor_alpha=1.0:1.3",
                   "--target", "Z_after_bonding=20", "-o", tmp_path / "cal-20", "--stage-store", out / ".stages")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "reused from the stage store" in proc.stdout
    message = proc.stderr.strip().splitlines()[-1]
    z_lo, z_hi = evaluations["Z_after_bonding"].iloc[0], evaluations["Z_after_bonding"].iloc[1]
    assert "does not bracket" in message and f"{z_lo:.6g}" in message and f"{z_hi:.6g}" in message, message


def test_python_api_run_and_sweep(tmp_path, liggghts):
    import demspec as api

    summary = api.run(DECKS / "tiny.toml", out=tmp_path / "run", set={"fragmentation.overlap_factor_alpha": 1.3},
                      stages=("compaction", "fragmentation"), log=lambda m: None)
    assert summary["Z_after_bonding"] > summary["Z_before_bonding"] > 0
    assert "overlap_factor_alpha = 1.3" in (tmp_path / "run" / "scenario.toml").read_text()
    table = api.sweep(DECKS / "tiny.toml", vary={"compression.final_strain": [0.005, 0.01]}, out=tmp_path / "s",
                      jobs=2, log=lambda m: None)
    assert isinstance(table, pd.DataFrame) and len(table) == 2 and (table["status"] == "done").all()
    assert list(table["compression.final_strain"]) == [0.005, 0.01]
    for stage in STAGE_NAMES:           # only the compression reads the final strain
        assert len(store_entries(tmp_path / "s", stage)) == (2 if stage == "compression" else 1), stage


# ---- a sweep through the local Slurm (tests/support/slurm_cluster.py) ---------------------------------------------

@pytest.fixture(scope="module")
def slurm_conf():
    """The test Slurm of tests/slurm/test_slurm.py when it is already up in this session, else one for this module."""
    from tests.support.slurm_cluster import PACKAGES, SlurmCluster, missing_binaries

    conf = os.environ.get("SLURM_CONF")
    if conf and Path(conf).is_file() and subprocess.run(["sinfo", "-h"], capture_output=True).returncode == 0:
        yield conf
        return
    missing = missing_binaries()
    if missing:
        pytest.fail(f"Slurm is not installed (missing {', '.join(missing)}): run `make install` "
                    f"(apt-get install --no-install-recommends {PACKAGES})")
    cluster = SlurmCluster(Path(tempfile.mkdtemp(prefix="demspec-slurm-", dir="/tmp"))).start()
    os.environ["SLURM_CONF"] = str(cluster.conf)
    try:
        yield str(cluster.conf)
    finally:
        cluster.stop()
        os.environ.pop("SLURM_CONF", None)


@pytest.mark.slurm
@pytest.mark.slow
def test_two_variant_sweep_through_slurm(slurm_conf, tmp_path, liggghts):
    """A compression-speed sweep: one job array per stage (task i = variant i, aftercorr chaining); the three stages
    before the compression are shared: one task runs each, the other waits for it and links it."""
    from demspec.runner import scheduler

    sweep_dir = tmp_path / "speed"
    proc = demspec("sweep", DECKS / "tiny.toml", "--vary", "compression.wall_velocity=0.4,0.5", "-o", sweep_dir,
                   "--submit", "--profile", DECKS / "cluster-local.toml", check=True)
    jobs = json.loads((sweep_dir / "jobs" / "jobs.json").read_text())["jobs"]
    assert [j["stage"] for j in jobs] == [*STAGE_NAMES, "collect"], proc.stdout
    for before, job in zip(jobs, jobs[1:-1]):
        assert "--array=0-1" in job["command"] and f"--dependency=aftercorr:{before['job_id']}" in job["command"]
    assert f"--dependency=afterany:{jobs[-2]['job_id']}" in jobs[-1]["command"]
    deadline = time.monotonic() + 400
    while True:
        states = scheduler.current().states([j["job_id"] for j in jobs]) or {}
        tasks = {(j["stage"], i): t.state.value for j in jobs if j["job_id"] in states
                 for i, t in states[j["job_id"]].tasks.items()}
        if len(tasks) == 9 and not any(scheduler.JobState(s).active for s in tasks.values()):
            break
        assert time.monotonic() < deadline, f"sweep jobs not finished: {tasks}"
        time.sleep(1)
    assert all(s == "COMPLETED" for s in tasks.values()), tasks
    table = pd.read_csv(sweep_dir / "sweep.csv")
    assert len(table) == 2 and (table["status"] == "done").all(), table
    for stage in STAGE_NAMES:           # the speed of the end walls is read by the compression only
        assert len(store_entries(sweep_dir, stage)) == (2 if stage == "compression" else 1), stage
    proc = demspec("status", sweep_dir)
    assert proc.returncode == 0 and proc.stdout.count(" done ") == 2, proc.stdout + proc.stderr


@pytest.mark.slow
def test_calibrate_two_targets_from_two_keys(tmp_path, liggghts):
    """Second stage: Z after bonding from alpha and the final packing density from the compaction time, together
    (block Gauss-Seidel of two brentq solves); both within 2 %."""
    import demspec as api

    random_box = [s for s in RANDOM_SET if not s.startswith("compaction.time")]
    record = api.calibrate(DECKS / "tiny.toml",
                           vary={"fragmentation.overlap_factor_alpha": (1.0, 1.3), "compaction.time": (0.0015, 0.003)},
                           target={"Z_after_bonding": 6.0, "D_final": 0.56}, out=tmp_path / "cal2", set=random_box,
                           max_evaluations=20, log=lambda m: None)
    assert record["converged"], record
    assert record["key"] == ["fragmentation.overlap_factor_alpha", "compaction.time"]
    for achieved, goal in zip(record["achieved"], (6.0, 0.56)):
        assert abs(achieved - goal) <= 0.02 * goal, record
    summary = json.loads((Path(record["run_dir"]) / "summary.json").read_text())
    assert [summary["Z_after_bonding"], summary["D_final"]] == record["achieved"]
    assert len(pd.read_csv(tmp_path / "cal2" / "calibration.csv")) == record["evaluations"] <= 20
