"""Dump and thermo readers: column order, streaming, truncation, corruption (runner.readers)."""
import types
import warnings

import numpy as np
import pandas as pd
import pytest

from demspec.runner.readers import (DumpFormatError, MissingColumnsError, ThermoError, TruncatedFrameWarning,
                                 iter_dump, read_last_frame, read_thermo, require_columns)
from tests.support.synthetic import DUMP_COLUMNS, format_frame, random_frame_columns, write_dump

BOX = ((0.0, 0.04), (0.0, 0.04), (0.0, 0.16))


def _frames(n_frames, n_atoms, seed=0):
    rng = np.random.default_rng(seed)
    return [(1000 * i, BOX, random_frame_columns(n_atoms, rng)) for i in range(n_frames)]


def _sorted(cols, name):
    return np.asarray(cols[name])[np.argsort(cols["id"])]


@pytest.mark.parametrize("order", [list(DUMP_COLUMNS), list(reversed(DUMP_COLUMNS)),
                                   ["c_contacts", "z", "radius", "id", "x", "type", "y", "vx", "vy", "vz",
                                    "omegax", "omegay", "omegaz"]])
def test_any_column_order_sorted_by_id(tmp_path, order):
    frames = _frames(3, 257)
    path = write_dump(tmp_path / "d.dump", frames, order=order)
    got = list(iter_dump(path, required=("x", "y", "z", "radius")))
    assert [f.timestep for f in got] == [0, 1000, 2000]
    for fr, (_, _, cols) in zip(got, frames):
        assert list(fr.columns) == order
        np.testing.assert_array_equal(fr.ids, np.arange(1, 258))
        assert fr.ids.dtype == np.int64 and fr["type"].dtype == np.int64
        for c in ("x", "y", "z", "radius", "vx", "omegaz", "c_contacts"):
            # written with %.10g: 1e-9 relative is the formatting round-off
            np.testing.assert_allclose(fr[c], _sorted(cols, c), rtol=1e-9, atol=1e-300)
        np.testing.assert_allclose(fr.box, np.array(BOX))
        assert fr.positions().shape == (257, 3)


def test_streaming_many_frames_is_lazy(tmp_path):
    """A generator; 400 frames with varying atom counts and small read chunks; the first frames are
    delivered before a corrupt frame near the end is reached."""
    rng = np.random.default_rng(3)
    frames = [(i, BOX, random_frame_columns(int(rng.integers(1, 60)), rng)) for i in range(400)]
    path = write_dump(tmp_path / "many.dump", frames)
    gen = iter_dump(path, chunk_size=512)
    assert isinstance(gen, types.GeneratorType)
    n = 0
    for fr, (ts, _, cols) in zip(gen, frames):
        assert fr.timestep == ts and fr.natoms == len(cols["id"]) and fr.index == n
        np.testing.assert_allclose(fr["x"], _sorted(cols, "x"), rtol=1e-9)
        n += 1
    assert n == 400
    # corrupt frame 390: the generator still yields frames 0..389 first, then raises
    text = path.read_text().replace("ITEM: TIMESTEP\n390\n", "ITEM: TIMESTEP\n390\nJUNK\n")
    bad = tmp_path / "bad.dump"
    bad.write_text(text)
    got = []
    with pytest.raises(DumpFormatError, match="timestep 390"):
        for fr in iter_dump(bad, chunk_size=1024):
            got.append(fr.timestep)
    assert got == list(range(390))


@pytest.mark.parametrize("cut", ["mid_atoms", "mid_line", "mid_header", "after_atoms_header"])
def test_truncated_last_frame_warns_and_skips(tmp_path, cut):
    frames = _frames(4, 100)
    full = "".join(format_frame(ts, b, c, DUMP_COLUMNS) for ts, b, c in frames)
    last = full.rindex("ITEM: TIMESTEP")
    if cut == "mid_atoms":
        text = full[: last + (len(full) - last) // 2]
        text = text[: text.rindex("\n") + 1]
    elif cut == "mid_line":
        text = full[:-20]
    elif cut == "mid_header":
        text = full[: last + len("ITEM: TIMESTEP\n3000\nITEM: NUMBER OF ATOMS\n")]
    else:
        text = full[: full.index("ITEM: ATOMS", last)]
        text += full[full.index("ITEM: ATOMS", last):].split("\n", 1)[0] + "\n"
    path = tmp_path / "t.dump"
    path.write_text(text)
    with pytest.warns(TruncatedFrameWarning) as rec:
        got = list(iter_dump(path))
    assert [f.timestep for f in got] == [0, 1000, 2000]
    msg = str(rec[0].message)
    assert str(path) in msg and "timestep 3000" in msg
    with pytest.warns(TruncatedFrameWarning):
        assert read_last_frame(path).timestep == 2000


def test_complete_file_without_final_newline_is_fine(tmp_path):
    frames = _frames(2, 10)
    text = "".join(format_frame(ts, b, c) for ts, b, c in frames).rstrip("\n")
    path = tmp_path / "n.dump"
    path.write_text(text)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert [f.timestep for f in iter_dump(path)] == [0, 1000]


def test_missing_required_column_names_file_and_frame(tmp_path):
    frames = _frames(3, 20)
    order = [c for c in DUMP_COLUMNS if c != "radius"]
    path = write_dump(tmp_path / "m.dump", frames, order=order)
    with pytest.raises(DumpFormatError) as exc:
        list(iter_dump(path, required=("x", "radius")))
    msg = str(exc.value)
    assert str(path) in msg and "frame 0" in msg and "timestep 0" in msg and "radius" in msg
    # a column missing only in a later frame is reported at that frame
    text = format_frame(*frames[0], order=DUMP_COLUMNS) + format_frame(*frames[1], order=order)
    path.write_text(text)
    with pytest.raises(DumpFormatError, match=r"frame 1 \(timestep 1000\).*radius"):
        list(iter_dump(path, required=("radius",)))
    fr = next(iter_dump(path))
    with pytest.raises(MissingColumnsError, match="timestep 0"):
        fr["nonexistent"]


@pytest.mark.parametrize("junk", ["0.1 abc", "1.2.3", "--"])
def test_non_numeric_junk_raises_with_timestep_and_line(tmp_path, junk):
    frames = _frames(3, 30)
    lines = "".join(format_frame(ts, b, c, DUMP_COLUMNS) for ts, b, c in frames).split("\n")
    # line index of the 5th atom line of frame 1 (9 header lines per frame + 30 atom lines)
    k = 39 + 9 + 4
    words = lines[k].split()
    words[3] = junk
    lines[k] = " ".join(words)
    path = tmp_path / "j.dump"
    path.write_text("\n".join(lines))
    with pytest.raises(DumpFormatError) as exc:
        list(iter_dump(path))
    msg = str(exc.value)
    assert "frame 1 (timestep 1000)" in msg and str(path) in msg


def test_wrong_atom_count_mid_file_raises(tmp_path):
    frames = _frames(3, 30)
    text = "".join(format_frame(ts, b, c) for ts, b, c in frames)
    fewer = text.replace("ITEM: NUMBER OF ATOMS\n30\nITEM: BOX BOUNDS ff ff ff\n0 0.04\n0 0.04\n0 0.16\n",
                         "ITEM: NUMBER OF ATOMS\n31\nITEM: BOX BOUNDS ff ff ff\n0 0.04\n0 0.04\n0 0.16\n", 1)
    (tmp_path / "a.dump").write_text(fewer)
    with pytest.raises(DumpFormatError, match=r"timestep 0\).*fewer than 31"):
        list(iter_dump(tmp_path / "a.dump"))
    more = text.replace("ITEM: NUMBER OF ATOMS\n30\n", "ITEM: NUMBER OF ATOMS\n29\n", 1)
    (tmp_path / "b.dump").write_text(more)
    with pytest.raises(DumpFormatError, match="expected 'ITEM: TIMESTEP' after frame 0"):
        list(iter_dump(tmp_path / "b.dump"))


def test_duplicate_ids_and_ragged_lines_raise(tmp_path):
    rng = np.random.default_rng(0)
    cols = random_frame_columns(10, rng)
    cols["id"][3] = cols["id"][4]
    path = write_dump(tmp_path / "dup.dump", [(5, BOX, cols)])
    with pytest.raises(DumpFormatError, match="duplicate atom ids"):
        list(iter_dump(path))
    cols = random_frame_columns(10, rng)
    lines = format_frame(7, BOX, cols).split("\n")
    lines[9] += " 1.0"    # one value too many on one line ...
    lines[10] = lines[10].rsplit(" ", 1)[0]  # ... and one too few on the next: same total count
    path.write_text("\n".join(lines))
    with pytest.raises(DumpFormatError, match="timestep 7"):
        list(iter_dump(path))


def test_whitespace_variants_use_robust_path(tmp_path):
    rng = np.random.default_rng(1)
    cols = random_frame_columns(50, rng)
    text = format_frame(9, BOX, cols).replace(" ", "   ").replace("ITEM:   ", "ITEM: ")
    text = text.replace("ITEM: NUMBER   OF   ATOMS", "ITEM: NUMBER OF ATOMS").replace("BOX   BOUNDS", "BOX BOUNDS")
    text = text.replace("ff   ff   ff", "ff ff ff")
    path = tmp_path / "ws.dump"
    path.write_text(text)
    fr = next(iter_dump(path))
    np.testing.assert_allclose(fr["z"], _sorted(cols, "z"), rtol=1e-9)


def test_thermo_reader_required_columns_and_truncation(tmp_path):
    df = pd.DataFrame({"step": [0, 100, 200], "time_s": [0.0, 1e-5, 2e-5], "n_contacts": [0, 3, 9]})
    p = tmp_path / "thermo.csv"
    df.to_csv(p, index=False)
    out = read_thermo(p, required=("step", "time_s", "n_contacts"))
    assert out["n_contacts"].tolist() == [0, 3, 9]
    with pytest.raises(MissingColumnsError) as exc:
        read_thermo(p, required=("wall_xlo_force_N",))
    assert str(p) in str(exc.value) and "wall_xlo_force_N" in str(exc.value)
    with pytest.raises(MissingColumnsError, match="side-wall pressure needs"):
        require_columns(out, ["wall_xlo_force_N"], metric="side-wall pressure", source=p)
    # half-written last row: dropped with a warning
    p.write_text(p.read_text() + "300,3e-")
    with pytest.warns(TruncatedFrameWarning, match="last line 5"):
        out = read_thermo(p)
    assert len(out) == 3
    # junk in the middle: error naming file, line and column
    p.write_text("step,time_s\n0,0\n100,abc\n200,2e-5\n")
    with pytest.raises(ThermoError, match=r"line 3.*time_s"):
        read_thermo(p)


def test_liggghts_trailing_spaces(tmp_path):
    """LIGGGHTS 3.8.0 ends the ATOMS header and every atom line with a space (checked on a real run)."""
    text = ("ITEM: TIMESTEP\n50\nITEM: NUMBER OF ATOMS\n3\nITEM: BOX BOUNDS ff ff ff\n0 0.02\n0 0.02\n0 0.04\n"
            "ITEM: ATOMS id type x y z radius vx vy vz omegax omegay omegaz c_contacts \n"
            "2 1 0.0037 0 0 0.0019 0.001 0 0 0 0 0 4 \n"
            "1 1 0 0 0 0.0019 0.001 0 0 0 0 0 3 \n"
            "3 1 0.0074 0 0 0.0019 0.001 0 0 0 0 0 4 \n")
    path = tmp_path / "lig.dump"
    path.write_text(text)
    fr = next(iter_dump(path, required=DUMP_COLUMNS))
    assert list(fr.columns) == list(DUMP_COLUMNS)
    np.testing.assert_array_equal(fr.ids, [1, 2, 3])
    np.testing.assert_array_equal(fr["x"], [0.0, 0.0037, 0.0074])
    np.testing.assert_array_equal(fr["c_contacts"], [3, 4, 4])


def _liggghts_text(frames):
    """Frames (timestep, rows of words) as LIGGGHTS 3.8.0 writes them (a space after every value)."""
    out = []
    for ts, rows in frames:
        out.append(f"ITEM: TIMESTEP\n{ts}\nITEM: NUMBER OF ATOMS\n{len(rows)}\nITEM: BOX BOUNDS ff ff ff\n"
                   "0 0.02\n0 0.02\n0 0.04\nITEM: ATOMS id type x y z \n")
        out += ["".join(f"{w} " for w in row) + "\n" for row in rows]
    return "".join(out)


def test_values_are_the_correctly_rounded_doubles(tmp_path):
    """Shortest round-trip digits (x), 20 significant digits as LIGGGHTS writes them (y) and 25 (z) give the
    correctly rounded double, as float() does (checked bit for bit, with subnormal, huge and negative values)."""
    rng = np.random.default_rng(11)
    values = np.concatenate([rng.uniform(-0.05, 0.05, 3000), rng.lognormal(0, 30, 600), [5e-324, 2.2250738585072014e-308,
                             1.7976931348623157e308, -0.0, 0.1, 1 / 3]])
    n = len(values) // 3
    rows = [[i + 1, 1, repr(float(x)), f"{y:.20g}", f"{z:.25g}"] for i, (x, y, z) in
            enumerate(values[:3 * n].reshape(n, 3))]
    path = tmp_path / "r.dump"
    path.write_text(_liggghts_text([(0, rows)]))
    fr = next(iter_dump(path))
    for j, c in enumerate("xyz"):
        expected = np.array([float(r[2 + j]) for r in rows])
        np.testing.assert_array_equal(fr[c].view(np.int64), expected.view(np.int64))


def test_block_end_search_recovers_when_its_skip_overshoots(tmp_path):
    """The search for the next ITEM: line skips ~3/4 of the atom lines, estimated from the first line's length. A
    long first line and short others (the skip lands in the next frame) still give every frame right; so does a
    frame that announces more atoms than it has (the skip passes its end: an error naming the frame)."""
    long_first = [1, 1, "0.0012345678901234567", "0.0012345678901234567", "0.0012345678901234567"]
    frames = [(ts, [long_first] + [[i, 2, 0, 0, 0] for i in range(2, 41)]) for ts in (0, 10, 20)]
    path = tmp_path / "o.dump"
    path.write_text(_liggghts_text(frames))
    got = list(iter_dump(path))
    assert [f.timestep for f in got] == [0, 10, 20] and all(f.natoms == 40 for f in got)
    np.testing.assert_array_equal(got[1]["type"], [1] + [2] * 39)
    assert [f.line for f in got] == [1, 50, 99]
    short = _liggghts_text(frames).replace("NUMBER OF ATOMS\n40\n", "NUMBER OF ATOMS\n400\n", 1)
    path.write_text(short)
    with pytest.raises(DumpFormatError, match=r"frame 0 \(timestep 0\).*fewer than 400 atom lines.*line 50"):
        list(iter_dump(path))


def test_columns_subset_equals_the_full_read(tmp_path):
    frames = _frames(3, 500, seed=4)
    path = write_dump(tmp_path / "s.dump", frames)
    for full, part in zip(iter_dump(path), iter_dump(path, columns=("z", "type")), strict=True):
        assert list(part.columns) == ["id", "type", "z"]
        for c in part.columns:
            np.testing.assert_array_equal(part[c], full[c])
            assert part[c].dtype == full[c].dtype and part[c].flags.writeable


@pytest.mark.slow
@pytest.mark.parametrize("atoms, few, many", [(20_000, 2, 20), (100, 300, 1200)])
def test_memory_is_independent_of_the_number_of_frames(tmp_path, atoms, few, many):
    """Reading many frames takes no more memory than reading few: peak of the Python and numpy allocations
    (tracemalloc) plus the most pyarrow held at any frame. Large frames (20 000 atoms x 13 columns: 2.1 MB of
    arrays, 2.6 MB of text) are parsed one at a time; small ones (100 atoms, 13 kB) in batches of at most 1 MiB of
    text, so both counts of small frames here fill whole batches. The consumer keeps only the frame at hand."""
    import tracemalloc
    import pyarrow as pa
    one = format_frame(0, BOX, random_frame_columns(atoms, np.random.default_rng(5)), DUMP_COLUMNS)

    def peak(n_frames):
        path = tmp_path / f"{n_frames}.dump"
        path.write_text("".join(one.replace("ITEM: TIMESTEP\n0\n", f"ITEM: TIMESTEP\n{i}\n", 1)
                                for i in range(n_frames)))
        tracemalloc.start()
        arrow, n = 0, 0
        for fr in iter_dump(path):
            arrow = max(arrow, pa.total_allocated_bytes())
            n += 1
        python = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert n == n_frames
        return python + arrow

    low, high = peak(few), peak(many)
    assert high < 1.25 * low, (low, high)
    one_frame = atoms * len(DUMP_COLUMNS) * 8
    assert high < 3 * max(one_frame, 1 << 20), (high, one_frame)   # the frame at hand and the one being parsed
