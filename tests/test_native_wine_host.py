"""The Windows DLLs of the native FMUs at work: the C host of tests/c_host, cross-compiled with
mingw-w64 and run under Wine, loads the plant, controller and reference DLLs from the FMUs,
closes a paper scenario's loop and writes its trajectory. The same host built for Linux on the
.so files gives the same trajectory to 1e-9 (only the C runtimes' libm may differ, in the last
bits) and the same FMI statuses for the same misuse."""
from __future__ import annotations

import subprocess

import numpy as np
import pytest
from test_native_c_host import HOST_SOURCE, MODELS, ORDER, host_path, write_config

from plant import STATE_NAMES
from scenarios.packaging.native import fmi_header_dir
from scenarios.packaging.platforms import CompilerMissing, find_compiler

SCENARIO = "wheels-and-arm"    # both arms move: every trigonometric path of the plant runs


def _compile(platform, exe):
    try:
        compiler = find_compiler(platform)
    except CompilerMissing as exc:
        pytest.skip(str(exc))
    # -static: the Windows host, like the DLLs, needs no mingw runtime DLL beside it.
    link = ["-ldl"] if platform == "linux64" else ["-static"]
    subprocess.run([compiler, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror",
                    f"-I{fmi_header_dir()}", str(HOST_SOURCE), "-o", str(exe), *link],
                   check=True, capture_output=True, text=True)
    return exe


@pytest.fixture(scope="module")
def hosts(tmp_path_factory):
    folder = tmp_path_factory.mktemp("hosts")
    return {"win64": _compile("win64", folder / "wacrobot_host.exe"),
            "linux64": _compile("linux64", folder / "wacrobot_host")}


#: FMI version -> the session fixture of its native FMUs, and where their DLLs are.
VERSIONS = {2: ("native_fmu_dir", "win64"), 3: ("native_fmi3_fmu_dir", "x86_64-windows")}


def _windows_fmus(request, version):
    import zipfile
    fixture, folder = VERSIONS[version]
    fmu_dir = request.getfixturevalue(fixture)
    for name in MODELS.values():
        with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as zf:
            if f"binaries/{folder}/{name}.dll" not in zf.namelist():
                pytest.fail(f"{name}.fmu (FMI {version}.0) has no {folder} DLL although "
                            "mingw-w64 is installed")
    return fmu_dir


def _run(platform, hosts, wine, config, *args):
    if platform == "win64":
        return wine.run(hosts["win64"], *args, host_path(config, platform))
    return subprocess.run([str(hosts["linux64"]), *args, str(config)], capture_output=True,
                          text=True, timeout=120)


@pytest.fixture(scope="module", params=sorted(VERSIONS), ids=lambda v: f"fmi{v}")
def loops(request, hosts, wine, tmp_path_factory):
    """(FMI version, platform -> (host stdout, trajectory array with time first, header))."""
    from scenarios.spec import load_scenario
    version = request.param
    fmu_dir = _windows_fmus(request, version)
    scenario = load_scenario(SCENARIO)
    out = {}
    for platform in ("linux64", "win64"):
        work = tmp_path_factory.mktemp(f"loop_fmi{version}_{platform}")
        config, trajectory = work / "loop.cfg", work / "trajectory.csv"
        write_config(config, fmu_dir, scenario, work, platform=platform, trajectory=trajectory)
        proc = _run(platform, hosts, wine, config)
        assert proc.returncode == 0, (platform, proc.stderr[-2000:])
        header = trajectory.read_text().splitlines()[0].split(",")
        out[platform] = (proc.stdout, np.loadtxt(trajectory, delimiter=",", skiprows=1), header)
    return version, out


def test_windows_host_under_wine_equals_the_linux_host_to_1e_9(loops):
    _, runs = loops
    (_, linux, header), (stdout, windows, win_header) = runs["linux64"], runs["win64"]
    assert header == win_header == ["time", *STATE_NAMES, "tau1", "tau2"]
    assert windows.shape == linux.shape == (12001, 9)          # 0 .. 12 s at 1 ms
    np.testing.assert_array_equal(windows[:, 0], linux[:, 0])  # the same communication points
    np.testing.assert_allclose(windows[:, 1:], linux[:, 1:], rtol=0, atol=1e-9)
    # The loop really did its job (an equal pair of idle runs would pass the comparison too):
    # paper 3.4.3 drives the wheels to x = 1.6 m (theta1 * wheel radius 0.05 m) and the first
    # arm to theta2 = 0.8 rad.
    final = dict(zip(header, windows[-1]))
    assert final["theta1"] * 0.05 == pytest.approx(1.6, abs=1e-3)
    assert final["theta2"] == pytest.approx(0.8, abs=1e-3)
    assert "libpython_mapped 0" in stdout


#: What docs/importing.md states for the native FMUs (0 OK, 2 Discard, 3 Error; instances: 1
#: made, 0 not): a call out of order is an error, a step h <= 0, NaN or > 3600 s a discard,
#: NULL callbacks are survived (the FMU then logs nowhere), a NULL GUID / token refused, a NULL
#: value array for one value reference and a NULL instance are errors, freeing NULL does nothing.
#: FMI 3.0 has no fmi3SetupExperiment (the host's "setup" is a no-op there).
MISUSE_STATUSES = {
    "instantiate_wrong_guid": "0", "instantiate_null_guid": "0",
    "instantiate_without_callbacks": "1", "instantiate": "1",
    "do_step_before_initialization": "3", "exit_initialization_before_enter": "3",
    "setup": "0", "enter_initialization": "0", "enter_initialization_twice": "3",
    "get_real_unknown_reference": "3", "get_real_null_values": "3",
    "exit_initialization": "0",
    "setup_after_initialization": "3", "do_step": "0", "do_step_negative_step": "2",
    "do_step_nan_step": "2", "do_step_huge_step": "2", "do_step_null_instance": "3",
    "free_null_instance": "1",
    "terminate": "0", "do_step_after_terminate": "3", "terminate_twice": "3"}


@pytest.mark.parametrize("version", sorted(VERSIONS), ids=lambda v: f"fmi{v}")
@pytest.mark.parametrize("role", ORDER)
def test_misuse_gets_the_same_statuses_on_windows_and_linux(request, hosts, wine, tmp_path,
                                                            role, version):
    from scenarios.spec import load_scenario
    fmu_dir = _windows_fmus(request, version)
    results = {}
    for platform in ("linux64", "win64"):
        config = tmp_path / f"{platform}.cfg"
        write_config(config, fmu_dir, load_scenario(SCENARIO), tmp_path / platform,
                     platform=platform)
        # The misuse drives the first FMU of the configuration: put the one of this role first.
        lines = config.read_text().splitlines()
        fmu_lines = [line for line in lines if line.startswith("fmu")]
        wanted = next(line for line in fmu_lines if f" {MODELS[role]} " in line)
        config.write_text(wanted + "\n" + "\n".join(x for x in lines if not x.startswith("fmu"))
                          + "\n")
        proc = _run(platform, hosts, wine, config, "--misuse")
        assert proc.returncode == 0, (platform, proc.stderr[-2000:])
        results[platform] = (dict(line.split() for line in proc.stdout.splitlines()),
                             proc.stderr)
    statuses, log = results["win64"]
    assert statuses == results["linux64"][0]
    expected = dict(MISUSE_STATUSES)
    if version == 3:
        del expected["setup_after_initialization"]
    assert statuses == expected
    # The same log messages, word for word (the DLL formats them with the same code).
    assert log == results["linux64"][1]
    assert "{00000000-0000-0000-0000-000000000000}" in log    # the refused GUID / token named
    assert ("GUID" if version == 2 else "instantiationToken") + " NULL does not match" in log
    assert "value array is NULL for 1 value references" in log
    assert log.count("refused: it must be positive and finite") == 2   # h = -h, NaN
