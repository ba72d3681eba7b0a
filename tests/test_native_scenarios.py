"""The paper's scenarios through the native FMUs equal the pythonfmu runs (both couplings)."""
from __future__ import annotations

import numpy as np
import pytest

from scenarios.runner import CONTROLLER, PLANT, run_scenario_fmu
from scenarios.spec import COUPLINGS, PAPER_SCENARIOS, load_scenario

COMPARED = ("theta1", "theta2", "theta3", "omega1", "omega2", "omega3", "tau1", "tau2")
#: The first seconds of each scenario (the whole 12 s runs are the `Must show` script,
#: docs/importing.md); long enough for every reference to move and the gains to be scheduled.
STOP_TIME = 2.0


@pytest.fixture(scope="module")
def flavours(native_fmu_dir, fmu_dir):
    native = {n: native_fmu_dir / f"{n}.fmu" for n in (PLANT, CONTROLLER)}
    if not native[CONTROLLER].is_file():
        from scenarios.packaging.native import NativeModelMissing, model_sources
        try:
            model_sources(CONTROLLER)
        except NativeModelMissing as exc:
            pytest.skip(f"native controller not written yet: {exc}")
    return {n: fmu_dir / f"{n}.fmu" for n in (PLANT, CONTROLLER)}, native


@pytest.mark.parametrize("coupling", COUPLINGS)
@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_native_run_equals_pythonfmu_run(flavours, name, coupling):
    python, native = flavours
    scenario = load_scenario(name).with_overrides(stop_time=STOP_TIME)
    a = run_scenario_fmu(scenario, python, coupling=coupling)
    b = run_scenario_fmu(scenario, native, coupling=coupling)
    assert a.ok and b.ok, (a.error, b.error)
    assert a.steps == b.steps == round(STOP_TIME / scenario.step)
    for column in COMPARED:
        np.testing.assert_allclose(b.column(column), a.column(column), rtol=0, atol=1e-9,
                                   err_msg=column)
    assert np.max(np.abs(a.column("theta1"))) > 1e-3    # the loop did something


def test_cosim_check_native_passes_in_libcosim(flavours, native_fmu_dir, tmp_path, capsys):
    """``export-ssp --native`` packs the native FMUs; libcosim runs that SSP and equals our
    master (``cosim-check --native``) to its 1e-9 tolerance."""
    from scenarios.cli import main
    ssp = tmp_path / "wheels.ssp"
    assert main(["export-ssp", "wheels", "--native", "--fmu-dir", str(native_fmu_dir),
                 "-o", str(ssp)]) == 0
    import zipfile
    with zipfile.ZipFile(ssp) as archive:
        with archive.open("resources/WAcrobotPlant.fmu") as plant:
            inner = zipfile.ZipFile(plant)
            assert "sources/fmi_layer.c" in inner.namelist()      # the native flavour
    capsys.readouterr()
    assert main(["cosim-check", "wheels", "--native", "--fmu-dir", str(native_fmu_dir),
                 "--stop-time", "1.0"]) == 0
    assert "PASS" in capsys.readouterr().out
