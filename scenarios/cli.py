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


#: ``--help`` of ``--mode`` and ``--lead``, the same in every command that takes them.
MODE_HELP = ("controller mode (default: the scenario's; quasi-static is the paper's law); "
             "dynamic tracks a planned motion with feed-forward torques")
LEAD_HELP = ("dynamic mode: pre-actuation time [s] before the earliest trajectory start, at "
             "most {most:g} time constants of the task's unstable zero (default: chosen by the "
             "planner from the zero dynamics)")


def add_mode_options(parser, modes=None) -> None:
    """Add ``--mode`` and ``--lead`` to a command's parser, as every command has them
    (checked by :func:`scenarios.dynamic.check_mode_and_lead`).

    Parameters
    ----------
    parser : argparse.ArgumentParser
    modes : sequence of str, optional
        The modes the command offers (default: every mode of
        :data:`controller.modes.MODE_VALUES`).
    """
    from controller.modes import MODE_VALUES
    from controller.planner import MAX_LEAD_TIME_CONSTANTS

    parser.add_argument("--mode", choices=tuple(MODE_VALUES if modes is None else modes),
                        default=None, help=MODE_HELP)
    parser.add_argument("--lead", type=float, default=None, metavar="SECONDS",
                        help=LEAD_HELP.format(most=MAX_LEAD_TIME_CONSTANTS))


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


#: ``wacrobot --debug COMMAND ...`` (or ``--debug`` anywhere before ``--``, or the environment
#: variable ``WACROBOT_DEBUG=1``): an unexpected error also prints its traceback.
DEBUG_FLAG = "--debug"
#: Exit code of an unexpected error (a bug): the failure is ours, not the input's.
EXIT_INTERNAL = 1


def _take_debug_flag(argv: list) -> bool:
    """Remove every ``--debug`` before a ``--`` from ``argv``; True if there was one."""
    import os

    end = argv.index("--") if "--" in argv else len(argv)
    found = DEBUG_FLAG in argv[:end]
    argv[:end] = [a for a in argv[:end] if a != DEBUG_FLAG]
    return found or os.environ.get("WACROBOT_DEBUG", "") not in ("", "0")


def _inputs(args) -> str:
    """The files the command was given (its existing path arguments), for an error line."""
    from pathlib import Path

    found = []
    for key, value in vars(args).items():
        if key in ("func", "command", "started") or value is None:
            continue
        for item in value if isinstance(value, (list, tuple)) else [value]:
            if isinstance(item, (str, Path)) and str(item) and Path(str(item)).exists() \
                    and str(item) not in found:
                found.append(str(item))
    if not found:
        return ""
    shown = ", ".join(found[:3]) + (f" and {len(found) - 3} more" if len(found) > 3 else "")
    return f" (input: {shown})"


def one_line(text, limit=300) -> str:
    """``text`` on one line (newlines folded), at most ``limit`` characters."""
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _unexpected(command, args, exc, debug) -> int:
    """An exception no command handled: one line naming the command and input, exit 1."""
    if debug:
        import traceback
        traceback.print_exception(exc)
    where = _inputs(args) if args is not None else ""
    hint = "" if debug else f"; {DEBUG_FLAG} shows the traceback"
    print(f"wacrobot {command}: unexpected error{where}: {type(exc).__name__}: "
          f"{one_line(exc)} (a bug in wacrobot, please report it{hint})", file=sys.stderr)
    return EXIT_INTERNAL


def main(argv=None) -> int:
    """Run ``wacrobot ARGV``; return the exit code.

    Whatever happens, the user sees at most one line on stderr for an error, never a traceback:
    a command's own refusals keep their exit code (2 for bad input); an OSError the command did
    not foresee is exit 2; any other exception that still escapes a command is one line naming
    the command, its input and the exception, exit 1 (``--debug`` adds the traceback);
    Ctrl-C is exit 130.
    """
    from scenarios.packaging import PackagingError

    from_command_line = argv is None
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = _take_debug_flag(argv)
    command, args = (argv[0] if argv else "wacrobot"), None
    try:
        parser = build_parser()
        parser.add_argument(DEBUG_FLAG, action="store_true",
                            help="on an unexpected error, also print its traceback (also "
                                 "accepted after the command; or set WACROBOT_DEBUG=1)")
        args = parser.parse_args(argv)
    except PackagingError as exc:
        print(f"wacrobot: packaging error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        # Ctrl-C while the command modules (numpy, scipy, matplotlib ...) are still loading.
        print("wacrobot: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:            # a broken installation: a dependency fails to import
        return _unexpected(command, None, exc, debug)
    args.started = STARTED if from_command_line else time.perf_counter()
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    command = args.command
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        # Ctrl-C outside a run's own handling (while loading, building, plotting).
        print(f"wacrobot {command}: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:
        # A file-system problem the command did not foresee: still one line, not a traceback.
        if debug:
            import traceback
            traceback.print_exception(exc)
        where = f" {exc.filename}" if getattr(exc, "filename", None) else ""
        print(f"wacrobot {command}: error:{where}: {one_line(exc.strerror or exc)}",
              file=sys.stderr)
        return 2
    except RecursionError as exc:
        return _unexpected(command, args, exc, debug)
    except MemoryError as exc:
        print(f"wacrobot {command}: out of memory{_inputs(args)}: {one_line(exc) or 'no detail'}",
              file=sys.stderr)
        return EXIT_INTERNAL
    except Exception as exc:
        return _unexpected(command, args, exc, debug)
    finally:
        if from_command_line:
            _skip_exit_collections()


def _skip_exit_collections():
    """Leave the objects the command made out of the interpreter's exit-time collections.

    CPython's finalisation runs full garbage collections over every object still alive; after
    a sweep (distributed, matplotlib) they took 0.2-0.3 s of a 6 s command (measured), for a
    process that is ending. ``gc.freeze`` moves them to the permanent generation: atexit
    handlers, ``__del__`` of what module teardown releases and the flushing of open files all
    still happen; only the search for unreachable cycles among them is skipped.
    """
    import gc

    gc.freeze()


if __name__ == "__main__":
    sys.exit(main())
