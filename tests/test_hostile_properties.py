"""Property-based hostile input (hypothesis): generated scenario, sweep and case files.

The contract, for any file a careless user or a hostile generator could write: the loader
returns a valid object or raises its own error with a one-line message (never another
exception); the command exits 0, 1 or 2, an error is one line on stderr, never a traceback, and
nothing outside ``--out`` changes. The examples are derandomized (the same every run) and few,
so the file takes seconds; a valid generated scenario is short (at most 0.3 s of simulated
time) so even a run that happens to be valid stays cheap.
"""
from __future__ import annotations

import json
import tempfile
from pathlib import Path

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from tests.test_integrity import changed, snapshot  # noqa: E402

CHEAP = settings(max_examples=40, derandomize=True, deadline=None, database=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
FEW = settings(CHEAP, max_examples=15)

#: Numbers a careless or hostile file holds: huge integers, non-finite, tiny, signed zero.
NUMBERS = st.sampled_from([0, 1, 2, -1, 10 ** 339, -(2 ** 70), 2 ** 63, 0.0, -0.0, 0.5, 0.2,
                           1e-300, 1e308, -1e308, float("inf"), float("-inf"), float("nan"),
                           0.001, 3.0, 1.5707963267948966, 1.5707963267948968, 1e9])
STRINGS = st.sampled_from(["", "wheels", "../../escaped", "/tmp/abs", "index.html", "nul",
                           "caf\u00e9", "a b", "x" * 70, "quasi-static", "dynamic", "jacobi",
                           "\u202e", "short"])
SCALARS = st.one_of(NUMBERS, STRINGS, st.booleans())


def _values():
    return st.recursive(SCALARS, lambda inner: st.one_of(
        st.lists(inner, max_size=3), st.dictionaries(STRINGS.filter(bool), inner, max_size=3)),
        max_leaves=8)


SCENARIO_KEYS = ["name", "description", "tracked_arm", "step", "start_time", "stop_time",
                 "coupling", "bogus"]
SECTIONS = {"arm": ["start", "end", "duration", "blend"],
            "wheel": ["start", "end", "duration", "blend"],
            "plant": ["m1", "g", "max_substep", "wheel_reaction"],
            "controller": ["Q1", "R1", "mode", "lead", "schedule_points", "g"],
            "initial": ["theta2", "omega1"]}


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return {"inf": "inf", "-inf": "-inf", "nan": "nan"}.get(repr(value), repr(value))
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(v)}" for k, v in value.items()) + "}"


@st.composite
def scenario_texts(draw):
    """A scenario file: known keys (and an unknown one) with hostile values; mostly a short,
    plausible task, so both refusals and runs are generated."""
    top = {"tracked_arm": draw(st.sampled_from([1, 1, 2, 3, True, "1"])),
           "stop_time": draw(st.sampled_from([0.2, 0.3, 0.0, -1.0, 1e9, 10 ** 339, "x"]))}
    for key in draw(st.lists(st.sampled_from(SCENARIO_KEYS), max_size=3, unique=True)):
        top[key] = draw(st.one_of(NUMBERS, STRINGS) if key != "stop_time" else NUMBERS)
    lines = [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in top.items()]
    for section in draw(st.lists(st.sampled_from(sorted(SECTIONS)), max_size=3, unique=True)):
        lines.append(f"[{section}]")
        keys = draw(st.lists(st.sampled_from(SECTIONS[section]), min_size=1, max_size=3,
                             unique=True))
        lines += [f"{k} = {_toml_value(draw(_values()))}" for k in keys]
    return "\n".join(lines) + "\n"


@st.composite
def hostile_bytes(draw, texts):
    """``texts`` encoded as UTF-8, sometimes damaged the ways files are: a byte order mark,
    UTF-16, a Latin-1 byte, a NUL, a cut in the middle, or nesting hundreds deep."""
    text = draw(texts)
    data = text.encode("utf-8")
    damage = draw(st.sampled_from(["none", "none", "bom", "utf16", "latin1", "nul", "cut",
                                   "deep"]))
    if damage == "bom":
        data = b"\xef\xbb\xbf" + data
    elif damage == "utf16":
        data = text.encode("utf-16")
    elif damage == "latin1":
        at = draw(st.integers(0, len(data)))
        data = data[:at] + b"\xe9" + data[at:]
    elif damage == "nul":
        data += b"\x00"
    elif damage == "cut":
        data = data[:draw(st.integers(0, len(data)))]
    elif damage == "deep":
        depth = draw(st.sampled_from([40, 400, 4000]))
        data += b"deep = " + b"[" * depth + b"]" * depth + b"\n"
    return data


def _one_line(message):
    assert "\n" not in str(message).strip(), message


@CHEAP
@given(data=hostile_bytes(scenario_texts()))
def test_a_scenario_file_loads_or_is_refused_in_one_line(data):
    from scenarios.spec import ScenarioError, load_scenario

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "case.toml"
        path.write_bytes(data)
        try:
            scenario = load_scenario(path)
        except ScenarioError as exc:
            _one_line(exc)
        else:
            assert scenario.stop_time > scenario.start_time


@FEW
@given(data=hostile_bytes(scenario_texts()))
def test_run_of_a_hostile_scenario_keeps_the_contract(data, fmu_dir):
    """``wacrobot run FILE``: exit 0, 1 or 2; an error is one line (2) or one FAILED line per
    scenario (1), no traceback; nothing outside --out changes."""
    from tests.test_integrity import cli_capture

    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        path = work / "case.toml"
        path.write_bytes(data)
        before = snapshot(work)
        code, out, err = cli_capture(["run", path, "--out", work / "out", "--fmu-dir", fmu_dir,
                                      "--quiet", "--no-figures", "--no-animation"])
        assert code in (0, 1, 2), (code, err)
        assert "Traceback" not in err + out
        if code == 2:
            assert len(err.strip().splitlines()) == 1, err
        outside = [p for p in changed(before, snapshot(work)) if p != "out"
                   and not p.startswith("out/")]
        assert outside == []


SWEEP_KEYS = ["step", "stop_time", "plant.m1", "controller.Q1", "arm.end", "bogus", "name",
              "plant.g"]


@st.composite
def sweep_texts(draw):
    lines = [f"scenario = {_toml_value(draw(st.sampled_from(['wheels', 'missing', 'x.toml', 5])))}"]
    for key in draw(st.lists(st.sampled_from(["samples", "seed", "fall_angle", "description"]),
                             max_size=3, unique=True)):
        lines.append(f"{key} = {_toml_value(draw(st.one_of(NUMBERS, STRINGS)))}")
    lines.append("[vary]")
    for key in draw(st.lists(st.sampled_from(SWEEP_KEYS), max_size=3, unique=True)):
        spec = draw(st.one_of(
            st.fixed_dictionaries({"values": st.lists(NUMBERS, max_size=4)}),
            st.fixed_dictionaries({"distribution": st.sampled_from(
                ["uniform", "loguniform", "normal", "cauchy"]), "low": NUMBERS,
                "high": NUMBERS}),
            _values()))
        lines.append(f"{json.dumps(key)} = {_toml_value(spec)}")
    if draw(st.booleans()):
        lines += ["[limits]", f"max_x_error = {_toml_value(draw(NUMBERS))}"]
    return "\n".join(lines) + "\n"


@CHEAP
@given(data=hostile_bytes(sweep_texts()))
def test_a_sweep_file_loads_or_is_refused_in_one_line_and_writes_nothing(data):
    """The loader never raises anything but SweepError; when it refuses, ``wacrobot sweep``
    exits 2 with that one line and creates no folder."""
    from scenarios.sweep.spec import SweepError, load_sweep
    from tests.test_integrity import cli_capture

    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        path = work / "sw.toml"
        path.write_bytes(data)
        try:
            load_sweep(path)
        except SweepError as exc:
            _one_line(exc)
            before = snapshot(work)
            code, out, err = cli_capture(["sweep", path, "--engine", "inprocess", "--out",
                                          work / "out", "--quiet"])
            assert code == 2 and len(err.strip().splitlines()) == 1, err
            assert "Traceback" not in err
            assert changed(before, snapshot(work)) == []


@st.composite
def case_texts(draw):
    case = {"name": draw(st.sampled_from(["c", "", "../x", "a b", 5])),
            "step": draw(NUMBERS), "stop_time": draw(NUMBERS)}
    for key in draw(st.lists(st.sampled_from(["initial", "tau1", "tau2", "parameters",
                                              "tolerances", "window_end", "bogus"]),
                             max_size=3, unique=True)):
        case[key] = draw(st.one_of(
            NUMBERS, st.dictionaries(st.sampled_from(
                ["offset", "amplitude", "frequency", "phase", "omega2_start", "m1", "x",
                 "theta2_start"]), NUMBERS, max_size=3)))
    text = json.dumps(case, allow_nan=True)
    if draw(st.booleans()):
        text = text.replace('"stop_time": 1', '"stop_time": 1' + "0" * draw(
            st.sampled_from([3, 400, 5000])))
    return text


@CHEAP
@given(data=hostile_bytes(case_texts()))
def test_a_case_file_loads_or_is_refused_in_one_line_and_writes_nothing(data):
    """make-reference: the checks of every definition (prepare_case) never raise anything but
    CaseError; a refused definition is exit 2, one line, no output folder."""
    from scenarios.verification.cases import CaseError, _read_json
    from scenarios.verification.make_reference import prepare_case
    from tests.test_integrity import cli_capture

    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        path = work / "c.json"
        path.write_bytes(data)
        try:
            prepare_case(_read_json(path))
        except CaseError as exc:
            _one_line(exc)
            before = snapshot(work)
            code, out, err = cli_capture(["make-reference", path, "-o", work / "ref"])
            assert code == 2 and len(err.strip().splitlines()) == 1, err
            assert "Traceback" not in err
            assert changed(before, snapshot(work)) == []
