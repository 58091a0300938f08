"""bench/studies/reproduction.py: readings grouped over seeds (mean, sample std), the closest reading per paper
number, and the Fig. 7 rotational-energy ratio, on hand-made run directories (the study: bench/studies/reproduce.py)."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd

from bench.studies import reproduction


def make_run(root, name, E, Z, ke_rot):
    d = root / name
    (d / "stabilisation").mkdir(parents=True)
    (d / "summary.json").write_text(json.dumps({"E_macro_Pa": E, "Z_after_bonding": Z, "n_particles": 1999,
                                                "fit_eq15": {"Z_0": 4.5, "C": 40.0, "D_i": 0.57}}))
    pd.DataFrame({"ke_rotational_J": ke_rot}).to_csv(d / "stabilisation" / "thermo.csv", index=False)
    return name


def test_reading_table_means_and_sample_std_over_seeds(tmp_path):
    readings = {make_run(tmp_path, "a1", 3.4e9, 11.7, [0.5, 0.5]): "default",
                make_run(tmp_path, "a2", 3.6e9, 11.5, [0.5, 0.49]): "default",
                make_run(tmp_path, "b1", 3.7e9, 10.3, [0.5, 0.01]): "rotational"}
    table = reproduction.reading_table(tmp_path, readings)
    e = table[(table["reading"] == "default") & (table["quantity"] == "E_macro_Pa")].iloc[0]
    assert e["mean"] == 3.5e9 and np.isclose(e["std"], np.std([3.4e9, 3.6e9], ddof=1)) and e["n"] == 2
    one = table[(table["reading"] == "rotational") & (table["quantity"] == "E_macro_Pa")].iloc[0]
    assert one["n"] == 1 and np.isnan(one["std"])                  # no scatter from one seed
    decay = table[(table["reading"] == "rotational") & (table["quantity"] == "ke_rotational_decay")].iloc[0]
    assert np.isclose(decay["mean"], 0.02)                           # end / start of the stabilisation

    closest = {c["quantity"]: c for c in reproduction.closest_readings(table, "poly")}
    assert closest["E_macro_Pa"]["reading"] == "rotational"          # 3.7 GPa: the paper's
    assert np.isclose(closest["E_macro_Pa"]["deviation_percent"], 0.0)
    assert closest["Z_after_bonding"]["reading"] == "rotational"
    assert closest["ke_rotational_decay"]["reading"] == "rotational"  # the behaviour: the smallest ratio
    assert closest["n_particles"]["deviation_percent"] < -40          # 1999 against the paper's 3499
    text = reproduction.markdown_table(table, "poly", ["default", "rotational"])
    assert "| E [GPa] | 3.7 | 3.5 ± 0.14 (2) | 3.7 (1) |" in text


def test_sweep_section_reads_readings_json(tmp_path):
    """A sweep with readings.json gets the "closest reading" section (postprocess/sweep_report.py's report)."""
    make_run(tmp_path, "v1", 3.4e9, 11.7, [0.5, 0.5])
    make_run(tmp_path, "v2", 2.7e9, 10.3, [0.5, 0.5])
    assert reproduction.sweep_section(tmp_path, "poly") is None            # not a reproduction sweep
    (tmp_path / "readings.json").write_text(json.dumps({"default": ["v1"], "alpha sweep": ["v1", "v2"],
                                                       "alpha matched to Z": ["v2"]}))
    assert reproduction.read_readings(tmp_path) == {"v1": "default", "v2": "alpha matched to Z"}
    section = reproduction.sweep_section(tmp_path, "poly")
    assert "| Z after bonding | 10.3 | alpha matched to Z | 10.3 (1) | +0.0 % | - |" in section["closest_md"]
    assert section["table_md"].splitlines()[0] == "| quantity | paper | default | alpha matched to Z |"
