"""WAcrobotWheelErrors (the closed-loop FMU's wheel tracking errors), both flavours through fmpy:
x_error = x - x_ref and v_error = l1 omega1 - v_ref, by hand, as direct feedthrough (the outputs
follow a set at once, doStep changes nothing); a bad l1 fails initialisation naming it. The
generic checks (model description equal to the pythonfmu one, fmpy validate, fmutool, exports,
FMI 3.0) run for it in tests/test_native_build.py and tests/test_native_fmi3.py."""
from __future__ import annotations

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from scenarios.engine.fmu_log import FmuLog

MODEL = "WAcrobotWheelErrors"


@pytest.fixture(scope="module", params=["native", "pythonfmu"])
def errors_fmu(request, native_fmu_dir, fmu_dir, tmp_path_factory):
    folder = native_fmu_dir if request.param == "native" else fmu_dir
    path = folder / f"{MODEL}.fmu"
    return path, extract(str(path), unzipdir=str(tmp_path_factory.mktemp(request.param)))


def _instance(errors_fmu, l1):
    path, unzip = errors_fmu
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    log = FmuLog()
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=MODEL,
                    instanceName="errors")
    fmu.instantiate(callbacks=log.callbacks, loggingOn=True)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setReal([vr["l1"]], [l1])
    return fmu, vr, log


def _set(fmu, vr, **values):
    fmu.setReal([vr[n] for n in values], list(values.values()))


def _errors(fmu, vr):
    return tuple(fmu.getReal([vr["x_error"], vr["v_error"]]))


def test_errors_follow_the_inputs_at_once(errors_fmu):
    fmu, vr, _ = _instance(errors_fmu, 0.06)
    try:
        _set(fmu, vr, x=1.25, omega1=20.0, x_ref=1.0, v_ref=1.5)
        assert _errors(fmu, vr) == (1.25 - 1.0, 0.06 * 20.0 - 1.5)   # initialisation mode
        fmu.exitInitializationMode()
        assert _errors(fmu, vr) == (0.25, 0.06 * 20.0 - 1.5)
        _set(fmu, vr, x=0.5, omega1=-3.0)   # no doStep: direct feedthrough
        assert _errors(fmu, vr) == (0.5 - 1.0, 0.06 * -3.0 - 1.5)
        fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)
        assert _errors(fmu, vr) == (0.5 - 1.0, 0.06 * -3.0 - 1.5)
        _set(fmu, vr, x_ref=0.5, v_ref=-0.18)
        assert _errors(fmu, vr) == (0.0, 0.06 * -3.0 + 0.18)
        fmu.terminate()
    finally:
        fmu.freeInstance()


@pytest.mark.parametrize("l1", [0.0, -0.05])
def test_a_bad_wheel_radius_fails_initialisation_naming_it(errors_fmu, l1):
    fmu, _, log = _instance(errors_fmu, l1)
    try:
        with pytest.raises(FMICallException):
            fmu.exitInitializationMode()
        assert "parameter l1" in log.text() and "must be positive" in log.text(), log.text()
    finally:
        fmu.freeInstance()
