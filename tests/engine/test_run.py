"""The whole specimen in LIGGGHTS on decks/tiny.toml: stages, physics of each stage, resumability, failures, MPI."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import numpy as np
import pandas as pd
import pytest

from conftest import DECKS, DEMSPEC, demspec

STAGES = ("compaction", "fragmentation", "stabilisation", "compression")


@pytest.fixture(scope="module")
def full_run(tmp_path_factory, liggghts):
    run_dir = tmp_path_factory.mktemp("full") / "tiny"
    proc = demspec("run", DECKS / "tiny.toml", "-o", run_dir, "--no-progress", "--no-post", check=True)
    return run_dir, proc


def test_every_stage_complete(full_run):
    run_dir, _ = full_run
    for stage in STAGES:
        info = json.loads((run_dir / stage / "stage.json").read_text())
        assert info["stage"] == stage
        assert not (run_dir / f"{stage}.partial").exists()
    for stage in ("compaction", "stabilisation", "compression"):
        for name in (f"in.{stage}", "log.liggghts", "thermo.csv", "particles.dump", "final.restart"):
            assert (run_dir / stage / name).stat().st_size > 0, (stage, name)


def test_fragmentation_raises_coordination(full_run):
    run_dir, _ = full_run
    report = json.loads((run_dir / "fragmentation" / "fragmentation.json").read_text())
    assert report["z_after"] > report["z_before"] > 0
    assert report["max_distance_over_sum_radii"] < 1.4
    assert report["n_isolated"] == 0
    bonds = pd.read_csv(run_dir / "fragmentation" / "bonds.csv")
    assert len(bonds) == report["n_bonds"]
    assert np.allclose(bonds["rest_length_m"], bonds["distance_m"])          # rest_length = "current"
    assert np.allclose(bonds["harmonic_K_N_per_m"], bonds["stiffness_N_per_m"] / 2)
    deck = (run_dir / "stabilisation" / "in.stabilisation").read_text()
    assert "neigh_modify    exclude molecule all" in deck
    longest = report["longest_bond_m"]
    cutoff = float(deck.split("communicate     single cutoff ")[1].split()[0])
    assert cutoff > longest


def test_stabilisation_is_free_and_settles(full_run):
    run_dir, _ = full_run
    thermo = pd.read_csv(run_dir / "stabilisation" / "thermo.csv")
    assert {"xmin_m", "zmax_m", "bond_energy_J", "ke_rotational_J"} <= set(thermo.columns)
    assert "wall_" not in " ".join(thermo.columns)
    ke = thermo["ke_translational_J"].to_numpy()
    assert ke[-1] < 0.05 * ke[0]
    traj = (run_dir / "stabilisation" / "trajectories.dump").read_text()
    assert traj.count("ITEM: TIMESTEP") > 20
    n_sampled = int(traj.split("ITEM: NUMBER OF ATOMS\n")[1].split()[0])
    assert n_sampled == 20
    # the body keeps its shape to within a few percent while free
    compaction = pd.read_csv(run_dir / "compaction" / "thermo.csv").iloc[-1]
    last = thermo.iloc[-1]
    height = compaction["wall_zhi_position_m"] - compaction["wall_zlo_position_m"]
    assert abs((last["zmax_m"] - last["zmin_m"]) / height - 1) < 0.3


def test_compression_dumps_every_strain_per_dump(full_run):
    """nu is fitted to the compression's dump frames, so they come at fixed axial strain, whatever the wall speed
    and dt: one frame per compression.strain_per_dump of strain (decks/tiny.toml: 0.01 / 5e-4 = 20), plus the
    first frame and those while the walls close their start gap (1 % of the smallest radius)."""
    run_dir, _ = full_run
    text = (run_dir / "compression" / "particles.dump").read_text()
    steps = [int(b.split("\n", 2)[1]) for b in text.split("ITEM: TIMESTEP")[1:]]
    assert 20 + 1 <= len(steps) <= 20 + 4, len(steps)
    assert len(set(np.diff(steps))) == 1                      # evenly spaced
    thermo = pd.read_csv(run_dir / "compression" / "thermo.csv")
    length0 = thermo["zmax_m"].iloc[0] - thermo["zmin_m"].iloc[0]
    dt = json.loads((run_dir / "compression" / "stage.json").read_text())["dt_s"]
    expected = 5e-4 * length0 / (2 * 0.5) / dt                 # strain_per_dump L / (2 v) / dt, v = 0.5 m/s
    assert abs(np.diff(steps)[0] - expected) <= 0.01 * expected + 1


def test_compression_elastic_at_small_strain(full_run):
    run_dir, _ = full_run
    thermo = pd.read_csv(run_dir / "compression" / "thermo.csv")
    force = (thermo["wall_zhi_force_N"] - thermo["wall_zlo_force_N"]) / 2     # both walls pushed outwards
    length0 = thermo["zmax_m"].iloc[0] - thermo["zmin_m"].iloc[0]
    gap = thermo["zmin_m"].iloc[0] - thermo["wall_zlo_position_m"].iloc[0]
    strain = ((thermo["wall_zhi_position_m"].iloc[0] - thermo["wall_zhi_position_m"])
              + (thermo["wall_zlo_position_m"] - thermo["wall_zlo_position_m"].iloc[0]) - 2 * gap) / length0
    assert gap > 0
    assert (force[strain < -1e-5] == 0).all()            # no force before the walls touch the body
    assert (strain < 0).sum() >= 1
    loaded = (strain > 0.001) & (strain < 0.006)
    assert loaded.sum() >= 5
    slope, intercept = np.polyfit(strain[loaded], force[loaded], 1)
    fit = slope * strain[loaded] + intercept
    r2 = 1 - np.sum((force[loaded] - fit) ** 2) / np.sum((force[loaded] - force[loaded].mean()) ** 2)
    assert slope > 0 and r2 > 0.97, (slope, r2)
    assert force.iloc[-1] > 0


def test_rerun_skips_completed_stages(full_run):
    run_dir, _ = full_run
    before = {s: (run_dir / s / "stage.json").read_text() for s in STAGES}
    proc = demspec("run", DECKS / "tiny.toml", "-o", run_dir, "--no-progress", "--no-post", check=True)
    assert proc.stdout.count("with the same inputs, skipped") == 4, proc.stdout
    assert {s: (run_dir / s / "stage.json").read_text() for s in STAGES} == before


def test_changed_scenario_needs_force_and_reruns_only_changed_stages(full_run, tmp_path):
    run_dir, _ = full_run
    proc = demspec("run", DECKS / "tiny.toml", "-o", run_dir, "--set", "compression.final_strain=0.008",
                   "--no-progress", "--no-post")
    assert proc.returncode == 2 and "--force" in proc.stderr
    before = {s: (run_dir / s / "stage.json").read_text() for s in STAGES}
    proc = demspec("run", DECKS / "tiny.toml", "-o", run_dir, "--set", "compression.final_strain=0.008", "--force",
                   "--no-progress", "--no-post", check=True)
    after = {s: (run_dir / s / "stage.json").read_text() for s in STAGES}
    for stage in ("compaction", "fragmentation", "stabilisation"):
        assert after[stage] == before[stage], stage
    assert after["compression"] != before["compression"]
    # and back: the compression stage is rerun again (never a stale reuse)
    demspec("run", DECKS / "tiny.toml", "-o", run_dir, "--force", "--no-progress", "--no-post", check=True)
    assert (run_dir / "compression" / "stage.json").read_text() != after["compression"]


@pytest.mark.slow
def test_kill_9_of_the_engine_loses_no_completed_stage(tmp_path, liggghts):
    run_dir = tmp_path / "killed"
    slow = ["--set", "fragmentation.stabilisation_time=0.05"]      # ~230k steps: long enough to kill mid-stage
    proc = subprocess.Popen([str(DEMSPEC), "run", str(DECKS / "tiny.toml"), "-o", str(run_dir), "--no-progress",
                             "--no-post", *slow], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (run_dir / "stabilisation.partial" / "log.liggghts").exists():
        time.sleep(0.1)
    time.sleep(1.0)
    # only this run's engine: a child of the demspec process (stdbuf execs the engine in place)
    pids = subprocess.run(["pgrep", "-P", str(proc.pid), "-f", "in.stabilisation"], capture_output=True, text=True)
    pids = [int(p) for p in pids.stdout.split()]
    assert pids, "the stabilisation engine was not found running"
    for pid in pids:
        os.kill(pid, signal.SIGKILL)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode != 0
    assert "stabilisation" in out
    for stage in ("compaction", "fragmentation"):
        assert (run_dir / stage / "stage.json").exists()
    assert not (run_dir / "stabilisation").exists()
    kept = (run_dir / "compaction" / "stage.json").read_text()
    proc = demspec("run", DECKS / "tiny.toml", "-o", run_dir, "--no-progress", "--no-post", *slow, check=True,
                   timeout=900)
    assert proc.stdout.count("with the same inputs, skipped") == 2
    assert (run_dir / "compaction" / "stage.json").read_text() == kept
    assert (run_dir / "compression" / "stage.json").exists()


def test_engine_error_is_reported_with_its_line_and_log(tmp_path, liggghts):
    run_dir = tmp_path / "broken"
    demspec("generate", DECKS / "tiny.toml", "-o", run_dir, check=True)
    deck = run_dir / "inputs" / "in.compaction"
    deck.write_text(deck.read_text().replace("fix integrate all nve/sphere", "fix integrate all nve/spheres"))
    proc = demspec("run", DECKS / "tiny.toml", "-o", run_dir, "--no-progress", "--no-post")
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1
    assert "ERROR: Invalid fix style" in lines[0] and "stdout.txt" in lines[0]
    assert not (run_dir / "compaction").exists()


def test_missing_executable_is_reported(tmp_path):
    proc = demspec("run", DECKS / "tiny.toml", "-o", tmp_path / "x", "--set", "engine.executable='no-such-liggghts'",
                   "--no-progress", "--no-post")
    # refused as bad input before anything is written (the fault corpus, class 6)
    assert proc.returncode == 2
    assert "engine.executable = 'no-such-liggghts'" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()


def test_two_mpi_ranks_agree_with_one(full_run, tmp_path):
    run_dir, _ = full_run
    two = tmp_path / "two"
    demspec("run", DECKS / "tiny.toml", "-o", two, "--set", "engine.ranks=2", "--stages", "compaction,fragmentation,"
            "stabilisation,compression", "--no-progress", "--no-post", check=True)
    for stage in ("compaction", "compression"):
        a = pd.read_csv(run_dir / stage / "thermo.csv")
        b = pd.read_csv(two / stage / "thermo.csv")
        assert len(a) == len(b)
        walls = [c for c in a.columns if c.endswith("_force_N")]
        scale = a[walls].abs().to_numpy().max()
        # same physics, different summation order across ranks: the chaotic dynamics amplify round-off,
        # so compare the forces to 2 % of the largest wall force of the stage
        assert np.max(np.abs(a[walls].to_numpy() - b[walls].to_numpy())) < 0.02 * scale, stage
    assert json.loads((two / "compaction" / "stage.json").read_text())["ranks"] == 2


def test_contacts_kept_after_bonding(tmp_path, liggghts):
    """fragmentation.contacts = "keep": no exclusion, the Hooke contacts act on top of the bonds."""
    run_dir = tmp_path / "keep"
    demspec("run", DECKS / "tiny.toml", "-o", run_dir, "--set", "fragmentation.contacts='keep'", "--no-progress",
            "--no-post", check=True)
    deck = (run_dir / "stabilisation" / "in.stabilisation").read_text()
    assert "exclude molecule" not in deck
    thermo = pd.read_csv(run_dir / "stabilisation" / "thermo.csv")
    assert thermo["n_contacts"].iloc[0] > 0           # the compacted contacts are still there


def test_make_specimen_tiny_under_a_minute(liggghts, tmp_path):
    """`make specimen-tiny` (README quick start): the whole tiny specimen with postprocessing, < 60 s. Its run
    directory goes to tmp_path (TINY_DIR): a test never writes runs/tiny, a user's run, inside the repository."""
    run_dir = tmp_path / "tiny"
    start, started_at = time.monotonic(), time.time()
    proc = subprocess.run(["make", "specimen-tiny", "VENV=" + str(DEMSPEC.parent.parent), f"TINY_DIR={run_dir}"],
                          cwd=DECKS.parent, capture_output=True, text=True, timeout=300)
    elapsed = time.monotonic() - start
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert elapsed < 60, elapsed
    assert not (DECKS.parent / "runs" / "tiny" / "scenario.toml").exists() or \
        (DECKS.parent / "runs" / "tiny" / "scenario.toml").stat().st_mtime < started_at
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["n_particles"] == 200 and summary["E_macro_Pa"] > 0
    for name in ("report.md", "report.html", "plots/fig4_compaction.png", "plots/fig10_compression.png"):
        assert (run_dir / name).stat().st_size > 0, name
