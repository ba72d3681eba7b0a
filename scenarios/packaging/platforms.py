"""The platforms a native FMU carries binaries for, and how each binary is made and checked.

One table (:data:`PLATFORMS`): the FMI folder names, the compiler to look for, its flags and
the Debian package that provides it. The C sources are the same for every platform; only the
compiler changes. Nothing here goes inside an FMU.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from plant.errors import WAcrobotError

__all__ = ["Platform", "PLATFORMS", "DEFAULT_PLATFORMS", "CompilerMissing", "parse_platforms",
           "find_compiler", "available_platforms", "resolve_platforms", "binary_folder",
           "dll_imports_exports", "check_windows_dll", "fmi_function_names",
           "WINDOWS_SYSTEM_DLLS"]


class CompilerMissing(WAcrobotError, RuntimeError):
    """No C compiler for a platform: the message says what to install."""


@dataclass(frozen=True)
class Platform:
    """How the binary of one platform is built.

    Attributes
    ----------
    name : str
        The FMI 2.0 folder under ``binaries/`` (``linux64``, ``win64``); also the name the
        command line uses.
    fmi3_folder : str
        The FMI 3.0 folder (``x86_64-linux``, ``x86_64-windows``).
    suffix : str
        Suffix of the shared library.
    compilers : tuple of str
        Compiler names tried on PATH, in order.
    env : str
        Environment variable that names the compiler instead (tried first).
    flags : tuple of str
        Flags of this platform added to the common ones (``native.CFLAGS``).
    package : str
        The Debian/Ubuntu package that provides the compiler.
    """

    name: str
    fmi3_folder: str
    suffix: str
    compilers: tuple
    env: str
    flags: tuple
    package: str


#: Every platform a native FMU can carry. Both are x86-64 with SSE2 doubles; the common flags
#: (no FMA contraction, no fast-math) make the arithmetic round the same on both, so only the C
#: runtimes' libm (glibc vs msvcrt sin/cos/atan2) can differ, in the last bits.
PLATFORMS = {
    "linux64": Platform("linux64", "x86_64-linux", ".so", ("cc", "gcc", "clang"), "CC",
                        ("-fPIC",), "gcc"),
    # -static-libgcc -static: no libgcc_s_seh-1.dll / libwinpthread-1.dll beside the DLL (a
    # Windows host would not find them); the DLL then imports KERNEL32 and msvcrt only.
    # --no-insert-timestamp and --disable-auto-image-base (ld otherwise derives the preferred
    # base from the output's full path): the same sources give the same bytes wherever they
    # are built (cacheable, reproducible); the DLL is still relocatable (ASLR, DYNAMIC_BASE).
    # -s: no DWARF tables (no Windows debugger reads them; the DLL shrinks from 376 to 112 kB).
    "win64": Platform("win64", "x86_64-windows", ".dll", ("x86_64-w64-mingw32-gcc",),
                      "CC_WIN64", ("-static-libgcc", "-static", "-Wl,--no-insert-timestamp",
                                   "-Wl,--disable-auto-image-base", "-s"),
                      "gcc-mingw-w64-x86-64"),
}

#: What ``wacrobot build --native`` builds without ``--platforms``: Linux always, Windows when
#: its cross compiler is installed.
DEFAULT_PLATFORMS = ("linux64", "win64")

#: DLLs every Windows has: the only imports a self-contained FMU binary may have (lower case;
#: plus the ``api-ms-win-crt-*`` forwarders of the universal C runtime).
WINDOWS_SYSTEM_DLLS = frozenset({"kernel32.dll", "msvcrt.dll", "ucrtbase.dll", "user32.dll",
                                 "advapi32.dll", "ntdll.dll"})


def parse_platforms(text: str) -> tuple:
    """``"linux64,win64"`` -> ``("linux64", "win64")``.

    Raises
    ------
    ValueError
        One line naming the unknown platform and the known ones.
    """
    names = tuple(dict.fromkeys(p.strip() for p in text.split(",") if p.strip()))
    unknown = [n for n in names if n not in PLATFORMS]
    if unknown or not names:
        raise ValueError(f"unknown platform {', '.join(unknown) or repr(text)}; "
                         f"known: {', '.join(PLATFORMS)} (comma separated)")
    return names


def find_compiler(platform: str = "linux64") -> str:
    """Path of the C compiler of ``platform`` (its environment variable, else on PATH).

    Raises
    ------
    CompilerMissing
        One line naming the Debian package to install.
    """
    spec = PLATFORMS[platform]
    candidates = [os.environ[spec.env]] if os.environ.get(spec.env) else list(spec.compilers)
    for name in candidates:
        path = shutil.which(name)
        if path:
            return path
    raise CompilerMissing(
        f"no C compiler for {platform} found (tried {', '.join(candidates)}): install "
        f"{spec.package} (Debian/Ubuntu: apt-get install {spec.package}) or set {spec.env}")


def available_platforms(platforms=DEFAULT_PLATFORMS) -> tuple:
    """The platforms of ``platforms`` whose compiler is on this machine."""
    found = []
    for name in platforms:
        try:
            find_compiler(name)
        except CompilerMissing:
            continue
        found.append(name)
    return tuple(found)


def resolve_platforms(requested=None) -> tuple:
    """(platforms to build, default platforms left out because their compiler is missing).

    ``requested`` None: :data:`DEFAULT_PLATFORMS`, Linux always, the others when their compiler
    is installed. Otherwise every platform of ``requested`` (names or ``"a,b"``), each needing
    its compiler.

    Raises
    ------
    CompilerMissing
        A requested platform (or Linux, by default) has no compiler: one line naming the
        package.
    ValueError
        An unknown platform name.
    """
    if requested is None:
        find_compiler("linux64")
        found = available_platforms(DEFAULT_PLATFORMS)
        return found, tuple(p for p in DEFAULT_PLATFORMS if p not in found)
    names = parse_platforms(requested) if isinstance(requested, str) else tuple(requested)
    parse_platforms(",".join(names))
    for name in names:
        find_compiler(name)
    return names, ()


def binary_folder(platform: str, fmi_version: str = "2.0") -> str:
    """The folder under ``binaries/`` of ``platform`` in an FMU of ``fmi_version``."""
    spec = PLATFORMS[platform]
    return spec.fmi3_folder if fmi_version.startswith("3") else spec.name


def fmi_function_names(fmi_version: str = "2.0") -> frozenset:
    """Every function the FMI standard's header of ``fmi_version`` declares for export (read
    from fmpy's copy of the Modelica Association's ``fmi2Functions.h`` / ``fmi3Functions.h``)."""
    from .native import fmi_header_dir
    major = fmi_version[0]
    text = (fmi_header_dir() / f"fmi{major}Functions.h").read_text(encoding="utf-8")
    return frozenset(re.findall(rf"^\s*FMI{major}_Export\s+fmi{major}\w+TYPE\s+(fmi{major}\w+);",
                                text, re.MULTILINE))


def _objdump() -> str:
    compiler = find_compiler("win64")
    for name in (compiler[:-3] + "objdump" if compiler.endswith("gcc") else "",
                 "x86_64-w64-mingw32-objdump", "objdump"):
        path = name and shutil.which(name)
        if path:
            return path
    raise CompilerMissing("no x86_64-w64-mingw32-objdump found: install binutils-mingw-w64-x86-64")


def dll_imports_exports(dll) -> tuple:
    """(imported DLL names, exported symbol names) of the Windows DLL ``dll``, read from its
    PE import and export tables with mingw-w64's ``objdump -p``."""
    proc = subprocess.run([_objdump(), "-p", str(dll)], capture_output=True, text=True,
                          check=False)
    if proc.returncode != 0:
        detail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"{Path(dll).name} is not a readable Windows DLL ({detail})")
    text = proc.stdout
    imports = re.findall(r"^\s*DLL Name:\s*(\S+)", text, re.MULTILINE)
    exports = []
    table = text.split("[Ordinal/Name Pointer] Table", 1)
    if len(table) == 2:
        for line in table[1].splitlines()[1:]:
            match = re.match(r"^\s*\[\s*\d+\]\s+(\S+)\s*$", line)
            if not match:
                break
            exports.append(match.group(1))
    return imports, exports


def check_windows_dll(dll, fmi_version: str = "2.0") -> None:
    """Refuse a DLL that a Windows host could not load on its own or that exports more or less
    than the FMI API of ``fmi_version``.

    Raises
    ------
    RuntimeError
        Naming the foreign imports, the missing FMI functions or the extra exports.
    """
    imports, exports = dll_imports_exports(dll)
    foreign = [d for d in imports if d.lower() not in WINDOWS_SYSTEM_DLLS
               and not d.lower().startswith("api-ms-win-crt-")]
    expected = fmi_function_names(fmi_version)
    missing, extra = sorted(expected - set(exports)), sorted(set(exports) - expected)
    problems = []
    if foreign:
        problems.append(f"imports non-system DLLs {', '.join(foreign)}")
    if missing:
        problems.append(f"does not export {', '.join(missing)}")
    if extra:
        problems.append(f"exports more than the FMI {fmi_version} API: {', '.join(extra)}")
    if problems:
        raise RuntimeError(f"{Path(dll).name}: " + "; ".join(problems))
