"""Release pythonfmu's interpreter handle before process exit, so the host does not abort there.

Why this exists: pythonfmu 0.7's binary keeps a global ``std::shared_ptr<PyState>`` and clears it
again from an ``__attribute__((destructor))`` function (``finalizePythonInterpreter``). When a
Linux host exits with the FMU's library still mapped (every Python host: fmpy's ``dlclose`` does
not unload a C++ library with unique symbols), ``exit`` first runs the global's static destructor
(registered with ``__cxa_atexit``) and only then the library destructors (``_dl_fini``), so
``finalizePythonInterpreter`` releases a control block that is already freed. valgrind shows the
invalid read; glibc aborts with ``corrupted double-linked list`` when the freed chunk sits in an
unsorted bin, which depends on the heap's history: a host crash at exit, now and then.

The guard calls ``finalizePythonInterpreter`` itself from a Python ``atexit`` handler, which runs
in ``Py_FinalizeEx`` before C's exit handlers. The global is then empty when both destructors
run, and clearing an empty ``shared_ptr`` twice is harmless. Live instances keep their own copy
of the pointer, so nothing they use is freed. Only Python hosts started as a program (non-empty
``sys.orig_argv``) get the guard: there the host, not pythonfmu, owns the interpreter, and the
destructor order above is the one measured. Windows runs ``DllMain`` before the DLL's static
destructors, so the order is right there and nothing is done.
"""
from __future__ import annotations

import atexit
import ctypes
import os
import sys
from pathlib import Path

__all__ = ["guard_library_exit"]

#: Libraries whose handle release is already registered (one handler per binary file).
_GUARDED: set[str] = set()


def _release(binary: str) -> None:
    try:
        # RTLD_NOLOAD: only a library still mapped; never load one again during shutdown.
        library = ctypes.CDLL(binary, mode=os.RTLD_NOLOAD | os.RTLD_LAZY)
        library.finalizePythonInterpreter()
    except (OSError, AttributeError):
        pass   # unloaded already (then the destructors ran in the right order), or not pythonfmu


def guard_library_exit(resources: str | None, model_identifier: str) -> str | None:
    """Register the exit release for the binary of the FMU unpacked around ``resources``.

    Parameters
    ----------
    resources : str or None
        The instance's resources directory (pythonfmu's ``resources`` argument).
    model_identifier : str
        The FMU's model identifier (the binary's file name without extension).

    Returns
    -------
    str or None
        The guarded binary's path, or None where no guard applies (not Linux, not a Python
        program, no resources, or no such binary).
    """
    if not sys.platform.startswith("linux") or not getattr(sys, "orig_argv", None) \
            or not resources:
        return None
    binary = Path(resources).parent / "binaries" / "linux64" / f"{model_identifier}.so"
    if not binary.is_file():
        return None
    key = str(binary.resolve())
    if key not in _GUARDED:
        _GUARDED.add(key)
        atexit.register(_release, key)
    return key
