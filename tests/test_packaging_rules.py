"""Packaging rules: a broken installation fails loudly, the version has one source, the
pythonfmu workaround checks the pythonfmu that runs it."""
from __future__ import annotations

import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import pytest

import plant
from scenarios import cli
from scenarios.packaging import PackagingError, build

ROOT = Path(__file__).resolve().parents[1]


def test_a_missing_command_module_is_a_packaging_error(monkeypatch, capsys):
    monkeypatch.setattr(cli, "COMMAND_MODULES", cli.COMMAND_MODULES + ("scenarios.no_such_cmd",))
    with pytest.raises(PackagingError, match="scenarios.no_such_cmd is missing"):
        cli.build_parser()
    assert cli.main(["build", "--help"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "packaging error" in err and "no_such_cmd" in err


def test_a_missing_slave_script_stops_the_build_before_anything_is_built(monkeypatch, tmp_path):
    scripts = dict(build.FMU_SCRIPTS)
    scripts["WAcrobotPlant"] = (tmp_path / "gone_fmu.py", ("plant", "fmu_src"))
    monkeypatch.setattr(build, "FMU_SCRIPTS", scripts)
    with pytest.raises(PackagingError, match="WAcrobotPlant.*gone_fmu.py"):
        build.build_fmus(tmp_path / "out")
    assert not list((tmp_path / "out").glob("*.fmu"))


def test_the_version_is_written_once():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" not in project["project"] and "version" in project["project"]["dynamic"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "plant.__version__"}
    assert build._project_version() == plant.__version__


def test_pythonfmu_version_check():
    import pythonfmu

    from fmu_src.runtime.base import PYTHONFMU_VERIFIED, pythonfmu_version_problem
    assert pythonfmu.__version__ in PYTHONFMU_VERIFIED      # the pin of pyproject.toml
    assert pythonfmu_version_problem() is None
    text = pythonfmu_version_problem("0.9.2")
    assert "pythonfmu 0.9.2" in text and "0.7.0" in text and "\n" not in text


_HOST_WITH_OTHER_PYTHONFMU = textwrap.dedent("""
    import sys
    import pythonfmu
    pythonfmu.__version__ = "0.9.2"        # the host's pythonfmu, as the FMU will see it
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy import calloc, free
    from fmpy.fmi2 import (fmi2CallbackFunctions, fmi2CallbackLoggerTYPE,
                           fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE)
    messages = []
    def log(env, name, status, category, message):
        messages.append((status, message.decode()))
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(log)
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    path = sys.argv[1]
    md = read_model_description(path)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="plant")
    fmu.instantiate(callbacks=callbacks, loggingOn=True)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.terminate()
    fmu.freeInstance()
    print("WARNINGS", [m for s, m in messages if s == 1 and "pythonfmu 0.9.2" in m])
""")


def test_an_unverified_pythonfmu_is_warned_about_by_the_fmu(plant_fmu):
    run = subprocess.run([sys.executable, "-c", _HOST_WITH_OTHER_PYTHONFMU, str(plant_fmu)],
                         capture_output=True, text=True, timeout=120, cwd="/")
    assert run.returncode == 0, run.stderr[-2000:]
    assert "pythonfmu 0.9.2 is not a version" in run.stdout.split("WARNINGS", 1)[1]
    assert "pythonfmu 0.9.2" in run.stderr             # also on the host's console


@pytest.mark.parametrize("failure", [OSError(28, "No space left on device"), KeyboardInterrupt()],
                         ids=["disk-full", "ctrl-c"])
def test_a_build_that_fails_while_writing_keeps_the_fmu_that_was_there(monkeypatch, tmp_path,
                                                                        failure):
    """pythonfmu writes the archive where it is told; ours is renamed over the old FMU only
    once complete, so a failure halfway leaves the previous FMU and no partial file."""
    from pythonfmu import FmuBuilder

    old = tmp_path / "WAcrobotPlant.fmu"
    old.write_bytes(b"the FMU that was there")

    def half_written(script, dest, **kwargs):
        Path(dest).write_bytes(b"PK\x03\x04 truncated")
        raise failure

    monkeypatch.setattr(FmuBuilder, "build_FMU", staticmethod(half_written))
    with pytest.raises(type(failure)):
        build.build_fmus(tmp_path, names=["WAcrobotPlant"])
    assert old.read_bytes() == b"the FMU that was there"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["WAcrobotPlant.fmu"]
