"""The master's stepping loop in C: the same calls as the Python loop, without Python per step.

Driven from Python, a step of two FMUs costs six ctypes calls (about 0.5 us each), three
buffer copies and the bookkeeping: 4-7 us, where a plain C host needs about 1 us
(``tests/c_host``). ``step_loop.c`` runs a block of steps of :meth:`Master.step_all` in C: per
step the same copies and FMI calls in the same order, the same finiteness test, the same buffer
copy into the block history, so the rows are bit-identical (a test runs every paper scenario
both ways). It returns to Python after every block (progress, the sink, Ctrl-C stay as they
are) and at the first call that does not return fmi2OK or the first non-finite output; the
master then reports it as its own loop does (a warning is noted and the step finished in
Python). FMI 2.0 and FMI 3.0 instances alike (a unit says which signatures its functions have);
an FMI 3.0 step that sets terminateSimulation stops the loop after that step.

The library is compiled on first use with the C compiler (``$CC``, ``cc``, ``gcc`` or
``clang``) into the cache folder (``$WACROBOT_CACHE``, else ``~/.cache/wacrobot``), named by the
hash of its source and compiler, and loaded once per process. Without a compiler, on a platform
other than Linux/macOS, or with ``WACROBOT_PYTHON_LOOP=1`` in the environment, the master keeps
its Python loop: the same results, slower.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

__all__ = ["available", "load_library", "build_library", "Unit", "CALL_NAMES", "DISABLE_VARIABLE"]

SOURCE = Path(__file__).with_name("step_loop.c")
#: Set to 1 to run the Python loop (the reference the C loop is tested against).
DISABLE_VARIABLE = "WACROBOT_PYTHON_LOOP"
#: ``where[2]`` of a stop -> the FMI call (4: a non-finite output after fmi2GetReal; 5: an FMI
#: 3.0 step that asked to terminate); the FMI 2.0 names (an FMI 3.0 unit's are its binding's).
CALL_NAMES = {1: "fmi2SetReal", 2: "fmi2DoStep", 3: "fmi2GetReal", 4: "non-finite",
              5: "terminateSimulation"}

_c_long_p = ctypes.POINTER(ctypes.c_long)


class Unit(ctypes.Structure):
    """One FMU instance as ``step_loop.c`` sees it (offsets into the value buffer)."""

    _fields_ = [("component", ctypes.c_void_p),
                ("set_real", ctypes.c_void_p), ("do_step", ctypes.c_void_p),
                ("get_real", ctypes.c_void_p),
                ("in_vr", ctypes.c_void_p), ("n_in", ctypes.c_long), ("in_offset", ctypes.c_long),
                ("out_vr", ctypes.c_void_p), ("n_out", ctypes.c_long),
                ("out_offset", ctypes.c_long),
                ("connections", ctypes.c_void_p), ("n_connections", ctypes.c_long),
                ("externals", ctypes.c_void_p), ("n_externals", ctypes.c_long),
                ("ext_block", ctypes.c_void_p), ("ext_columns", ctypes.c_long),
                ("fmi_version", ctypes.c_long)]


_library = None
_tried = False


def _cache_dir() -> Path:
    root = os.environ.get("WACROBOT_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"),
        "wacrobot")
    return Path(root)


def _compiler():
    for name in filter(None, (os.environ.get("CC"), "cc", "gcc", "clang")):
        path = shutil.which(name)
        if path:
            return path
    return None


def _build() -> Path | None:
    """The compiled library in the cache folder (compiled now if it is not there), or None."""
    return build_library(SOURCE, "step_loop")


def build_library(source: Path, stem: str) -> Path | None:
    """``source`` (one C file) compiled into a shared library in the cache folder, named by
    ``stem`` and the hash of the source and the compiler (compiled now if it is not there), or
    None without a compiler or if it does not compile."""
    cc = _compiler()
    if cc is None:
        return None
    code = Path(source).read_bytes()
    flags = ["-O2", "-std=c99", "-fPIC", "-shared", "-ffp-contract=off"]
    digest = hashlib.sha256(code + cc.encode() + " ".join(flags).encode()).hexdigest()[:16]
    target = _cache_dir() / f"{stem}-{digest}.so"
    if target.is_file():
        return target
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        # Compiled aside and renamed: concurrent workers never load a half-written library.
        from ..run_output import ScratchFolder

        with ScratchFolder(target) as tmp:     # one a killed build left goes with the next
            built = tmp / target.name
            subprocess.run([cc, *flags, str(source), "-o", str(built), "-lm"], check=True,
                           capture_output=True, timeout=120)
            os.replace(built, target)
    except (OSError, subprocess.SubprocessError):
        return None
    return target


def load_library():
    """The loaded C loop (``ctypes.CDLL``), or None where the Python loop must be used."""
    global _library, _tried
    if not _tried:
        _tried = True
        if sys.platform.startswith(("linux", "darwin")):
            path = _build()
            if path is not None:
                try:
                    lib = ctypes.CDLL(str(path))
                    lib.wacrobot_step_loop.restype = ctypes.c_int
                    lib.wacrobot_step_loop.argtypes = [
                        ctypes.POINTER(Unit), ctypes.c_long, ctypes.c_int, ctypes.c_void_p,
                        ctypes.c_long, ctypes.c_void_p, ctypes.c_double, ctypes.c_double,
                        ctypes.c_long, ctypes.c_long, ctypes.c_void_p, _c_long_p]
                    _library = lib
                except OSError:
                    _library = None
    return _library


def available() -> bool:
    """Will the master step in C (compiler found or library cached, not disabled)?"""
    return os.environ.get(DISABLE_VARIABLE, "") not in ("1", "true", "yes") and \
        load_library() is not None
