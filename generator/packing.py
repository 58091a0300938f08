"""Initial packings of the specimen: ``build_packing`` turns a scenario's [packing] table into a ``Packing`` by its
kind. All lengths in metres; the box spans [0, Lx] x [0, Ly] x [0, Lz], z the long axis.

Builders, one module each
-------------------------
- ``lattice``      (generator/lattice.py): one sphere at the centre of each occupied cell of an nx x ny x nz grid
  (Maknickas et al. 2008, Section 3, Fig. 2a);
- ``jiang``        (generator/jiang.py): polydisperse, strictly contact-free, layered density targets after Jiang,
  Konrad & Leroueil (2003), with its size laws (generator/sizes.py) and overlap relaxation (generator/relaxation.py);
- ``file``         (generator/packing_csv.py): a CSV ``x,y,z,radius`` (optionally ``id``), checked for overlaps and
  for spheres outside the box; the same module writes packing.csv.

Every builder returns a ``Packing`` (generator/packing_types.py) whose ``info`` is a JSON-serialisable report;
generator/measures.py holds what they measure on it.
"""
from __future__ import annotations

from pathlib import Path

from demspec.generator.jiang import jiang_packing
from demspec.generator.lattice import lattice_packing
from demspec.generator.packing_csv import file_packing
from demspec.generator.packing_types import PACKING_KINDS, Packing, PackingError


__all__ = ["Packing", "PackingError", "build_packing"]


def build_packing(packing: dict, box, seed: int, base_dir: Path | None = None) -> Packing:
    """Build the packing described by a scenario's [packing] table (keys as in decks/*.toml).
    kind = "lattice" -> lattice_packing(cells, n_particles, radius, fill_order), "jiang" -> jiang_packing(...),
    "file" -> file_packing(path relative to base_dir, or to the working directory when base_dir is None)."""
    kind = packing.get("kind")
    if kind == "lattice":
        return lattice_packing(packing["cells"], packing["n_particles"], packing["radius"], box,
                               fill_order=packing.get("fill_order", "bottom-up"), seed=seed)
    if kind == "jiang":
        keys = ("radius_min", "radius_max", "n_particles", "target_density", "size_law", "size_std", "n_layers",
                "undercompaction_first", "undercompaction_last", "undercompaction_profile", "gap", "size_basis")
        kwargs = {k: packing[k] for k in keys if k in packing}
        return jiang_packing(box, seed=seed, **kwargs)
    if kind == "file":
        if "path" not in packing:
            raise PackingError("packing.path: missing; kind = \"file\" needs a CSV path (x,y,z,radius[,id])")
        path = Path(packing["path"])
        if not path.is_absolute() and base_dir is not None:
            path = Path(base_dir) / path
        return file_packing(path, box)
    raise PackingError(f"packing.kind = {kind!r}: allowed are {', '.join(PACKING_KINDS)}")
