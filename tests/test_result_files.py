"""Result files as users read them: time text, units, settling metrics, reference rates."""
from __future__ import annotations

import numpy as np
import pytest

from scenarios.inprocess import run_inprocess
from scenarios.results import (
    ERROR_COLUMNS,
    RESULT_COLUMNS,
    ResultWriter,
    compute_metrics,
    error_columns,
    time_texts,
)
from scenarios.spec import load_scenario


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """Wheels and first arm moving for 2.5 s, then 2.5 s of settling."""
    path = tmp_path_factory.mktemp("scenario") / "short.toml"
    path.write_text("tracked_arm = 1\nstop_time = 5.0\n[wheel]\nstart = 0.0\nend = 0.3\n"
                    "duration = 2.5\nblend = 0.5\n[arm]\nstart = 0.0\nend = 0.2\n"
                    "duration = 2.5\nblend = 0.5\n")
    scenario = load_scenario(str(path))
    assert scenario.trajectory_end == pytest.approx(2.5)
    return scenario, run_inprocess(scenario)


def test_time_text_is_the_step_multiple_as_written():
    assert time_texts(0.0, 0.001, 0, 4) == ["0", "0.001", "0.002", "0.003"]
    assert time_texts(0.0, 0.001, 11999, 2) == ["11.999", "12"]
    assert time_texts(0.5, 0.0025, 1, 2) == ["0.5025", "0.505"]
    assert time_texts(-0.2, 0.1, 0, 4) == ["-0.2", "-0.1", "0", "0.1"]
    # 1000 steps of 1 ms accumulated in floating point drift; the text does not
    assert float(time_texts(0.0, 0.001, 1000, 1)[0]) == 1.0


def test_csv_time_text_and_values_round_trip(short_run, tmp_path):
    from fmpy.util import read_csv

    scenario, run = short_run
    path = tmp_path / "result.csv"
    with ResultWriter(path, scenario) as writer:
        writer.write(run.data[:1234])           # two blocks, as the master writes them
        writer.write(run.data[1234:])
    lines = path.read_text().splitlines()
    assert [line.split(",")[0] for line in lines[1:5]] == ["0", "0.001", "0.002", "0.003"]
    assert lines[-1].split(",")[0] == "5"
    assert max(len(line.split(",")[0]) for line in lines[1:]) <= len("4.999")
    table = read_csv(str(path))
    # every simulated value is written exactly (17 digits); time differs by at most 1 ulp
    for i, name in enumerate(RESULT_COLUMNS[1:], start=1):
        assert np.array_equal(table[name], run.data[:, i]), name
    assert np.allclose(table["time"], run.data[:, 0], rtol=1e-15, atol=0)
    errors = error_columns(scenario, run.columns, run.data)
    assert np.array_equal(table["x_error"], errors[:, 0])


def test_metrics_name_every_column_unit(short_run, plant_fmu):
    from fmpy import read_model_description

    scenario, run = short_run
    m = compute_metrics(scenario, run.columns, run.data, run.wall_time)
    units = m["column_units"]
    assert list(units) == list(RESULT_COLUMNS) + list(ERROR_COLUMNS)
    # independent source: the plant FMU's model description
    md = read_model_description(str(plant_fmu))
    declared = {v.name: (v.declaredType.unit if v.declaredType is not None else v.unit)
                for v in md.modelVariables}
    for name in ("x", "theta1", "theta2", "theta3", "omega1", "omega2", "omega3",
                 "theta3_abs", "energy", "tau1", "tau2"):
        assert units[name] == declared[name].replace("N·m", "N.m"), name
    assert units["time"] == "s" and units["x_error"] == "m" and units["v_error"] == "m/s"


def test_settling_excludes_the_end_instant(short_run):
    scenario, run = short_run
    data = run.data.copy()
    t = data[:, 0]
    end = scenario.trajectory_end
    i_end = int(np.argmin(np.abs(t - end)))
    x = run.columns.index("x")
    data[i_end, x] += 50.0              # a spike exactly at the end instant
    m = compute_metrics(scenario, run.columns, data, run.wall_time)["tracking_error"]["x"]
    e = np.abs(error_columns(scenario, run.columns, data)[:, 0])
    assert m["max"] == pytest.approx(e[i_end])
    assert m["max_strictly_after_end"] == pytest.approx(e[i_end + 1:].max())
    assert m["max_strictly_after_end"] < 0.01 * m["max"]
    # the spike lasts one row and the real errors are far below 2 % of it (1 m)
    assert m["settling_time_after_end"] == pytest.approx(scenario.step, abs=1e-12)


def test_settling_time_means_staying_in_the_band(short_run):
    scenario, run = short_run
    m = compute_metrics(scenario, run.columns, run.data, run.wall_time)["tracking_error"]
    t = run.column("time")
    e = np.abs(error_columns(scenario, run.columns, run.data))
    for j, name in enumerate(("x", "v", "theta2", "omega2", "theta3_abs", "omega3_abs")):
        settle, band = m[name]["settling_time_after_end"], 0.02 * e[:, j].max()
        assert 0.0 < settle < t[-1] - scenario.trajectory_end, name
        settled = t >= scenario.trajectory_end + settle - 1e-9
        assert e[settled, j].max() <= band, name
        just_before = t > scenario.trajectory_end + settle - scenario.step - 1e-9
        assert e[just_before & ~settled, j].max() > band, name


def test_velocity_panels_show_the_arm_rate_references(short_run):
    from scenarios.figures import responses_figure

    scenario, run = short_run
    fig = responses_figure(scenario, run.columns, run.data)
    t = run.column("time")
    for label, angle_ref in (("omega2", run.column("theta2_ref")),
                             ("omega3_abs", run.column("theta3_abs_ref"))):
        ax = next(a for a in fig.axes if a.get_ylabel().endswith(f"{label} [rad/s]"))
        ref = next(line for line in ax.get_lines() if line.get_label() == f"{label}_ref")
        # independent: the numerical derivative of the angle reference
        rate = np.gradient(angle_ref, t)
        inner = slice(5, -5)
        assert np.allclose(ref.get_ydata()[inner], rate[inner], atol=2e-3), label
        assert np.ptp(ref.get_ydata()) > 0.05


def _time_texts_row_by_row(start, step, first, count):
    """The time texts as the writer before block formatting computed them (Decimal per row)."""
    from decimal import Decimal

    start_d, step_d = Decimal(repr(float(start))), Decimal(repr(float(step)))
    digits = max(0, -start_d.as_tuple().exponent, -step_d.as_tuple().exponent)
    scale = 10 ** digits
    start_i, step_i = int(start_d * scale), int(step_d * scale)
    texts = []
    for k in range(first, first + count):
        value = start_i + k * step_i
        sign, value = ("-", -value) if value < 0 else ("", value)
        whole, frac = divmod(value, scale)
        frac_text = f"{frac:0{digits}d}".rstrip("0") if digits else ""
        texts.append(f"{sign}{whole}.{frac_text}" if frac_text else f"{sign}{whole}")
    return texts


@pytest.mark.parametrize("start, step, first, count", [
    (0.0, 0.001, 0, 3000), (0.0, 0.001, 119000, 1001), (0.5, 0.0025, 7, 500),
    (-0.2, 0.1, 0, 40), (0.0, 1.0, 0, 20), (1.25, 3e-7, 0, 50), (0.0, 1e-8, 5, 20)])
def test_time_texts_equal_decimal_arithmetic_per_row(start, step, first, count):
    assert time_texts(start, step, first, count) == _time_texts_row_by_row(start, step, first,
                                                                           count)


def _awkward_block(rng, n=1500, m=9):
    """Doubles of every magnitude, signed zeros, NaN, infinities, subnormals, columns that stay
    constant for a while (the writer reuses their text) and alternate -0.0 / 0.0."""
    block = rng.standard_normal((n, m)) * 10.0 ** rng.integers(-320, 300, (n, m))
    block[:, 1] = np.repeat(rng.standard_normal(n // 100 + 1), 100)[:n]
    block[:, 2] = np.where(np.arange(n) % 3 == 0, -0.0, 0.0)
    block[:, 3] = 0.1 * np.arange(n) // 7
    block[:5, 4] = [np.nan, np.inf, -np.inf, 5e-324, -2.2250738585072014e-308]
    block[200:900, 5] = 1.0 / 3.0
    return block


def test_block_formatter_writes_the_bytes_of_savetxt():
    from scenarios.csvtext import format_rows, savetxt_rows

    rng = np.random.default_rng(25)
    block = _awkward_block(rng)
    expected = savetxt_rows(block)
    assert format_rows(block)[0] == expected
    # In blocks (the writer's case), each continuing from the previous block's last row.
    pieces, state = [], None
    for lo in range(0, len(block), 333):
        text, state = format_rows(block[lo:lo + 333], previous=state)
        pieces.append(text)
    assert "".join(pieces) == expected
    assert "-0," in expected and ",0," in expected and "nan" in expected   # the cases occur


#: savetxt's value format, applied with % as savetxt does.
PERCENT_G17 = "%.17g"


def _c_formatter_or_skip():
    from scenarios.csvtext import c_formatter

    if c_formatter() is None:
        pytest.skip("no C compiler: the result files are written by the Python formatter")


def test_c_formatter_writes_what_python_writes_for_every_kind_of_double():
    """Python's '%.17g' is the expectation, value by value: random bit patterns (every binary
    exponent), every power of ten and its neighbours, integers, exact binary fractions (ties
    at the 17th digit), values that round up to the next power of ten."""
    import math

    from scenarios.csvtext import format_rows_bytes

    _c_formatter_or_skip()
    rng = np.random.default_rng(2512)
    values = rng.integers(0, 2 ** 64, 60000, dtype=np.uint64).view(np.float64).tolist()
    values += (rng.standard_normal(60000) * 10.0 ** rng.integers(-35, 35, 60000)).tolist()
    for e in range(-330, 310):
        p = float(f"1e{e}")
        values += [p, math.nextafter(p, 0.0), math.nextafter(p, math.inf), -p]
    values += (rng.integers(1, 2 ** 53, 20000) / 2.0 ** rng.integers(0, 70, 20000)).tolist()
    values += (rng.integers(1, 10 ** 6, 5000) * 10.0 ** rng.integers(0, 20, 5000)).tolist()
    values += [(2 * i + 1) * 5e-17 for i in range(2000)] + [1e17 - i for i in range(2000)]
    values += [0.0, -0.0, math.inf, -math.inf, math.nan, -math.nan, 5e-324, 2 ** -1022]
    values += [0.0] * (-len(values) % 4)
    block = np.array(values).reshape(-1, 4)
    # %-formatting, as numpy.savetxt(fmt="%.17g") does
    expected = "".join(",".join(PERCENT_G17 % v for v in row) + "\n" for row in block.tolist())
    assert format_rows_bytes(block) == expected.encode("ascii")


@pytest.mark.parametrize("start, step, first, count", [
    (0.0, 0.001, 0, 3000), (0.0, 0.001, 119000, 1001), (0.5, 0.0025, 7, 500),
    (-0.2, 0.1, 0, 40), (0.0, 1.0, 0, 20), (1.25, 3e-7, 0, 50), (-1.0, 1e-8, 5, 20),
    (2.0, 0.0, 0, 3), (0.0, 1e-15, 0, 30)])
def test_c_formatter_time_column_is_the_decimal_text(start, step, first, count):
    from scenarios.csvtext import format_rows_bytes, time_grid

    _c_formatter_or_skip()
    block = np.random.default_rng(first).standard_normal((count, 3))
    texts = _time_texts_row_by_row(start, step, first, count)
    expected = "".join(f"{t},{','.join(PERCENT_G17 % v for v in row)}\n"
                       for t, row in zip(texts, block.tolist()))
    assert format_rows_bytes(block, time_grid(start, step), first) == expected.encode("ascii")
    assert format_rows_bytes(np.empty((count, 0)), time_grid(start, step), first) == \
        "".join(t + "\n" for t in texts).encode("ascii")


def test_c_formatter_falls_back_where_its_integers_do_not_fit():
    from scenarios.csvtext import format_rows_bytes, time_grid

    assert not time_grid(0.0, 1e-16).fits_c(0, 10)        # 16 decimals: Python writes
    assert not time_grid(0.0, 1e9).fits_c(10 ** 7, 10)     # 1e16 > 2^53
    assert format_rows_bytes(np.zeros((2, 2)), time_grid(0.0, 1e-16), 0) is None


@pytest.mark.parametrize("formatter", ["c", "python"])
def test_result_csv_is_byte_identical_to_the_row_by_row_writer(short_run, tmp_path, formatter,
                                                               monkeypatch):
    """The file the block writer makes equals the one the savetxt writer made on the same rows
    (header, exact times, 17-digit values, error columns), written in uneven blocks, by the C
    formatter and by the Python one."""
    from scenarios.csvtext import PYTHON_VARIABLE, savetxt_rows

    if formatter == "c":
        _c_formatter_or_skip()
    else:
        monkeypatch.setenv(PYTHON_VARIABLE, "1")
    scenario, run = short_run
    path = tmp_path / "result.csv"
    cuts = [0, 1, 1000, 1234, 3000, len(run.data)]
    with ResultWriter(path, scenario) as writer:
        for lo, hi in zip(cuts, cuts[1:]):
            writer.write(run.data[lo:hi])
    names = list(RESULT_COLUMNS) + list(ERROR_COLUMNS)
    expected = [",".join(f'"{n}"' for n in names) + "\n"]
    for lo, hi in zip(cuts, cuts[1:]):
        rows = run.data[lo:hi]
        full = np.hstack([rows, error_columns(scenario, run.columns, rows)])
        times = _time_texts_row_by_row(scenario.start_time, scenario.step, lo, hi - lo)
        expected.append(savetxt_rows(full[:, 1:], first=times))
    assert path.read_bytes() == "".join(expected).encode("ascii")


@pytest.mark.parametrize("formatter", ["c", "python"])
def test_result_csv_off_the_time_grid_writes_the_time_values(short_run, tmp_path, formatter,
                                                             monkeypatch):
    """Rows whose times are not the regular grid (a master that stepped differently) keep
    their time column as 17-digit values, with both formatters."""
    from scenarios.csvtext import PYTHON_VARIABLE, savetxt_rows

    if formatter == "c":
        _c_formatter_or_skip()
    else:
        monkeypatch.setenv(PYTHON_VARIABLE, "1")
    scenario, run = short_run
    rows = run.data[:500].copy()
    rows[:, 0] += 0.3 * scenario.step
    path = tmp_path / "result.csv"
    with ResultWriter(path, scenario) as writer:
        writer.write(rows[:200])
        writer.write(rows[200:])
    full = np.hstack([rows, error_columns(scenario, run.columns, rows)])
    header = ",".join(f'"{n}"' for n in list(RESULT_COLUMNS) + list(ERROR_COLUMNS)) + "\n"
    assert path.read_bytes() == (header + savetxt_rows(full)).encode("ascii")
