"""Legacy-VTK POLYDATA point files of dump frames, for ParaView.

One vertex per particle; point data: radius, velocity (vector), omega (vector), type, contacts, id —
whichever the dump has. In ParaView: open the .vtk file, apply the *Glyph* filter with Glyph Type =
Sphere, Orientation Array = No orientation array, Scale Array = radius, Scale Factor = 2 (ParaView's sphere
glyph has radius 0.5, so a factor of 2 draws each particle at its true radius), Glyph Mode = All Points.

The engine's .dump files open directly in OVITO (File > Load File), which reads LAMMPS text dumps with
any column order; map ``radius`` to the Radius property if OVITO does not do it automatically.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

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
