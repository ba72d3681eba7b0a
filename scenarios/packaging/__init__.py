"""Build tooling: turns ``fmu_src`` into FMUs and keeps the generated docs tables current.

Nothing here goes inside an FMU; what an FMU contains lives in ``fmu_src``.
"""

from pathlib import Path
from plant.errors import WAcrobotError

__all__ = ["PackagingError", "stale_fmus"]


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
