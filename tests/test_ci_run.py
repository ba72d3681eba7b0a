""".ci/run: the README's test command, after .ci/install-windows-tools has installed the
mingw-w64 cross compiler and Wine where it may (root, apt-get) and they are missing.

The install script runs here with a PATH of stand-ins (``id``, ``apt-get``, the tools) that
record how they were called, so nothing is installed."""
from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
INSTALL = ROOT / ".ci" / "install-windows-tools"


def test_ci_run_ends_with_exactly_the_readme_test_command():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    command = re.search(r"^(python -m pip install -e \"\.\[test\]\".*)$", readme, re.M).group(1)
    lines = [x for x in (ROOT / ".ci" / "run").read_text().splitlines()
             if x.strip() and not x.startswith("#")]
    assert lines[-1] == command
    assert lines[-2] == ".ci/install-windows-tools"


def _fake_bin(tmp_path, uid, tools=()):
    folder = tmp_path / "bin"
    folder.mkdir()
    log = tmp_path / "calls.log"

    def script(name, body):
        path = folder / name
        path.write_text(f"#!/bin/sh\n{body}\n")
        path.chmod(0o755)

    script("id", f"echo {uid}")
    script("apt-get", f'echo "apt-get $* DEBIAN_FRONTEND=$DEBIAN_FRONTEND" >> {log}')
    for tool in tools:
        script(tool, "exit 0")
    return folder, log


def _install(folder, tmp_path):
    return subprocess.run(["/bin/bash", str(INSTALL)], capture_output=True, text=True,
                          timeout=60, env={"PATH": str(folder),
                                           "WACROBOT_WINE_DIR": str(tmp_path / "no-wine")})


def test_as_root_the_missing_tools_are_installed_after_one_update(tmp_path):
    folder, log = _fake_bin(tmp_path, 0)
    proc = _install(folder, tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert log.read_text().splitlines() == [
        "apt-get update -qq DEBIAN_FRONTEND=noninteractive",
        "apt-get install -y -qq gcc-mingw-w64-x86-64 wine64 DEBIAN_FRONTEND=noninteractive"]


@pytest.mark.parametrize("tools, wanted", [(("x86_64-w64-mingw32-gcc",), "wine64"),
                                           (("wine64",), "gcc-mingw-w64-x86-64")])
def test_only_the_missing_one_is_installed(tmp_path, tools, wanted):
    folder, log = _fake_bin(tmp_path, 0, tools)
    assert _install(folder, tmp_path).returncode == 0
    assert log.read_text().splitlines()[-1].split()[4:-1] == [wanted]


def test_nothing_is_installed_when_present_or_not_root(tmp_path):
    folder, log = _fake_bin(tmp_path, 0, ("x86_64-w64-mingw32-gcc", "wine64"))
    proc = _install(folder, tmp_path)
    assert proc.returncode == 0 and not log.exists() and proc.stderr == ""
    user = tmp_path / "user"
    user.mkdir()
    folder, log = _fake_bin(user, 1000)
    proc = _install(folder, user)
    assert proc.returncode == 0 and not log.exists()
    assert proc.stderr.count("\n") == 1 and "Windows tests will be skipped" in proc.stderr
    assert "gcc-mingw-w64-x86-64 wine64" in proc.stderr
