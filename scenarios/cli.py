"""The ``wacrobot`` command.

Each subcommand lives in the module that does its job; a module joins the CLI by defining
``register(subparsers)`` that adds its parser and sets ``func`` (called with the parsed args,
returning the exit code). Modules are imported lazily so that ``wacrobot build`` does not pay
for matplotlib.
"""
from __future__ import annotations

import argparse
import importlib
import sys
import time

#: When the command started: ``wacrobot run`` reports the time the user waited from here.
STARTED = time.perf_counter()

#: Modules that contribute subcommands, in the order ``--help`` lists them.
COMMAND_MODULES = (
    "scenarios.packaging.build",
    "scenarios.verification.cli",
    "scenarios.runner",
    "scenarios.modes",
    "scenarios.manifold",
    "scenarios.interop.ssp",
    "scenarios.interop.cosim_check",
    "scenarios.packaging.closed_loop",
    "scenarios.stability",
    "scenarios.sweep.cli",
)


def package_version() -> str:
    """The installed distribution's version (``pyproject.toml``), or a note if not installed."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("wacrobot")
    except PackageNotFoundError:
        return "unknown (not installed; run python -m pip install -e .)"


class OneLineErrorParser(argparse.ArgumentParser):
    """argparse, but a usage mistake is one line on stderr (exit 2), not the usage block.

    Every subcommand's parser is of this class too (``add_subparsers`` uses the parent's).
    """

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def non_negative_number(text) -> float:
    """argparse type: a finite number >= 0 (a tolerance); else a one-line usage error."""
    import math

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value >= 0.0):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The parser with every command of :data:`COMMAND_MODULES`.

    Raises
    ------
    scenarios.packaging.PackagingError
        A command module is missing or has no ``register``: a broken installation, never
        skipped (a silently missing command would hide it).
    """
    from scenarios.packaging import PackagingError

    parser = OneLineErrorParser(
        prog="wacrobot",
        description="WAcrobot FMI co-simulation: build the FMUs, verify the plant, run scenarios.")
    parser.add_argument("--version", action="version",
                        version=f"%(prog)s {package_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:      # the module exists; something it imports is missing
                raise
            raise PackagingError(f"command module {name} is missing: the installation is "
                                 "incomplete") from None
        if not callable(getattr(module, "register", None)):
            raise PackagingError(f"command module {name} defines no register(subparsers)")
        module.register(sub)
    return parser


def main(argv=None) -> int:
    from scenarios.packaging import PackagingError

    try:
        parser = build_parser()
        args = parser.parse_args(argv)
    except PackagingError as exc:
        print(f"wacrobot: packaging error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        # Ctrl-C while the command modules (numpy, scipy, matplotlib ...) are still loading.
        print("wacrobot: interrupted", file=sys.stderr)
        return 130
    args.started = STARTED if argv is None else time.perf_counter()
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        # Ctrl-C outside a run's own handling (while loading, building, plotting).
        print(f"wacrobot {args.command}: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:
        # A file-system problem the command did not foresee: still one line, not a traceback.
        where = f" {exc.filename}" if getattr(exc, "filename", None) else ""
        print(f"wacrobot {args.command}: error:{where}: {exc.strerror or exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
