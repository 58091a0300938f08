"""How these fixtures were cut from the breakable-bond prototype's LAMMPS 2025 outputs (bpm/rotational, lattice
bodies of R = 1 mm spheres; gen.py, in.bar_tension, in.block_shear of the prototype). Kept for provenance; the
tests read only the files it wrote:

  bar.data, columns.data         the bodies (bpm/sphere data files, reference state; no Bond Coeffs: the decks set them)
  bar_broken.dump                store/local records of the 3x3x12 bar in direct tension at 0.01 m/s (45 bonds),
                                 its non-empty blocks, columns renamed to demspec's `id1 id2 time x y z`
  bar_particles.dump             the frames at steps 14100 (the last before the first break, 14135) and 14200
  columns_broken.dump            the 3x3x8 columns sheared along x at 0.01 m/s (45 bonds), LAMMPS's own column
                                 names (id1 id2 step x y z xref yref zref)
  columns_particles.dump         the frames at steps 29600 and 29700 (breaks at 29690)

usage: python extract.py PROTOTYPE_DIR
"""
import re
import sys
from pathlib import Path


def blocks(text):
    return re.split(r"(?=ITEM: TIMESTEP\n)", text)[1:]


def cut_broken(src, dst, rename=None):
    keep = [b for b in blocks(Path(src).read_text()) if not re.search(r"NUMBER OF ENTRIES\n0\n", b)]
    out = "".join(keep)
    if rename:
        out = out.replace("ITEM: ENTRIES id1 id2 step x y z xref yref zref", rename)
        out = "\n".join(" ".join(l.split()[:6]) if l and l[0].isdigit() and len(l.split()) == 9 else l
                        for l in out.split("\n"))
    Path(dst).write_text(out)


def fmt(line):
    parts = line.split()
    return " ".join(parts[:2] + [f"{float(v):.12g}" for v in parts[2:]])


def cut_frames(src, dst, steps):
    out = []
    for b in blocks(Path(src).read_text()):
        lines = b.rstrip("\n").split("\n")
        if int(lines[1]) in steps:
            out += lines[:9] + [fmt(l) for l in lines[9:]]
    Path(dst).write_text("\n".join(out) + "\n")


if __name__ == "__main__":
    p = Path(sys.argv[1])
    for name in ("bar.data", "columns.data"):
        Path(name).write_text((p / name).read_text())
    cut_broken(p / "broken_t_v0.01.dump", "bar_broken.dump", rename="ITEM: ENTRIES id1 id2 time x y z")
    cut_frames(p / "parts_t_v0.01.dump", "bar_particles.dump", {14100, 14200})
    cut_broken(p / "broken_c_v0.01.dump", "columns_broken.dump")
    cut_frames(p / "parts_c_v0.01.dump", "columns_particles.dump", {29600, 29700})
