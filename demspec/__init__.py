"""demspec: DEM solid specimens from a scenario file to engine decks, runs and reports. The command is
demspec/cli.py; the version is the installed package's (pyproject.toml)."""
from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("demspec")
except PackageNotFoundError:   # a source tree on sys.path that was never installed
    __version__ = "unknown (not installed)"

# the Python API (demspec/api.py): run, sweep, calibrate, read_sweep, read_calibration. Looked up on first use, so
# that importing a bottom module (demspec.layout, demspec.pipeline, demspec.errors) or demspec.generator does not
# import the runner and postprocess layers above it.
API = ("calibrate", "read_calibration", "read_sweep", "run", "sweep")


def __getattr__(name: str):
    if name in API:
        from demspec import api

        return getattr(api, name)
    raise AttributeError(f"module 'demspec' has no attribute {name!r} (the API is {', '.join(API)}; a folder named "
                         f"demspec/ beside your script shadows the installed package: {__file__})")


def __dir__():
    return sorted(list(globals()) + list(API))
