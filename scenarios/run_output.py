"""The life cycle of a run's output folder: nothing stale, nothing mixed, nothing outside --out.

Guarantees (docs/scenarios.md, "What is on disk"):

* **One run per output folder.** :class:`OutputLock` holds an exclusive ``flock`` on
  ``OUT/.wacrobot.lock`` for the whole command; a second command into the same folder is
  refused at once with the other run's process id. The kernel drops the lock when the process
  ends, however it ends, so a crash leaves no stale lock.
* **Each scenario folder is replaced whole.** A scenario writes into a fresh staging folder
  ``OUT/.NAME.partial-PID`` (:class:`StagedFolder`); when the run ends, ok, failed or
  interrupted, the staging folder replaces ``OUT/NAME`` by two renames. A reader sees the
  previous complete folder or the new complete one, never a mix, and no figure of an earlier
  run survives beside newer data. A run killed outright (SIGKILL, power loss) leaves the old
  folder untouched and a ``.NAME.partial-PID`` folder that the next run into OUT removes.
* **Nothing outside OUT.** Scenario names are one path component of safe characters
  (:func:`check_name`, also applied when a scenario file is read) and every path a run writes
  is resolved and proven to be inside OUT (:func:`inside`).
* **Ctrl-C stops cleanly.** :class:`InterruptFlag` turns SIGINT into a flag checked between
  blocks of steps (never an exception inside an FMU call, which pythonfmu would turn into
  fmi2Fatal); the current scenario ends as ``interrupted`` with the rows it has, no later
  scenario starts, and the command exits with 130.
"""
from __future__ import annotations

import os
import re
import shutil
import signal
from pathlib import Path

__all__ = ["OutputError", "OutputLock", "StagedFolder", "InterruptFlag", "check_name", "inside",
           "prepare_output_folder", "write_text_atomic", "NAME_PATTERN", "EXIT_INTERRUPTED"]

#: Exit code of a command stopped by Ctrl-C (128 + SIGINT, the shell's convention).
EXIT_INTERRUPTED = 130
#: A scenario name: one path component of letters, digits, '.', '_' and '-', starting with a
#: letter or digit (so never '.', '..' or a hidden file), at most 64 characters.
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
LOCK_NAME = ".wacrobot.lock"


class OutputError(Exception):
    """The output folder cannot be used (the message is one line for the user)."""


def check_name(name: str) -> str:
    """Return ``name`` if it is a safe scenario folder name, else raise ValueError saying why."""
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name):
        raise ValueError(
            f"{name!r} is not a valid scenario name: use 1-64 letters, digits, '.', '_' or '-', "
            "starting with a letter or digit (the name is the folder the results go to)")
    return name


def inside(root, path) -> Path:
    """``path`` resolved, after proving it lies inside ``root`` (else :class:`OutputError`)."""
    root_r, path_r = Path(root).resolve(), Path(path).resolve()
    if path_r != root_r and root_r not in path_r.parents:
        raise OutputError(f"refusing to write {path_r}: it is outside the output folder {root_r}")
    return path_r


def prepare_output_folder(out) -> Path:
    """Create ``out`` (and parents) and prove it is a writable folder; return it resolved."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputError(f"output folder {out}: a file of that name (or a file in its path) "
                          "exists") from None
    except NotADirectoryError:
        raise OutputError(f"output folder {out}: a part of its path is a file, not a "
                          "folder") from None
    except OSError as exc:
        raise OutputError(f"output folder {out} cannot be created: {exc.strerror}") from None
    if not out.is_dir():
        raise OutputError(f"output folder {out} is not a folder")
    probe = out / f".wacrobot-write-test-{os.getpid()}"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise OutputError(f"output folder {out} is not writable: {exc.strerror}") from None
    return out.resolve()


def write_text_atomic(path, text: str):
    """Write ``text`` to ``path`` through a temporary file and a rename (never half a file)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


class OutputLock:
    """Exclusive use of an output folder for one command (``with OutputLock(out): ...``).

    Raises
    ------
    OutputError
        When another process holds the folder; the message names its process id.
    """

    def __init__(self, out):
        self.out = Path(out)
        self.path = self.out / LOCK_NAME
        self._fd = None

    def __enter__(self):
        try:
            import fcntl
        except ImportError:   # pragma: no cover - Windows: no advisory locks; documented
            return self
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            try:
                holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "unknown"
            finally:
                os.close(fd)
            raise OutputError(f"output folder {self.out} is in use by another wacrobot run "
                              f"(pid {holder}); wait for it or give another --out") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        self._fd = fd
        _remove_leftovers(self.out)
        return self

    def __exit__(self, *exc):
        if self._fd is not None:
            os.close(self._fd)   # releases the flock; the file stays (removing it would race)
            self._fd = None
        return False


def _remove_leftovers(out: Path):
    """Staging folders of runs that were killed outright (we hold the lock: none is live)."""
    for leftover in out.glob(".*.partial-*"):
        if leftover.is_dir():
            shutil.rmtree(leftover, ignore_errors=True)
    for leftover in out.glob(".*.old-*"):
        if leftover.is_dir():
            shutil.rmtree(leftover, ignore_errors=True)


class StagedFolder:
    """A scenario's results folder, written aside and swapped in whole by :meth:`commit`.

    Parameters
    ----------
    out : path-like
        The (prepared, locked) output folder.
    name : str
        The scenario name (checked with :func:`check_name`).
    """

    def __init__(self, out, name):
        self.out = Path(out)
        check_name(name)
        self.final = inside(self.out, self.out / name)
        self.path = inside(self.out, self.out / f".{name}.partial-{os.getpid()}")
        if self.path.exists():
            shutil.rmtree(self.path)
        self.path.mkdir(parents=True)

    def file(self, name) -> Path:
        """Path of a file of this scenario (inside the staging folder)."""
        return inside(self.path, self.path / name)

    def commit(self) -> Path:
        """Replace the scenario folder by the staged one; return the final path."""
        old = None
        if self.final.exists() or self.final.is_symlink():
            old = self.final.with_name(f".{self.final.name}.old-{os.getpid()}")
            if old.exists():
                shutil.rmtree(old)
            os.replace(self.final, old)
        os.replace(self.path, self.final)
        if old is not None:
            if old.is_dir() and not old.is_symlink():
                shutil.rmtree(old, ignore_errors=True)
            else:
                old.unlink()
        return self.final

    def final_path(self, staged_path) -> Path:
        """Where ``staged_path`` (a file in the staging folder) is after :meth:`commit`."""
        return self.final / Path(staged_path).relative_to(self.path)


class InterruptFlag:
    """Turn SIGINT into a flag for the duration of a ``with`` block (main thread only).

    A second Ctrl-C while the flag is set restores Python's default behaviour for the rest of
    the block, so an impatient user can still force a KeyboardInterrupt.
    """

    def __init__(self):
        self.requested = False
        self._previous = None

    def _handler(self, signum, frame):
        if self.requested:
            signal.signal(signal.SIGINT, signal.default_int_handler)
        self.requested = True

    def __enter__(self):
        try:
            self._previous = signal.signal(signal.SIGINT, self._handler)
        except ValueError:   # not the main thread: leave the default handler
            self._previous = None
        return self

    def __exit__(self, *exc):
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
        return False
