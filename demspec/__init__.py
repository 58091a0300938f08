"""demspec: DEM solid specimens from a scenario file to engine decks, runs and reports. The command is
demspec/cli.py; the version is the installed package's (pyproject.toml)."""
from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("demspec")
except PackageNotFoundError:   # a source tree on sys.path that was never installed
    __version__ = "unknown (not installed)"

# the Python API (demspec/api.py): run, sweep, calibrate
from demspec.api import calibrate, read_calibration, read_sweep, run, sweep  # noqa: E402,F401
