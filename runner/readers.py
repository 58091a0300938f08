"""Readers for what the engine writes: LAMMPS/LIGGGHTS text dumps and thermo CSVs (imported through runner.rundir,
the owner of the run directory, which also reads packing.csv and the JSON records).

Dump reader
-----------
:func:`iter_dump` is a generator over the frames of a LAMMPS/LIGGGHTS text dump
(``ITEM: TIMESTEP / ITEM: NUMBER OF ATOMS / ITEM: BOX BOUNDS ... / ITEM: ATOMS id type x y z ...``).
Columns are found by name (any order); every frame is returned with its columns sorted by atom id.
Memory is one frame (the one being parsed, while the caller holds the last) plus at most ``chunk_size`` bytes of
mapped file, whatever the number of frames (tests/fast/test_post_readers.py measures it).

Speed: the file is memory-mapped; the end of a frame's atom block is found by one substring search for the
next ``ITEM:`` line (starting 3/4 of the expected block in) and the whole block, without a copy, is parsed in one
call of pyarrow's CSV parser (single spaces, LIGGGHTS' trailing space; values correctly rounded, as ``float()``).
A block it refuses (runs of blanks or tabs in a hand-edited file) is parsed again with its whitespace made single;
a block that still does not parse is an error, named by a line-by-line scan that runs only then. No Python code
runs per atom line. Atom ids that are a permutation of a range are put in order by one scatter, not a sort.

Errors: anything that would give a wrong number raises :class:`DumpFormatError` naming the file, the frame
index, its timestep and the line. A truncated LAST frame (the engine was killed or is still writing) is
skipped with a :class:`TruncatedFrameWarning` naming the file and timestep. Non-finite values (nan/inf,
which an exploding simulation writes) are kept and reported with a :class:`NonFiniteWarning`.

Size: about 600 lines, over the project's ~500, on purpose: the memory-mapped frame scanner, the batched pyarrow
parse, its whitespace fallback and the line-naming error scan are one algorithm whose invariants (one frame in
memory, no Python per atom line, every wrong number an error with its line) hold only together; the thermo-CSV
reader at the end shares its error classes.
"""
from __future__ import annotations

import mmap
import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator, Sequence

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.csv as pacsv

from demspec.layout import END_WALLS, SIDE_WALLS, WALLS   # the wall names' owner

__all__ = [
    "DumpFormatError", "TruncatedFrameWarning", "NonFiniteWarning", "ThermoError", "MissingColumnsError",
    "Frame", "iter_dump", "read_last_frame", "read_thermo", "require_columns", "THERMO_REQUIREMENTS",
]

_CHUNK = 1 << 24  # 16 MiB read size
_INT_COLUMNS = ("id", "type", "mol")


class DumpFormatError(ValueError):
    """A dump file is corrupt (not merely truncated at its end)."""


class TruncatedFrameWarning(UserWarning):
    """The last frame of a dump is incomplete and was skipped."""


class NonFiniteWarning(UserWarning):
    """A frame or thermo file holds nan/inf values."""


class ThermoError(ValueError):
    """A thermo CSV cannot be read or holds non-numeric data."""


class MissingColumnsError(KeyError):
    """Columns needed by a metric are absent. ``str()`` names file, metric and the missing columns."""

    def __init__(self, message: str, missing: Sequence[str] = ()):
        super().__init__(message)
        self.message = message
        self.missing = list(missing)

    def __str__(self) -> str:  # KeyError would quote the message
        return self.message


@dataclass
class Frame:
    """One dump frame.

    ``columns`` maps the dump's column names to 1-d arrays sorted by atom id (``id``/``type`` as int64,
    everything else float64). ``box`` is a (3, 2) array of [lo, hi] per axis (for a triclinic box the
    bounding-box bounds as written, ``box_tilt`` = (xy, xz, yz)).
    """

    timestep: int
    natoms: int
    box: np.ndarray
    columns: dict[str, np.ndarray]
    source: Path
    index: int
    boundary: tuple[str, ...] = ()
    box_tilt: np.ndarray | None = None
    time: float | None = None  # only when the dump has an ``ITEM: TIME`` section
    line: int = 0  # 1-based line of the frame's ``ITEM: TIMESTEP``

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.columns[name]
        except KeyError:
            raise MissingColumnsError(
                f"{self.source}: frame {self.index} (timestep {self.timestep}): no column {name!r}; "
                f"columns present: {' '.join(self.columns)}", [name]) from None

    def __contains__(self, name: str) -> bool:
        return name in self.columns

    @property
    def ids(self) -> np.ndarray:
        return self["id"]

    def positions(self) -> np.ndarray:
        """(n, 3) positions in metres from ``x y z`` (or unwrapped ``xu yu zu``, or scaled ``xs ys zs``)."""
        for names in (("x", "y", "z"), ("xu", "yu", "zu")):
            if all(n in self.columns for n in names):
                return np.column_stack([self.columns[n] for n in names])
        if all(n in self.columns for n in ("xs", "ys", "zs")):
            lo, hi = self.box[:, 0], self.box[:, 1]
            return lo + np.column_stack([self.columns[n] for n in ("xs", "ys", "zs")]) * (hi - lo)
        raise MissingColumnsError(
            f"{self.source}: frame {self.index} (timestep {self.timestep}): no position columns (x y z); "
            f"columns present: {' '.join(self.columns)}", ["x", "y", "z"])


class _MappedFile:
    """The dump file mapped read-only: header lines one by one, atom blocks as zero-copy views.

    The pages already consumed are released from the process every ``release_every`` bytes (``madvise``), so the
    mapping holds at most about that much plus one frame, whatever the file's size."""

    def __init__(self, fh, release_every: int = _CHUNK):
        size = os.fstat(fh.fileno()).st_size
        self.mm = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) if size else None
        self.size = len(self.mm) if size else 0
        self.pos = 0
        self.released = 0
        self.release_every = max(mmap.PAGESIZE, release_every)

    def close(self) -> None:
        if self.mm is not None:
            try:
                self.mm.close()
            except BufferError:   # a view is still held by an exception's traceback: unmapped when it goes
                pass

    def readline(self) -> bytes | None:
        """Next line without its newline; None at EOF. A final line without newline is returned as is."""
        if self.pos >= self.size:
            return None
        i = self.mm.find(b"\n", self.pos)
        end = self.size if i < 0 else i
        line = self.mm[self.pos:end]
        self.pos = end + 1
        return line.rstrip(b"\r")

    def take_block(self, skip: int = 0) -> tuple[int, int, int, bool]:
        """The atom block from ``pos``: up to the next line that starts with ``ITEM:`` (or EOF), without the blank
        lines after the atom lines. Returns (start, end, blank lines after it, whether an ITEM: line follows).

        One substring search per frame (no line counting), from ``skip`` bytes on: the caller skips most of the
        atom lines it expects and must take the block again with ``skip=0`` (after ``pos = start``) if the parser
        refuses it (an ``ITEM:`` line in the skipped part, or a skip past the block's end, cannot parse)."""
        mm, start = self.mm, self.pos
        i = start + skip
        while True:
            i = mm.find(b"ITEM:", i) if mm is not None else -1
            if i < 0:
                stop, found = self.size, False
                break
            if i == start or mm[i - 1] == 10:
                stop, found = i, True
                break
            i += 1
        j = stop   # back over the blank lines that end the block (a few bytes)
        while j > start and mm[j - 1] in b" \t\r\n":
            j -= 1
        k = mm.find(b"\n", j, stop) if j < stop else -1
        end = stop if k < 0 else k + 1
        self.pos = stop
        return start, end, (mm.count(b"\n", end, stop) if end < stop else 0), found

    def first_line(self, start: int, end: int) -> bytes:
        """The line that starts at ``start`` (not consumed)."""
        k = self.mm.find(b"\n", start, end)
        return self.mm[start:end if k < 0 else k].rstrip(b"\r")

    def view(self, start: int, end: int) -> memoryview:
        return memoryview(self.mm)[start:end]

    def release(self) -> None:
        """Drop the consumed pages from this process's memory (the page cache keeps them)."""
        upto = self.pos // mmap.PAGESIZE * mmap.PAGESIZE
        if upto - self.released >= self.release_every and hasattr(self.mm, "madvise"):
            self.mm.madvise(mmap.MADV_DONTNEED, self.released, upto - self.released)
            self.released = upto


_ARROW_PARSE = pacsv.ParseOptions(delimiter=" ", quote_char=False, double_quote=False, escape_char=False,
                                  newlines_in_values=False, ignore_empty_lines=False)


def _arrow_columns(block, ncol: int, trailing_space: bool, wanted: Sequence[int]) -> list[np.ndarray] | None:
    """Parse single-space separated lines of ``ncol`` numbers (with ``trailing_space``: every line ends with a
    space, as LIGGGHTS writes) with pyarrow's CSV parser, one call per block; the ``wanted`` columns are converted
    to float64 ("nan"/"inf" kept), the others only counted. ``block`` is any bytes-like object (not copied).
    Returns one read-only array per wanted column, or None when the block does not parse so (irregular
    whitespace, junk, wrong counts of values)."""
    names = [str(j) for j in range(ncol)]
    include = [names[j] for j in wanted]
    buffer = pa.py_buffer(block)
    try:
        table = pacsv.read_csv(
            buffer,
            read_options=pacsv.ReadOptions(column_names=names + ["trailing"] if trailing_space else names,
                                           use_threads=False, block_size=len(buffer) + 1),
            parse_options=_ARROW_PARSE,
            convert_options=pacsv.ConvertOptions(column_types=dict.fromkeys(include, pa.float64()),
                                                 include_columns=include, null_values=[], strings_can_be_null=False))
    except pa.ArrowInvalid:
        return None
    finally:
        del buffer   # releases the view of the mapping
    return [table.column(j).to_numpy() for j in range(len(include))]


def _single_spaced(block: bytes) -> bytes:
    """The block with any run of blanks/tabs as one space and no blanks at line ends (hand-edited dumps)."""
    return re.sub(rb"(?m)^ | $", b"", re.sub(rb"[ \t\r\f\v]+", b" ", block))


def _first_bad_line(block: bytes, ncol: int) -> tuple[int, str] | None:
    """(0-based line, reason) of the first line that is not ``ncol`` numbers; None if every line is. Only runs
    after the parser refused the block, to name the line."""
    lines = block.split(b"\n")
    if block.endswith(b"\n"):
        lines.pop()   # the empty string after the last newline
    for k, line in enumerate(lines):
        words = line.split()
        if len(words) != ncol:
            return k, f"expected {ncol} values, found {len(words)}"
        for c, w in enumerate(words):
            try:
                float(w)
            except ValueError:
                return k, f"column {c + 1}: could not convert {w.decode('ascii', 'replace')[:30]!r} to a number"
    return None


def _id_order(ids: np.ndarray) -> np.ndarray | None:
    """The permutation that sorts a frame by atom id (float64 ids as parsed); None when it is sorted already.
    Ids that are a permutation of a range, as the engine writes them, are placed by one scatter (O(n)); any
    others are argsorted (stable, so repeated ids stay in file order and are reported by the caller)."""
    n = len(ids)
    if n < 2 or np.all(ids[1:] > ids[:-1]):
        return None
    lo, hi = ids.min(), ids.max()
    if hi - lo == n - 1:   # false for nan
        slot = (ids - lo).astype(np.int64)
        order = np.full(n, -1, dtype=np.int64)
        order[slot] = np.arange(n)
        if np.array_equal(slot, ids - lo) and (order >= 0).all():   # integers, each slot once: no repeats
            return order
    return np.argsort(ids, kind="stable")


def _fmt_where(path: Path, index: int, timestep, line: int | None = None) -> str:
    ts = "?" if timestep is None else timestep
    at = "" if line is None else f" at line {line}"
    return f"{path}: frame {index} (timestep {ts}){at}"


def iter_dump(path: str | Path, required: Iterable[str] = ("id",), columns: Iterable[str] | None = None,
              chunk_size: int = _CHUNK) -> Iterator[Frame]:
    """Yield the frames of a LAMMPS/LIGGGHTS text dump one at a time (a generator).

    Parameters
    ----------
    path : dump file.
    required : column names every frame must have; a frame without one raises :class:`DumpFormatError`
        naming the file, frame and timestep. ``id`` is always required (frames are sorted by it).
    columns : keep only these columns (plus ``id``) in the returned frames; None keeps all.
    chunk_size : the file is mapped, not read; the pages already parsed are released every ``chunk_size`` bytes.

    Truncated last frame -> :class:`TruncatedFrameWarning` and the frame is not yielded. Any other
    inconsistency (bad header, wrong number of atom lines, non-numeric value, missing column, duplicate
    id) -> :class:`DumpFormatError`.
    """
    path = Path(path)
    required = set(required) | {"id"}
    keep = None if columns is None else set(columns) | {"id"}
    with open(path, "rb") as fh:
        buf = _MappedFile(fh, chunk_size)
        try:
            yield from _frames(buf, path, required, keep)
        finally:
            buf.close()


_BATCH_BYTES = 1 << 20   # atom blocks smaller than this are parsed together, up to this many bytes per parser call


class _Truncated(Exception):
    """The last frame is incomplete: warned about, not yielded, the end of the frames."""


@dataclass
class _Header:
    """One frame's header, and where its atom block is once located."""
    source: Path
    index: int
    frame_line: int   # 1-based line of ITEM: TIMESTEP
    timestep: int
    natoms: int
    box: np.ndarray
    tilt: np.ndarray | None
    boundary: tuple[str, ...]
    time: float | None
    names: list[str]
    first_data_line: int = 0
    block: tuple[int, int, int, bool] = (0, 0, 0, False)   # located atom block (start, end, blank lines, ITEM: follows)

    def where(self, line: int | None = None) -> str:
        return _fmt_where(self.source, self.index, self.timestep, self.frame_line if line is None else line)


def _truncated(path: Path, index: int, timestep, what: str) -> _Truncated:
    warnings.warn(f"{_fmt_where(path, index, timestep)}: truncated last frame ({what}); frame skipped",
                  TruncatedFrameWarning, stacklevel=5)
    return _Truncated()


def _read_header(buf: _MappedFile, path: Path, index: int, lineno: int, required: set[str]) -> tuple[_Header, int] | None:
    """The next frame's header lines (None at the end of the file), and the lines consumed so far."""
    line = buf.readline()
    while line is not None and not line.strip():   # blank lines between frames
        lineno += 1
        line = buf.readline()
    if line is None:
        return None
    lineno += 1
    frame_line = lineno
    if line.strip() != b"ITEM: TIMESTEP":
        prev = f"after frame {index - 1}" if index else "at the start"
        raise DumpFormatError(
            f"{path}: line {lineno}: expected 'ITEM: TIMESTEP' {prev}, found {line[:60]!r} "
            f"(more atom lines than NUMBER OF ATOMS, or not a dump file)")
    timestep = natoms = box = tilt = time = names = None
    boundary: tuple[str, ...] = ()

    def value_line():
        nonlocal lineno
        v = buf.readline()
        if v is None:
            raise _truncated(path, index, timestep, "header incomplete")
        lineno += 1
        return v

    while names is None:
        text = value_line().decode("ascii", "replace").strip()
        try:
            if timestep is None:
                timestep = int(text)
                continue
            if not text.startswith("ITEM:"):
                raise ValueError(f"expected an ITEM: line, found {text[:60]!r}")
            item = text[5:].strip()
            if item == "NUMBER OF ATOMS":
                natoms = int(value_line())
            elif item.startswith("BOX BOUNDS"):
                words = item.split()[2:]
                triclinic = words[:3] == ["xy", "xz", "yz"]
                boundary = tuple(words[3:] if triclinic else words)
                rows = [[float(w) for w in value_line().split()] for _ in range(3)]
                if any(len(r) != (3 if triclinic else 2) for r in rows):
                    raise ValueError("malformed BOX BOUNDS lines")
                box = np.array([r[:2] for r in rows], dtype=float)
                if triclinic:
                    tilt = np.array([r[2] for r in rows], dtype=float)
            elif item == "TIME":
                time = float(value_line())
            elif item.startswith("ATOMS"):
                names = item.split()[1:]
            else:  # e.g. ITEM: UNITS <style>: value on the next line
                value_line()
        except ValueError as exc:
            raise DumpFormatError(f"{_fmt_where(path, index, timestep, frame_line)}: line {lineno}: bad header: "
                                  f"{exc}") from None
    where = _fmt_where(path, index, timestep, frame_line)
    if natoms is None or box is None:
        raise DumpFormatError(f"{where}: header lacks NUMBER OF ATOMS or BOX BOUNDS")
    if len(set(names)) != len(names):
        raise DumpFormatError(f"{where}: duplicate column names {names}")
    missing = [c for c in sorted(required) if c not in names]
    if missing:
        raise DumpFormatError(f"{where}: missing required column(s) {', '.join(missing)}; "
                              f"columns present: {' '.join(names)}")
    return _Header(path, index, frame_line, timestep, natoms, box, tilt, boundary, time, names, lineno + 1), lineno


def _block_arrays(buf: _MappedFile, h: _Header, wanted: list[int], trailing_space: bool,
                  parsed: list[np.ndarray] | None = None) -> list[np.ndarray]:
    """The wanted columns of one frame's located atom block (``parsed``: its fast parse, if already tried), or
    :class:`DumpFormatError` naming the line, or :class:`_Truncated` for an incomplete last frame."""
    start, end, blank_after, item_follows = h.block
    path, natoms, first = h.source, h.natoms, h.first_data_line
    if end == start:
        arrays = [np.empty(0) for _ in wanted]
    else:
        arrays = parsed if parsed is not None else _arrow_columns(buf.view(start, end), len(h.names),
                                                                  trailing_space, wanted)
    block = None   # the atom lines as bytes: only when the fast parse fails
    if arrays is None:   # irregular whitespace (hand-edited), or junk
        block = _single_spaced(buf.mm[start:end])
        arrays = _arrow_columns(block, len(h.names), False, wanted)
    terminated = end == start or buf.mm[end - 1] == 10
    if arrays is None:
        if not terminated and not item_follows:  # half-written last line
            raise _truncated(path, h.index, h.timestep, "last atom line incomplete")
        bad = _first_bad_line(block, len(h.names))
        if bad is None:
            raise DumpFormatError(f"{h.where()}: atom lines {first}-{first + natoms - 1} do not parse")
        if bad[0] < natoms:
            raise DumpFormatError(f"{_fmt_where(path, h.index, h.timestep)}: line {first + bad[0]}: {bad[1]}")
    nlines = block.count(b"\n") + (0 if terminated else 1) if arrays is None else len(arrays[0])
    if nlines > natoms:
        extra = (block if block is not None else buf.mm[start:end]).split(b"\n", natoms + 1)[natoms]
        raise DumpFormatError(
            f"{path}: line {first + natoms}: expected 'ITEM: TIMESTEP' after frame {h.index}, found "
            f"{extra[:60]!r} (more atom lines than NUMBER OF ATOMS {natoms} of frame {h.index}, "
            f"timestep {h.timestep})")
    if nlines < natoms:
        if not item_follows:
            raise _truncated(path, h.index, h.timestep, f"{nlines} of {natoms} atom lines")
        raise DumpFormatError(f"{h.where()}: fewer than {natoms} atom lines (found 'ITEM:' at line "
                              f"{first + nlines + blank_after})")
    return arrays


def _frame(h: _Header, names: list[str], arrays: list[np.ndarray]) -> Frame:
    """A frame from its parsed columns (``names``): sorted by id, integer columns as int64, checked."""
    ids = arrays[names.index("id")]
    order = _id_order(ids)
    cols: dict[str, np.ndarray] = {}
    finite = []
    for name, col in zip(names, arrays):
        finite.append(bool(np.isfinite(col).all()))
        col = col[order] if order is not None else np.array(col)   # owned by numpy, writable
        if name in _INT_COLUMNS:
            with np.errstate(invalid="ignore"):
                as_int = col.astype(np.int64)
            if not np.array_equal(as_int, col):   # fractions, nan, inf, out of range
                raise DumpFormatError(f"{h.where()}: non-integer values in column {name!r}")
            col = as_int
        cols[name] = col
    if order is not None and np.any(np.diff(cols["id"]) == 0):
        dup = cols["id"][1:][np.diff(cols["id"]) == 0][:5]
        raise DumpFormatError(f"{h.where()}: duplicate atom ids {dup.tolist()}")
    if not all(finite):
        badcols = [name for name, ok in zip(names, finite) if not ok]
        warnings.warn(f"{h.where()}: non-finite values in column(s) {', '.join(badcols)}", NonFiniteWarning,
                      stacklevel=4)
    return Frame(timestep=h.timestep, natoms=h.natoms, box=h.box, columns=cols, source=h.source, index=h.index,
                 boundary=h.boundary, box_tilt=h.tilt, time=h.time, line=h.frame_line)


def _batch_arrays(buf: _MappedFile, batch: list[_Header], wanted: list[int],
                  trailing_space: bool) -> list[list[np.ndarray]] | None:
    """The wanted columns of each frame of a batch of small frames (same columns), from ONE parser call on their
    atom blocks joined; None if that does not parse or a block's line count differs from its NUMBER OF ATOMS
    (then each frame is read alone, for the precise error)."""
    blocks = [buf.mm[h.block[0]:h.block[1]] for h in batch]
    if not all(b.endswith(b"\n") for b in blocks) or any(b.count(b"\n") != h.natoms for b, h in zip(blocks, batch)):
        return None
    arrays = _arrow_columns(b"".join(blocks), len(batch[0].names), trailing_space, wanted)
    if arrays is None:
        return None
    ends = np.cumsum([h.natoms for h in batch]).tolist()
    return [[a[lo:hi] for a in arrays] for lo, hi in zip([0] + ends[:-1], ends)]


def _frames(buf: _MappedFile, path: Path, required: set[str], keep: set[str] | None) -> Iterator[Frame]:
    """The frames of an open dump (:func:`iter_dump`): small frames (atom blocks < 1 MiB) are parsed in batches of
    up to 1 MiB (one parser call per batch, so the parser's fixed cost is paid once per MiB), larger ones alone.
    Memory: one batch or one frame, whatever the number of frames."""
    index, lineno = 0, 0
    batch: list[_Header] = []
    batch_bytes = 0
    failure: BaseException | None = None   # raised once the frames before it are yielded

    def flush(batch):
        names = batch[0].names
        wanted = [j for j, name in enumerate(names) if keep is None or name in keep]
        kept = [names[j] for j in wanted]
        trailing_space = buf.first_line(batch[0].block[0], batch[0].block[1]).endswith(b" ")
        many = _batch_arrays(buf, batch, wanted, trailing_space) if len(batch) > 1 else None
        for k, h in enumerate(batch):
            yield _frame(h, kept, many[k] if many else _block_arrays(buf, h, wanted, trailing_space))

    try:
        while True:
            try:
                got = _read_header(buf, path, index, lineno, required)
            except (DumpFormatError, _Truncated) as exc:
                failure, got = exc, None
            if got is None:
                break
            h, lineno = got
            first = buf.first_line(buf.pos, buf.size)
            expected = h.natoms * (len(first) + 1)
            if expected < _BATCH_BYTES:
                h.block = buf.take_block()
                if batch and (h.names != batch[0].names or batch_bytes + expected > _BATCH_BYTES):
                    yield from flush(batch)
                    batch = []
                if not batch:
                    batch_bytes = 0
                batch.append(h)
                batch_bytes += h.block[1] - h.block[0]
            else:   # a large frame alone; the search for its end skips ~3/4 of its atom lines
                if batch:
                    yield from flush(batch)
                    batch = []
                wanted = [j for j, name in enumerate(h.names) if keep is None or name in keep]
                trailing_space = first.endswith(b" ")
                h.block = buf.take_block(int(0.75 * expected))
                start, end = h.block[:2]
                arrays = _arrow_columns(buf.view(start, end), len(h.names), trailing_space, wanted)
                if arrays is None:   # an ITEM: line in the skipped part, or the skip went past the block
                    buf.pos = start
                    h.block = buf.take_block()
                frame = _frame(h, [h.names[j] for j in wanted], _block_arrays(buf, h, wanted, trailing_space, arrays))
                arrays = None   # the parser's copy goes before the frame is handed over
                yield frame
            lineno = h.first_data_line - 1 + h.natoms + h.block[2]
            index += 1
            buf.release()
        if batch:
            yield from flush(batch)
    except _Truncated:
        return
    if isinstance(failure, DumpFormatError):
        raise failure


def read_last_frame(path: str | Path, required: Iterable[str] = ("id",)) -> Frame | None:
    """The last complete frame of a dump (None if it has none).

    Streams through the file (memory: one frame), so truncation and corruption are reported as by
    :func:`iter_dump`.
    """
    last = None
    for fr in iter_dump(path, required=required):
        last = fr
    return last


# --------------------------------------------------------------------------------------------------- thermo

#: columns each metric needs in a stage's thermo.csv (``{w}`` = wall name)
THERMO_REQUIREMENTS: dict[str, tuple[str, ...]] = {
    "time": ("step", "time_s"),
    "packing_density": tuple(f"wall_{w}_position_m" for w in WALLS),
    "side_wall_pressure": tuple(f"wall_{w}_{q}" for w in SIDE_WALLS for q in ("position_m", "force_N"))
    + tuple(f"wall_{w}_position_m" for w in END_WALLS),
    "end_wall_pressure": tuple(f"wall_{w}_{q}" for w in END_WALLS for q in ("position_m", "force_N")),
    "coordination_thermo": ("n_contacts",),
    "kinetic_energy": ("ke_translational_J", "ke_rotational_J"),
    "shape": ("xmin_m", "xmax_m", "ymin_m", "ymax_m", "zmin_m", "zmax_m"),
    "compression": ("wall_zlo_force_N", "wall_zhi_force_N", "zmin_m", "zmax_m", "xmin_m", "xmax_m", "ymin_m",
                    "ymax_m"),
}


def require_columns(df: pd.DataFrame, cols: Iterable[str], *, metric: str, source: str | Path = "thermo") -> None:
    """Raise :class:`MissingColumnsError` naming ``source`` and ``metric`` if any of ``cols`` is absent."""
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise MissingColumnsError(f"{source}: {metric} needs column(s) {', '.join(missing)}; "
                                  f"columns present: {' '.join(map(str, df.columns))}", missing)


def has_columns(df: pd.DataFrame, metric: str) -> bool:
    return all(c in df.columns for c in THERMO_REQUIREMENTS[metric])


def read_thermo(path: str | Path, required: Iterable[str] = ("step", "time_s")) -> pd.DataFrame:
    """Read a stage's thermo.csv (pandas). All columns must be numeric.

    A last row with missing or non-numeric fields (the file is still being written) is dropped with a
    :class:`TruncatedFrameWarning`; a missing or non-numeric value in any other row raises
    :class:`ThermoError` naming the file, line and column. ``required`` columns are checked with
    :func:`require_columns` (raises :class:`MissingColumnsError`).
    """
    path = Path(path)
    try:
        raw = pd.read_csv(path, skipinitialspace=True, dtype=str, keep_default_na=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise ThermoError(f"{path}: cannot parse thermo CSV: {exc}") from None
    raw.columns = [str(c).strip() for c in raw.columns]
    df = pd.DataFrame({c: pd.to_numeric(raw[c].str.strip(), errors="coerce") for c in raw.columns})
    # "nan"/"inf" are numbers the engine wrote; empty fields and junk are not
    text_nan = raw.apply(lambda s: s.str.strip().str.lower().isin(["nan", "-nan", "inf", "-inf"]))
    bad = df.isna() & ~text_nan
    bad_rows = np.flatnonzero(bad.any(axis=1).to_numpy())
    if len(bad_rows) and bad_rows[0] == len(df) - 1:
        warnings.warn(f"{path}: last line {len(df) + 1} is incomplete or non-numeric; dropped",
                      TruncatedFrameWarning, stacklevel=2)
        df = df.iloc[:-1]
        bad_rows = bad_rows[1:]
    if len(bad_rows):
        r = int(bad_rows[0])
        cols = [c for c in df.columns if bad[c].iloc[r]]
        vals = [raw[c].iloc[r] for c in cols]
        raise ThermoError(f"{path}: line {r + 2}: missing or non-numeric value(s) {vals!r} in column(s) "
                          f"{', '.join(cols)}")
    if not np.isfinite(df.to_numpy(dtype=float)).all():
        warnings.warn(f"{path}: non-finite values", NonFiniteWarning, stacklevel=2)
    require_columns(df, required, metric="thermo", source=path)
    return df.reset_index(drop=True)
