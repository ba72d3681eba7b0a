"""Scenario files: shipped files, starting equilibria, references, and clear errors."""
from __future__ import annotations

import math

import pytest

from scenarios.spec import (
    PAPER_SCENARIOS,
    ScenarioError,
    load_scenario,
    scenario_from_dict,
    scenario_names,
)

# Table 2, written out here so the expectation does not come from plant/.
M2, M3, L2, LC2, LC3, G = 0.28, 0.72, 0.15, 0.075, 0.225, 9.81


def test_all_paper_scenarios_ship_and_load():
    assert set(PAPER_SCENARIOS) <= set(scenario_names())
    for name in PAPER_SCENARIOS:
        s = load_scenario(name)
        assert s.name == name
        assert s.step == 1e-3 and s.stop_time == 12.0 and s.n_steps == 12000
        assert s.trajectory_end == 10.0


def test_default_timing_lspb_values():
    s = load_scenario("wheels")
    # symmetric LSPB 0 -> 1.5 m over 10 s with 2 s blends: midpoint, cruise speed D/(T-b)
    mid = s.references(5.0)
    assert mid["x_ref"] == pytest.approx(0.75, abs=1e-12)
    assert mid["v_ref"] == pytest.approx(1.5 / 8.0, abs=1e-12)
    # end of the first blend: x = a b^2 / 2 with a = V / b
    assert s.references(2.0)["x_ref"] == pytest.approx(0.5 * (1.5 / 8.0) * 2.0, abs=1e-12)
    end = s.references(11.0)
    assert end == {"x_ref": 1.5, "v_ref": 0.0, "arm_ref": 0.0, "arm_rate_ref": 0.0}


def test_wheels_arm_1rad_starts_on_the_equilibrium_with_relative_theta3():
    s = load_scenario("wheels-arm-1rad")
    t1, t2, t3, w1, w2, w3 = s.initial_state
    assert (t1, t2, w1, w2, w3) == (0.0, 1.0, 0.0, 0.0, 0.0)
    theta3_abs = math.asin(-(M3 * L2 + M2 * LC2) / (M3 * LC3) * math.sin(1.0))
    assert theta3_abs == pytest.approx(-0.7343, abs=5e-5)          # the paper's printed value
    assert t2 + t3 == pytest.approx(theta3_abs, abs=1e-12)        # plant's theta3 is relative
    assert t3 == pytest.approx(-1.7343, abs=5e-5)
    # the passive joint balances: G2 = 0
    assert M3 * LC3 * math.sin(t2 + t3) + (M3 * L2 + M2 * LC2) * math.sin(t2) == \
        pytest.approx(0.0, abs=1e-12)


def test_second_arm_scenario_tracks_the_absolute_second_arm():
    s = load_scenario("second-arm")
    assert s.tracked_arm == 2 and s.arm_name == "theta3_abs"
    assert s.controller_start_values()["tracked_arm"] == 2
    assert s.references(10.0)["arm_ref"] == pytest.approx(0.6)


def _base():
    return {"tracked_arm": 1, "wheel": {"start": 0.0, "end": 1.0},
            "arm": {"start": 0.0, "end": 0.0}}


@pytest.mark.parametrize("change, key, words", [
    (lambda d: d.update(colour="red"), "colour", "unknown key"),
    (lambda d: d["wheel"].update(durration=3.0), "wheel.durration", "unknown key"),
    (lambda d: d["wheel"].pop("end"), "wheel.end", "missing value"),
    (lambda d: d.pop("tracked_arm"), "tracked_arm", "missing value"),
    (lambda d: d.update(tracked_arm=3), "tracked_arm", "is not 1"),
    (lambda d: d["wheel"].update(blend=6.0), "wheel.blend", "half the duration"),
    (lambda d: d.update(step=0.0007), "step", "whole steps"),
    (lambda d: d.update(step=-1.0), "step", "positive"),
    (lambda d: d.update(coupling="magic"), "coupling", "gauss-seidel"),
    (lambda d: d["arm"].update(end="far"), "arm.end", "number"),
    (lambda d: d.update(plant={"m9": 1.0}), "plant.m9", "unknown key"),
    (lambda d: d.update(controller={"schedule_points": 1.5}), "controller.schedule_points",
     "integer"),
    (lambda d: d.update(initial={"theta4": 0.1}), "initial.theta4", "unknown key"),
    (lambda d: d.update(tracked_arm=2, arm={"start": 0.0, "end": 1.2}), "arm.end",
     "infeasible trajectory"),
])
def test_invalid_scenarios_name_the_key_and_reason(change, key, words):
    data = _base()
    change(data)
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(data, source="my.toml")
    assert info.value.key == key
    assert words in str(info.value)
    assert "my.toml" in str(info.value)


def test_infeasible_second_arm_message_gives_the_range():
    data = _base()
    data.update(tracked_arm=2, arm={"start": 0.0, "end": 1.2})
    with pytest.raises(ScenarioError, match=r"0\.92"):   # asin(C) = 0.921 rad for Table 2
        scenario_from_dict(data)


def test_user_file_by_path_and_initial_override(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('tracked_arm = 1\nstop_time = 2.0\n[wheel]\nstart = 0.0\nend = 0.2\n'
                    'duration = 1.5\nblend = 0.5\n[initial]\nomega2 = 0.05\n')
    s = load_scenario(str(path))
    assert s.name == "mine" and s.stop_time == 2.0
    assert s.initial_state == (0.0, 0.0, 0.0, 0.0, 0.05, 0.0)
    assert s.references(1.5)["x_ref"] == pytest.approx(0.2)


def test_unknown_name_lists_shipped_scenarios():
    with pytest.raises(ScenarioError, match="wheels-and-arm"):
        load_scenario("wheelz")


def test_bad_toml_is_reported(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("tracked_arm = = 1\n")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(str(path))


def test_one_schedule_point_is_a_fixed_gain_and_zero_is_refused():
    from scenarios.inprocess import controller_for

    data = _base()
    data.update(controller={"schedule_points": 1})
    ctrl = controller_for(scenario_from_dict(data))
    assert list(ctrl.schedule.grid) == [0.0]
    data.update(controller={"schedule_points": 0})
    with pytest.raises(ScenarioError, match=r"controller.schedule_points.*integer >= 1"):
        scenario_from_dict(data)


def test_controller_keys_are_the_controller_fmu_parameters():
    """spec keeps its key set (it must not import python-control to read a file); it has to
    name exactly the parameters TrackingController.from_parameters reads."""
    from controller import CONTROLLER_PARAMETER_NAMES
    from plant import PARAMETER_NAMES
    from scenarios import spec

    expected = set(PARAMETER_NAMES) | {"wheel_reaction"} | set(CONTROLLER_PARAMETER_NAMES)
    assert spec._CONTROLLER_KEYS | {"tracked_arm"} == expected   # tracked_arm is top level
