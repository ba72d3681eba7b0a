"""The FMI 3.0 plant verified like the FMI 2.0 one: verify-plant through Co-Simulation and
through Model Exchange under fmpy's CVode, the cross-check export in the FMI 3.0 layout,
directional derivatives against finite differences, FMU state replay and refusal of a tampered
serialised state."""
from __future__ import annotations

import ctypes
import math
import struct

import numpy as np
import pytest

from plant import STATE_NAMES

PLANT = "WAcrobotPlant"
START = {"theta2_start": 0.3, "theta3_start": -0.5, "omega1_start": 0.2}


@pytest.fixture(scope="module")
def plant3(native_fmi3_fmu_dir, tmp_path_factory):
    from fmpy import extract, read_model_description
    fmu = native_fmi3_fmu_dir / f"{PLANT}.fmu"
    unzip = extract(str(fmu), unzipdir=str(tmp_path_factory.mktemp("plant3")))
    return fmu, unzip, read_model_description(str(fmu))


def _instance(plant3, kind, name):
    from fmpy.fmi3 import FMU3Model, FMU3Slave

    from scenarios.engine.fmu_log import FmuLog
    fmu, unzip, md = plant3
    cls = FMU3Slave if kind == "cs" else FMU3Model
    inst = cls(guid=md.guid, unzipDirectory=unzip, modelIdentifier=PLANT, instanceName=name)
    log = FmuLog()
    inst.instantiate(loggingOn=True, logMessage=log.fmi3_callback(name))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    return inst, vr, log


def test_verify_plant_passes_cs_and_me(native_fmi3_fmu_dir, capsys):
    """Every reference case, through Co-Simulation and through Model Exchange integrated by
    fmpy's CVode (rtol 1e-12), as for the FMI 2.0 plant."""
    from scenarios.cli import main
    fmu = str(native_fmi3_fmu_dir / f"{PLANT}.fmu")
    assert main(["verify-plant", fmu]) == 0
    assert "45/45 checks passed" in capsys.readouterr().out
    assert main(["verify-plant", "--model-exchange", fmu]) == 0
    assert "45/45 checks passed" in capsys.readouterr().out


@pytest.mark.filterwarnings("ignore:Please import:DeprecationWarning")   # fmpy's scipy import
def test_export_cross_check_writes_the_fmi3_layout(native_fmi3_fmu_dir, tmp_path, capsys):
    """fmus/3.0/{cs,me}/x86_64-linux/...: fmpy's per-model validator passes each folder, and the
    FMU driven by the exported inputs (CS, and ME under CVode at the file's RelTol) stays in the
    cross-check's band around the exported reference (fmpy's own validate_result)."""
    import fmpy
    from fmpy.cross_check import validate_result
    from fmpy.cross_check.validate_vendor_repo import validate_test_fmu
    from fmpy.util import read_csv, read_ref_opt_file

    from scenarios.cli import main
    assert main(["export-cross-check", str(tmp_path), "--fmu",
                 str(native_fmi3_fmu_dir / f"{PLANT}.fmu"), "--platform", "linux64"]) == 0
    capsys.readouterr()
    folders = sorted(p for p in (tmp_path / "fmus").glob("*/*/*/*/*/*") if p.is_dir())
    layout = {p.relative_to(tmp_path / "fmus").parts[:3] for p in folders}
    assert layout == {("3.0", "cs", "x86_64-linux"), ("3.0", "me", "x86_64-linux")}
    for folder in folders:
        assert validate_test_fmu(str(folder)) == [], folder
        assert "FMI 3.0" in (folder / "ReadMe.md").read_text()
        fmi_type = "CoSimulation" if "cs" in folder.parts else "ModelExchange"
        opt = read_ref_opt_file(str(folder / f"{PLANT}_ref.opt"))
        reference = read_csv(str(folder / f"{PLANT}_ref.csv"))
        result = fmpy.simulate_fmu(str(folder / f"{PLANT}.fmu"), fmi_type=fmi_type,
                                   step_size=opt["StepSize"], output_interval=opt["StepSize"],
                                   stop_time=opt["StopTime"], relative_tolerance=opt["RelTol"],
                                   input=read_csv(str(folder / f"{PLANT}_in.csv")),
                                   output=list(reference.dtype.names[1:]))
        assert validate_result(result, reference, opt["StartTime"], opt["StopTime"]) is None
        early = reference["time"] <= 1.0     # before the chaos amplifies the solver's error
        got = np.interp(reference["time"][early], result["time"], result["theta2"])
        assert np.max(np.abs(got - reference["theta2"][early])) < 1e-5, fmi_type


def test_directional_derivatives_agree_with_finite_differences(plant3):
    """fmi3GetDirectionalDerivative (the generated analytic Jacobian) against central
    differences of the FMU's own fmi3GetContinuousStateDerivatives and outputs."""
    me, vr, log = _instance(plant3, "me", "me3")
    try:
        me.enterInitializationMode(startTime=0.0)
        me.exitInitializationMode()
        me.updateDiscreteStates()
        me.enterContinuousTimeMode()
        knowns = list(STATE_NAMES) + ["tau1", "tau2"]
        unknowns = [f"der({n})" for n in STATE_NAMES] + ["theta3_abs", "x", "energy"]
        z0 = np.array([0.1, 0.4, -0.7, 1.0, -2.0, 0.5, 0.1, -0.3])

        def evaluate(z):
            me.setContinuousStates((ctypes.c_double * 6)(*z[:6]), 6)
            me.setFloat64([vr["tau1"], vr["tau2"]], list(z[6:]))
            dx = (ctypes.c_double * 6)()
            me.getContinuousStateDerivatives(dx, 6)
            return np.array(list(dx) + me.getFloat64([vr[n] for n in unknowns[6:]]))

        evaluate(z0)
        jac = np.array([me.getDirectionalDerivative([vr[u] for u in unknowns], [vr[k]], [1.0])
                        for k in knowns]).T
        eps = 1e-6
        num = np.column_stack([(evaluate(z0 + eps * e) - evaluate(z0 - eps * e)) / (2 * eps)
                               for e in np.eye(8)])
        np.testing.assert_allclose(jac, num, rtol=1e-6, atol=1e-6)
        assert np.max(np.abs(jac)) > 1.0        # not trivially zero
        # der(theta_i) = omega_i exactly.
        for i in range(3):
            assert jac[i].tolist() == [1.0 if j == 3 + i else 0.0 for j in range(8)]
    finally:
        me.terminate()
        me.freeInstance()


def _run(inst, vr, k0, n, h=0.01):
    rows = []
    for k in range(k0, k0 + n):
        inst.setFloat64([vr["tau1"], vr["tau2"]], [0.02 * math.sin(k), 0.1])
        inst.doStep(k * h, h)
        rows.append(inst.getFloat64([vr[s] for s in STATE_NAMES + ("energy", "time")]))
    return rows


def test_fmu_state_replays_exactly_and_a_tampered_state_is_refused(plant3):
    from fmpy.fmi1 import FMICallException
    cs, vr, log = _instance(plant3, "cs", "cs3")
    other, _, other_log = _instance(plant3, "cs", "other3")
    try:
        cs.enterInitializationMode(startTime=0.0)
        cs.setFloat64([vr[k] for k in START], list(START.values()))
        cs.exitInitializationMode()
        _run(cs, vr, 0, 10)
        saved = cs.getFMUState()
        blob = bytes(cs.serializeFMUState(saved))
        first = _run(cs, vr, 10, 20)
        cs.setFMUState(saved)
        second = _run(cs, vr, 10, 20)
        cs.setFMUState(cs.deserializeFMUState(blob))
        third = _run(cs, vr, 10, 20)
        assert first == second == third
        assert first[-1][-1] == pytest.approx(0.3)          # `time` after 30 steps of 10 ms
        # Into another instance with other parameters: the state carries its own.
        other.enterInitializationMode(startTime=0.0)
        other.setFloat64([vr["m2"]], [0.5])
        other.exitInitializationMode()
        other.setFMUState(other.deserializeFMUState(blob))
        assert _run(other, vr, 10, 20) == first
        # Tampered: m1 (a Real of the value block) made NaN; a truncated copy; a bad magic.
        offset = _value_offset(blob, vr["m1"])
        nan = blob[:offset] + struct.pack("<d", float("nan")) + blob[offset + 8:]
        for bad, why in ((nan, "m1"), (blob[:-8], "size"), (b"X" + blob[1:], "magic")):
            with pytest.raises(FMICallException):
                other.deserializeFMUState(bad)
            assert any(why in m for m in other_log.errors()), (why, other_log.errors())
        # The refusals changed nothing: the next step starts where the instance was.
        assert other.getFloat64([vr["time"]]) == [pytest.approx(0.3)]
        other.doStep(0.3, 0.01)
        cs.freeFMUState(saved)
    finally:
        for inst in (cs, other):
            inst.terminate()
            inst.freeInstance()


def _value_offset(blob: bytes, vr: int) -> int:
    """Byte offset of Real ``vr`` in a native FMU state: after the header (fmi_layer.c
    StateHeader: magic, version, GUID[64], three uint64 sizes, state, three int32, two
    doubles)."""
    header = 4 + 4 + 64 + 3 * 8 + 4 + 3 * 4 + 2 * 8
    assert struct.unpack_from("<I", blob, 0)[0] == 0x57414353      # 'WACS'
    return header + 8 * vr
