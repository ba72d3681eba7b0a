"""The reference traces and ``wacrobot verify-plant``: a correct plant passes, a wrong one fails."""
from __future__ import annotations

import csv
import io
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

from plant import WAcrobotModel
from plant.backend import NUMPY
from scenarios.cli import main as wacrobot
from scenarios.verification.cases import (
    INPUTS,
    REFERENCE_DIR,
    SIGNALS,
    find_reference_dir,
    load_cases,
)
from scenarios.verification.compare import compare, verify_fmu
from scenarios.verification.plants import ModelPlant, simulate
from scenarios.verification.reports import format_table
from scenarios.verification.traces import read_trace

CASES = load_cases(REFERENCE_DIR)
ISSUE_CASES = {"free_fall_small_tilt", "sine_near_upright", "swing_from_hanging",
               "constant_torques"}


def test_the_issue_cases_are_present():
    assert ISSUE_CASES <= {c.name for c in CASES}
    for case in CASES:
        assert (REFERENCE_DIR / case.csv_name).is_file()
        assert 0 < case.window_end <= case.stop_time
        assert set(case.tolerances) == set(SIGNALS)
        assert case.window_note


def test_csv_is_in_the_cross_check_format_with_model_description_names(plant_fmu):
    with zipfile.ZipFile(plant_fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    names = {v.get("name") for v in root.iter("ScalarVariable")}
    for case in CASES:
        header = (REFERENCE_DIR / case.csv_name).read_text().splitlines()[0]
        assert header.split(",")[0] == '"time"'
        columns = next(csv.reader(io.StringIO(header)))
        assert header == ",".join(f'"{c}"' for c in columns)       # every name quoted
        assert columns == ["time", *SIGNALS, *INPUTS]
        assert set(columns[1:]) <= names
        trace = read_trace(REFERENCE_DIR / case.csv_name)
        t = trace["time"]
        assert t[0] == 0.0 and t[-1] == pytest.approx(case.stop_time)
        np.testing.assert_allclose(np.diff(t), case.step, rtol=1e-9)
        # The torques recorded are the law sampled at the communication points.
        np.testing.assert_array_equal(trace["tau1"], [case.tau1(float(x)) for x in t])
        np.testing.assert_array_equal(trace["tau2"], [case.tau2(float(x)) for x in t])


def test_a_reference_is_reproduced_by_make_reference(tmp_path):
    """Regenerating a shipped case from its own JSON reproduces its CSV and JSON bit for bit
    (one short case here; all five were checked when the cases became package data)."""
    from scenarios.verification.make_reference import make_reference

    shipped = REFERENCE_DIR / "sine_near_upright.json"
    make_reference(shipped, tmp_path)
    assert (tmp_path / "sine_near_upright.csv").read_bytes() == \
        (REFERENCE_DIR / "sine_near_upright.csv").read_bytes()
    assert (tmp_path / "sine_near_upright.json").read_text() == shipped.read_text()


def test_verify_plant_reports_missing_inputs(tmp_path, capsys):
    assert wacrobot(["verify-plant", str(tmp_path / "none.fmu")]) == 2
    assert "wacrobot build" in capsys.readouterr().err
    with pytest.raises(FileNotFoundError, match="reference cases not found"):
        find_reference_dir(tmp_path)
    with pytest.raises(FileNotFoundError, match="nowhere: no such folder"):
        find_reference_dir(tmp_path / "nowhere")


def _in_process_rows(model):
    rows = []
    for case in CASES:
        reference = read_trace(REFERENCE_DIR / case.csv_name)
        with ModelPlant(model, case.initial_state()) as p:
            rows += compare(case, reference, simulate(p, case, until=case.window_end))
    return rows


def test_correct_model_in_process_passes_with_margin():
    rows = _in_process_rows(WAcrobotModel())
    assert all(r.passed for r in rows)
    assert max(r.max_error / r.tolerance for r in rows) < 0.1


class PrintedM23(WAcrobotModel):
    """Paper eq. 8 as printed: M23 without I3."""

    def _mass_terms(self, m, t2, t3):
        m11, m12, m13, m22, m23, m33 = super()._mass_terms(m, t2, t3)
        return m11, m12, m13, m22, m23 - self.params.I3, m33


class FlippedCentrifugalH3(WAcrobotModel):
    """Sign error in H3 = m3 l2 lc3 sin(theta3) theta2'^2 (r3 = tau2 - H3 - G3 gets +2 H3)."""

    def _forces(self, m, t2, t3, w2, w3, tau1, tau2):
        r1, r2, r3 = super()._forces(m, t2, t3, w2, w3, tau1, tau2)
        p = self.params
        return r1, r2, r3 + 2 * p.m3 * p.l2 * p.lc3 * m.sin(t3) * w2 * w2

    def derivatives(self, *state_and_inputs, m=NUMPY):
        # This model diverges; numpy's sin(inf) is NaN (a failed trace) where math.sin raises.
        with np.errstate(all="ignore"):
            return super().derivatives(*state_and_inputs, m=NUMPY)


class FlippedElbowTorque(WAcrobotModel):
    """tau2 applied with the wrong sign."""

    def _forces(self, m, t2, t3, w2, w3, tau1, tau2):
        return super()._forces(m, t2, t3, w2, w3, tau1, -tau2)


class MissingWheelInertia(WAcrobotModel):
    """M11 without I1 (wheel spin forgotten)."""

    def _mass_terms(self, m, t2, t3):
        m11, *rest = super()._mass_terms(m, t2, t3)
        return (m11 - self.params.I1, *rest)


class WheelReactionOn(WAcrobotModel):
    """The physically complete actuation where the references use the paper's."""

    def _forces(self, m, t2, t3, w2, w3, tau1, tau2):
        r1, r2, r3 = super()._forces(m, t2, t3, w2, w3, tau1, tau2)
        return r1, r2 - tau1, r3


@pytest.mark.parametrize("altered", [PrintedM23, FlippedCentrifugalH3, FlippedElbowTorque,
                                     MissingWheelInertia, WheelReactionOn])
def test_a_model_with_one_wrong_term_fails_the_same_comparison(altered):
    rows = _in_process_rows(altered())
    failed = [r for r in rows if not r.passed]
    assert failed, f"{altered.__name__} passed the reference comparison"
    # Not marginal: the worst error is far beyond its tolerance.
    assert max(r.max_error / r.tolerance for r in failed) > 10


def test_verify_fmu_tables_every_signal_of_every_case(plant_fmu):
    """(The command itself, installed, runs in tests/test_verification_ci.py.)"""
    result = verify_fmu(plant_fmu)
    assert result.passed and result.reference_dir == REFERENCE_DIR
    table = format_table(result.rows)
    assert "max error" in table and "tolerance" in table and "window" in table
    assert sum(line.endswith(" pass") for line in table.splitlines()) == len(CASES) * len(SIGNALS)
