"""Build tooling: turns ``fmu_src`` into FMUs and keeps the generated docs tables current.

Nothing here goes inside an FMU; what an FMU contains lives in ``fmu_src``.
"""

from pathlib import Path

from plant.errors import WAcrobotError

__all__ = ["PackagingError", "stale_fmus", "check_rebuildable"]


class PackagingError(WAcrobotError, RuntimeError):
    """A file the installation must contain is missing (a slave script, a command module).

    Never a user's mistake and never skipped: a broken installation fails loudly, naming the
    missing piece.
    """


def stale_fmus(fmu_dir, names, newest_source_mtime: float) -> list:
    """The FMUs among ``names`` that ``fmu_dir`` lacks or that are older than their sources.

    The one staleness rule of ``ensure_fmus`` (pythonfmu) and ``ensure_native_fmus``: an FMU is
    rebuilt when its file is missing or its modification time precedes the newest source file.
    """
    fmu_dir = Path(fmu_dir)
    return [n for n in names if not (fmu_dir / f"{n}.fmu").is_file()
            or (fmu_dir / f"{n}.fmu").stat().st_mtime < newest_source_mtime]


#: What proves an FMU is one a wacrobot build made (and so may be replaced by a fresh build):
#: the pythonfmu build bundles its source fingerprint, the native build names itself as the
#: modelDescription's generationTool.
PYTHONFMU_PROOF = "resources/wacrobot_fingerprint.json"
NATIVE_TOOL_PREFIX = "wacrobot native build"


def built_by(path) -> str | None:
    """``"pythonfmu"`` or ``"native"`` if ``path`` is an FMU a wacrobot build made, else None."""
    import re
    import zipfile

    try:
        with zipfile.ZipFile(path) as archive:
            names = set(archive.namelist())
            if PYTHONFMU_PROOF in names:
                return "pythonfmu"
            if "modelDescription.xml" in names:
                head = archive.open("modelDescription.xml").read(4096).decode("utf-8", "replace")
                tool = re.search(r'generationTool="([^"]*)"', head)
                if tool and tool.group(1).startswith(NATIVE_TOOL_PREFIX):
                    return "native"
    except (OSError, zipfile.BadZipFile, KeyError, ValueError):
        return None
    return None


def check_rebuildable(fmu_dir, stale, kind):
    """Refuse to rebuild over an FMU of ``stale`` that a wacrobot ``kind`` build did not make.

    ``ensure_fmus`` rebuilds an FMU older than the sources; in a ``--fmu-dir`` of the user's
    (their own FMUs, native ones given to a pythonfmu run) that silently replaced them.

    Raises
    ------
    scenarios.run_output.OutputError
        Naming the FMU and what to do; nothing is replaced.
    """
    from scenarios.run_output import OutputError

    for name in stale:
        path = Path(fmu_dir) / f"{name}.fmu"
        if not path.exists():
            continue
        found = built_by(path)
        if found != kind:
            what = ("a native wacrobot build (add --native to run it)" if found == "native"
                    else "a pythonfmu wacrobot build (drop --native to run it)"
                    if found == "pythonfmu" else "not an FMU a wacrobot build made")
            raise OutputError(f"{path} is older than the wacrobot sources and is {what}: it is "
                              f"not replaced by a fresh {kind} build; give another --fmu-dir, "
                              "or move it away to have it rebuilt")
