"""The fault corpus: every bad input and fault gets the answer README.md promises.

- bad input: exit 2, ONE stderr line naming the key or file, the value and what is allowed, nothing written, no
  warning before it;
- engine or stage failure: exit 1, the engine's ERROR line or its (or mpirun's) last words and the output's path;
- never a traceback.

Most cases call demspec.cli.main() in-process (a subprocess costs ~1.5 s of imports per case); a few run the
installed command to check the real stderr. Engine cases run the real LIGGGHTS on decks/tiny.toml.
"""
from __future__ import annotations

import itertools
import json
import os
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

from conftest import DECKS, demspec
from demspec import cli
from demspec.generator.packing import Packing
from demspec.generator.packing_csv import write_packing_csv

TINY = DECKS / "tiny.toml"
POLY = DECKS / "poly.toml"


# ---- fixtures: the files the cases point at ----------------------------------------------------------------------

def lattice_positions(kind: str, n: int, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Centres of an n x n x n block of touching spheres (exact 2R spacing, built with numpy) and the box."""
    if kind == "sc":
        a, basis = 2 * radius, [(0, 0, 0)]
    elif kind == "bcc":
        a, basis = 4 * radius / np.sqrt(3), [(0, 0, 0), (0.5, 0.5, 0.5)]
    else:
        a, basis = 2 * np.sqrt(2) * radius, [(0, 0, 0), (0.5, 0.5, 0), (0.5, 0, 0.5), (0, 0.5, 0.5)]
    cells = np.array(list(itertools.product(range(n), repeat=3)), float)
    pos = (cells[:, None, :] + np.array(basis, float)[None]).reshape(-1, 3) * a + radius
    return pos, pos.max(axis=0) + radius


GOOD_CSV = "x,y,z,radius\n0.005,0.005,0.005,0.001\n0.010,0.010,0.010,0.001\n"
CSV_FILES = {
    "empty.csv": "",
    "header_only.csv": "x,y,z,radius\n",
    "missing_column.csv": "x,y,z\n0.005,0.005,0.005\n",
    "semicolons.csv": "x;y;z;radius\n0.005;0.005;0.005;0.001\n",
    "tabs.csv": "x\ty\tz\tradius\n0.005\t0.005\t0.005\t0.001\n",
    "short_row.csv": GOOD_CSV + "0.015,0.015\n",
    "long_row.csv": GOOD_CSV + "0.015,0.015,0.015,0.001,7\n",
    "not_a_number.csv": GOOD_CSV + "0.015,abc,0.015,0.001\n",
    "nan.csv": GOOD_CSV + "0.015,nan,0.015,0.001\n",
    "inf.csv": GOOD_CSV + "0.015,0.015,0.015,inf\n",
    "negative_radius.csv": GOOD_CSV + "0.015,0.015,0.015,-0.001\n",
    "duplicate_id.csv": "id,x,y,z,radius\n1,0.005,0.005,0.005,0.001\n1,0.010,0.010,0.010,0.001\n",
    "fractional_id.csv": "id,x,y,z,radius\n1.5,0.005,0.005,0.005,0.001\n",
    "duplicate_column.csv": "x,x,y,z,radius\n0.005,0.005,0.005,0.005,0.001\n",
    "overlap.csv": "x,y,z,radius\n0.005,0.005,0.005,0.001\n0.0065,0.005,0.005,0.001\n",
    "outside.csv": "x,y,z,radius\n0.0005,0.005,0.005,0.001\n",
    "upper_case.csv": "X,Y,Z,RADIUS\n0.005,0.005,0.005,0.001\n0.010,0.010,0.010,0.001\n",
}


@pytest.fixture
def ws(tmp_path, monkeypatch):
    """A workspace: fixture files in tmp_path/in, the current directory tmp_path (defaults land there)."""
    d = tmp_path / "in"
    d.mkdir()
    for name, text in CSV_FILES.items():
        (d / name).write_text(text)
    (d / "latin1.csv").write_bytes("x,y,z,radius\n0.005,0.005,0.005,0.001\n# caf\xe9\n".encode("latin-1"))
    (d / "binary.csv").write_bytes(b"\x7fELF\x02\x01\x01\x00" + bytes(range(256)))
    (d / "dir.csv").mkdir()
    with open(d / "huge.csv", "wb") as fh:      # sparse: larger than any packing of the particle limit
        fh.truncate(600 * 2**20)
    (d / "binary.toml").write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR" + bytes(range(64)))
    (d / "latin1.toml").write_bytes(TINY.read_text().replace("Tiny fast", "Caf\xe9 tiny").encode("latin-1"))
    (d / "scenario_dir.toml").mkdir()
    (d / "empty.toml").write_text("")
    (d / "not_toml.toml").write_text("name = tiny\n")
    (d / "nan.toml").write_text(TINY.read_text().replace("density = 2300.0", "density = nan"))
    with open(d / "huge.toml", "wb") as fh:
        fh.truncate(32 * 2**20)
    os.mkfifo(d / "fifo.toml")
    (d / "bom.toml").write_bytes(b"\xef\xbb\xbf" + TINY.read_bytes())
    (d / "file").write_text("a regular file\n")
    (d / "damaged").mkdir()
    (d / "damaged" / "scenario.toml").write_bytes(b"\x00\x01\x02 not a scenario \xff")
    for kind in ("sc", "bcc", "fcc"):
        pos, box = lattice_positions(kind, 4, 0.001)
        write_packing_csv(Packing(pos, np.full(len(pos), 0.001)), d / f"{kind}.csv")
        (d / f"{kind}.box").write_text(" ".join(repr(float(b) * (1 + 1e-12)) for b in box))
    pos, box = lattice_positions("fcc", 3, 0.001)
    write_packing_csv(Packing(pos * (1 - 1e-6) + 0.001, np.full(len(pos), 0.001)), d / "fcc_overlap.csv")
    monkeypatch.chdir(tmp_path)
    return d


def tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def run_main(argv) -> tuple[int, list[str], str]:
    """demspec.cli.main(argv) in-process: (exit code, stderr lines, stdout); fails on any warning or exception."""
    import contextlib
    import io

    err, out = io.StringIO(), io.StringIO()
    with warnings.catch_warnings(record=True) as caught, contextlib.redirect_stderr(err), \
            contextlib.redirect_stdout(out):
        warnings.simplefilter("always")
        try:
            code = cli.main([str(a) for a in argv])
        except SystemExit as exc:            # argparse
            code = exc.code
    assert not caught, [str(w.message) for w in caught]
    return code, err.getvalue().strip().splitlines(), out.getvalue()


def file_packing_args(ws, name, box="0.02 0.02 0.02"):
    x, y, z = box.split()
    return ["--set", "packing.kind='file'", "--set", f"packing.path='{ws / name}'",
            "--set", f"box.x={x}", "--set", f"box.y={y}", "--set", f"box.z={z}",
            "--set", "compaction.wall_velocity=[0.01,0.01,0.01]", "--set", "compaction.time=0.0002"]


# ---- the corpus: (id, arguments, exit code, words the single stderr line must hold) ------------------------------
# arguments: a function of the workspace returning the argv after `demspec`; "OUT" stands for the run directory.

def S(*sets):
    """--set arguments."""
    return [a for s in sets for a in ("--set", s)]


BAD_INPUT = [
    # 1. sizes that allocate or run: refused before anything is built
    ("particles-1e9", lambda ws: ["generate", TINY, "-o", "OUT", *S("packing.cells=[1000,1000,1000]",
                                                                   "packing.n_particles=1000000000")],
     ["packing.n_particles", "1000000000", "limit"]),
    ("lattice-cells-1e15", lambda ws: ["generate", TINY, "-o", "OUT", *S("packing.cells=[100000,100000,100000]")],
     ["packing.cells", "limit"]),
    ("jiang-n-particles-5e6", lambda ws: ["generate", POLY, "-o", "OUT", *S("packing.n_particles=5000000",
                                                                          "packing.target_density=0")],
     ["packing.n_particles", "limit 4000000"]),
    ("jiang-target-density-huge-box", lambda ws: ["info", POLY, *S("box.x=1", "box.y=1", "box.z=1",
                                                                  "compaction.wall_velocity=[0.01,0.01,0.01]")],
     ["packing.target_density", "particles", "limit"]),
    ("size-class-tolerance-1e-6", lambda ws: ["info", POLY, *S("timestep.size_class_tolerance=1e-6")],
     ["timestep.size_class_tolerance", "size classes", "limit 500"]),
    ("size-class-tolerance-1e-30", lambda ws: ["info", POLY, *S("timestep.size_class_tolerance=1e-30")],
     ["timestep.size_class_tolerance", "size classes", "limit 500"]),
    ("stabilisation-time-1e30", lambda ws: ["run", TINY, "-o", "OUT", *S("fragmentation.stabilisation_time=1e30",
                                                                        "plausibility=off")],
     ["fragmentation.stabilisation_time", "steps", "2147483647"]),
    ("compaction-time-steps", lambda ws: ["generate", TINY, "-o", "OUT",
                                          *S("compaction.wall_velocity=[1e-9,1e-9,1e-9]", "compaction.time=1000",
                                             "plausibility=off")],
     ["compaction.time", "steps"]),
    ("compression-speed-steps", lambda ws: ["generate", TINY, "-o", "OUT", *S("compression.wall_velocity=1e-12")],
     ["compression.wall_velocity", "steps"]),
    ("dt-1e-15-steps", lambda ws: ["generate", TINY, "-o", "OUT", *S("timestep.dt=1e-15", "plausibility=off")],
     ["compaction.time", "steps of dt = 1e-15"]),
    ("thermo-rows", lambda ws: ["generate", TINY, "-o", "OUT", *S("output.thermo_interval=1",
                                                                 "fragmentation.stabilisation_time=10")],
     ["output.thermo_interval", "thermo rows"]),
    ("dump-volume", lambda ws: ["generate", TINY, "-o", "OUT", *S("output.dump_interval=1",
                                                                 "fragmentation.stabilisation_time=1")],
     ["output.dump_interval", "GiB"]),
    ("n-layers-1e9", lambda ws: ["generate", POLY, "-o", "OUT", *S("packing.n_layers=1000000000")],
     ["packing.n_layers", "more layers than particles"]),
    ("packing-csv-huge", lambda ws: ["generate", TINY, "-o", "OUT", *file_packing_args(ws, "huge.csv")],
     ["packing.path", "bytes, more than"]),
    # 2. encodings and file kinds of the scenario (and a run directory's recorded scenario.toml)
    ("scenario-binary", lambda ws: ["generate", ws / "binary.toml", "-o", "OUT"], ["scenario", "binary"]),
    ("scenario-latin1", lambda ws: ["generate", ws / "latin1.toml", "-o", "OUT"],
     ["scenario", "not UTF-8", "line 6"]),
    ("scenario-directory", lambda ws: ["generate", ws / "scenario_dir.toml", "-o", "OUT"],
     ["scenario", "is a directory"]),
    ("scenario-fifo", lambda ws: ["info", ws / "fifo.toml"], ["scenario", "not a regular file"]),
    ("scenario-huge", lambda ws: ["info", ws / "huge.toml"], ["scenario", "larger than"]),
    ("scenario-missing", lambda ws: ["run", ws / "nope.toml", "-o", "OUT"], ["scenario", "no such file"]),
    ("scenario-empty", lambda ws: ["generate", ws / "empty.toml", "-o", "OUT"], ["name = None", "is required"]),
    ("scenario-not-toml", lambda ws: ["generate", ws / "not_toml.toml", "-o", "OUT"], ["scenario", "not valid TOML"]),
    ("scenario-nan-literal", lambda ws: ["generate", ws / "nan.toml", "-o", "OUT"],
     ["material.density = nan", "finite"]),
    ("scenario-dot", lambda ws: ["generate", ".", "-o", "OUT"], ["scenario", "is a directory"]),
    # 3. file packings: one checked CSV reader, errors name the line
    *[(f"csv-{name}", (lambda n: lambda ws: ["generate", TINY, "-o", "OUT", *file_packing_args(ws, n)])(name), words)
      for name, words in [
          ("empty.csv", ["packing.path", "empty file"]),
          ("header_only.csv", ["packing.path", "only the header line"]),
          ("missing_column.csv", ["packing.path", "line 1", "lacks radius"]),
          ("semicolons.csv", ["packing.path", "line 1", "semicolons"]),
          ("tabs.csv", ["packing.path", "line 1", "tabs"]),
          ("short_row.csv", ["packing.path", "line 4", "2 fields"]),
          ("long_row.csv", ["packing.path", "line 4", "5 fields"]),
          ("not_a_number.csv", ["packing.path", "line 4, column y", "'abc' is not a number"]),
          ("nan.csv", ["packing.path", "line 4, column y", "not a finite number"]),
          ("inf.csv", ["packing.path", "line 4, column radius", "not a finite number"]),
          ("negative_radius.csv", ["packing.path", "line 4", "must be > 0"]),
          ("duplicate_id.csv", ["packing.path", "lines 2 and 3", "id 1 appears twice"]),
          ("fractional_id.csv", ["packing.path", "line 2, column id", "not an integer"]),
          ("duplicate_column.csv", ["packing.path", "line 1", "appears twice"]),
          ("overlap.csv", ["packing.path", "lines 2 and 3", "overlap"]),
          ("outside.csv", ["packing.path", "line 2", "outside the box"]),
          ("latin1.csv", ["packing.path", "line 3", "not UTF-8"]),
          ("binary.csv", ["packing.path", "binary"]),
          ("dir.csv", ["packing.path", "is a directory"]),
          ("missing.csv", ["packing.path", "no such file"]),
          ("fcc_overlap.csv", ["packing.path", "overlap by"]),
      ]],
    # 5. output paths
    ("out-proc", lambda ws: ["generate", TINY, "-o", "/proc/demspec-run"], ["-o", "/proc/demspec-run", "cannot"]),
    ("out-through-file", lambda ws: ["generate", TINY, "-o", ws / "file" / "run"], ["-o", "is a file"]),
    ("out-onto-file", lambda ws: ["run", TINY, "-o", ws / "file"], ["-o", "is a file, not a directory"]),
    ("out-empty", lambda ws: ["generate", TINY, "-o", ""], ["-o", "empty path"]),
    ("out-newline", lambda ws: ["generate", TINY, "-o", "runs/a\nrm -rf x"], ["-o", "control characters"]),
    ("submit-out-through-file", lambda ws: ["submit", TINY, "--dry-run", "-o", ws / "file" / "run"],
     ["-o", "is a file"]),
    ("compare-out-empty", lambda ws: ["compare", ws, ws, "-o", ""], ["-o", "empty path"]),
    ("sweep-out-proc", lambda ws: ["sweep", TINY, "--vary", "material.friction=0.1,0.2", "-o", "/proc/x"],
     ["-o", "/proc/x", "cannot"]),
    ("calibrate-out-through-file", lambda ws: ["calibrate", TINY, "--vary", "material.friction=0.1:0.3", "--target",
                                               "Z_after_bonding=10", "-o", ws / "file" / "cal"], ["-o", "is a file"]),
    # 2. (continued) a run directory's recorded scenario.toml
    ("post-binary-recorded-scenario", lambda ws: ["post", ws / "damaged"], ["scenario.toml", "binary"]),
    ("compare-binary-recorded-scenario", lambda ws: ["compare", ws / "damaged", ws / "damaged"],
     ["scenario.toml", "binary"]),
    ("status-binary-recorded-scenario", lambda ws: ["status", ws / "damaged"], ["scenario", "binary"]),
    # 6. engine command strings and launchers
    ("executable-unbalanced-quote", lambda ws: ["generate", TINY, "-o", "OUT", *S("engine.executable='liggghts \"'")],
     ["engine.executable", "balanced quotes"]),
    ("launcher-unbalanced-quote", lambda ws: ["generate", TINY, "-o", "OUT",
                                              *S("engine.mpi_launcher=\"mpirun '--bind-to\"")],
     ["engine.mpi_launcher", "balanced quotes"]),
    ("executable-newline", lambda ws: ["generate", TINY, "-o", "OUT", *S('engine.executable="liggghts\\nrm -rf /"')],
     ["engine.executable", "one line"]),
    ("executable-blank", lambda ws: ["generate", TINY, "-o", "OUT", *S("engine.executable='  '")],
     ["engine.executable", "non-empty"]),
    ("run-executable-missing", lambda ws: ["run", TINY, "-o", "OUT", *S("engine.executable='ligghts-typo'")],
     ["engine.executable = 'ligghts-typo'", "no such program"]),
    ("run-launcher-missing", lambda ws: ["run", TINY, "-o", "OUT", *S("engine.ranks=2",
                                                                     "engine.mpi_launcher='mpirun-typo -x'")],
     ["engine.mpi_launcher = 'mpirun-typo'", "no such program"]),
    # 7. vectors and tables
    ("gravity-nan", lambda ws: ["generate", TINY, "-o", "OUT", *S("gravity.acceleration=[nan,0,-9.81]")],
     ["gravity.acceleration", "nan", "finite"]),
    ("gravity-minus-inf", lambda ws: ["generate", TINY, "-o", "OUT", *S("gravity.acceleration=[0,0,-inf]")],
     ["gravity.acceleration", "inf", "finite"]),
    ("wall-velocity-inf", lambda ws: ["generate", TINY, "-o", "OUT", *S("compaction.wall_velocity=[inf,0.1,0.1]")],
     ["compaction.wall_velocity", "finite"]),
    ("density-nan", lambda ws: ["generate", TINY, "-o", "OUT", *S("material.density=nan")],
     ["material.density", "finite"]),
    ("box-inf", lambda ws: ["generate", TINY, "-o", "OUT", *S("box.x=inf")], ["box.x", "finite"]),
    ("set-replaces-table", lambda ws: ["generate", TINY, "-o", "OUT", *S("material={density=2500}")],
     ["--set material", "not a whole table"]),
    ("set-replaces-vector-table", lambda ws: ["generate", TINY, "-o", "OUT", *S("gravity={acceleration=[0,0,-9.81]}")],
     ["--set gravity", "not a whole table"]),
    ("set-key-as-table", lambda ws: ["generate", TINY, "-o", "OUT", *S("material.density={value=1}")],
     ["--set material.density", "not a whole table"]),
    ("set-without-equals", lambda ws: ["generate", TINY, "-o", "OUT", *S("material.density")],
     ["material.density", "section.key=value"]),
    # 8. time step
    ("dt-above-critical", lambda ws: ["generate", TINY, "-o", "OUT", *S("timestep.dt=3.5e-6")],
     ["timestep.dt = 3.5e-06", "critical step 2.78e-06 s"]),
    ("beta-too-small", lambda ws: ["generate", TINY, "-o", "OUT", *S("timestep.beta=1")],
     ["timestep.beta = 1.0", "critical step"]),
    ("dt-keep-contacts", lambda ws: ["generate", TINY, "-o", "OUT", *S("timestep.dt=2.5e-6",
                                                                      "fragmentation.contacts='keep'")],
     ["timestep.dt = 2.5e-06", "critical step 1.96e-06 s", "keep"]),
    # 10. seeds: primes > 10000
    ("seed-10008", lambda ws: ["generate", TINY, "-o", "OUT", *S("seed=10008")], ["seed = 10008", "prime > 10000"]),
    ("seed-prime-below-10000", lambda ws: ["generate", TINY, "-o", "OUT", *S("seed=9973")], ["seed = 9973", "prime"]),
    ("seed-above-int32", lambda ws: ["generate", TINY, "-o", "OUT", *S("seed=2147483659")],
     ["seed = 2147483659", "2147483647"]),
    ("seed-negative", lambda ws: ["generate", TINY, "-o", "OUT", *S("seed=-10007")], ["seed = -10007", "prime"]),
    # 11. what demspec writes, it reads back: strings must be text TOML can hold
    ("name-dotdot", lambda ws: ["generate", TINY, *S("name='..'")], ["name = '..'", "not only dots"]),
    ("name-newline", lambda ws: ["generate", TINY, "-o", "OUT", *S('name="a\\nb"')], ["name", "letters"]),
    ("description-surrogate", lambda ws: ["generate", TINY, "-o", "OUT", "--set", "description=caf\udce9"],
     ["description", "UTF-8"]),
    ("packing-path-newline", lambda ws: ["generate", TINY, "-o", "OUT",
                                         *S("packing.kind='file'", 'packing.path="a.csv\\nrun 1"')],
     ["packing.path", "one line"]),
    # README's list: one line naming key, value and what is allowed
    ("unknown-key", lambda ws: ["generate", TINY, "-o", "OUT", *S("material.youngs_modulusx=1")],
     ["material.youngs_modulusx", "did you mean 'youngs_modulus'"]),
    ("unknown-section", lambda ws: ["generate", TINY, "-o", "OUT", *S("materail.density=1")],
     ["materail.density", "did you mean 'material'"]),
    ("string-for-number", lambda ws: ["generate", TINY, "-o", "OUT", *S("material.density='heavy'")],
     ["material.density = 'heavy'", "finite number"]),
    ("poisson-0.5", lambda ws: ["generate", TINY, "-o", "OUT", *S("material.poisson_ratio=0.5")],
     ["material.poisson_ratio = 0.5", "(-1, 0.5)"]),
    ("bad-stage", lambda ws: ["run", TINY, "-o", "OUT", "--stages", "compaction,melting"],
     ["--stages = 'melting'", "compaction"]),
    ("post-not-a-run", lambda ws: ["post", ws], ["RUN_DIR", "not a demspec run directory"]),
    ("unknown-option", lambda ws: ["generate", TINY, "--frobnicate"], ["unrecognized arguments: --frobnicate"]),
    ("no-command", lambda ws: [], ["required", "COMMAND"]),
    ("unknown-command", lambda ws: ["explode"], ["invalid choice: 'explode'"]),
]


@pytest.mark.parametrize("case,argv,words", BAD_INPUT, ids=[c[0] for c in BAD_INPUT])
def test_bad_input_one_line_exit_2_nothing_written(ws, case, argv, words):
    out = ws.parent / "out"
    args = [out if a == "OUT" else a for a in argv(ws)]
    before = tree(ws.parent)
    code, err, _ = run_main(args)
    assert code == 2, (code, err)
    assert len(err) == 1, err
    assert err[0].startswith("demspec: error: "), err
    for word in words:
        assert word in err[0], (word, err[0])
    assert "Traceback" not in err[0]
    assert not out.exists()
    assert tree(ws.parent) == before, tree(ws.parent) - before


def test_recorded_scenario_that_cannot_be_read_is_refused(ws):
    """A run directory whose scenario.toml is binary: refused by run and generate without --force (nothing
    changed), overwritten with --force."""
    out = ws.parent / "out"
    assert run_main(["generate", TINY, "-o", out])[0] == 0
    (out / "scenario.toml").write_bytes(b"\x00\x01binary\xff")
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    for command in ("generate", "run"):
        code, err, _ = run_main([command, TINY, "-o", out])
        assert code == 2 and len(err) == 1, err
        assert "scenario.toml that cannot be read" in err[0] and "binary" in err[0] and "--force" in err[0]
        assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert run_main(["generate", TINY, "-o", out, "--force"])[0] == 0
    assert tomllib.loads((out / "scenario.toml").read_text())["name"] == "tiny"


# ---- accepted inputs that used to fail --------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["sc", "bcc", "fcc"])
def test_touching_lattices_are_accepted_as_file_packings(ws, kind):
    """An exactly touching SC/BCC/FCC block built with numpy (pairs a rounding error either side of contact)."""
    out = ws.parent / "out"
    box = (ws / f"{kind}.box").read_text()
    code, err, stdout = run_main(["generate", TINY, "-o", out, *file_packing_args(ws, f"{kind}.csv", box)])
    assert code == 0, err
    assert f"{ {'sc': 64, 'bcc': 128, 'fcc': 256}[kind]} particles" in stdout


@pytest.mark.parametrize("name", ["upper_case.csv"])
def test_upper_case_header_is_read_everywhere(ws, name):
    out = ws.parent / "out"
    code, err, _ = run_main(["generate", TINY, "-o", out, *file_packing_args(ws, name)])
    assert code == 0, err
    assert (out / "packing.csv").read_text().startswith("id,x,y,z,radius\n")


def test_bom_scenario_and_dt_below_the_bound_are_accepted(ws):
    out = ws.parent / "out"
    code, err, _ = run_main(["generate", ws / "bom.toml", "-o", out, "--set", "timestep.dt=2.5e-6"])
    assert code == 0, err


def test_generate_and_dry_run_submit_work_without_a_local_engine(ws):
    """Decks are also made here for a cluster: a missing engine only stops `run`."""
    out = ws.parent / "out"
    missing = ["--set", "engine.executable='/opt/cluster/bin/liggghts'"]
    code, err, _ = run_main(["generate", TINY, "-o", out, *missing])
    assert code == 0, err
    code, err, stdout = run_main(["submit", TINY, "--dry-run", "-o", ws.parent / "cluster", *missing])
    assert code == 0, err
    assert "sbatch" in stdout and not (ws.parent / "cluster").exists()


def test_strings_with_line_breaks_never_become_commands(ws):
    """A reading and a description with line breaks that look like engine and shell commands: the resolved
    scenario.toml reads back to the same values, and no deck or job script holds them as a line."""
    out = ws.parent / "out"
    note = "first line\nrun 1000000\nshell rm -rf /tmp/x\n$(reboot) & \\\" ' # \u2028 end"
    code, err, _ = run_main(["generate", TINY, "-o", out, "--set", f"reading.note={json.dumps(note)}",
                             "--set", f'description="desc\\nwrite_restart evil.restart"'])
    assert code == 0, err
    again = tomllib.loads((out / "scenario.toml").read_text())
    assert again["reading"]["note"] == note
    assert again["description"] == "desc\nwrite_restart evil.restart"
    code, err, stdout = run_main(["submit", out / "scenario.toml", "--dry-run", "-o", out])
    assert code == 0, err
    texts = [p.read_text() for p in out.rglob("in.*")] + [stdout]
    for text in texts:
        lines = {line.strip() for line in text.splitlines()}
        assert not lines & {"run 1000000", "shell rm -rf /tmp/x", "write_restart evil.restart", "$(reboot) &"}


def test_unexpected_exception_is_one_line_exit_1(ws, monkeypatch):
    """The last resort of main(): an internal error is one line asking for a bug report, never a traceback."""
    def broken(args):
        raise RuntimeError("something\nunexpected")

    monkeypatch.setitem(cli.COMMANDS, "info", broken)
    code, err, _ = run_main(["info", TINY])
    assert code == 1 and len(err) == 1, err
    assert "internal error RuntimeError: something unexpected" in err[0] and "bug" in err[0]


# ---- the installed command (real stderr) ---------------------------------------------------------------------------

@pytest.mark.parametrize("args,words", [
    (["generate", TINY, "-o", "/proc/x"], ["-o = '/proc/x'"]),
    (["generate", TINY, "--set", "seed=10008"], ["seed = 10008"]),
    (["info", POLY, "--set", "timestep.size_class_tolerance=1e-6"], ["timestep.size_class_tolerance"]),
    (["generate", DECKS], ["is a directory"]),
])
@pytest.mark.slow
def test_installed_command_one_line(tmp_path, args, words):
    proc = demspec(*args, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    for word in words:
        assert word in lines[0]
    assert list(tmp_path.iterdir()) == []


# ---- engine failures (real LIGGGHTS, tiny) -----------------------------------------------------------------------

@pytest.mark.engine
def test_mpirun_last_words_when_there_is_no_error_line(tmp_path, liggghts):
    """More ranks than slots: mpirun refuses before LIGGGHTS starts; its own words are shown (exit 1)."""
    out = tmp_path / "run"
    proc = demspec("run", TINY, "-o", out, "--stages", "compaction", "--no-progress", "--no-post",
                   "--set", "engine.ranks=4096", cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr
    err = [line for line in proc.stderr.strip().splitlines()]
    assert len(err) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "without an ERROR line" in err[0] and "last words" in err[0] and "slots" in err[0], err[0]
    log = out / "compaction.partial" / "stdout.txt"
    assert f"full output: {log}" in err[0] and log.is_file()


@pytest.mark.engine
def test_lost_atoms_names_dt_wall_speed_and_cause(tmp_path, liggghts):
    """Walls at 150 m/s with dt just below the bound push particles through: the engine's ERROR line, then dt,
    the critical step and the wall speed, and the likely cause (exit 1)."""
    out = tmp_path / "run"
    proc = demspec("run", TINY, "-o", out, "--stages", "compaction", "--no-progress", "--no-post",
                   "--set", "timestep.dt=2.7e-6", "--set", "compaction.wall_velocity=[150,150,150]",
                   "--set", "compaction.time=6e-5", "--set", "plausibility=off", cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr
    err = proc.stderr.strip().splitlines()[-1]
    assert "Traceback" not in proc.stderr
    assert "ERROR: Lost atoms" in err and "dt = 2.7e-06 s" in err and "wall speed 150 m/s" in err, err
    assert "time step" in err and "walls move too fast" in err
