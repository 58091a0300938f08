"""The six rigid walls of the box as triangle meshes (ASCII STL, metres).

Each wall is one rectangle (two triangles) covering its face of the box [0, Lx] x [0, Ly] x [0, Lz], with the
normal pointing into the box. The engine moves each mesh inwards along its axis (fix move/mesh); a wall stays
as large as the initial face, so it always covers the shrinking cross-section.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from demspec.layout import WALLS, mesh_name  # noqa: F401  (the wall names belong to the run directory's layout)

AXIS = {"x": 0, "y": 1, "z": 2}


def wall_axis(wall: str) -> int:
    return AXIS[wall[0]]


def inward_direction(wall: str) -> int:
    """+1 for the lo walls (they move towards +axis), -1 for the hi walls."""
    return 1 if wall.endswith("lo") else -1


def wall_rectangle(wall: str, lo, hi) -> np.ndarray:
    """Corners (4, 3) of the face of the box [lo, hi] on which `wall` lies, counter-clockwise seen from inside."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    a = wall_axis(wall)
    u, v = [i for i in range(3) if i != a]
    plane = lo[a] if wall.endswith("lo") else hi[a]
    corners = []
    for cu, cv in ((lo[u], lo[v]), (hi[u], lo[v]), (hi[u], hi[v]), (lo[u], hi[v])):
        p = np.zeros(3)
        p[a], p[u], p[v] = plane, cu, cv
        corners.append(p)
    corners = np.array(corners)
    normal = np.cross(corners[1] - corners[0], corners[2] - corners[0])
    if np.sign(normal[a]) != inward_direction(wall):
        corners = corners[::-1]
    return corners


def stl_text(name: str, corners: np.ndarray) -> str:
    """ASCII STL of a rectangle split into two triangles."""
    lines = [f"solid {name}"]
    for tri in ((0, 1, 2), (0, 2, 3)):
        p = corners[list(tri)]
        n = np.cross(p[1] - p[0], p[2] - p[0])
        n = n / np.linalg.norm(n)
        lines.append(f"  facet normal {n[0]:.9g} {n[1]:.9g} {n[2]:.9g}")
        lines.append("    outer loop")
        lines += [f"      vertex {q[0]:.12g} {q[1]:.12g} {q[2]:.12g}" for q in p]
        lines.append("    endloop")
        lines.append("  endfacet")
    lines.append(f"endsolid {name}")
    return "\n".join(lines) + "\n"


def write_wall_meshes(directory: Path, lo, hi, walls=WALLS) -> dict[str, Path]:
    """Write wall_<w>.stl for each wall of the box [lo, hi]; returns {wall: path}."""
    directory.mkdir(parents=True, exist_ok=True)
    paths = {}
    for wall in walls:
        path = directory / mesh_name(wall)
        path.write_text(stl_text(f"wall_{wall}", wall_rectangle(wall, lo, hi)))
        paths[wall] = path
    return paths


def read_stl_vertices(path: Path) -> np.ndarray:
    """All vertices (n, 3) of an ASCII STL file."""
    rows = [line.split()[1:4] for line in Path(path).read_text().splitlines() if line.strip().startswith("vertex")]
    return np.array(rows, dtype=float)
