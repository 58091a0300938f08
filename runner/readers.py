"""Readers for what the engine writes: LAMMPS/LIGGGHTS text dumps and thermo CSVs (imported through runner.rundir,
the owner of the run directory, which also reads packing.csv and the JSON records).

Dump reader
-----------
:func:`iter_dump` is a generator over the frames of a LAMMPS/LIGGGHTS text dump
(``ITEM: TIMESTEP / ITEM: NUMBER OF ATOMS / ITEM: BOX BOUNDS ... / ITEM: ATOMS id type x y z ...``).
Columns are found by name (any order); every frame is returned with its columns sorted by atom id.
Memory is one frame plus one read chunk, whatever the number of frames.

Speed: the file is read in large binary chunks; the end of a frame's atom block is found by a vectorised
newline search and the whole block is parsed in one call (pandas' C parser, single-space fast path;
``numpy.loadtxt`` as the robust whitespace fallback). No Python code runs per atom line.

Errors: anything that would give a wrong number raises :class:`DumpFormatError` naming the file, the frame
index, its timestep and the line. A truncated LAST frame (the engine was killed or is still writing) is
skipped with a :class:`TruncatedFrameWarning` naming the file and timestep. Non-finite values (nan/inf,
which an exploding simulation writes) are kept and reported with a :class:`NonFiniteWarning`.
"""
from __future__ import annotations

import io
import math
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator, Sequence

import numpy as np
import pandas as pd

from demspec.runner.rundir import END_WALLS, SIDE_WALLS, WALLS   # the wall names' owner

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


class _Buf:
    """Binary read buffer with line-oriented and block-oriented access."""

    def __init__(self, fh, chunk: int = _CHUNK):
        self.fh = fh
        self.chunk = chunk
        self.buf = bytearray()
        self.pos = 0
        self.eof = False

    def _fill(self) -> bool:
        if self.eof:
            return False
        data = self.fh.read(self.chunk)
        if not data:
            self.eof = True
            return False
        if self.pos:
            del self.buf[: self.pos]
            self.pos = 0
        self.buf += data
        return True

    def readline(self) -> bytes | None:
        """Next line without its newline; None at EOF. A final line without newline is returned as is."""
        while True:
            i = self.buf.find(b"\n", self.pos)
            if i >= 0:
                line = bytes(self.buf[self.pos:i])
                self.pos = i + 1
                return line.rstrip(b"\r")
            if not self._fill():
                if self.pos < len(self.buf):
                    line = bytes(self.buf[self.pos:])
                    self.pos = len(self.buf)
                    return line.rstrip(b"\r")
                return None

    def at_eof(self) -> bool:
        while self.pos >= len(self.buf):
            if not self._fill():
                return True
        return False

    def take_lines(self, n: int) -> tuple[bytes, bool, bool]:
        """Next ``n`` lines as one bytes block. Returns (block, complete, newline_terminated).

        Reads until the buffer probably holds the n lines (mean length of the first lines), then finds the n-th
        newline counting each byte about once (``_find_nth_newline``); more is read only if the estimate fell short."""
        if n == 0:
            return b"", True, True
        while len(self.buf) - self.pos < self._estimated_bytes(n) and self._fill():
            pass
        end = self._find_nth_newline(n)
        while end is None and self._fill():
            end = self._find_nth_newline(n)
        if end is not None:
            block = bytes(memoryview(self.buf)[self.pos:end + 1])
            self.pos = end + 1
            return block, True, True
        # EOF before n newlines: everything that is left; a trailing unterminated line counts as a line
        block = bytes(memoryview(self.buf)[self.pos:])
        self.pos = len(self.buf)
        counted = block.count(b"\n")
        has_tail = bool(block) and not block.endswith(b"\n")
        complete = counted + (1 if has_tail else 0) >= n
        return block, complete, not has_tail

    def _estimated_bytes(self, n: int) -> int:
        """Bytes that n lines probably take, from the mean length of the lines in the first 64 KiB after pos
        (+2 % and 4 KiB of margin); 0 when the buffer holds no complete line yet (then: read on)."""
        buf, pos = self.buf, self.pos
        probe_end = min(len(buf), pos + 65536)
        k = buf.count(b"\n", pos, probe_end)
        if k == 0:
            return len(buf) - pos + 1 if not self.eof else 0
        mean = (buf.rfind(b"\n", pos, probe_end) + 1 - pos) / k
        return int(mean * n * 1.02) + 4096

    def _find_nth_newline(self, n: int) -> int | None:
        """Index in self.buf of the n-th newline after self.pos, or None when the buffer holds fewer than n."""
        buf, pos = self.buf, self.pos
        size = len(buf)
        probe_end = min(size, pos + 65536)
        k = buf.count(b"\n", pos, probe_end)
        if k >= n:
            i = pos - 1
            for _ in range(n):
                i = buf.find(b"\n", i + 1)
            return i
        if k == 0:
            return None
        mean = (buf.rfind(b"\n", pos, probe_end) + 1 - pos) / k
        guess = min(size, pos + int(mean * n))
        c = buf.count(b"\n", pos, guess)  # newlines strictly before guess
        if c >= n:  # the n-th newline is at or before the c-th one, the last before guess
            if c - n > 2000:
                nl = np.flatnonzero(np.frombuffer(memoryview(buf)[pos:guess], dtype=np.uint8) == 10)
                return pos + int(nl[n - 1])
            i = buf.rfind(b"\n", pos, guess)
            for _ in range(c - n):
                i = buf.rfind(b"\n", pos, i)
            return i
        need = n - c
        if need > 2000:
            nl = np.flatnonzero(np.frombuffer(memoryview(buf)[guess:], dtype=np.uint8) == 10)
            return guess + int(nl[need - 1]) if len(nl) >= need else None
        i = guess - 1
        for _ in range(need):
            i = buf.find(b"\n", i + 1)
            if i < 0:
                return None
        return i


def _parse_block(block: bytes, n: int, ncol: int) -> np.ndarray:
    """Parse ``n`` whitespace-separated lines of ``ncol`` numbers into a (ncol, n) C-contiguous array
    (one row per dump column). Raises ValueError with a reason."""
    if n == 0:
        return np.empty((ncol, 0))
    try:  # fast path: single spaces, optional trailing space (what LAMMPS/LIGGGHTS write)
        df = pd.read_csv(io.BytesIO(block), sep=" ", header=None, dtype=np.float64, engine="c",
                         skip_blank_lines=False)
        if df.shape[1] > ncol and df.iloc[:, ncol:].isna().all().all():
            df = df.iloc[:, :ncol]
        if df.shape == (n, ncol):
            cols = np.ascontiguousarray(df.to_numpy().T)
            if not np.isnan(cols).any():
                return cols
    except (ValueError, pd.errors.ParserError):
        pass
    # robust path: any whitespace, nan/inf accepted; gives a precise message on junk
    arr = np.loadtxt(io.BytesIO(block), dtype=np.float64, ndmin=2, comments=None)
    if arr.shape != (n, ncol):
        raise ValueError(f"expected {n} lines of {ncol} values, parsed an array of shape {arr.shape}")
    return np.ascontiguousarray(arr.T)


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
    chunk_size : bytes per read.

    Truncated last frame -> :class:`TruncatedFrameWarning` and the frame is not yielded. Any other
    inconsistency (bad header, wrong number of atom lines, non-numeric value, missing column, duplicate
    id) -> :class:`DumpFormatError`.
    """
    path = Path(path)
    required = set(required) | {"id"}
    keep = None if columns is None else set(columns) | {"id"}
    with open(path, "rb") as fh:
        buf = _Buf(fh, chunk_size)
        index = 0
        lineno = 0  # lines consumed so far

        def where():   # the current frame, for error messages (index, timestep, frame_line as parsed so far)
            return _fmt_where(path, index, timestep, frame_line)

        def truncated(ts, what):
            warnings.warn(f"{_fmt_where(path, index, ts)}: truncated last frame ({what}); frame skipped",
                          TruncatedFrameWarning, stacklevel=3)

        while True:
            # skip blank lines between frames
            line = buf.readline()
            while line is not None and not line.strip():
                lineno += 1
                line = buf.readline()
            if line is None:
                return
            lineno += 1
            frame_line = lineno
            if line.strip() != b"ITEM: TIMESTEP":
                prev = f"after frame {index - 1}" if index else "at the start"
                raise DumpFormatError(
                    f"{path}: line {lineno}: expected 'ITEM: TIMESTEP' {prev}, found {line[:60]!r} "
                    f"(more atom lines than NUMBER OF ATOMS, or not a dump file)")
            timestep = None
            natoms = None
            box = None
            tilt = None
            boundary: tuple[str, ...] = ()
            time = None
            names = None
            while names is None:
                line = buf.readline()
                if line is None:
                    truncated(timestep, "header incomplete")
                    return
                lineno += 1
                text = line.decode("ascii", "replace").strip()
                try:
                    if timestep is None:
                        timestep = int(text)
                        continue
                    if not text.startswith("ITEM:"):
                        raise ValueError(f"expected an ITEM: line, found {text[:60]!r}")
                    item = text[5:].strip()
                    if item == "NUMBER OF ATOMS":
                        v = buf.readline()
                        if v is None:
                            truncated(timestep, "header incomplete")
                            return
                        lineno += 1
                        natoms = int(v)
                    elif item.startswith("BOX BOUNDS"):
                        words = item.split()[2:]
                        triclinic = words[:3] == ["xy", "xz", "yz"]
                        boundary = tuple(words[3:] if triclinic else words)
                        rows = []
                        for _ in range(3):
                            v = buf.readline()
                            if v is None:
                                truncated(timestep, "header incomplete")
                                return
                            lineno += 1
                            rows.append([float(w) for w in v.split()])
                        if any(len(r) != (3 if triclinic else 2) for r in rows):
                            raise ValueError("malformed BOX BOUNDS lines")
                        box = np.array([r[:2] for r in rows], dtype=float)
                        if triclinic:
                            tilt = np.array([r[2] for r in rows], dtype=float)
                    elif item == "TIME":
                        v = buf.readline()
                        if v is None:
                            truncated(timestep, "header incomplete")
                            return
                        lineno += 1
                        time = float(v)
                    elif item.startswith("ATOMS"):
                        names = item.split()[1:]
                    else:  # e.g. ITEM: UNITS <style>: value on the next line
                        v = buf.readline()
                        if v is None:
                            truncated(timestep, "header incomplete")
                            return
                        lineno += 1
                except ValueError as exc:
                    raise DumpFormatError(f"{where()}: line {lineno}: bad header: {exc}") \
                        from None
            if natoms is None or box is None:
                raise DumpFormatError(f"{where()}: header lacks NUMBER OF ATOMS or "
                                      f"BOX BOUNDS")
            if len(set(names)) != len(names):
                raise DumpFormatError(f"{where()}: duplicate column names {names}")
            missing = [c for c in sorted(required) if c not in names]
            if missing:
                raise DumpFormatError(
                    f"{where()}: missing required column(s) {', '.join(missing)}; "
                    f"columns present: {' '.join(names)}")
            block, complete, terminated = buf.take_lines(natoms)
            first_data_line = lineno + 1
            lineno += natoms
            if not complete:
                got = block.count(b"\n") + (0 if terminated else 1)
                truncated(timestep, f"{got} of {natoms} atom lines")
                return
            try:
                data = _parse_block(block, natoms, len(names))
            except ValueError as exc:
                if not terminated and buf.at_eof():  # half-written last line
                    truncated(timestep, "last atom line incomplete")
                    return
                bad = block.find(b"ITEM:")
                if bad >= 0:
                    at = first_data_line + block.count(b"\n", 0, bad)
                    raise DumpFormatError(f"{where()}: fewer than {natoms} atom "
                                          f"lines (found 'ITEM:' at line {at})") from None
                at = re.search(r"at row (\d+)(, column \d+)?", str(exc))   # numpy: row from 0, column from 1
                if at:
                    raise DumpFormatError(f"{_fmt_where(path, index, timestep)}: line "
                                          f"{first_data_line + int(at.group(1))}{at.group(2) or ''}: "
                                          f"{str(exc)[:at.start()].strip()}") from None
                raise DumpFormatError(f"{where()}: atom lines {first_data_line}-"
                                      f"{first_data_line + natoms - 1}: {exc}") from None
            del block
            ids = data[names.index("id")]
            if natoms > 1 and not np.all(ids[1:] > ids[:-1]):
                data = data[:, np.argsort(ids, kind="stable")]
            cols: dict[str, np.ndarray] = {}
            for j, name in enumerate(names):
                if keep is not None and name not in keep:
                    continue
                col = data[j]
                if name in _INT_COLUMNS:
                    if not np.all(np.isfinite(col)) or np.any(col != np.round(col)):
                        raise DumpFormatError(f"{where()}: non-integer values in "
                                              f"column {name!r}")
                    col = col.astype(np.int64)
                cols[name] = col
            if natoms > 1 and np.any(np.diff(cols["id"]) == 0):
                dup = cols["id"][1:][np.diff(cols["id"]) == 0][:5]
                raise DumpFormatError(f"{where()}: duplicate atom ids {dup.tolist()}")
            if not np.isfinite(data).all():
                badcols = [names[j] for j in range(len(names)) if not np.isfinite(data[j]).all()]
                warnings.warn(f"{where()}: non-finite values in column(s) "
                              f"{', '.join(badcols)}", NonFiniteWarning, stacklevel=2)
            yield Frame(timestep=timestep, natoms=natoms, box=box, columns=cols, source=path, index=index,
                        boundary=boundary, box_tilt=tilt, time=time, line=frame_line)
            index += 1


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
