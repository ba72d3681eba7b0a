"""The exception tree: every exception class of the project derives from WAcrobotError.

The classes are found by importing every module of the four packages, so a class added later
anywhere is checked too (not a list kept beside the code).
"""
from __future__ import annotations

import importlib
import inspect
import pickle
import pkgutil

import pytest

from plant.errors import InputFileError, WAcrobotError, WAcrobotWarning

PACKAGES = ("plant", "controller", "fmu_src", "scenarios")


def _project_classes():
    """(module name, class) of every exception or warning class defined in the packages."""
    found = []
    for package in PACKAGES:
        root = importlib.import_module(package)
        names = [package] + [n for _, n, _ in pkgutil.walk_packages(root.__path__, package + ".")]
        for name in names:
            module = importlib.import_module(name)
            for _, cls in inspect.getmembers(module, inspect.isclass):
                if issubclass(cls, BaseException) and cls.__module__ == name:
                    found.append((name, cls))
    return found


CLASSES = _project_classes()


def test_the_walk_finds_the_known_classes():
    # A walk that found nothing would pass the tree test below vacuously.
    names = {cls.__name__ for _, cls in CLASSES}
    assert {"ParameterError", "PlanError", "IllegalCall", "MasterError", "ScenarioError",
            "SweepError", "OutputError", "StepLimitWarning"} <= names
    assert len(CLASSES) >= 28


@pytest.mark.parametrize("module, cls", CLASSES, ids=[c.__name__ for _, c in CLASSES])
def test_every_project_exception_has_the_root(module, cls):
    root = WAcrobotWarning if issubclass(cls, Warning) else WAcrobotError
    assert issubclass(cls, root), f"{module}.{cls.__name__} does not derive from {root.__name__}"


def test_builtin_bases_are_kept_for_existing_callers():
    from plant import InfeasibleEquilibrium, ParameterError
    from scenarios.engine.master import MasterError
    from scenarios.spec import ScenarioError

    assert issubclass(ParameterError, ValueError) and issubclass(InfeasibleEquilibrium, ValueError)
    assert issubclass(ScenarioError, ValueError)
    assert issubclass(MasterError, RuntimeError)


def test_scenario_and_sweep_errors_share_one_shape():
    from scenarios.spec import ScenarioError
    from scenarios.sweep.spec import SweepError

    for cls, kind in ((ScenarioError, "scenario"), (SweepError, "sweep")):
        assert issubclass(cls, InputFileError)
        err = cls("runs/a.toml", "plant.m1", "must be positive")
        assert str(err) == f"{kind} runs/a.toml: key 'plant.m1': must be positive"
        assert (err.source, err.key, err.reason) == ("runs/a.toml", "plant.m1", "must be positive")
        assert str(cls("b.toml", None, "not TOML")) == f"{kind} b.toml: file: not TOML"
        # Crosses a process boundary (a sweep worker) with its parts.
        copy = pickle.loads(pickle.dumps(err))
        assert type(copy) is cls and copy.key == "plant.m1" and str(copy) == str(err)


def test_one_except_catches_a_project_error_from_any_layer():
    from plant import WAcrobotParameters
    from scenarios.spec import scenario_from_dict

    caught = []
    for call in (lambda: WAcrobotParameters(m1=-1.0),
                 lambda: scenario_from_dict({"name": "x", "step": -1.0}, "<dict>")):
        try:
            call()
        except WAcrobotError as exc:
            caught.append(type(exc).__name__)
    assert caught == ["ParameterError", "ScenarioError"]
