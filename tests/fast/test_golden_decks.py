"""The rendered decks and job scripts of tiny, mono and poly in both engines equal the checked-in references
(tests/gold/decks/, rewritten by `python tests/gold/decks/regenerate.py` when a change of a deck is meant)."""
from __future__ import annotations

import importlib.util
from pathlib import Path

GOLD = Path(__file__).resolve().parents[1] / "gold" / "decks"


def _regenerate():
    spec = importlib.util.spec_from_file_location("regenerate_golden_decks", GOLD / "regenerate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_rendered_decks_equal_the_references(tmp_path):
    regenerate = _regenerate()
    regenerate.render_all(tmp_path)
    diff = regenerate.differences(GOLD, tmp_path)
    assert not diff, "rendered decks differ from tests/gold/decks (regenerate.py rewrites them):\n" + "\n".join(diff)
    assert len(list(tmp_path.glob("*/in.*"))) == 3 * 2 * 2 * 3 + 3 * 2 * 3   # + poly-breakage, -tension, -brazilian
