"""FMU log capture for our fmpy hosts, without fmpy's process-wide logger proxy.

Why not ``fmpy.logging.addLoggerProxy``: its native proxy keeps ONE global pointer to the last
Python logger registered with it. Once that logger is garbage-collected (a finished run, or
``fmpy.simulate_fmu(logger=...)`` returning), every later FMU that logs through the proxy calls
freed memory. We measured exactly that: random segfaults in a test session that ran the master
after other fmpy hosts. pythonfmu hands each message over as a complete format string with no
arguments, so no native formatting is needed: our callback reads the text directly.

The callbacks structures are kept alive for the life of the process (a few hundred bytes each):
an instance leaked after fmi2Fatal (FMI forbids calling into it, even to free it) may still
hold a pointer to its logger.
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["LogRecord", "FmuLog", "STATUS_LABELS"]

STATUS_LABELS = ("ok", "warning", "discard", "error", "fatal", "pending")

_KEEP_ALIVE: list = []


@dataclass(frozen=True)
class LogRecord:
    """A message an FMU sent to the logger callback (or a host wrote about it)."""

    instance: str
    status: str
    category: str
    message: str

    def __str__(self):
        return f"[{self.instance}] {self.status} ({self.category}): {self.message}"


def _text(value) -> str:
    if value is None:
        return ""
    return value.decode("utf-8", "replace") if isinstance(value, bytes) else str(value)


class FmuLog:
    """Collects the log messages of the FMU instances it is given to.

    Parameters
    ----------
    echo : file or None
        Where to print messages with status >= warning as they arrive (None: only collect).

    Attributes
    ----------
    records : list of LogRecord
    callbacks : fmpy.fmi2.fmi2CallbackFunctions
        Pass to ``FMU2Slave.instantiate(callbacks=..., loggingOn=True)``.
    """

    def __init__(self, echo=None):
        from fmpy import calloc, free
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )

        self.records: list = []
        self.echo = echo
        #: A ctypes integer counting the records, for the master's C loop (None: not counted).
        self.counter = None
        #: Another FmuLog that receives this one's messages (an instance kept between runs
        #: logs through the callbacks it was created with, into the current run's log).
        self.forward = None
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        _KEEP_ALIVE.append(callbacks)
        self.callbacks = callbacks

    def fmi3_callback(self, instance: str):
        """An ``fmi3LogMessageCallback`` that records into this log as ``instance`` (FMI 3.0's
        logger has no instance-name argument). Pass it as ``logMessage`` at instantiation."""
        from fmpy.fmi3 import fmi3LogMessageCallback

        def log(env, status, category, message):
            self._record(instance, status, category, _text(message))

        callback = fmi3LogMessageCallback(log)
        _KEEP_ALIVE.append(callback)
        return callback

    def _log(self, env, instance_name, status, category, message):
        # FMI 2.0 messages are format strings: a literal '%' arrives as '%%'.
        self._record(_text(instance_name), status, category, _text(message).replace("%%", "%"))

    def _record(self, instance, status, category, text):
        label = STATUS_LABELS[status] if 0 <= status < len(STATUS_LABELS) else str(status)
        record = LogRecord(instance, label, _text(category), text)
        log = self.forward or self
        log.records.append(record)
        if log.counter is not None:
            log.counter.value += 1
        if log.echo is not None and status >= 1:
            print(f"[{label.upper()}] {record.instance}: {text}", file=self.echo)

    def note(self, instance: str, message: str, status: str = "ok"):
        """Record a message of the host itself about ``instance``."""
        self.records.append(LogRecord(instance, status, "host", message))

    @property
    def messages(self) -> list:
        """(STATUS, message) pairs in arrival order."""
        return [(r.status.upper(), r.message) for r in self.records]

    def for_instance(self, instance: str, since: int = 0) -> list:
        return [r for r in self.records[since:] if r.instance == instance]

    def errors(self) -> list:
        """Messages with status warning or worse."""
        return [r.message for r in self.records if r.status not in ("ok", "pending")]

    def text(self) -> str:
        return "\n".join(f"[{r.status.upper()}] {r.message}" for r in self.records)
