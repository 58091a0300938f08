"""The stage store shared across studies (no engine): --stage-store on run, sweep and calibrate, the .users record
of the linked run directories, `demspec clean --stages STORE`; a calibration directory holds one calibration; the
help names each command's real default output."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from demspec.calibration import check_same_question, question
from demspec.errors import UsageError
from demspec.generator.scenario import load_scenario
from demspec.runner import rundir, store as stage_store, sweep, vary

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "decks" / "tiny.toml"


def demspec(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "demspec.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd)


def fake_entry(store: Path, stage: str, ident: str) -> Path:
    entry = rundir.store_entry(store, stage, ident)
    entry.mkdir(parents=True)
    rundir.write_json(entry / rundir.STAGE_JSON, {"identity": ident})
    return entry


@pytest.mark.slow
def test_place_records_the_linked_run_directory_and_clean_drops_only_unlinked_entries(tmp_path):
    store = tmp_path / "runs" / ".stages"
    used, orphan, elsewhere = (fake_entry(store, "compaction", i) for i in ("a" * 64, "b" * 64, "c" * 64))
    run = tmp_path / "runs" / "tiny"
    run.mkdir(parents=True)
    rundir.place(run, "compaction", used, link=True)
    outside = tmp_path / "elsewhere" / "run"          # a run directory outside the store's parent: its .users line
    outside.mkdir(parents=True)
    rundir.place(outside, "compaction", elsewhere, link=True)
    users = rundir.store_users(store, "compaction", "c" * 64).read_text().splitlines()
    assert users == [str(outside.resolve())]
    assert [e[1] for e in stage_store.unreferenced_entries(store)] == ["b" * 64]

    proc = demspec("clean", "--stages", store, "--dry-run")
    assert proc.returncode == 0, proc.stderr
    assert "would remove 1 entry" in proc.stdout and "b" * 12 in proc.stdout and orphan.is_dir()
    proc = demspec("clean", "--stages", store)
    assert proc.returncode == 0, proc.stderr
    assert not orphan.exists() and used.is_dir() and elsewhere.is_dir()

    rundir.remove_path(run / "compaction")            # the run is gone (as after `demspec clean RUN_DIR`)
    assert demspec("clean", "--stages", store).returncode == 0
    assert not used.exists() and elsewhere.is_dir() and (outside / "compaction").is_dir()


@pytest.mark.slow
def test_clean_needs_a_run_dir_or_a_store_and_refuses_what_is_not_a_store(tmp_path):
    for args in ((), (tmp_path, "--stages", tmp_path)):
        proc = demspec("clean", *args)
        assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    proc = demspec("clean", "--stages", tmp_path)
    assert proc.returncode == 2 and "is not a stage store" in proc.stderr


def test_a_sweep_records_its_shared_store_and_a_resume_uses_it(tmp_path):
    store = tmp_path / "shared"
    st = sweep.make_study(TINY, [vary.parse_vary("compression.wall_velocity=0.4,0.5")], out=tmp_path / "sw",
                          stage_store=store)
    assert st.store == store.resolve()
    sweep.write_record(st)
    assert json.loads((tmp_path / "sw" / "sweep.json").read_text())["stage_store"] == str(store.resolve())
    assert sweep.study_from_dir(tmp_path / "sw").store == store.resolve()
    plain = sweep.make_study(TINY, [vary.parse_vary("compression.wall_velocity=0.4,0.5")], out=tmp_path / "p")
    assert plain.store == tmp_path / "p" / ".stages" and "stage_store" not in sweep.record_of(plain)


def test_a_second_calibration_with_another_question_is_refused_and_the_answer_kept(tmp_path):
    base = load_scenario(TINY)
    keys, targets = [("fragmentation.overlap_factor_alpha", 1.0, 1.6)], [("Z_after_bonding", 8.0)]
    asked = question(keys, targets, 0.02, base, [])
    answer = {"kind": "calibration", **asked, "value": 1.3, "converged": True}
    (tmp_path / "calibration.json").write_text(json.dumps(answer))
    check_same_question(tmp_path, asked)                       # the same question: a resume
    for other in (question(keys, [("Z_after_bonding", 9.0)], 0.02, base, []),
                  question([("fragmentation.overlap_factor_alpha", 1.1, 1.6)], targets, 0.02, base, []),
                  question(keys, targets, 0.05, base, []),
                  question(keys, targets, 0.02, base, ["material.friction=0.5"])):
        with pytest.raises(UsageError, match="holds another calibration") as err:
            check_same_question(tmp_path, other)
        assert "\n" not in str(err.value) and "--force" in str(err.value)
        check_same_question(tmp_path, other, force=True)
    assert json.loads((tmp_path / "calibration.json").read_text()) == answer


def test_the_command_refuses_a_second_calibration_in_one_line_exit_2(tmp_path):
    asked = question([("fragmentation.overlap_factor_alpha", 1.0, 1.6)], [("Z_after_bonding", 8.0)], 0.02,
                     load_scenario(TINY), [])
    out = tmp_path / "cal"
    out.mkdir()
    (out / "calibration.json").write_text(json.dumps({**asked, "converged": True}))
    before = sorted(out.rglob("*"))
    proc = demspec("calibrate", TINY, "-o", out, "--vary", "fragmentation.overlap_factor_alpha=1.0:1.6",
                   "--target", "Z_after_bonding=9")
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "holds another calibration" in proc.stderr
    assert sorted(out.rglob("*")) == before


@pytest.mark.parametrize("command,default,metavar", [("run", "runs/<scenario name>/", "RUN_DIR"),
                                                     ("sweep", "runs/<scenario name>-sweep/", "SWEEP_DIR"),
                                                     ("calibrate", "runs/<scenario name>-calibrate/", "DIR")])
def test_help_names_the_real_default_output_and_the_shared_store(command, default, metavar):
    text = " ".join(demspec(command, "--help").stdout.split())
    assert f"-o {metavar}, --output {metavar} output directory (default {default})" in text
    assert "--stage-store STORE" in text


@pytest.mark.parametrize("target", ["specimen-tiny", "specimen-mono", "specimen-poly"])
def test_make_specimen_targets_take_the_rank_count(target):
    dry = subprocess.run(["make", "-n", "-C", str(ROOT), target, "RANKS=2"], capture_output=True, text=True)
    runs = [line for line in dry.stdout.splitlines() if " run decks/" in line]
    assert runs and all("--set engine.ranks=2" in line for line in runs), dry.stdout
    plain = subprocess.run(["make", "-n", "-C", str(ROOT), target], capture_output=True, text=True).stdout
    assert "engine.ranks" not in plain
