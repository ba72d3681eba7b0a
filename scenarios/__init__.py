"""WAcrobot scenarios: the ``wacrobot`` commands and their Python API.

The API (:mod:`scenarios.api`) is importable from here::

    import scenarios
    result = scenarios.run_scenario("wheels", native=True)   # RunResult
    result.data          # result.csv as a numpy structured array, time first
    result.metrics       # metrics.json

``import scenarios`` loads nothing else: the names below are imported on first use.
"""
__all__ = [
    "RunResult",
    "SweepResult",
    "ArgumentError",
    "FmuBuildError",
    "FmuFolderError",
    "SummaryError",
    "fmu_cache_dir",
    "load_scenario",
    "load_sweep",
    "run_scenario",
    "run_sweep",
]


def __getattr__(name):
    # PEP 562: the API module (and numpy, the FMU stack ...) only when a name is used.
    if name in __all__:
        from . import api
        return getattr(api, name)
    raise AttributeError(f"module 'scenarios' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
