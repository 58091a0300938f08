"""The house rule for bad input, as one assertion: `demspec generate` with the given --set overrides exits 2 with one
line on stderr that holds `message`, and writes nothing under tmp_path."""
from __future__ import annotations

from pathlib import Path

from conftest import DECKS, demspec


def assert_generate_refused(tmp_path: Path, overrides, message: str, deck: str = "tiny.toml") -> None:
    args = ["generate", DECKS / deck, "-o", tmp_path / "run"]
    for o in overrides:
        args += ["--set", o]
    proc = demspec(*args)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert message in lines[0]
    assert list(Path(tmp_path).iterdir()) == []
