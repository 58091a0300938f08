"""One stage store across studies, with the real engine on tiny: a run, then a sweep and a calibration given the
same --stage-store reuse its compaction (one compaction in all); a calibration's messages go to its log, not to
stdout; `demspec clean --stages` keeps what is linked and drops what no run directory links to any more."""
from __future__ import annotations

from pathlib import Path

from conftest import DECKS, demspec

from demspec.errors import StudyError

STAGES = ("--stages", "compaction,fragmentation", "--no-post")


def entries(store: Path, stage: str) -> list[Path]:
    folder = store / stage
    return sorted(p for p in folder.iterdir() if p.is_dir()) if folder.is_dir() else []


def test_a_run_then_a_sweep_and_a_calibration_share_one_compaction(tmp_path, liggghts, capfd):
    import demspec as api

    runs = tmp_path / "runs"
    store = runs / ".stages"
    demspec("run", DECKS / "tiny.toml", "-o", runs / "tiny", "--stage-store", store, "--no-progress", *STAGES,
            check=True)
    assert len(entries(store, "compaction")) == 1
    (entry,) = entries(store, "compaction")

    proc = demspec("sweep", DECKS / "tiny.toml", "--vary", "fragmentation.overlap_factor_alpha=1.2,1.6",
                   "-o", runs / "tiny-sweep", "--stage-store", store, *STAGES, check=True)
    assert proc.stdout.count("compaction: reused from the stage store") == 2, proc.stdout
    assert len(entries(store, "compaction")) == 1          # the sweep ran no compaction of its own
    for variant in ("overlap_factor_alpha=1.2", "overlap_factor_alpha=1.6"):
        assert (runs / "tiny-sweep" / variant / "compaction").resolve() == entry.resolve()
    assert not (runs / "tiny-sweep" / ".stages").exists()
    assert f"report: {runs / 'tiny-sweep' / 'report.html'}" in proc.stdout

    capfd.readouterr()
    lines: list[str] = []
    try:                               # two evaluations (the ends): the answer or "does not bracket", either way
        api.calibrate(DECKS / "tiny.toml", vary={"fragmentation.overlap_factor_alpha": (1.2, 1.6)},
                      target={"Z_after_bonding": 7.0}, out=runs / "tiny-cal", stage_store=store, max_evaluations=2,
                      log=lines.append)
    except StudyError:
        pass
    out = capfd.readouterr().out
    assert "reused" not in out and "calibrate:" not in out, out        # everything went to the log
    assert any("compaction: reused from the stage store" in line for line in lines), lines
    assert len(entries(store, "compaction")) == 1

    # every entry is linked: clean drops nothing; with the run and the sweep gone, their fragmentation entries go
    proc = demspec("clean", "--stages", store, check=True)
    assert "removing 0 entries" in proc.stdout, proc.stdout
    demspec("clean", runs / "tiny", check=True)
    for variant in ("overlap_factor_alpha=1.2", "overlap_factor_alpha=1.6"):
        demspec("clean", runs / "tiny-sweep" / variant, check=True)
    before = len(entries(store, "fragmentation"))
    proc = demspec("clean", "--stages", store, check=True)
    assert entry.is_dir()                                  # the calibration's evaluations still link it
    dropped = before - len(entries(store, "fragmentation"))
    assert dropped >= 1 and f"removing {dropped} entr" in proc.stdout, proc.stdout
