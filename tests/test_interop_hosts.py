"""Robust in foreign hosts: several FMUs in one interpreter, mixed versions, missing modules,
and fmpy's own single-FMU simulator."""
from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import textwrap
import zipfile

import numpy as np
import pytest

from fmu_src.runtime.provenance import FINGERPRINT_FILE
from plant import WAcrobotModel, advance
from scenarios.engine.fmu_log import FmuLog


def _open(path, name, log=None):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    callbacks = None if log is None else log.callbacks
    fmu.instantiate(loggingOn=True, callbacks=callbacks)
    return fmu, {v.name: v.valueReference for v in md.modelVariables}


def test_all_fmus_together_and_twice_each_in_one_process(fmu_dir):
    """Two plants, two controllers and two reference sources share one interpreter."""
    opened = {}
    for model in ("WAcrobotPlant", "WAcrobotController", "WAcrobotReference"):
        for copy in (1, 2):
            opened[(model, copy)] = _open(fmu_dir / f"{model}.fmu", f"{model}-{copy}")
    try:
        for (model, copy), (fmu, vr) in opened.items():
            fmu.setupExperiment(startTime=0.0)
            if model == "WAcrobotPlant":
                fmu.setReal([vr["theta2_start"]], [0.05 * copy])
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
        outputs = {}
        for (model, copy), (fmu, vr) in opened.items():
            for k in range(20):
                fmu.doStep(k * 1e-3, 1e-3)
            if model == "WAcrobotPlant":
                outputs[copy] = fmu.getReal([vr["theta2"]])[0]
            if model == "WAcrobotReference":
                x_ref, = fmu.getReal([vr["x_ref"]])
                # Default trajectory: wheels 0 -> 1.5 m over 10 s with 2 s blends, at t = 20 ms.
                assert x_ref == pytest.approx(0.5 * (1.5 / 8 / 2) * 0.02 ** 2, rel=1e-12)
        model = WAcrobotModel()
        for copy in (1, 2):
            state = (0.0, 0.05 * copy, 0.0, 0.0, 0.0, 0.0)
            for _ in range(20):
                state = advance(model.derivatives, state, 0.0, 0.0, 1e-3)
            assert outputs[copy] == pytest.approx(state[1], abs=1e-12)
    finally:
        for fmu, _ in opened.values():
            fmu.terminate()
            fmu.freeInstance()


def _variant(source, target, package="plant", file="dynamics.py"):
    """A copy of ``source`` whose bundled ``package/file`` differs (with a matching fingerprint),
    as a different version of the project would."""
    member = f"resources/{package}/{file}"
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(target, "w") as zout:
        record = json.loads(zin.read(f"resources/{FINGERPRINT_FILE}"))
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == member:
                data += b"\n# another version of the project\n"
                record["packages"][package][file] = hashlib.sha256(data).hexdigest()
            if item.filename != f"resources/{FINGERPRINT_FILE}":
                zout.writestr(item, data)
        zout.writestr(f"resources/{FINGERPRINT_FILE}", json.dumps(record))
    return target


def test_an_fmu_of_another_version_refuses_to_mix(fmu_dir, tmp_path):
    """The test process runs the work tree's plant/; an FMU bundling a different plant/ must
    not silently run this one: its instantiation fails and the log names the module."""
    variant = _variant(fmu_dir / "WAcrobotPlant.fmu", tmp_path / "WAcrobotPlant.fmu")
    log = FmuLog()
    with pytest.raises(Exception, match="instantiate"):
        _open(variant, "variant", log)
    text = log.text()
    assert "package 'plant' is already imported" in text
    assert "dynamics.py" in text
    # The genuine FMU still works in the same process afterwards.
    fmu, vr = _open(fmu_dir / "WAcrobotPlant.fmu", "genuine")
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.doStep(0.0, 1e-3)
    fmu.terminate()
    fmu.freeInstance()


_SABOTAGED_HOST = textwrap.dedent("""
    import importlib.abc, sys
    from fmpy import extract, read_model_description, calloc, free
    from fmpy.fmi2 import (FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE,
                           fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE)
    path, missing = sys.argv[1], sys.argv[2]
    md = read_model_description(path)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="x")
    # The host has no `missing` (fmpy already holds its own references to numpy).
    for name in [m for m in sys.modules if m == missing or m.startswith(missing + ".")]:
        del sys.modules[name]
    class Missing(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name == missing or name.startswith(missing + "."):
                raise ModuleNotFoundError(f"No module named {name!r}", name=name)
    sys.meta_path.insert(0, Missing())
    messages = []
    def logger(env, name, status, category, message):
        messages.append(message.decode())
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(logger)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    try:
        fmu.instantiate(loggingOn=True, callbacks=cb)
        print("INSTANTIATED")
    except Exception as exc:
        print("FAILED:", exc)
    print("LOG:", " | ".join(messages))
""")


@pytest.mark.parametrize("model, missing", [("WAcrobotPlant", "numpy"),
                                             ("WAcrobotController", "control"),
                                             ("WAcrobotReference", "numpy")])
def test_missing_dependency_is_named_in_the_log(fmu_dir, model, missing):
    run = subprocess.run([sys.executable, "-c", _SABOTAGED_HOST, str(fmu_dir / f"{model}.fmu"),
                          missing], capture_output=True, text=True, timeout=120)
    assert "FAILED:" in run.stdout, run.stdout + run.stderr
    log = run.stdout.split("LOG:", 1)[1]
    assert f"missing Python module '{missing}'" in log
    assert "requirements.txt" in log and "pythonfmu deploy" in log
    # Without logging a host still sees it: the slave also writes it to stderr.
    assert f"missing Python module '{missing}'" in run.stderr


def test_plant_alone_in_fmpy_simulate_fmu_with_given_inputs(plant_fmu):
    from fmpy import simulate_fmu

    tau = np.array([(0.0, 0.02, -0.01), (0.5, 0.02, -0.01)],
                   dtype=[("time", float), ("tau1", float), ("tau2", float)])
    result = simulate_fmu(str(plant_fmu), stop_time=0.5, step_size=1e-3, output_interval=1e-3,
                          start_values={"theta2_start": 0.05, "theta3_start": -0.02},
                          input=tau, output=["theta1", "theta2", "theta3", "omega2"])
    assert result["time"][-1] == pytest.approx(0.5)
    model = WAcrobotModel()
    state = (0.0, 0.05, -0.02, 0.0, 0.0, 0.0)
    for _ in range(500):
        state = advance(model.derivatives, state, 0.02, -0.01, 1e-3)
    for name, value in zip(("theta1", "theta2", "theta3"), state[:3]):
        assert result[name][-1] == pytest.approx(value, abs=1e-10)


def test_simulate_fmu_returns_a_truncated_result_on_discard(plant_fmu, capfd):
    """The trap: a discarded step ends fmpy's simulate_fmu early WITHOUT an exception.

    Our tools never rely on simulate_fmu (the master checks every status); this records the
    behaviour and that the end time shows it, as docs/importing.md tells users."""
    from fmpy import simulate_fmu

    tau = np.array([(0.0, 0.0), (0.1, 0.0), (0.1, np.nan), (0.3, np.nan)],
                   dtype=[("time", float), ("tau1", float)])
    # No logger= here: fmpy would register it with its process-wide native proxy and leave a
    # dangling pointer behind when this call returns (see scenarios/fmu_log.py). fmpy's default
    # logger prints the FMU's messages instead.
    result = simulate_fmu(str(plant_fmu), stop_time=0.3, step_size=1e-3, input=tau,
                          debug_logging=True)
    printed = capfd.readouterr().out
    assert result["time"][-1] < 0.2          # stopped near 0.1 s, no exception raised
    assert "tau1" in printed and "not finite" in printed


_FATAL_THEN_FREE_HOST = textwrap.dedent("""
    import gc, sys
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from scenarios.engine.fmu_log import FmuLog
    path = sys.argv[1]
    md = read_model_description(path)
    unzipped = extract(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    log = FmuLog()
    for i in range(40):
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName=f"bad{i}")
        fmu.instantiate(callbacks=log.callbacks, loggingOn=True)
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        # Each entry point that can raise: exitInitializationMode (wrapped), and setReal and
        # getReal, which hold the references in their own except (the per-step calls).
        try:
            if i % 3 == 0:
                fmu.setReal([vr["m2"]], [-1.0])
                fmu.exitInitializationMode()
            elif i % 3 == 1:
                fmu.exitInitializationMode()
                fmu.setReal([vr["m2"]], [2.0])     # a fixed parameter after initialisation
            else:
                fmu.getReal([10 ** 6])              # no such variable
        except Exception:
            pass
        fmu.freeInstance()          # what every host does after an error
        gc.collect()
    good = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                     modelIdentifier=md.coSimulation.modelIdentifier, instanceName="good")
    good.instantiate(callbacks=log.callbacks, loggingOn=True)
    good.setupExperiment(startTime=0.0)
    good.enterInitializationMode()
    good.setReal([vr["theta2_start"]], [0.1])
    good.exitInitializationMode()
    good.doStep(0.0, 1e-3)
    print("THETA2", good.getReal([vr["theta2"]])[0])
    print("FATALS", sum(r.status == "fatal" for r in log.records))
""")


def test_freeing_instances_after_fatal_errors_does_not_corrupt_the_host(plant_fmu):
    """pythonfmu 0.7 releases the slave's references twice (at the exception and again in
    fmi2FreeInstance); without fmu_src.runtime.base's compensation this loop segfaults the host."""
    run = subprocess.run([sys.executable, "-c", _FATAL_THEN_FREE_HOST, str(plant_fmu)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, f"host died with {run.returncode}: {run.stderr[-2000:]}"
    assert "FATALS 40" in run.stdout
    theta2 = float(run.stdout.split("THETA2", 1)[1].split()[0])
    assert 0.1 < theta2 < 0.1001          # the fresh instance falls away from 0.1 rad


_LOAD_THEN_EXIT_HOST = textwrap.dedent("""
    import sys
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    for path in sys.argv[1:]:
        md = read_model_description(path)
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="x")
        fmu.instantiate()
        fmu.freeInstance()          # fmpy dlcloses here, yet the C++ library stays mapped
    print("EXITING")
""")


def test_a_host_exits_without_touching_freed_memory(plant_fmu):
    """pythonfmu 0.7's binary releases its interpreter handle twice when a host exits with the
    library mapped (a static destructor, then finalizePythonInterpreter): a read of freed memory
    every time, a `corrupted double-linked list` abort now and then (once in CI). valgrind sees
    the read deterministically; fmu_src/runtime/exit_guard.py releases the handle first. The
    binary is pythonfmu's, the same in every FMU: the plant alone keeps this at ~12 s."""
    import shutil

    valgrind = shutil.which("valgrind")
    if valgrind is None:
        pytest.skip("valgrind not installed")
    python = os.path.realpath(sys.executable)          # not a shell shim valgrind cannot follow
    env = dict(os.environ, PYTHONMALLOC="malloc")      # every block visible to memcheck
    run = subprocess.run([valgrind, "--error-limit=no", "--undef-value-errors=no", python, "-c",
                          _LOAD_THEN_EXIT_HOST, str(plant_fmu)],
                         capture_output=True, text=True, timeout=600, env=env)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "EXITING" in run.stdout
    assert "ERROR SUMMARY" in run.stderr                # valgrind really ran the host
    records = run.stderr.split("\n==")
    bad = [r for r in records if "finalizePythonInterpreter" in r or "createInstance" in r]
    assert not bad, "\n".join(bad)[:3000]
