"""The controller modes come from one enumeration (controller/modes.py).

Every consumer is checked against it: the scenario keys and --mode choices, the FMU ``mode``
variables (start value, description) of the pythonfmu controller and reference, the constants
of the generated C headers, and the refusal of an unknown value by both native FMUs.
"""
import re

import pytest

from controller.modes import (
    CONTROLLER_MODES,
    DEFAULT_MODE,
    MODE_VALUES,
    MODES,
    TRACKING_MODES,
    controller_mode_description,
    invalid_mode_message,
    mode_named,
    mode_valued,
    reference_mode_description,
)
from scenarios.packaging import codegen


def test_enumeration_is_contiguous_and_consistent():
    values = [m.value for m in CONTROLLER_MODES]
    assert values == list(range(1, len(values) + 1))
    assert len({m.name for m in CONTROLLER_MODES}) == len(values)
    assert MODES == {m.value: m.name for m in CONTROLLER_MODES}
    assert MODE_VALUES == {m.name: m.value for m in CONTROLLER_MODES}
    assert DEFAULT_MODE.name == "quasi-static" and DEFAULT_MODE.value == 1
    assert {"quasi-static", "dynamic"} <= set(TRACKING_MODES)
    for mode in CONTROLLER_MODES:
        assert mode_named(mode.name) is mode and mode_valued(mode.value) is mode


@pytest.mark.parametrize("bad", [0, len(CONTROLLER_MODES) + 1, -1, True, "dynamic"])
def test_unknown_value_is_refused_naming_every_mode(bad):
    with pytest.raises(ValueError) as err:
        mode_valued(bad)
    text = str(err.value)
    assert text == invalid_mode_message(bad)
    for mode in CONTROLLER_MODES:
        assert f"{mode.value} ({mode.name})" in text


def test_unknown_name_is_refused():
    with pytest.raises(KeyError) as err:
        mode_named("swing")
    assert err.value.args[0].startswith("unknown controller mode 'swing': use \"quasi-static\"")


def test_scenario_keys_and_cli_choices_come_from_the_enumeration():
    from scenarios import spec

    assert spec.MODES == MODE_VALUES and spec.DEFAULT_MODE == DEFAULT_MODE.name
    s = spec.load_scenario("wheels")
    for mode in CONTROLLER_MODES:
        values = s.with_overrides(mode=mode.name).controller_start_values()
        assert values.get("mode", DEFAULT_MODE.value) == mode.value


@pytest.mark.parametrize("model, describe", [
    ("WAcrobotController", controller_mode_description),
    ("WAcrobotReference", lambda: reference_mode_description("plan.csv"))])
def test_fmu_mode_variable_is_described_by_the_enumeration(model, describe):
    slave = codegen.slave_instance(model)
    (var,) = [v for v in slave.vars.values() if v.name == "mode"]
    assert var.description == describe()
    assert var.getter() == DEFAULT_MODE.value
    for mode in CONTROLLER_MODES:
        assert f"{mode.value} = {mode.name} (" in var.description


@pytest.mark.parametrize("model", ["WAcrobotController", "WAcrobotReference"])
def test_generated_c_constants_match_the_enumeration(model):
    header = (codegen.OUT_DIR / f"{model}_variables.h").read_text(encoding="utf-8")
    assert header == codegen.variables_header(model)   # committed file is up to date
    found = dict(re.findall(r"#define (WAC_MODE_[A-Z_]+) (\d+)\n", header))
    assert found == {m.c_name: str(m.value) for m in CONTROLLER_MODES}
    choices = re.search(r'#define WAC_MODE_CHOICES "(.*)"', header).group(1)
    assert invalid_mode_message(7).endswith(choices)
    plays = re.search(r"#define WAC_MODE_PLAYS_PLAN\(m\) \((.*)\)\n", header).group(1)
    assert set(re.findall(r"WAC_MODE_[A-Z_]+", plays)) == {
        m.c_name for m in CONTROLLER_MODES if m.plays_plan}


def test_native_sources_use_no_mode_literals():
    """The C adapters compare ``mode`` with the generated constants only."""
    from scenarios.packaging.native import NATIVE_SRC

    for folder in ("controller", "reference"):
        for path in (NATIVE_SRC / folder).glob("*.c"):
            text = path.read_text(encoding="utf-8")
            assert not re.search(r"mode\s*[!=]=\s*\d", text), path
            assert "quasi-static) or" not in text, path
