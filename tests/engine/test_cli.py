"""The `demspec` command as a user meets it: the closing block of run/post, --json, report labels from the
scenario, --version and --help, info's dt and step estimate, clean, bash completion, the ParaView time series.
Real LIGGGHTS on decks/tiny.toml."""
from __future__ import annotations

import json
import re
import shutil
import subprocess
import xml.etree.ElementTree as ET
from importlib.metadata import version

import numpy as np
import pytest

from conftest import DECKS, demspec
from demspec.postprocess.vtk import read_data_array
from demspec.runner.readers import iter_dump, read_last_frame, read_thermo


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory, liggghts):
    """decks/tiny.toml run end to end by `demspec run` (post included); (run_dir, stdout)."""
    run_dir = tmp_path_factory.mktemp("cli") / "tiny"
    proc = demspec("run", DECKS / "tiny.toml", "-o", run_dir, "--no-progress", check=True)
    return run_dir, proc.stdout


def closing_block(stdout: str) -> dict[str, str]:
    """{label: rest of line} of the closing block (the lines after 'headline numbers')."""
    lines = stdout.splitlines()
    start = next(i for i, line in enumerate(lines) if "headline numbers" in line)
    block = {}
    for line in lines[start + 1:]:
        m = re.match(r"^  (\S.*?)\s{2,}(.*)$", line)
        if m:
            block[m.group(1)] = m.group(2)
    return block


def numbers(text: str) -> list[float]:
    return [float(x) for x in re.findall(r"[-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?", text)]


def test_run_ends_with_the_headline_numbers_of_summary_json(tiny_run):
    run_dir, stdout = tiny_run
    s = json.loads((run_dir / "summary.json").read_text())
    block = closing_block(stdout)
    # printed to 4 significant digits: rel 1e-3 covers the rounding, nothing more
    d1, t1 = (numbers(x)[0] for x in block["D_1 (transition)"].split("="))
    assert d1 == pytest.approx(s["D_transition"], rel=1e-3) and t1 == pytest.approx(s["T_transition"], rel=1e-3)
    z_before, z_after, alpha = numbers(block["Z bonding"])
    assert (z_before, z_after) == (pytest.approx(s["Z_before_bonding"], rel=1e-3),
                                   pytest.approx(s["Z_after_bonding"], rel=1e-3))
    assert alpha == 1.4 and z_after > z_before
    assert numbers(block["shape distortion"])[0] == pytest.approx(s["distortion_percent"], rel=5e-3)
    e_gpa, r2, lo, hi = numbers(block["E"].replace("R^2", "R"))
    assert e_gpa * 1e9 == pytest.approx(s["E_macro_Pa"], rel=1e-3) and r2 == pytest.approx(s["E_r2"], abs=1e-5)
    assert (lo, hi) == (pytest.approx(s["E_window_strain"][0], rel=5e-3), pytest.approx(s["E_window_strain"][1], rel=5e-3))
    walls = dict(re.findall(r"(\w+) ([\d.e+-]+) s", block["wall time"]))
    assert set(walls) == {"compaction", "fragmentation", "stabilisation", "compression"}
    for stage, t in walls.items():
        assert float(t) == pytest.approx(s["stages"][stage]["wall_time_s"], rel=5e-3)
    assert block["report"] == str(run_dir / "report.html") and (run_dir / "report.html").stat().st_size > 0
    assert "nu" not in block or "nu_macro" in s         # nu is printed only when the summary has it
    if "nu_macro" in s and s["nu_macro"] is not None:
        assert numbers(block["nu"])[0] == pytest.approx(s["nu_macro"], rel=1e-3)


def test_post_prints_the_same_block_and_json(tiny_run):
    run_dir, stdout = tiny_run
    proc = demspec("post", run_dir, check=True)
    assert len(proc.stdout.splitlines()) < 15                       # the short block, not summary.json
    assert closing_block(proc.stdout).keys() == closing_block(stdout).keys()
    as_json = json.loads(demspec("post", run_dir, "--json", check=True).stdout)
    s = json.loads((run_dir / "summary.json").read_text())
    assert as_json["E_Pa"] == s["E_macro_Pa"] and as_json["Z_after_bonding"] == s["Z_after_bonding"]
    assert as_json["D_transition"] == s["D_transition"] and as_json["overlap_factor_alpha"] == 1.4
    assert as_json["report_html"] == str(run_dir / "report.html")


def test_run_json_keeps_stdout_machine_readable(tiny_run):
    run_dir, _ = tiny_run
    proc = demspec("run", DECKS / "tiny.toml", "-o", run_dir, "--no-progress", "--json", check=True)
    data = json.loads(proc.stdout)                                  # nothing but the JSON on stdout
    assert data["wall_time_s"].keys() == {"compaction", "fragmentation", "stabilisation", "compression"}
    assert "skipped" in proc.stderr                                 # the stage messages went to stderr


def test_report_label_shows_the_runs_alpha(tiny_run, tmp_path):
    run_dir = tmp_path / "alpha12"
    proc = demspec("run", DECKS / "tiny.toml", "-o", run_dir, "--set", "fragmentation.overlap_factor_alpha=1.2",
                   "--stages", "compaction,fragmentation", "--no-progress", check=True)
    md, html = (run_dir / "report.md").read_text(), (run_dir / "report.html").read_text()
    assert "Z after bonding (alpha = 1.2)" in md and "Z after bonding (alpha = 1.2)" in html
    assert "alpha = 1.4)" not in md and "alpha = 1.4)" not in html
    assert "(alpha = 1.2)" in closing_block(proc.stdout)["Z bonding"]
    z12 = json.loads((run_dir / "summary.json").read_text())["Z_after_bonding"]
    z14 = json.loads((tiny_run[0] / "summary.json").read_text())["Z_after_bonding"]
    assert z12 < z14                                                # a shorter reach bonds fewer pairs


def test_version_and_help():
    proc = demspec("--version", check=True)
    assert proc.stdout.strip() == f"demspec {version('demspec')}"
    text = demspec("--help", check=True).stdout
    assert "a typical session" in text and "exit codes" in text
    for command in ("info", "generate", "run", "post", "submit", "status", "cancel", "compare", "clean", "completion"):
        assert re.search(rf"^\s+{command}\b", text, re.M), command


def test_info_says_dt_once_and_predicts_the_steps_of_the_run(tiny_run):
    run_dir, _ = tiny_run
    out = demspec("info", DECKS / "tiny.toml", check=True).stdout
    dt_line = next(line for line in out.splitlines() if "dt =" in line)
    dt = numbers(dt_line.split("dt =")[1])[0]
    assert dt_line.count(f"{dt:.5g}") == 1
    predicted = {m.group(1): int(m.group(2)) for m in re.finditer(r"^\s+(\w+)\s+\S+ s = (\d+) steps", out, re.M)}
    actual = {st: json.loads((run_dir / st / "stage.json").read_text())["steps"]
              for st in ("compaction", "stabilisation", "compression")}
    assert predicted["compaction"] == actual["compaction"] and predicted["stabilisation"] == actual["stabilisation"]
    # compression: the run measures the body after stabilisation; info can only take the packing's z-extent
    # clipped by the compaction walls. On tiny the bottom layer is pushed 0.1 mm ahead of its wall: 1611 vs 1606.
    assert predicted["compression"] == pytest.approx(actual["compression"], rel=0.01)


def test_info_of_a_directory_is_one_line(tmp_path):
    proc = demspec("info", DECKS)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1 and str(DECKS) in proc.stderr


def test_clean_dry_run_then_clean(tiny_run, tmp_path):
    run_dir = tmp_path / "copy"
    shutil.copytree(tiny_run[0], run_dir)
    before = sorted(p.name for p in run_dir.iterdir())
    proc = demspec("clean", run_dir, "--dry-run", check=True)
    assert sorted(p.name for p in run_dir.iterdir()) == before      # nothing removed
    for name in ("compaction", "summary.json", "vtk", "report.html"):
        assert re.search(rf"^\s+{re.escape(name)}/?\s", proc.stdout, re.M), name
    demspec("clean", run_dir, check=True)
    assert not run_dir.exists()


def test_clean_refuses_what_is_not_a_run_dir(tmp_path):
    (tmp_path / "keep.txt").write_text("mine")
    proc = demspec("clean", tmp_path)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "not a demspec run directory" in proc.stderr and (tmp_path / "keep.txt").read_text() == "mine"


def test_clean_refuses_a_run_dir_in_use(tiny_run, tmp_path):
    from demspec.runner import rundir

    run_dir = tmp_path / "busy"
    shutil.copytree(tiny_run[0], run_dir)
    with rundir.run_lock(run_dir):                                  # this process writes there
        proc = demspec("clean", run_dir)
    assert proc.returncode == 1 and "in use" in proc.stderr and (run_dir / "summary.json").is_file()


def test_bash_completion_script(tmp_path):
    script = tmp_path / "demspec.bash"
    script.write_text(demspec("completion", "bash", check=True).stdout)
    assert subprocess.run(["bash", "-n", str(script)]).returncode == 0

    def complete(*words):
        cmd = (f"source {script}; COMP_WORDS=({' '.join(repr(w) for w in words)}); "
               f"COMP_CWORD={len(words) - 1}; _demspec; echo \"${{COMPREPLY[*]}}\"")
        return subprocess.run(["bash", "-c", cmd], capture_output=True, text=True).stdout.split()

    assert complete("demspec", "cl") == ["clean"]
    assert complete("demspec", "run", "x.toml", "--se") == ["--set"]
    assert "fragmentation.overlap_factor_alpha=" in complete("demspec", "run", "x.toml", "--set", "fragmentation.o")
    assert "--json" in complete("demspec", "post", "runs/x", "--")


def _pvd(path):
    root = ET.parse(path).getroot()
    assert root.tag == "VTKFile" and root.get("type") == "Collection"
    return [(float(d.get("timestep")), int(d.get("part")), path.parent / d.get("file"))
            for d in root.find("Collection").iter("DataSet")]


def _vtp_points(path):
    root = ET.parse(path).getroot()
    assert root.get("type") == "PolyData"
    piece = root.find("PolyData/Piece")
    pts = piece.find("Points/DataArray")
    xyz = read_data_array(pts).reshape(-1, 3)
    assert len(xyz) == int(piece.get("NumberOfPoints"))
    arrays = {a.get("Name"): read_data_array(a) for a in piece.find("PointData")}
    return xyz, arrays, piece


def test_paraview_series_of_every_dump_frame_with_walls(tiny_run):
    run_dir, _ = tiny_run
    for stage, n_walls in (("compaction", 6), ("stabilisation", 0), ("compression", 2)):
        entries = _pvd(run_dir / "vtk" / f"{stage}.pvd")
        frames = list(iter_dump(run_dir / stage / "particles.dump"))
        final = read_last_frame(run_dir / stage / "final.dump")
        steps = [f.timestep for f in frames] + ([final.timestep] if final.timestep > frames[-1].timestep else [])
        particles = [e for e in entries if e[1] == 0]
        walls = [e for e in entries if e[1] == 1]
        assert len(particles) == len(steps) and len(walls) == (len(steps) if n_walls else 0)
        thermo = read_thermo(run_dir / stage / "thermo.csv")
        times = np.interp(steps, thermo["step"], thermo["time_s"])
        assert [e[0] for e in particles] == pytest.approx(list(times), rel=1e-9, abs=1e-15)
        xyz, arrays, _ = _vtp_points(particles[0][2])              # the first frame is the dump's, to 1e-9
        assert np.allclose(xyz, frames[0].positions(), rtol=1e-9, atol=1e-15)
        assert np.allclose(arrays["radius"], frames[0]["radius"], rtol=1e-9)
        if n_walls:
            # the last frame's walls are where thermo.csv says: each mesh moved to its logged position
            wxyz, _, piece = _vtp_points(walls[-1][2])
            assert int(piece.get("NumberOfPolys")) == 2 * n_walls
            cell_wall = read_data_array(piece.find("CellData/DataArray"))
            for i, wall in enumerate(w for w in ("xlo", "xhi", "ylo", "yhi", "zlo", "zhi")
                                     if f"wall_{w}_position_m" in thermo):
                axis = "xyz".index(wall[0])
                tri = np.flatnonzero(cell_wall == i)
                coords = wxyz.reshape(-1, 3, 3)[tri][:, :, axis]
                logged = np.interp(steps[-1], thermo["step"], thermo[f"wall_{wall}_position_m"])
                assert np.abs(coords - logged).max() < 1e-11, (wall, np.abs(coords - logged).max())   # bit-exact binary


def test_paraview_opens_the_series(tiny_run, tmp_path):
    """ParaView's own PVD reader (pvpython, Debian's paraview) reads the series: optional, skipped without it."""
    pvpython = shutil.which("pvpython")
    if pvpython is None:
        pytest.skip("pvpython not installed (Debian: apt-get install paraview python3-paraview)")
    run_dir, _ = tiny_run
    script = tmp_path / "open.py"
    script.write_text(
        "import sys\n"
        "from paraview.simple import PVDReader\n"
        "from paraview import servermanager as sm\n"
        "r = PVDReader(FileName=sys.argv[1])\n"
        "t = list(r.TimestepValues)\n"
        "r.UpdatePipeline(t[-1])\n"
        "d = sm.Fetch(r)\n"
        "b = [d.GetBlock(i) for i in range(d.GetNumberOfBlocks())]\n"
        "b = [x.GetBlock(0) if x.IsA('vtkMultiBlockDataSet') else x for x in b]\n"
        "print(len(t), b[0].GetNumberOfPoints(), b[1].GetNumberOfCells())\n")
    proc = subprocess.run([pvpython, "--force-offscreen-rendering", str(script),
                           str(run_dir / "vtk" / "compaction.pvd")], capture_output=True, text=True, timeout=300)
    n_times, n_points, n_cells = map(int, proc.stdout.split()[-3:])
    assert n_times == len(_pvd(run_dir / "vtk" / "compaction.pvd")) // 2
    assert n_points == 200 and n_cells == 12
