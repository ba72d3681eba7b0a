"""Build tooling of the native (C) FMUs: compiling, packaging, ``wacrobot build --native``.

Nothing here goes inside an FMU; the C sources that do live in ``fmu_src/native/``.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
from pathlib import Path

__all__ = ["NATIVE_SRC", "CompilerMissing", "find_compiler", "compile_shared_library"]

NATIVE_SRC = Path(__file__).resolve().parents[2] / "fmu_src" / "native"

#: Flags of every native build: C99, optimised but IEEE-exact (no -ffast-math, no FMA
#: contraction), so that the C arithmetic rounds like Python's floats.
CFLAGS = ("-std=c99", "-O2", "-fPIC", "-ffp-contract=off", "-Wall", "-Wextra")


class CompilerMissing(RuntimeError):
    """No C compiler: the message says what to install."""


def find_compiler() -> str:
    """Path of the C compiler (``$CC``, else ``cc``/``gcc``/``clang`` on PATH).

    Raises
    ------
    CompilerMissing
        With one line naming what to install.
    """
    candidates = [os.environ["CC"]] if os.environ.get("CC") else ["cc", "gcc", "clang"]
    for name in candidates:
        path = shutil.which(name)
        if path:
            return path
    raise CompilerMissing(
        "no C compiler found (tried " + ", ".join(candidates) + "): the native FMUs need one; "
        "install gcc (Debian/Ubuntu: apt-get install gcc) or set CC")


def compile_shared_library(sources, out_file, include_dirs=(), defines=(), cache_dir=None):
    """Compile C ``sources`` into the shared library ``out_file`` (libc and libm only).

    With ``cache_dir``, the library is kept there under the SHA-256 of the sources, headers,
    flags and compiler, and copied to ``out_file`` when nothing changed (no recompilation).

    Returns
    -------
    Path of ``out_file``.

    Raises
    ------
    CompilerMissing
        If there is no compiler.
    RuntimeError
        If compilation fails (the compiler's message included).
    """
    compiler = find_compiler()
    sources = [Path(s) for s in sources]
    out_file = Path(out_file)
    args = list(CFLAGS) + [f"-I{d}" for d in include_dirs] + [f"-D{d}" for d in defines]
    cached = None
    if cache_dir is not None:
        digest = hashlib.sha256()
        digest.update(compiler.encode())
        digest.update(" ".join(args).encode())
        headers = sorted({h for d in include_dirs for h in Path(d).glob("*.h")}
                         | {h for s in sources for h in s.parent.glob("*.h")})
        for path in sources + headers:
            digest.update(path.name.encode())
            digest.update(path.read_bytes())
        cached = Path(cache_dir) / digest.hexdigest()[:24] / out_file.name
        if cached.is_file():
            out_file.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(cached, out_file)
            return out_file
    out_file.parent.mkdir(parents=True, exist_ok=True)
    cmd = [compiler, *args, "-shared", "-o", str(out_file), *map(str, sources), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"compiling {out_file.name} failed: {' '.join(cmd)}\n{proc.stderr}")
    if cached is not None:
        cached.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(out_file, cached)
    return out_file
