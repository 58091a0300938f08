"""Packing files: the one checked reader of x,y,z,radius CSV files (file packings, the run directory's packing.csv,
the estimates before a build), the file packing built from one (checked against the box and for overlaps), and the
writer of packing.csv (``id,x,y,z,radius``, ids 1..N, shortest round-trip floats, so equal packings give equal
bytes). Lengths in metres.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from demspec.generator import limits, physics
from demspec.generator.measures import min_gap, pairs_within_contact
from demspec.generator.packing_types import Packing, PackingError, checked_box, size_report


__all__ = ["read_packing_csv", "read_packing_rows", "file_packing", "write_packing_csv", "CSV_COLUMNS"]


CSV_COLUMNS = ("x", "y", "z", "radius")


def _csv_text(path: Path, where: str) -> str:
    """The text of a packing CSV: a regular, readable, bounded, non-binary, UTF-8 file (a BOM is dropped)."""
    if path.is_dir():
        raise PackingError(f"{where}: is a directory, not a CSV file")
    if not path.exists():
        raise PackingError(f"{where}: no such file")
    if not path.is_file():
        raise PackingError(f"{where}: not a regular file (a CSV file x,y,z,radius is expected)")
    limit = limits.MAX_PARTICLES * limits.MAX_CSV_LINE_BYTES
    try:
        size = path.stat().st_size
        if size > limit:
            raise PackingError(f"{where}: {size} bytes, more than {limit} bytes ({limits.MAX_PARTICLES} particles "
                               f"of {limits.MAX_CSV_LINE_BYTES} bytes, the particle limit of generator/limits.py)")
        data = path.read_bytes()
    except OSError as exc:
        raise PackingError(f"{where}: cannot be read ({exc.strerror})") from None
    if b"\0" in data:
        line = data[:data.index(b"\0")].count(b"\n") + 1
        raise PackingError(f"{where}: line {line}: a NUL byte: a binary file, not a CSV text file")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise PackingError(f"{where}: line {line}: byte 0x{data[exc.start]:02x} is not UTF-8 text "
                           f"(save the CSV as UTF-8)") from None


def _csv_header(header: str, lineno: int, where: str) -> list[str]:
    """Column names of the header line (any letter case): x, y, z, radius required, id optional, others ignored."""
    fields = [h.strip() for h in header.split(",")]
    if len(fields) == 1:
        for sep, word in ((";", "semicolons"), ("\t", "tabs"), ("|", "bars"), (" ", "spaces")):
            if sep in header.strip():
                raise PackingError(f"{where}: line {lineno}: header {header.strip()!r} is one column: columns must "
                                   f"be separated by commas, not {word}")
    names = [f.lower() for f in fields]
    twice = sorted({n for n in names if n and names.count(n) > 1})
    if twice:
        raise PackingError(f"{where}: line {lineno}: column {', '.join(twice)} appears twice in the header "
                           f"{header.strip()!r}")
    missing = [c for c in CSV_COLUMNS if c not in names]
    if missing:
        raise PackingError(f"{where}: line {lineno}: header {header.strip()!r} lacks {', '.join(missing)} "
                           f"(needs x,y,z,radius in any order and letter case, optionally id)")
    return names


def _csv_numbers(rows, names: list[str], header: str, where: str) -> np.ndarray:
    """The x, y, z, radius (and id) columns of the data rows [(line number, text)] as floats; a short or long row,
    a field that is not a number or a non-finite value is refused naming its line and column."""
    ncol = len(names)
    for lineno, line in rows:
        if line.count(",") != ncol - 1:
            raise PackingError(f"{where}: line {lineno}: {line.count(',') + 1} fields, the header "
                               f"{header.strip()!r} has {ncol}")
    use = [names.index(c) for c in CSV_COLUMNS] + ([names.index("id")] if "id" in names else [])
    try:
        data = np.loadtxt([line for _, line in rows], delimiter=",", usecols=use, ndmin=2, dtype=float,
                          comments=None)
    except ValueError:
        for lineno, line in rows:   # find the first field that is not a number, for the message
            parts = line.split(",")
            for col in use:
                try:
                    float(parts[col])
                except ValueError:
                    raise PackingError(f"{where}: line {lineno}, column {names[col]}: {parts[col].strip()!r} is not "
                                       f"a number") from None
        raise PackingError(f"{where}: not a numeric CSV") from None
    finite = np.isfinite(data)
    if not finite.all():
        k, c = (int(a[0]) for a in np.nonzero(~finite))
        text = rows[k][1].split(",")[use[c]].strip()
        raise PackingError(f"{where}: line {rows[k][0]}, column {names[use[c]]}: {text!r} is not a finite number")
    return data


def _read_csv(path):
    """Read a packing CSV: the one checked reader of x,y,z,radius files (file packings, the run directory's
    packing.csv, the physics estimates). A header line names at least x, y, z, radius (any order, any letter
    case; an ``id`` column is optional, other columns are ignored), separated by commas; blank lines are
    skipped. Every problem is one PackingError naming the file and the line (1 = the first line of the file).
    Rows are returned sorted by id when ids are present (unique integers), in file order otherwise.
    Returns (Packing with info kind "file", path, n_particles, radius statistics; ids; line numbers)."""
    path = Path(path)
    where = f"packing.path = {str(path)!r}"
    numbered = [(i, line) for i, line in enumerate(_csv_text(path, where).splitlines(), start=1) if line.strip()]
    if not numbered:
        raise PackingError(f"{where}: empty file: a header line x,y,z,radius (optionally id) is required")
    (header_no, header), rows = numbered[0], numbered[1:]
    names = _csv_header(header, header_no, where)
    if not rows:
        raise PackingError(f"{where}: no particles: only the header line (line {header_no})")
    if len(rows) > limits.MAX_PARTICLES:
        raise PackingError(f"{where}: {len(rows)} particles, more than the limit {limits.MAX_PARTICLES} "
                           f"(generator/limits.py)")
    data = _csv_numbers(rows, names, header, where)
    lines = np.array([lineno for lineno, _ in rows], dtype=np.int64)
    pos, radii = np.ascontiguousarray(data[:, :3]), np.ascontiguousarray(data[:, 3])
    if "id" in names:
        ids = data[:, 4]
        fractional = np.nonzero(ids != np.round(ids))[0]
        if len(fractional):
            k = int(fractional[0])
            raise PackingError(f"{where}: line {lines[k]}, column id: {ids[k]!r} is not an integer")
        order = np.argsort(ids, kind="stable")
        ids, pos, radii, lines = ids[order].astype(np.int64), pos[order], radii[order], lines[order]
        same = np.nonzero(ids[1:] == ids[:-1])[0]
        if len(same):
            k = int(same[0])
            raise PackingError(f"{where}: lines {min(lines[k], lines[k + 1])} and {max(lines[k], lines[k + 1])}: "
                               f"id {ids[k]} appears twice (ids must be unique)")
    else:
        ids = np.arange(1, len(radii) + 1, dtype=np.int64)
    bad = np.nonzero(radii <= 0)[0]
    if len(bad):
        k = int(bad[0])
        raise PackingError(f"{where}: line {lines[k]}: particle id {int(ids[k])} has radius {radii[k]:g} m "
                           f"(must be > 0)")
    info = {"kind": "file", "path": str(path), "n_particles": int(len(radii)), **size_report(radii)}
    return Packing(pos, radii, info), ids, lines


def read_packing_csv(path) -> Packing:
    """Read a packing CSV (see ``_read_csv``): x, y, z, radius columns found by name, optional id."""
    return _read_csv(path)[0]


def read_packing_rows(path) -> tuple[Packing, np.ndarray]:
    """``read_packing_csv`` and the particle ids (the file's id column, else 1..N in file order), sorted by id."""
    packing, ids, _ = _read_csv(path)
    return packing, ids


def file_packing(path, box) -> Packing:
    """A packing read from CSV (``read_packing_csv``) and checked: every sphere inside the box and no two spheres
    overlapping, both up to the one touching tolerance (physics.TOUCH_TOLERANCE, relative): a sphere may touch a
    wall (x >= r (1 - tol), same for y, z and the upper walls) and two spheres may touch
    (d_ij >= (r_i + r_j)(1 - tol)), so an exactly touching lattice built with floating point is accepted.
    Errors name the particle ids (file ids, else 1-based row numbers) and their lines."""
    b = checked_box(box)
    pk, ids, lines = _read_csv(path)
    p, r = pk.positions, pk.radii
    tol = physics.TOUCH_TOLERANCE
    low = p - r[:, None] * (1.0 - tol)
    high = p + r[:, None] * (1.0 - tol) - b[None, :]
    out = np.nonzero((low < 0).any(axis=1) | (high > 0).any(axis=1))[0]
    if len(out):
        k = int(out[0])
        raise PackingError(f"packing.path = {str(path)!r}: line {lines[k]}: particle id {int(ids[k])} at "
                           f"({p[k, 0]:g}, {p[k, 1]:g}, {p[k, 2]:g}) m with radius {r[k]:g} m reaches outside the "
                           f"box [0, {b[0]:g}] x [0, {b[1]:g}] x [0, {b[2]:g}] m ({len(out)} such particles)")
    tree = cKDTree(p)
    i, j, d = pairs_within_contact(tree, p, r, margin=0.0)
    overlapping = d < (r[i] + r[j]) * (1.0 - tol)
    i, j, d = i[overlapping], j[overlapping], d[overlapping]
    if len(i):
        ov = r[i] + r[j] - d
        k = int(np.argmax(ov))
        raise PackingError(f"packing.path = {str(path)!r}: lines {lines[i[k]]} and {lines[j[k]]}: particles id "
                           f"{int(ids[i[k]])} and id {int(ids[j[k]])} overlap by {ov[k]:g} m (distance {d[k]:g} m < "
                           f"(r_i + r_j)(1 - {tol:g}), r_i + r_j = {r[i[k]] + r[j[k]]:g} m); {len(i)} overlapping "
                           f"pairs in all")
    pk.info.update({"packing_density": physics.packing_density(r, b[0] * b[1] * b[2]), "min_gap": min_gap(p, r),
                    "honoured": ["path"], "ids_in_file": bool(not np.array_equal(ids, np.arange(1, len(r) + 1)))})
    return pk


def write_packing_csv(packing: Packing, path) -> None:
    """Write ``id,x,y,z,radius`` (header, then one row per sphere, ids 1..N in array order), SI units, floats as
    Python repr (shortest string that reads back to the same double), '\\n' line ends: deterministic bytes."""
    p = np.asarray(packing.positions, dtype=float).tolist()
    r = np.asarray(packing.radii, dtype=float).tolist()
    lines = ["id,x,y,z,radius\n"]
    lines.extend(f"{k},{x!r},{y!r},{z!r},{rr!r}\n" for k, ((x, y, z), rr) in enumerate(zip(p, r), start=1))
    Path(path).write_text("".join(lines))
