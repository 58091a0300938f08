"""A compression that never loads the specimen gives no E, in both engines.

decks/tiny.toml with compression.final_strain = 1e-6: the end walls travel their start gap (1 % of the radius,
19 um) and then shorten the body by 1e-6 of its length (~15 nm), so they touch it only in the last thermo row or
so. The forces of that row are real but the specimen was never loaded over a strain range: post must give no E
(not a slope fitted to a few near-zero points, as the LAMMPS case E_macro_Pa = 0.0 with E_r2 = 1.0 was), say why,
and `demspec post` must exit 1 naming the missing result.
"""
from __future__ import annotations

import json

import pytest

from conftest import DECKS, demspec


@pytest.mark.parametrize("engine", ["liggghts", "lammps"])
def test_walls_that_barely_touch_give_no_e(engine, tmp_path, request):
    request.getfixturevalue("liggghts" if engine == "liggghts" else "lammps")
    run = tmp_path / "run"
    proc = demspec("run", DECKS / "tiny.toml", "-o", run, "--no-progress", "--set", f"engine.name={engine}",
                   "--set", "compression.final_strain=1e-6", timeout=900)
    assert proc.returncode == 0, proc.stderr          # the stages ran: run says so as a warning
    assert "no E_macro_Pa" in proc.stderr
    s = json.loads((run / "summary.json").read_text())
    assert s["E_macro_Pa"] is None and s["E_r2"] is None and s["nu_macro"] is None
    assert "loaded rows" in s["missing_headlines"]["E_macro_Pa"]
    table = s["compression"]
    assert table["E_Pa"] is None and table["reason"] == s["missing_headlines"]["E_macro_Pa"]
    # the other headline numbers are still there
    assert s["D_transition"] is not None and s["Z_after_bonding"] is not None and s["distortion_percent"] is not None
    proc = demspec("post", run)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert proc.stderr.splitlines()[-1].startswith("demspec: error:") and "no E_macro_Pa" in proc.stderr
