"""demspec post-processing: engine output (dumps, thermo CSVs) -> metrics/*.csv, fits, plots, summary.json,
report.md/.html, VTK. Entry point: :func:`post`. See postprocess/README.md."""
from .pipeline import post

__all__ = ["post"]
