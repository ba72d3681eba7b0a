"""The Windows DLLs of the native FMUs (mingw-w64 cross build): in every FMU, self-contained
(imports Windows system DLLs only) and exporting exactly the FMI API of the FMU's version.

The DLLs' PE tables are read here by a small reader of the PE format written for this test
(independent of the objdump parsing the build itself checks with)."""
from __future__ import annotations

import struct
import subprocess
import sys
import zipfile

import pytest

from scenarios.packaging.native import NATIVE_MODELS
from scenarios.packaging.platforms import (
    PLATFORMS,
    available_platforms,
    binary_folder,
    fmi_function_names,
)

NAMES = tuple(NATIVE_MODELS)
MINGW = PLATFORMS["win64"].package

needs_mingw = pytest.mark.skipif(
    "win64" not in available_platforms(("win64",)),
    reason=f"no mingw-w64 cross compiler: install {MINGW} (Debian/Ubuntu: apt-get install "
           f"{MINGW}) to build and test the Windows DLLs")


def pe_tables(data: bytes) -> tuple:
    """(imported DLL names, exported names) of a PE32+ image, from its data directories."""
    pe = struct.unpack_from("<I", data, 0x3C)[0]
    assert data[pe:pe + 4] == b"PE\0\0"
    n_sections, = struct.unpack_from("<H", data, pe + 6)
    opt_size, = struct.unpack_from("<H", data, pe + 20)
    opt = pe + 24
    assert struct.unpack_from("<H", data, opt)[0] == 0x20B, "not PE32+ (64-bit)"
    export_rva, _, import_rva, _ = struct.unpack_from("<IIII", data, opt + 112)
    # Each: VirtualSize, VirtualAddress, SizeOfRawData, PointerToRawData.
    sections = [struct.unpack_from("<IIII", data, opt + opt_size + 40 * k + 8)
                for k in range(n_sections)]

    def offset(rva):
        for vsize, vaddr, rsize, rptr in sections:
            if vaddr <= rva < vaddr + max(vsize, rsize):
                return rva - vaddr + rptr
        raise AssertionError(f"RVA {rva:#x} in no section")

    def c_string(rva):
        start = offset(rva)
        return data[start:data.index(b"\0", start)].decode("ascii")

    imports = []
    if import_rva:
        at = offset(import_rva)
        while any(struct.unpack_from("<5I", data, at)):
            imports.append(c_string(struct.unpack_from("<I", data, at + 12)[0]))
            at += 20
    exports = []
    if export_rva:
        at = offset(export_rva)
        n_names, = struct.unpack_from("<I", data, at + 24)
        names_rva, = struct.unpack_from("<I", data, at + 32)
        exports = [c_string(struct.unpack_from("<I", data, offset(names_rva) + 4 * k)[0])
                   for k in range(n_names)]
    return imports, exports


#: FMI version -> (session fixture of its native FMUs, Linux and Windows binary folders,
#: how many functions the standard's fmiXFunctions.h declares).
VERSIONS = {2: ("native_fmu_dir", "linux64", "win64", 44),
            3: ("native_fmi3_fmu_dir", "x86_64-linux", "x86_64-windows", 75)}


@needs_mingw
@pytest.mark.parametrize("version", sorted(VERSIONS), ids=lambda v: f"fmi{v}")
@pytest.mark.parametrize("name", NAMES)
def test_dll_is_self_contained_and_exports_exactly_the_fmi_api(request, name, version):
    fixture, linux, windows, n_functions = VERSIONS[version]
    fmu = request.getfixturevalue(fixture) / f"{name}.fmu"
    assert binary_folder("win64", f"{version}.0") == windows
    with zipfile.ZipFile(fmu) as zf:
        binaries = {n for n in zf.namelist() if n.startswith("binaries/")}
        dll = f"binaries/{windows}/{name}.dll"
        assert binaries == {f"binaries/{linux}/{name}.so", dll}, binaries
        imports, exports = pe_tables(zf.read(dll))
    # Only what every Windows has: no libgcc_s_seh-1.dll, libwinpthread-1.dll, ...
    assert {d.lower() for d in imports} == {"kernel32.dll", "msvcrt.dll"}, imports
    # Every function the standard's header declares, and none of ours.
    expected = fmi_function_names(f"{version}.0")
    assert len(expected) == n_functions
    assert sorted(exports) == sorted(expected)


def _cli(args, env=None):
    import os
    return subprocess.run([sys.executable, "-m", "scenarios.cli", *args], capture_output=True,
                          text=True, env={**os.environ, **(env or {})}, timeout=300)


def test_asked_platform_without_its_compiler_is_refused_in_one_line(tmp_path):
    out = tmp_path / "out"
    proc = _cli(["build", "--native", "--platforms", "linux64,win64", "--out", str(out)],
                env={"CC_WIN64": "no-such-mingw-gcc"})
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert f"apt-get install {MINGW}" in proc.stderr and "win64" in proc.stderr
    assert not out.exists()          # refused before anything was built


def test_unknown_platform_and_platforms_without_native_are_refused(tmp_path):
    proc = _cli(["build", "--native", "--platforms", "linux64,darwin64", "--out",
                 str(tmp_path / "o")])
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1
    assert "darwin64" in proc.stderr and "linux64, win64" in proc.stderr
    proc = _cli(["build", "--platforms", "win64", "--out", str(tmp_path / "p")])
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "--native" in proc.stderr
    assert not (tmp_path / "o").exists() and not (tmp_path / "p").exists()


def test_without_the_cross_compiler_the_build_says_once_it_is_linux_only(
        tmp_path, monkeypatch, capsys, request):
    from scenarios.packaging.native import cli_build_native
    monkeypatch.setenv("CC_WIN64", "no-such-mingw-gcc")
    cache = getattr(request.config, "cache", None)
    cache = cache.mkdir("wacrobot-native") if cache else None
    assert cli_build_native(tmp_path, cache_dir=cache) == 0
    out, err = capsys.readouterr()
    assert err.count("\n") == 1 and "linux64 binaries only" in err and MINGW in err, err
    assert out.count("(native, FMI 2.0, linux64)") == len(NAMES), out
    for name in NAMES:
        with zipfile.ZipFile(tmp_path / f"{name}.fmu") as zf:
            assert [n for n in zf.namelist() if n.startswith("binaries/")] == [
                f"binaries/linux64/{name}.so"]


@needs_mingw
def test_asked_platforms_are_exactly_what_the_fmus_carry(tmp_path, request):
    from scenarios.packaging.native import build_native_fmu
    cache = getattr(request.config, "cache", None)
    cache = cache.mkdir("wacrobot-native") if cache else None
    fmu = build_native_fmu("WAcrobotReference", tmp_path, cache_dir=cache, platforms=("win64",))
    with zipfile.ZipFile(fmu) as zf:
        assert [n for n in zf.namelist() if n.startswith("binaries/")] == [
            "binaries/win64/WAcrobotReference.dll"]


@needs_mingw
def test_the_same_sources_give_the_same_dll_wherever_they_are_built(tmp_path):
    """No timestamp, no image base derived from the build folder (each build stages its
    sources in a fresh temporary folder): two uncached builds are byte-identical."""
    import hashlib

    from scenarios.packaging.native import build_native_fmu
    digests = set()
    for folder in ("a", "b"):
        fmu = build_native_fmu("WAcrobotReference", tmp_path / folder, platforms=("win64",))
        with zipfile.ZipFile(fmu) as zf:
            data = zf.read("binaries/win64/WAcrobotReference.dll")
        digests.add(hashlib.sha256(data).hexdigest())
        assert pe_tables(data)[0]        # a real PE image with imports
    assert len(digests) == 1


@needs_mingw
def test_the_build_check_refuses_foreign_imports_and_exports(tmp_path):
    """What check_windows_dll stops before packaging: a DLL that needs a non-system DLL, lacks
    FMI functions or exports more; and a file that is no DLL. One message names each."""
    from scenarios.packaging.platforms import check_windows_dll, find_compiler
    gcc = find_compiler("win64")
    (tmp_path / "helper.c").write_text("__declspec(dllexport) int helper(void) { return 1; }\n")
    (tmp_path / "fmu.c").write_text(
        "__declspec(dllimport) int helper(void);\n"
        "__declspec(dllexport) const char *fmi2GetVersion(void) { return \"2.0\"; }\n"
        "__declspec(dllexport) int wac_internal(void) { return helper(); }\n")
    for args in (["helper.c", "-o", "libhelper.dll"],
                 ["fmu.c", "-o", "fmu.dll", "-L.", "-lhelper"]):
        subprocess.run([gcc, "-shared", *args], cwd=tmp_path, check=True, capture_output=True)
    with pytest.raises(RuntimeError) as refused:
        check_windows_dll(tmp_path / "fmu.dll", "2.0")
    message = str(refused.value)
    assert "\n" not in message
    assert "imports non-system DLLs libhelper.dll" in message
    assert "does not export fmi2CancelStep" in message and "fmi2GetVersion," not in message
    assert "exports more than the FMI 2.0 API: wac_internal" in message
    (tmp_path / "junk.dll").write_bytes(b"MZ not really")
    with pytest.raises(RuntimeError, match="junk.dll is not a readable Windows DLL"):
        check_windows_dll(tmp_path / "junk.dll")


def test_fmi3_folders_are_the_standards_names():
    assert [binary_folder(p, "3.0") for p in ("linux64", "win64")] == ["x86_64-linux",
                                                                        "x86_64-windows"]
    assert [binary_folder(p, "2.0") for p in ("linux64", "win64")] == ["linux64", "win64"]
