"""servo-cosim: a DC servo with LuGre friction and its controllers as FMI 2.0 co-simulation
FMUs, and ``cosim``, a co-simulation master over any FMI 2.0 co-simulation FMUs.

The Python API (module :mod:`cosim.api`, documented in docs/api.md)::

    import cosim
    res = cosim.run(stop_time=2.0, params={"plant.sigma0": 300})   # the paper's system, AFSMC
    res["plant.theta"], res.measures, res.system                   # arrays keyed by results.csv columns
    res.plot("figures")                                            # the paper's figures 2-6 as PNG
    cmp = cosim.compare_controllers(["afsmc", "pid"], stop_time=2.0)   # cmp.table: a row per controller
    sw = cosim.parameter_sweep({"plant.F_c": [1.5, 2.5]}, stop_time=2.0)   # sw.summary: a row per case
    b = cosim.benchmark(["afsmc"], suite="tiny", stop_time=2.0)    # b.scorecard
    cosim.load("runs/afsmc-...")                                   # a folder the command line wrote

Functions: ``run``, ``compare_controllers``, ``parameter_sweep``, ``benchmark``, ``load``, ``prepare``,
``export_ssp``, ``build_fmus``, ``parameters``, ``list_scenarios``, ``list_systems``. Results: ``RunResult``,
``Comparison``, ``SweepResult``, ``BenchResult``; ``NewFolder``. Errors: ``CosimError`` and
its subclasses ``ConfigError`` (and its ``UserScriptError``), ``SimulationError``, ``BuildError``;
warnings are ``CosimWarning``. ``__version__``.

``import cosim`` is light: the API's modules (numpy, fmpy, matplotlib) load when a name
above is first used, importlib.metadata when ``__version__`` is.
"""
from __future__ import annotations

from .errors import BuildError, ConfigError, CosimError, CosimWarning, SimulationError, UserScriptError

#: the names of the Python API, loaded from cosim.api when first used
_API = ("BenchResult", "Comparison", "NewFolder", "RunResult", "SweepResult", "benchmark", "build_fmus",
        "compare_controllers", "export_ssp", "list_scenarios", "list_systems", "load", "parameter_sweep", "parameters", "prepare", "run")

__all__ = ["BuildError", "ConfigError", "CosimError", "CosimWarning", "SimulationError", "UserScriptError", "__version__", *_API]


def _installed_version() -> str:
    """The installed distribution's version, or a note for a source tree never installed
    (read when ``cosim.__version__`` is first used: importlib.metadata is slow to import)."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("servo-cosim")
    except PackageNotFoundError:
        return "unknown (not installed)"


def __getattr__(name: str):
    if name == "__version__":
        value = globals()["__version__"] = _installed_version()
        return value
    if name in _API:
        from . import api
        value = getattr(api, name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'cosim' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API))
