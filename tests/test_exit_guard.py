"""fmu_src.runtime.exit_guard: which binaries get the exit release.

The valgrind proof that the release removes the invalid read at exit is
tests/test_interop_hosts.py::test_a_host_exits_without_touching_freed_memory."""
from __future__ import annotations

import sys

import pytest

from fmu_src.runtime import exit_guard


@pytest.fixture
def unpacked(tmp_path):
    (tmp_path / "resources").mkdir()
    binaries = tmp_path / "binaries" / "linux64"
    binaries.mkdir(parents=True)
    (binaries / "WAcrobotPlant.so").write_bytes(b"\x7fELF")
    return tmp_path


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the guard is Linux only")
def test_one_release_per_binary(unpacked, monkeypatch):
    registered = []
    monkeypatch.setattr(exit_guard, "_GUARDED", set())
    monkeypatch.setattr(exit_guard.atexit, "register", lambda f, *a: registered.append(a))
    resources = str(unpacked / "resources")
    first = exit_guard.guard_library_exit(resources, "WAcrobotPlant")
    again = exit_guard.guard_library_exit(resources, "WAcrobotPlant")
    assert first == again == str((unpacked / "binaries/linux64/WAcrobotPlant.so").resolve())
    assert registered == [(first,)]


def test_no_guard_without_a_binary_or_outside_a_python_program(unpacked, monkeypatch):
    monkeypatch.setattr(exit_guard, "_GUARDED", set())
    resources = str(unpacked / "resources")
    assert exit_guard.guard_library_exit(None, "WAcrobotPlant") is None
    assert exit_guard.guard_library_exit(resources, "WAcrobotController") is None   # no .so
    monkeypatch.setattr(sys, "orig_argv", [])       # an interpreter pythonfmu started itself
    assert exit_guard.guard_library_exit(resources, "WAcrobotPlant") is None
    monkeypatch.setattr(sys, "platform", "win32")
    assert exit_guard.guard_library_exit(resources, "WAcrobotPlant") is None


def test_release_of_a_library_not_loaded_is_silent(unpacked):
    # RTLD_NOLOAD: a binary that is not mapped is never loaded during shutdown.
    exit_guard._release(str(unpacked / "binaries/linux64/WAcrobotPlant.so"))
