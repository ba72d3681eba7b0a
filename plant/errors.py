"""The roots of the project's exceptions and warnings.

Every exception the project raises on purpose derives from :class:`WAcrobotError`, so a caller
catches all of them with one ``except WAcrobotError``; each also keeps the built-in base it
had (``ValueError`` for bad input, ``RuntimeError`` for a failed run or build, ...), so an
``except ValueError`` written before still works. Every warning derives from
:class:`WAcrobotWarning`. The module lives in ``plant`` because every other package (and every
FMU, which bundles ``plant``) already imports it; a test walks all packages and fails on an
exception class outside this tree.
"""
from __future__ import annotations

__all__ = ["WAcrobotError", "WAcrobotWarning", "InputFileError"]


class WAcrobotError(Exception):
    """Root of every exception the wacrobot project raises on purpose."""


class WAcrobotWarning(UserWarning):
    """Root of every warning the wacrobot project issues."""


class InputFileError(WAcrobotError, ValueError):
    """An invalid input file: the message names the kind of file, the file, the key, the reason.

    The shape that scenario and sweep files share (:class:`scenarios.spec.ScenarioError`,
    :class:`scenarios.sweep.spec.SweepError`): ``"<kind> <source>: key '<key>': <reason>"``, or
    ``"<kind> <source>: file: <reason>"`` when no key is at fault, ``"<kind> <source>: option
    --<name>: <reason>"`` when a command-line option overrode the key.

    Parameters
    ----------
    source : str or path
        The file (or ``<dict>`` / ``<string>`` for in-memory input).
    key : str or None
        The dotted key at fault; None for the file as a whole; a command-line option
        (``--stop-time``) when the value at fault came from it, not from the file.
    reason : str
        What is wrong, one line.
    """

    #: First word of the message; each subclass names its kind of file.
    kind = "input"

    def __init__(self, source, key, reason):
        self.source, self.key, self.reason = str(source), key, reason
        where = ((f"option {key}" if key.startswith("--") else f"key '{key}'") if key
                 else "file")
        super().__init__(f"{self.kind} {self.source}: {where}: {reason}")

    def __reduce__(self):
        # Rebuilt from the three parts (the default would call cls(message) and fail), so the
        # error crosses process boundaries (sweep workers) intact.
        return type(self), (self.source, self.key, self.reason)
