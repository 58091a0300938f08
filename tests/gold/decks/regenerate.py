"""Golden rendered decks and job scripts: every deck of tiny, mono and poly in both engines at both speed presets (and of
poly-breakage, poly-tension and poly-brazilian in LAMMPS), and their Slurm chain.

    .venv/bin/python tests/gold/decks/regenerate.py            # rewrite the references (commit them with a reason)
    .venv/bin/python tests/gold/decks/regenerate.py --check    # compare only; exit 1 and name what differs

What is rendered (no engine runs): `demspec generate` of the scenario (the compaction deck, the packing's data file
and the wall meshes), then the stabilisation and compression decks from the generated packing with stand-in bond
numbers (3 N bonds, the longest 2.2 R_max: the decks only print them and size the ghost cutoff), the compression's
end-wall meshes around the packing, and the five Slurm job scripts of decks/cluster-example.toml. Paths of the
temporary run directory, the time of rendering and the machine's executables are replaced by placeholders, so the
references hold on any machine. tests/fast/test_golden_decks.py runs the same comparison.
"""
from __future__ import annotations

import argparse
import difflib
import re
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[2]
SCENARIOS = ("tiny", "mono", "poly")
ENGINES = ("liggghts", "lammps")
LAMMPS_SCENARIOS = ("poly-breakage", "poly-tension",   # breakable bonds: LAMMPS only (LIGGGHTS refuses them)
                    "poly-brazilian")
PRESETS = ("paper", "fast")              # speed.preset: the decks' own rates, and the fast preset
PROFILE = ROOT / "decks" / "cluster-example.toml"


def render_case(name: str, engine: str, out: Path, preset: str = "paper") -> None:
    """Every deck and job script of decks/<name>.toml run by `engine` at speed.preset `preset`, into out/ (its
    own temporary run dir)."""
    import numpy as np

    from demspec.generator import physics
    from demspec.generator.decks import compression_deck, stabilisation_deck, tension_deck
    from demspec.pipeline import test_kind
    from demspec.generator.generate import generate
    from demspec.generator.scenario import load_scenario
    from demspec.runner import rundir
    from demspec.runner.chain import render_jobs
    from demspec.runner.profile import load_profile

    s = load_scenario(ROOT / "decks" / f"{name}.toml", [f"engine.name='{engine}'", f"speed.preset='{preset}'"])
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        generate(s, run_dir)
        (out / "in.compaction").write_text((run_dir / rundir.COMPACTION_DECK).read_text())
        packing = rundir.read_packing(run_dir)
        radii = packing["radius"].to_numpy()
        positions = packing[["x", "y", "z"]].to_numpy()
        classes = physics.classes_for_radii(radii, s["timestep"]["size_class_tolerance"])
        n_bonds, longest = 3 * len(radii), 2.2 * float(radii.max())
        stabilisation_deck(s, classes, radii, out / "in.stabilisation", "../fragmentation/bonded.data",
                           n_bonds, longest)
        rest = {"dump": "../compaction/final.dump", "step": 123456} if engine == "lammps" else None
        lo, hi = (positions - radii[:, None]).min(axis=0), (positions + radii[:, None]).max(axis=0)
        if test_kind(s).loading == ("brazilian",):      # the end walls on the packing (the disc is carved later)
            from demspec.generator.brazilian import brazilian_deck

            from demspec.generator import shapes
            from demspec.generator.brazilian import jaw_ids

            jaws = jaw_ids(np.arange(1, len(radii) + 1), positions, radii, shapes.box_centre(s["box"]),
                           shapes.specimen(s)["diameter"], s["compression"]["jaw_angle"])
            brazilian_deck(s, classes, radii, out / "in.brazilian", "specimen.data", n_bonds, longest, lo, hi,
                           "meshes", rest_state=rest, n_crossing=n_bonds // 10, jaws=jaws)
        elif test_kind(s).loading == ("tension",):
            tension_deck(s, classes, radii, out / "in.tension", "specimen.data", n_bonds, longest, lo, hi,
                         rest_state=rest)
        else:
            compression_deck(s, classes, radii, out / "in.compression", "specimen.data", n_bonds, longest,
                             lo, hi, "meshes", rest_state=rest)
        generated = rundir.read_generate(run_dir)
        for job in render_jobs(s, run_dir, load_profile(PROFILE), generated["physics"]):
            (out / job.script.name).write_text(normalise(job.text, run_dir.resolve()))


def normalise(text: str, run_dir: Path) -> str:
    """Placeholders for what depends on the machine and the moment: the run directory, the render time, the
    absolute paths of demspec and of the engine's MPI launcher."""
    text = text.replace(str(run_dir), "RUN_DIR").replace(str(ROOT), "REPO")
    text = re.sub(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d(\+00:00|Z)?", "RENDER_TIME", text)
    text = re.sub(r"\S*/(?:bin|lammps)/(demspec|mpirun|mpiexec|lmp|liggghts)\b", r"BIN/\1", text)
    return text


def render_all(target: Path) -> None:
    for name in SCENARIOS:
        for engine in ENGINES:
            for preset in PRESETS:
                render_case(name, engine, target / (f"{name}-{engine}" + ("" if preset == "paper" else f"-{preset}")),
                            preset)
    for name in LAMMPS_SCENARIOS:
        for preset in PRESETS:
            render_case(name, "lammps", target / (f"{name}-lammps" + ("" if preset == "paper" else f"-{preset}")),
                        preset)


def differences(reference: Path, rendered: Path) -> list[str]:
    """One line per file that differs, is missing or is extra (the first differing lines of each)."""
    ref = {p.relative_to(reference) for p in reference.rglob("*") if p.is_file() and p.suffix != ".py"}
    new = {p.relative_to(rendered) for p in rendered.rglob("*") if p.is_file()}
    out = [f"missing from the rendering: {p}" for p in sorted(ref - new)]
    out += [f"not in the references: {p}" for p in sorted(new - ref)]
    for p in sorted(ref & new):
        a, b = (reference / p).read_text(), (rendered / p).read_text()
        if a != b:
            diff = list(difflib.unified_diff(a.splitlines(), b.splitlines(), str(p), str(p), n=0, lineterm=""))
            out.append(f"{p} differs:\n  " + "\n  ".join(diff[2:8]))
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare with the references, write nothing")
    args = parser.parse_args(argv)
    if not args.check:
        for case in HERE.iterdir():
            if case.is_dir():
                import shutil
                shutil.rmtree(case)
        render_all(HERE)
        print(f"golden decks written to {HERE}")
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        render_all(Path(tmp))
        diff = differences(HERE, Path(tmp))
    print("\n".join(diff) if diff else "golden decks: identical")
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main())
