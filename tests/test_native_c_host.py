"""A C host (tests/c_host/wacrobot_host.c, compiled here with the system compiler and fmpy's FMI
headers) closes the `wheels` loop with the native FMUs: no Python in the process, same result as
our fmpy master; under valgrind no invalid read or write. The pythonfmu FMUs fail in that host."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from plant import STATE_NAMES
from scenarios.packaging.native import find_compiler, fmi_header_dir

HOST_SOURCE = Path(__file__).parent / "c_host" / "wacrobot_host.c"
ORDER = ("controller", "plant", "reference")   # Gauss-Seidel order; see write_config
MODELS = {"plant": "WAcrobotPlant", "controller": "WAcrobotController",
          "reference": "WAcrobotReference"}


@pytest.fixture(scope="module")
def host(tmp_path_factory) -> Path:
    exe = tmp_path_factory.mktemp("c_host") / "wacrobot_host"
    cmd = [find_compiler(), "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror",
           f"-I{fmi_header_dir()}", str(HOST_SOURCE), "-o", str(exe), "-ldl"]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return exe


def host_path(path, platform="linux64") -> str:
    """``path`` as the host of ``platform`` names it (under Wine, drive Z: is the root /)."""
    path = Path(path).resolve()
    return str(path) if platform == "linux64" else "Z:" + str(path).replace("/", "\\")


def host_uri(path, platform="linux64") -> str:
    """The file URI of folder ``path`` for the host of ``platform`` (Windows:
    ``file:///Z:/...``, the form a Windows FMU expects), with a trailing slash."""
    path = Path(path).resolve()
    if platform == "linux64":
        return path.as_uri() + "/"
    from pathlib import PureWindowsPath
    return PureWindowsPath(host_path(path, platform)).as_uri() + "/"


def write_config(path, fmu_dir, scenario, unzip_root, stop_time=None, platform="linux64",
                 trajectory=None) -> dict:
    """The host's configuration for ``scenario`` with the FMUs of ``fmu_dir`` (FMI 2.0 or
    3.0), their binaries of ``platform`` (``linux64``: the .so files; ``win64``: the DLLs, paths
    for Wine); with ``trajectory``, the host writes the recorded values at every communication
    point there.

    Order: controller, plant, reference. The reference source's outputs after doStep(t, h)
    are r(t + h), so stepping it last hands the controller r(t_k) at step k, exactly what our
    master sets (controller before plant is the master's Gauss-Seidel order).
    """
    from fmpy import extract, read_model_description

    from scenarios.interop.ssp import component_start_values, connections
    from scenarios.packaging.platforms import PLATFORMS, binary_folder
    index = {name: i for i, name in enumerate(ORDER)}
    mds, lines = {}, []
    for name in ORDER:
        fmu = Path(fmu_dir) / f"{MODELS[name]}.fmu"
        md = mds[name] = read_model_description(str(fmu))
        unzip = Path(extract(str(fmu), unzipdir=str(unzip_root / name)))
        binary = (unzip / "binaries" / binary_folder(platform, md.fmiVersion)
                  / f"{MODELS[name]}{PLATFORMS[platform].suffix}")
        if md.fmiVersion.startswith("3"):   # FMI 3.0: the resource folder as a path
            resources = host_path(unzip / "resources", platform)
            resources += "/" if platform == "linux64" else "\\"
            lines.append(f"fmu3 {host_path(binary, platform)} {MODELS[name]} {md.guid} "
                         f"{resources}")
        else:
            lines.append(f"fmu {host_path(binary, platform)} {MODELS[name]} {md.guid} "
                         f"{host_uri(unzip / 'resources', platform)}")
    by_name = {n: {v.name: v for v in mds[n].modelVariables} for n in ORDER}
    for name, values in component_start_values(scenario).items():
        for var, value in values.items():
            v = by_name[name][var]
            kind = {"Real": "R", "Float64": "R", "Integer": "I", "Int32": "I",
                    "Enumeration": "I", "Boolean": "B"}[v.type]
            lines.append(f"start {index[name]} {kind} {v.valueReference} {float(value)!r}")
    for src, out, dst, inp in connections():
        lines.append(f"connect {index[src]} {by_name[src][out].valueReference} "
                     f"{index[dst]} {by_name[dst][inp].valueReference}")
    for n in STATE_NAMES:
        lines.append(f"record {index['plant']} {by_name['plant'][n].valueReference} {n}")
    for n in ("tau1", "tau2"):
        lines.append(f"record {index['controller']} {by_name['controller'][n].valueReference} {n}")
    stop = scenario.stop_time if stop_time is None else stop_time
    lines.append(f"experiment {scenario.start_time!r} {stop!r} {scenario.step!r}")
    if trajectory is not None:
        lines.append(f"trajectory {host_path(trajectory, platform)}")
    Path(path).write_text("\n".join(lines) + "\n")
    return mds


def _parse(stdout):
    return {k: float(v) for k, v in (line.split() for line in stdout.splitlines())}


@pytest.fixture(scope="module")
def native_loop(native_fmu_dir):
    if not (native_fmu_dir / "WAcrobotController.fmu").is_file():
        from scenarios.packaging.native import NativeModelMissing, model_sources
        try:
            model_sources("WAcrobotController")
        except NativeModelMissing as exc:
            pytest.skip(f"native controller not written yet: {exc}")
    return native_fmu_dir


def test_c_host_closes_the_wheels_loop_without_python(host, native_loop, tmp_path):
    from scenarios.runner import run_scenario_fmu
    from scenarios.spec import load_scenario
    assert "python" not in subprocess.run(["ldd", str(host)], capture_output=True,
                                          text=True).stdout.lower()
    scenario = load_scenario("wheels")
    config = tmp_path / "wheels.cfg"
    write_config(config, native_loop, scenario, tmp_path)
    proc = subprocess.run([str(host), str(config)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    got = _parse(proc.stdout)
    assert got.pop("libpython_mapped") == 0
    # The same loop through our fmpy master with the same native FMUs.
    fmus = {MODELS["plant"]: native_loop / "WAcrobotPlant.fmu",
            MODELS["controller"]: native_loop / "WAcrobotController.fmu"}
    result = run_scenario_fmu(scenario, fmus, coupling="gauss-seidel")
    assert result.ok, result.error
    # The master records the state at each communication point; the last row is t = 12 s.
    expected = {n: result.column(n)[-1] for n in STATE_NAMES}
    for n in STATE_NAMES:
        assert got[n] == pytest.approx(expected[n], abs=1e-9), n
    assert got["theta1"] * 0.05 == pytest.approx(1.5, abs=1e-3)   # the wheels arrived at 1.5 m


def test_c_host_under_valgrind_has_no_invalid_access(host, native_loop, tmp_path):
    """2 s of the loop (the whole 12 s: tests/c_host/valgrind.sh) under memcheck."""
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        pytest.skip("valgrind not installed")
    from scenarios.spec import load_scenario
    config = tmp_path / "wheels.cfg"
    write_config(config, native_loop, load_scenario("wheels"), tmp_path, stop_time=2.0)
    proc = subprocess.run([valgrind, "--error-exitcode=9", "--leak-check=full",
                           "--errors-for-leak-kinds=definite", str(host), str(config)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Invalid read" not in proc.stderr and "Invalid write" not in proc.stderr
    assert "ERROR SUMMARY: 0 errors" in proc.stderr


def test_pythonfmu_plant_fails_in_the_c_host(host, fmu_dir, tmp_path):
    """What docs/importing.md states: a C host cannot load the pythonfmu FMU (no libpython)."""
    from fmpy import extract, read_model_description
    fmu = fmu_dir / "WAcrobotPlant.fmu"
    unzip = Path(extract(str(fmu), unzipdir=str(tmp_path / "p")))
    md = read_model_description(str(fmu))
    config = tmp_path / "p.cfg"
    config.write_text(f"fmu {unzip / 'binaries/linux64/WAcrobotPlant.so'} WAcrobotPlant "
                      f"{md.guid} {(unzip / 'resources').as_uri()}/\nexperiment 0 0.01 0.001\n")
    proc = subprocess.run([str(host), str(config)], capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0
    assert "loading" in proc.stderr and "undefined symbol" in proc.stderr, proc.stderr
