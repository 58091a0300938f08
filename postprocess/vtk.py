"""VTK files of the dump frames, for ParaView.

Per engine stage, in RUN_DIR/vtk/:

- ``<stage>.pvd``: a ParaView time series (PVD collection) over every frame of ``<stage>/particles.dump`` and the
  stage's end state (``final.dump``), time in seconds of the stage. Part 0 = the particles
  (``<stage>/particles_<step>.vtp``), part 1 = the walls at that time (``<stage>/walls_<step>.vtp``: the stage's
  wall meshes moved to the positions thermo.csv records; compaction six, compression two, stabilisation none).
  Part 2 in a test run to failure = the bonds broken so far, a point at each one's midpoint
  (``<stage>/broken_<step>.vtp``, point data step, axial_strain, mode, angle_to_load_axis_deg).
- ``<stage>_last.vtk``: the end state alone as a legacy-VTK POLYDATA file.

Particles are vertices with point data radius, velocity (vector), omega (vector), type, contacts, id — whichever
the dump has. In ParaView: File > Open ``<stage>.pvd``, then the *Glyph* filter with Glyph Type = Sphere,
Orientation Array = No orientation array, Scale Array = radius, Scale Factor = 2 (ParaView's sphere glyph has
radius 0.5, so a factor of 2 draws each particle at its true radius), Glyph Mode = All Points; the play button
steps through the frames. The walls are block 1 of the same data set.

The engine's .dump files open directly in OVITO (File > Load File), which reads LAMMPS text dumps with
any column order; map ``radius`` to the Radius property if OVITO does not do it automatically.
"""
from __future__ import annotations

import base64
import re
import shutil
from pathlib import Path
from typing import Iterable
from xml.sax.saxutils import quoteattr

import numpy as np
import pandas as pd

from demspec.generator.walls import read_stl_vertices, wall_axis
from demspec.runner.readers import Frame


def write_vtk_points(frame: Frame, path: str | Path, title: str | None = None) -> Path:
    """Write ``frame`` as an ASCII legacy-VTK POLYDATA file (positions + point data); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    x = frame.positions()
    n = len(x)
    title = (title or f"demspec {frame.source.name} timestep {frame.timestep}").replace("\n", " ")[:255]
    with open(path, "w") as fh:
        fh.write(f"# vtk DataFile Version 3.0\n{title}\nASCII\nDATASET POLYDATA\nPOINTS {n} double\n")
        np.savetxt(fh, x, fmt="%.10g")
        fh.write(f"VERTICES {n} {2 * n}\n")
        np.savetxt(fh, np.column_stack([np.ones(n, dtype=np.int64), np.arange(n)]), fmt="%d")
        fh.write(f"POINT_DATA {n}\n")

        def scalars(name, values, kind):
            fh.write(f"SCALARS {name} {kind} 1\nLOOKUP_TABLE default\n")
            np.savetxt(fh, np.asarray(values), fmt="%d" if kind == "int" else "%.10g")

        def vectors(name, cols):
            fh.write(f"VECTORS {name} double\n")
            np.savetxt(fh, np.column_stack([frame[c] for c in cols]), fmt="%.10g")

        if "radius" in frame:
            scalars("radius", frame["radius"], "double")
        if all(c in frame for c in ("vx", "vy", "vz")):
            vectors("velocity", ("vx", "vy", "vz"))
        if all(c in frame for c in ("omegax", "omegay", "omegaz")):
            vectors("omega", ("omegax", "omegay", "omegaz"))
        if "type" in frame:
            scalars("type", frame["type"], "int")
        if "c_contacts" in frame:
            scalars("contacts", np.rint(frame["c_contacts"]).astype(np.int64), "int")
        scalars("id", frame["id"], "int")
    return path


# ---- VTK XML (ParaView time series) ---------------------------------------------------------------------------------

def _data_array(name: str, values, components: int = 1) -> str:
    """A binary <DataArray> (Float64 or Int64 by the values' kind): VTK XML's inline "binary" format, the base64 of
    a UInt64 byte count (the file's header_type) followed by the little-endian values. Bit-exact and ~10x faster
    to write and read than ASCII text."""
    values = np.asarray(values)
    kind = "Int64" if np.issubdtype(values.dtype, np.integer) else "Float64"
    raw = np.ascontiguousarray(values.ravel(), dtype="<i8" if kind == "Int64" else "<f8").tobytes()
    body = base64.b64encode(np.uint64(len(raw)).astype("<u8").tobytes() + raw).decode("ascii")
    comps = f' NumberOfComponents="{components}"' if components > 1 else ""
    return f'<DataArray type="{kind}" Name={quoteattr(name)}{comps} format="binary">{body}</DataArray>'


def read_data_array(element) -> np.ndarray:
    """The values of a <DataArray> element this module wrote (binary) or an ASCII one (for tests and tools)."""
    kind = {"Int64": "<i8", "Float64": "<f8"}[element.get("type")]
    text = (element.text or "").strip()
    if element.get("format") == "ascii":
        return np.array(text.split(), dtype=kind)
    raw = base64.b64decode(text)
    n = int(np.frombuffer(raw[:8], dtype="<u8")[0])
    return np.frombuffer(raw[8:8 + n], dtype=kind)


def _particle_arrays(frame: Frame) -> list[str]:
    arrays = []
    if "radius" in frame:
        arrays.append(_data_array("radius", frame["radius"]))
    for name, cols in (("velocity", ("vx", "vy", "vz")), ("omega", ("omegax", "omegay", "omegaz"))):
        if all(c in frame for c in cols):
            arrays.append(_data_array(name, np.column_stack([frame[c] for c in cols]), 3))
    if "type" in frame:
        arrays.append(_data_array("type", frame["type"].astype(np.int64)))
    if "c_contacts" in frame:
        arrays.append(_data_array("contacts", np.rint(frame["c_contacts"]).astype(np.int64)))
    arrays.append(_data_array("id", frame["id"].astype(np.int64)))
    return arrays


def _write_polydata(path: Path, points, verts=None, polys=None, point_arrays=(), cell_arrays=()) -> Path:
    """A VTK XML PolyData file (.vtp, binary arrays inline). verts: point index per vertex cell; polys: (n, k) point indices."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    n_verts = 0 if verts is None else len(verts)
    polys = None if polys is None else np.asarray(polys, dtype=np.int64)
    n_polys = 0 if polys is None else len(polys)
    parts = ['<?xml version="1.0"?>',
             '<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian" header_type="UInt64">',
             "<PolyData>",
             f'<Piece NumberOfPoints="{len(points)}" NumberOfVerts="{n_verts}" NumberOfLines="0" '
             f'NumberOfStrips="0" NumberOfPolys="{n_polys}">',
             "<PointData>", *point_arrays, "</PointData>",
             "<CellData>", *cell_arrays, "</CellData>",
             "<Points>", _data_array("Points", points, 3), "</Points>"]
    if n_verts:
        parts += ["<Verts>", _data_array("connectivity", np.asarray(verts, dtype=np.int64)),
                  _data_array("offsets", np.arange(1, n_verts + 1, dtype=np.int64)), "</Verts>"]
    if n_polys:
        k = polys.shape[1]
        parts += ["<Polys>", _data_array("connectivity", polys.ravel()),
                  _data_array("offsets", np.arange(k, k * n_polys + 1, k, dtype=np.int64)), "</Polys>"]
    parts += ["</Piece>", "</PolyData>", "</VTKFile>", ""]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(parts))
    return path


def write_vtp_points(frame: Frame, path: str | Path) -> Path:
    """One dump frame as VTK XML PolyData: a vertex per particle with the dump's point data."""
    x = frame.positions()
    return _write_polydata(Path(path), x, verts=np.arange(len(x)), point_arrays=_particle_arrays(frame))


def stage_wall_meshes(run_dir: Path, stage_dir: Path, thermo: pd.DataFrame | None) -> dict[str, np.ndarray]:
    """{wall: vertices (n, 3) of its initial mesh} for each wall whose position thermo.csv records.

    The mesh is the stage's own (``<stage>/meshes/wall_<w>.stl``: compression) or the generated box walls
    (``inputs/meshes/wall_<w>.stl``: compaction)."""
    if thermo is None:
        return {}
    meshes = {}
    for col in thermo.columns:
        m = re.fullmatch(r"wall_(\w+)_position_m", col)
        if not m:
            continue
        wall = m.group(1)
        for path in (stage_dir / "meshes" / f"wall_{wall}.stl", run_dir / "inputs" / "meshes" / f"wall_{wall}.stl"):
            if path.is_file():
                meshes[wall] = read_stl_vertices(path)
                break
    return meshes


def walls_at(meshes: dict[str, np.ndarray], thermo: pd.DataFrame, timestep: int) -> dict[str, np.ndarray]:
    """Each wall mesh moved rigidly along its axis to its position at `timestep` (thermo.csv, interpolated
    linearly between rows). The mesh file holds the wall where it starts; the engine moves it as a whole."""
    out = {}
    steps = thermo["step"].to_numpy(dtype=float)
    for wall, vertices in meshes.items():
        axis = wall_axis(wall)
        position = float(np.interp(timestep, steps, thermo[f"wall_{wall}_position_m"].to_numpy(dtype=float)))
        moved = vertices.copy()
        moved[:, axis] += position - float(np.mean(vertices[:, axis]))
        out[wall] = moved
    return out


def write_walls_vtp(walls: dict[str, np.ndarray], path: str | Path) -> Path:
    """Wall meshes (triangles: every 3 vertices) as VTK XML PolyData with a cell array ``wall`` (index in order)."""
    names = list(walls)
    points = np.concatenate([walls[w] for w in names]) if names else np.zeros((0, 3))
    n_tri = [len(walls[w]) // 3 for w in names]
    polys = np.arange(3 * sum(n_tri), dtype=np.int64).reshape(-1, 3)
    index = np.repeat(np.arange(len(names), dtype=np.int64), n_tri)
    return _write_polydata(Path(path), points, polys=polys, cell_arrays=[_data_array("wall", index)])


def write_pvd(entries: list[tuple[float, int, str]], path: str | Path) -> Path:
    """A ParaView collection: (time [s], part, file relative to the .pvd) per data set."""
    lines = ['<?xml version="1.0"?>', '<VTKFile type="Collection" version="1.0" byte_order="LittleEndian">',
             "<Collection>"]
    lines += [f'<DataSet timestep="{t:.10g}" group="" part="{part}" file={quoteattr(f)}/>' for t, part, f in entries]
    lines += ["</Collection>", "</VTKFile>", ""]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines))
    return path


#: the failure modes of broken_bonds.csv as the integers of the VTK point array ``mode``
BROKEN_MODES = ("tension", "shear", "bending", "twisting", "unknown")


def write_broken_vtp(broken: pd.DataFrame, path: str | Path) -> Path:
    """Broken bonds (rows of broken_bonds.csv) as VTK XML PolyData: a vertex at each bond's midpoint at its break,
    point data step, axial_strain, mode (index in BROKEN_MODES), angle_to_load_axis_deg."""
    points = broken[["x_m", "y_m", "z_m"]].to_numpy(dtype=float)
    mode = broken["mode"].map({m: k for k, m in enumerate(BROKEN_MODES)}).fillna(len(BROKEN_MODES) - 1)
    arrays = [_data_array("step", broken["step"].to_numpy(dtype=np.int64)),
              _data_array("mode", mode.to_numpy(dtype=np.int64)),
              _data_array("angle_to_load_axis_deg", broken["angle_to_load_axis_deg"].to_numpy(dtype=float))]
    if "axial_strain" in broken:
        arrays.insert(1, _data_array("axial_strain", broken["axial_strain"].to_numpy(dtype=float)))
    return _write_polydata(Path(path), points, verts=np.arange(len(points)), point_arrays=arrays)


def write_stage_series(frames: Iterable[Frame], thermo: pd.DataFrame | None, meshes: dict[str, np.ndarray],
                       out_dir: str | Path, stage: str, broken: pd.DataFrame | None = None) -> list[Path]:
    """``out_dir/<stage>.pvd`` over the frames (particles part 0, walls part 1), one .vtp per frame and part in
    ``out_dir/<stage>/``. Time of a frame: thermo.csv's time_s at its step (else the step number). Returns the
    paths written, the .pvd first; [] when there is no frame.

    ``broken`` (broken_bonds.csv of a test run to failure): part 2 of each frame = the bonds broken at or before
    its step, as points (:func:`write_broken_vtp`; in ParaView colour them by ``mode`` or ``axial_strain``)."""
    out_dir = Path(out_dir)
    folder = out_dir / stage
    if folder.is_dir():
        shutil.rmtree(folder)   # no frame of an earlier post-processing stays behind
    entries, written = [], []
    for frame in frames:
        step = int(frame.timestep)
        if thermo is not None and len(thermo):
            time = float(np.interp(step, thermo["step"].to_numpy(float), thermo["time_s"].to_numpy(float)))
        else:
            time = float(step)
        p = write_vtp_points(frame, folder / f"particles_{step:010d}.vtp")
        written.append(p)
        entries.append((time, 0, f"{stage}/{p.name}"))
        if meshes:
            w = write_walls_vtp(walls_at(meshes, thermo, step), folder / f"walls_{step:010d}.vtp")
            written.append(w)
            entries.append((time, 1, f"{stage}/{w.name}"))
        if broken is not None:
            b = write_broken_vtp(broken[broken["step"] <= step], folder / f"broken_{step:010d}.vtp")
            written.append(b)
            entries.append((time, 2, f"{stage}/{b.name}"))
    if not entries:
        return []
    return [write_pvd(entries, out_dir / f"{stage}.pvd")] + written
