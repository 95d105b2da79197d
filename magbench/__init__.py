"""magbench: a benchmark suite for calibrating vector magnetometer arrays.

Data flow: scenario (YAML) -> simulate (field, sensors, array, motion) -> ArrayData ->
estimators -> metrics -> runner -> report / CLI. Units: nT, nT/m, m, deg, A m^2.

__version__ is the installed distribution's (setuptools-scm derives it from git at install
time); a source tree on PYTHONPATH that was never installed reports "0+unknown".
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("magbench")
except PackageNotFoundError:
    __version__ = "0+unknown"
del PackageNotFoundError, version


def __getattr__(name):
    """`magbench.run` (magbench/api.py), imported on first use: `import magbench` stays light
    for the CLI, which imports the package on every command."""
    if name in ("run", "RunResult"):
        from . import api  # lazy: the CLI's start-up time (see above)

        return getattr(api, name)
    raise AttributeError(f"module 'magbench' has no attribute {name!r}")
