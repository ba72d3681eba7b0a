"""Build tooling: turns ``fmu_src`` into FMUs and keeps the generated docs tables current.

Nothing here goes inside an FMU; what an FMU contains lives in ``fmu_src``.
"""

__all__ = ["PackagingError"]


class PackagingError(RuntimeError):
    """A file the installation must contain is missing (a slave script, a command module).

    Never a user's mistake and never skipped: a broken installation fails loudly, naming the
    missing piece.
    """
