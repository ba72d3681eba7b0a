"""The life cycle of a run's output folder: nothing stale, nothing mixed, nothing outside --out.

Guarantees (docs/scenarios.md, "What is on disk"):

* **One command per output folder.** :class:`OutputLock` holds an exclusive ``flock`` on
  ``OUT/.wacrobot.lock`` for the whole command (``wacrobot run`` or ``wacrobot sweep``); a
  second command into the same folder is refused at once with the holder's command and process
  id. The kernel drops the lock when the process ends, however it ends, so a crash leaves no
  stale lock (a lock file naming a dead process is simply taken over).
* **Each scenario folder is replaced whole.** A scenario writes into a fresh staging folder
  ``OUT/.NAME.partial-PID`` (:class:`StagedFolder`); when the run ends, ok, failed or
  interrupted, the staging folder replaces ``OUT/NAME`` by two renames. A reader sees the
  previous complete folder or the new complete one, never a mix, and no figure of an earlier
  run survives beside newer data. A run killed outright (SIGKILL, power loss) leaves the old
  folder untouched and a ``.NAME.partial-PID`` folder that the next run into OUT removes.
* **Only a command's own earlier result is replaced** (:class:`FolderRules`, one rule for every
  command that writes a folder: ``run``, ``compare-modes``, ``sweep``, ``make-reference``,
  ``export-cross-check``). Each of them writes a marker file ``.wacrobot-folder`` naming itself
  into the folder it fills (``run`` also into each scenario folder, which it replaces whole). A
  name the command would write that already exists is replaced only when the marker proves it is
  that command's earlier result; a folder made by another command, or a file or folder the user
  put there (``OUT/Documents`` for a scenario named ``Documents``), is refused before anything is
  written, exit 2, nothing touched.
* **Nothing outside OUT.** Scenario names are one path component of safe characters
  (:func:`check_name`, also applied when a scenario file is read) and every path a run writes
  is resolved and proven to be inside OUT (:func:`inside`).
* **Ctrl-C stops cleanly.** :class:`InterruptFlag` turns SIGINT into a flag checked between
  blocks of steps (never an exception inside an FMU call, which pythonfmu would turn into
  fmi2Fatal); the current scenario ends as ``interrupted`` with the rows it has, no later
  scenario starts, and the command exits with 130.
"""
from __future__ import annotations

import itertools
import json
import os
import re
import shutil
import signal
from pathlib import Path

from plant.errors import WAcrobotError

__all__ = ["OutputError", "OutputLock", "StagedFolder", "StagedFiles", "InterruptFlag",
           "ScratchFolder", "scratch_folder", "remove_stale_beside",
           "check_name", "inside", "prepare_output_folder", "prepare_run_folder",
           "write_text_atomic", "run_result_marks", "NAME_PATTERN", "EXIT_INTERRUPTED",
           "SWEEP_STATE_FILE", "MARKER_NAME", "RESERVED_NAMES", "FolderRules", "folder_owner",
           "check_out_argument", "RUN_FILES", "file_owner", "check_output_file",
           "check_output_files", "FILE_MARK_KEY"]

#: Exit code of a command stopped by Ctrl-C (128 + SIGINT, the shell's convention).
EXIT_INTERRUPTED = 130
#: A scenario name: one path component of letters, digits, '_' and '-', starting with a letter
#: or digit (so never '.', '..' or a hidden file), at most 64 characters; a '.' only between two
#: digits ("theta-0.5"), so a name never looks like a file ("index.html", "summary.json").
NAME_PATTERN = re.compile(r"(?=.{1,64}$)[A-Za-z0-9](?:[A-Za-z0-9_-]|(?<=[0-9])\.(?=[0-9]))*")
LOCK_NAME = ".wacrobot.lock"
#: The state file that ``wacrobot sweep`` writes first in its folder (scenarios/sweep/output.py).
SWEEP_STATE_FILE = "sweep.json"
#: The marker that proves which command made a folder (see :class:`FolderRules`).
MARKER_NAME = ".wacrobot-folder"
#: The files ``wacrobot run`` writes beside its scenario folders.
RUN_FILES = ("summary.md", "summary.json", "index.html")
#: Names that are never a scenario folder: every file a command writes beside scenario folders,
#: and the device names Windows reserves in every folder (compared without case).
RESERVED_NAMES = frozenset(
    n.lower() for n in RUN_FILES + ("samples.csv", SWEEP_STATE_FILE, "CON", "PRN", "AUX", "NUL",
                                    "CONIN$", "CONOUT$")
    + tuple(f"{d}{i}" for d in ("COM", "LPT") for i in range(10)))


class OutputError(WAcrobotError):
    """The output folder cannot be used (the message is one line for the user)."""


def check_name(name: str) -> str:
    """Return ``name`` if it is a safe scenario folder name, else raise ValueError saying why."""
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name):
        raise ValueError(
            f"{name!r} is not a valid scenario name: use 1-64 letters, digits, '_' or '-' (a '.' "
            "only between digits), starting with a letter or digit (the name is the folder the "
            "results go to)")
    if name.lower() in RESERVED_NAMES:
        raise ValueError(f"{name!r} is not a valid scenario name: it is reserved (a result file "
                         "or a Windows device name); choose another")
    return name


def check_out_argument(out, option="--out") -> Path:
    """``out`` as a path, refusing an empty one (``--out ''`` is not "the current folder")."""
    if out is None or not str(out).strip():
        raise OutputError(f"{option} {str(out)!r}: an empty name is not a folder; give a folder "
                          "(for the current folder, '.')")
    return Path(out)


def folder_owner(folder):
    """The command whose marker ``folder`` holds (``"wacrobot run"`` ...), else None.

    A folder a sweep made before markers existed is recognised by its ``sweep.json``.
    """
    folder = Path(folder)
    marker = folder / MARKER_NAME
    if marker.is_file() and not marker.is_symlink():
        try:
            data = json.loads(marker.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            data = None
        if isinstance(data, dict) and isinstance(data.get("command"), str):
            return data["command"]
        return "an unreadable marker"
    if (folder / SWEEP_STATE_FILE).is_file():
        return "wacrobot sweep"
    return None


def _lexists(path: Path) -> bool:
    return os.path.lexists(path)


class FolderRules:
    """What a command may replace in its output folder: only its own earlier result.

    One rule for every command that writes a folder. The command names the files it writes
    in the folder (``names``) and the sub-folders it replaces whole (``folders``):

    * a folder whose marker names another command is refused;
    * a folder without a marker is used only if none of ``names`` exists in it (it is then
      adopted: the marker is written); an existing name there is the user's, never replaced;
    * each of ``folders`` that exists must be a real folder holding this command's marker.

    Refusals are :class:`OutputError` (exit 2) raised before anything is written.

    Parameters
    ----------
    command : str
        ``"wacrobot run"``, ``"wacrobot sweep"`` ...: what the marker says.
    names : iterable of str
        Files (or anything) the command writes directly in the folder.
    folders : iterable of str
        Sub-folders the command replaces whole (each carries its own marker).
    """

    def __init__(self, command, names=(), folders=()):
        self.command = command
        self.names = tuple(names)
        self.folders = tuple(folders)

    def check(self, folder):
        """Raise :class:`OutputError` if the command may not write ``folder`` (reads only)."""
        folder = Path(folder)
        if not _lexists(folder):
            return
        if not folder.is_dir():
            raise OutputError(f"output folder {folder}: a file of that name exists")
        owner = folder_owner(folder)
        if owner is not None and owner != self.command:
            raise OutputError(f"output folder {folder} holds the results of {owner} "
                              f"({MARKER_NAME}), not of {self.command}: nothing replaced; give "
                              "another --out")
        if owner is None:
            present = [n for n in self.names if _lexists(folder / n)]
            if present:
                raise OutputError(f"{folder / present[0]} exists and was not written by "
                                  f"{self.command} (no {MARKER_NAME} in {folder}): nothing "
                                  "replaced; move it away or give another --out")
        for name in self.folders:
            check_own_folder(folder / name, self.command)

    def mark(self, folder):
        """Write the marker into ``folder`` (once the lock is held and :meth:`check` passed)."""
        if folder_owner(folder) != self.command or not (Path(folder) / MARKER_NAME).is_file():
            write_marker(folder, self.command)


def write_marker(folder, command):
    """Write ``folder/.wacrobot-folder`` naming ``command`` (atomically)."""
    write_text_atomic(Path(folder) / MARKER_NAME,
                      json.dumps({"command": command, "format": 1}) + "\n")


def check_own_folder(path, command):
    """Refuse (:class:`OutputError`) unless ``path`` is absent or a real folder whose marker
    names ``command``: only then may ``command`` replace it whole."""
    path = Path(path)
    if not _lexists(path):
        return
    if path.is_symlink() or not path.is_dir():
        raise OutputError(f"{path} exists and is not a folder {command} wrote: nothing "
                          "replaced; move it away or choose another name or --out")
    owner = folder_owner(path)
    if owner != command:
        why = f"no {MARKER_NAME}" if owner is None else f"it holds results of {owner}"
        raise OutputError(f"{path} exists and is not an earlier result of {command} ({why}): "
                          "nothing replaced; move it away or choose another name or --out")


#: The key of the mark a command writes into a JSON result file (``"written_by"``).
FILE_MARK_KEY = "written_by"
#: How each kind of single result file names the command that wrote it: the JSON key above,
#: the JUnit root's ``name``, an XML root's ``generationTool`` (an FMU's modelDescription.xml,
#: an SSP's SystemStructure.ssd), a PNG's ``Software`` text.
_MARK_PATTERNS = (re.compile(r'"written_by"\s*:\s*"(wacrobot [a-z][a-z-]*)'),
                  re.compile(r'<testsuites\b[^>]*\bname="(wacrobot [a-z][a-z-]*)"'),
                  re.compile(r'\bgenerationTool="(wacrobot [a-z][a-z-]*)'))
_HEAD = 8192


def file_owner(path) -> str | None:
    """The wacrobot command that wrote the single result file ``path``, from the mark it
    carries, else None (a user's file, or no file).

    A wacrobot build's FMU counts as ``"wacrobot build"`` (pythonfmu: its fingerprint
    resource; native: its ``generationTool``); a closed-loop FMU as ``"wacrobot
    export-closed-loop"``; an SSP archive by its ssd's ``generationTool``; a JSON or JUnit
    report by its mark (:data:`FILE_MARK_KEY`, the root's ``name``); a PNG by its ``Software``
    text chunk. Reads at most a few kilobytes of the file.
    """
    import zipfile

    path = Path(path)
    if path.is_symlink() or not path.is_file():
        return None
    try:
        with open(path, "rb") as f:
            head = f.read(_HEAD)
        if head.startswith(b"PK"):
            with zipfile.ZipFile(path) as archive:
                names = set(archive.namelist())
                from scenarios.packaging import PYTHONFMU_PROOF, built_by
                if PYTHONFMU_PROOF in names or built_by(path) == "native":
                    return "wacrobot build"
                inner = next((n for n in ("SystemStructure.ssd", "modelDescription.xml")
                              if n in names), None)
                if inner is None:
                    return None
                head = archive.open(inner).read(_HEAD)
        elif head.startswith(b"\x89PNG\r\n\x1a\n"):
            return _png_software(head)
    except (OSError, zipfile.BadZipFile, KeyError, ValueError, RuntimeError):
        return None
    text = head.decode("utf-8", "replace")
    for pattern in _MARK_PATTERNS:
        found = pattern.search(text)
        if found:
            return found.group(1)
    return None


def _png_software(head: bytes) -> str | None:
    """The ``Software`` tEXt chunk of a PNG (in its first bytes, where matplotlib puts it)."""
    import struct

    at = 8
    while at + 8 <= len(head):
        length, kind = struct.unpack(">I4s", head[at:at + 8])
        data = head[at + 8:at + 8 + length]
        if kind == b"tEXt" and data.startswith(b"Software\x00"):
            value = data[len(b"Software\x00"):].decode("latin-1")
            return value if value.startswith("wacrobot ") else None
        if kind == b"IDAT":
            return None
        at += 12 + length
    return None


def check_output_file(path, command, option="--out") -> Path:
    """The single-file rule (:class:`FolderRules` for a command that writes one file): refuse
    (:class:`OutputError`, before anything is written) unless ``command`` may write ``path``.

    ``path`` may be absent (its folder is created when written), or a regular file that
    ``command`` wrote earlier (:func:`file_owner`); a folder, a link, a device or a file of the
    user's or of another command is never replaced. Returns ``path`` as a Path.
    """
    path = check_out_argument(path, option)
    if not _lexists(path):
        for parent in path.parents:
            if _lexists(parent) and not parent.is_dir():
                raise OutputError(f"{option} {path}: {parent} is a file, not a folder")
        return path
    if path.is_dir() and not path.is_symlink():
        raise OutputError(f"{option} {path} is a folder: give the file to write "
                          f"(e.g. {path / 'NAME'})")
    owner = file_owner(path)
    if owner != command:
        why = ("a link" if path.is_symlink() else "not a regular file" if not path.is_file()
               else f"written by {owner}" if owner else f"not written by {command}")
        raise OutputError(f"{option} {path} exists and is {why}: nothing replaced; move it "
                          "away or give another file")
    return path


def check_output_files(command, files: dict) -> dict:
    """:func:`check_output_file` for each ``option -> path`` of one command (None: not asked
    for), refusing two options that name the same file; returns the checked paths."""
    checked, seen = {}, {}
    for option, path in files.items():
        if path is None:
            continue
        checked[option] = check_output_file(path, command, option)
        key = os.path.normcase(os.path.abspath(checked[option]))
        if key in seen:
            raise OutputError(f"{seen[key]} and {option} name the same file {path}: each report "
                              "needs its own")
        seen[key] = option
    return checked


def inside(root, path) -> Path:
    """``path`` resolved, after proving it lies inside ``root`` (else :class:`OutputError`)."""
    root_r, path_r = Path(root).resolve(), Path(path).resolve()
    if path_r != root_r and root_r not in path_r.parents:
        raise OutputError(f"refusing to write {path_r}: it is outside the output folder {root_r}")
    return path_r


def prepare_output_folder(out, rules=None) -> Path:
    """Create ``out`` (and parents) and prove it is a writable folder; return it resolved.

    With ``rules`` (a :class:`FolderRules`), ``out`` is first proven usable by that command:
    a refused folder is not created or touched.
    """
    out = check_out_argument(out)
    if rules is not None:
        rules.check(out)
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


def _temporary_name(path: Path) -> Path:
    """The hidden temporary file beside ``path`` that is renamed over it (``.NAME.tmp-PID``;
    one left by a killed command is removed by the next :class:`OutputLock` of the folder)."""
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


def run_rules(names=()) -> FolderRules:
    """The :class:`FolderRules` of ``wacrobot run`` writing the scenarios ``names``."""
    return FolderRules("wacrobot run", names=RUN_FILES, folders=names)


def prepare_run_folder(out, names=(), rules=None) -> Path:
    """:func:`prepare_output_folder` for ``wacrobot run`` writing the scenarios ``names``: it
    refuses a sweep's folder (its ``summary.md`` would replace the sweep's), any folder another
    command made, and a scenario folder that is not an earlier run's (:class:`FolderRules`)."""
    out = check_out_argument(out)
    if (out / SWEEP_STATE_FILE).is_file():
        raise OutputError(f"output folder {out} holds a wacrobot sweep ({SWEEP_STATE_FILE}), "
                          "not run results: give another --out")
    return prepare_output_folder(out, rules or run_rules(names))


def write_text_atomic(path, text: str):
    """Write ``text`` to ``path`` through a temporary file and a rename (never half a file)."""
    with StagedFiles() as staged:
        staged.file(path).write_text(text, encoding="utf-8")


class StagedFiles:
    """Files written aside and renamed over their final paths together when the block ends.

    ``with StagedFiles(root) as staged: write(staged.file(final_path))``: each
    :meth:`file` is a temporary path beside its final one. When the block ends without an
    exception every temporary file replaces its final path (one ``os.replace`` each, in the order
    asked, so a reader sees the previous file or the new one, never half a file); when it raises,
    the temporary files are removed and every final path keeps its previous content.

    Parameters
    ----------
    root : path-like, optional
        When given, every final path is proven to lie inside it (:func:`inside`).
    """

    def __init__(self, root=None):
        self.root = None if root is None else Path(root)
        self._pending = []     # (temporary, final)

    def file(self, final) -> Path:
        """The temporary path to write instead of ``final`` (temporary files that killed
        commands left for ``final`` are removed first: :func:`remove_stale_beside`)."""
        final = Path(final) if self.root is None else inside(self.root, final)
        remove_stale_beside(final)
        tmp = _temporary_name(final)
        self._pending.append((tmp, final))
        return tmp

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        pending, self._pending = self._pending, []
        if exc_type is None:
            try:
                for tmp, final in pending:
                    os.replace(tmp, final)
                return False
            except BaseException:
                _discard(tmp for tmp, _ in pending)
                raise
        _discard(tmp for tmp, _ in pending)
        return False


def _discard(paths):
    for path in paths:
        try:
            path.unlink()
        except OSError:
            pass


class OutputLock:
    """Exclusive use of an output folder for one command (``with OutputLock(out): ...``).

    The lock file holds the holder's process id and command (``1234 wacrobot sweep``) for the
    message of a refused command; the lock itself is the ``flock``, which the kernel releases
    when the holder ends, so a file naming a dead process is taken over.

    Parameters
    ----------
    out : path-like
        The (prepared) output folder.
    command : str
        What holds the folder, as the refusal of another command names it.
    check : callable, optional
        ``check(out)`` runs once the lock is taken, before anything is written (not even this
        process id): if it raises, the lock is released and the exception propagates, so a
        command refused for what the folder holds leaves every byte of it as it was.

    Raises
    ------
    OutputError
        When another process holds the folder; the message names the folder, the holder's
        command and its process id.
    """

    def __init__(self, out, command="wacrobot run", check=None, rules=None):
        self.out = Path(out)
        self.path = self.out / LOCK_NAME
        self.command = " ".join(str(command).split())
        self.rules = rules
        if rules is not None:
            def check_all(folder, first=check):
                rules.check(folder)
                if first is not None:
                    first(folder)
            check = check_all
        self.check = check
        self._fd = None

    def __enter__(self):
        try:
            import fcntl
        except ImportError:   # pragma: no cover - Windows: no advisory locks; documented
            if self.check is not None:
                self.check(self.out)
            return self
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            try:
                holder = os.pread(fd, 200, 0).decode("utf-8", "replace").split()
            finally:
                os.close(fd)
            pid = holder[0] if holder else "unknown"
            command = " ".join(holder[1:]) or "wacrobot command"
            raise OutputError(f"output folder {self.out} is in use by another {command} "
                              f"(pid {pid}); wait for it or give another --out") from None
        if self.check is not None:
            try:
                self.check(self.out)
            except BaseException:
                os.close(fd)
                raise
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()} {self.command}\n".encode(), 0)
        self._fd = fd
        _remove_leftovers(self.out)
        if self.rules is not None:
            self.rules.mark(self.out)
        return self

    def __exit__(self, *exc):
        if self._fd is not None:
            os.close(self._fd)   # releases the flock; the file stays (removing it would race)
            self._fd = None
        return False


def _process_gone(pid_text: str) -> bool:
    """True when the process ``pid_text`` (the ``PID`` of a leftover's name) has ended, so what
    it left can go; False while it runs, for a name that is no process id, and on Windows
    (whose ``os.kill`` would end the process, not probe it)."""
    if os.name == "nt" or not pid_text.isdigit():
        return False
    pid = int(pid_text)
    if pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except (PermissionError, OverflowError):
        return False          # another user's process: alive; an impossible id: not ours
    return False


def remove_stale_beside(final) -> None:
    """Remove the staging folders ``.NAME.partial-PID[-...]`` and temporary files
    ``.NAME.tmp-PID`` that a command killed outright (SIGKILL, power loss) left beside ``final``
    (``NAME`` is its name): those whose process has ended. The rule of :func:`_remove_leftovers`
    for a place no :class:`OutputLock` holds (a single output file's folder, the temporary
    folder), where a live command's own staging must survive, so the process id decides."""
    final = Path(final)
    pattern = re.compile(rf"\.{re.escape(final.name)}\.(partial|tmp)-(\d+)(?:-.*)?")
    try:
        names = os.listdir(final.parent)
    except OSError:
        return
    for name in names:
        match = pattern.fullmatch(name)
        if match is None or not _process_gone(match.group(2)):
            continue
        leftover = final.parent / name
        if match.group(1) == "partial" and leftover.is_dir() and not leftover.is_symlink():
            shutil.rmtree(leftover, ignore_errors=True)
        elif match.group(1) == "tmp" and leftover.is_file() and not leftover.is_symlink():
            _discard([leftover])


class ScratchFolder:
    """A private work folder beside ``final`` (``with ScratchFolder(final) as work: ...``):
    ``.NAME.partial-PID-N`` on ``final``'s file system (so its results rename into place), made
    after :func:`remove_stale_beside` removed those of killed commands, and removed when the
    block ends, however it ends short of SIGKILL; after a SIGKILL the next command writing
    ``final`` removes it.

    Parameters
    ----------
    final : path-like
        The file (or folder) the work is for; its folder must exist.
    """

    _numbers = itertools.count(1)     # two folders of one process never share a name

    def __init__(self, final):
        self.final = Path(final)
        self.path = self.final.with_name(
            f".{self.final.name}.partial-{os.getpid()}-{next(ScratchFolder._numbers)}")

    def __enter__(self) -> Path:
        remove_stale_beside(self.final)
        self.path.mkdir(mode=0o700)       # private, as tempfile's folders are
        return self.path

    def __exit__(self, *exc):
        shutil.rmtree(self.path, ignore_errors=True)
        return False


def scratch_folder(what: str) -> ScratchFolder:
    """A private work folder in the system's temporary folder for one step of a command
    (``with scratch_folder("ssp") as work: ...``): ``.wacrobot_WHAT.partial-PID-N``, removed
    when the block ends; one that a killed command left is removed by the next of its kind
    (:class:`ScratchFolder`), where ``tempfile``'s folders stayed until the next reboot."""
    import tempfile

    return ScratchFolder(Path(tempfile.gettempdir()) / f"wacrobot_{what}")


def _remove_leftovers(out: Path):
    """Staging folders and temporary files of commands that were killed outright (we hold the
    lock: none is live)."""
    for leftover in out.glob(".*.partial-*"):
        if leftover.is_dir():
            shutil.rmtree(leftover, ignore_errors=True)
    for leftover in out.glob(".*.old-*"):
        if leftover.is_dir():
            shutil.rmtree(leftover, ignore_errors=True)
    for leftover in out.glob(".*.tmp-*"):
        if leftover.is_file() and not leftover.is_symlink():
            _discard([leftover])


def run_result_marks(out) -> list:
    """What in folder ``out`` shows a ``wacrobot run`` result: its ``summary.json`` (a dict
    with ``scenarios``), its ``index.html``, scenario folders holding ``metrics.json`` or
    ``result.csv``; an empty list when there is none (or no folder)."""
    out = Path(out)
    if not out.is_dir():
        return []
    marks = []
    summary = out / "summary.json"
    if summary.is_file():
        import json
        try:
            data = json.loads(summary.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            data = None
        if isinstance(data, dict) and "scenarios" in data:
            marks.append("summary.json")
    if (out / "index.html").is_file():
        marks.append("index.html")
    marks += sorted(f"{child.name}/" for child in out.iterdir() if child.is_dir()
                    and not child.name.startswith(".")
                    and ((child / "metrics.json").is_file() or (child / "result.csv").is_file()))
    return marks


class StagedFolder:
    """A scenario's results folder, written aside and swapped in whole by :meth:`commit`.

    Parameters
    ----------
    out : path-like
        The (prepared, locked) output folder.
    name : str
        The scenario name (checked with :func:`check_name`).
    command : str
        The command whose marker the folder carries: an existing ``OUT/NAME`` is replaced only
        if it carries the same (:func:`check_own_folder`, checked here and again at commit).
    """

    def __init__(self, out, name, command="wacrobot run"):
        self.out = Path(out)
        self.command = command
        check_name(name)
        self.final = inside(self.out, self.out / name)
        check_own_folder(self.final, command)
        self.path = inside(self.out, self.out / f".{name}.partial-{os.getpid()}")
        if self.path.exists():
            shutil.rmtree(self.path)
        self.path.mkdir(parents=True)
        try:
            write_marker(self.path, command)
        except BaseException:        # disk full, Ctrl-C: no staging folder is left behind
            self.discard()
            raise

    def discard(self):
        """Remove the staging folder (a scenario that ends without a commit)."""
        shutil.rmtree(self.path, ignore_errors=True)

    def file(self, name) -> Path:
        """Path of a file of this scenario (inside the staging folder)."""
        return inside(self.path, self.path / name)

    def commit(self) -> Path:
        """Replace the scenario folder by the staged one; return the final path.

        Raises
        ------
        OutputError
            ``OUT/NAME`` appeared meanwhile and is not this command's (the staging folder is
            removed, ``OUT/NAME`` kept).
        """
        old = None
        try:
            check_own_folder(self.final, self.command)
            if self.final.exists() or self.final.is_symlink():
                old = self.final.with_name(f".{self.final.name}.old-{os.getpid()}")
                if old.exists():
                    shutil.rmtree(old)
                os.replace(self.final, old)
            os.replace(self.path, self.final)
        except BaseException:
            # Refused, or the swap failed (a full disk, a second Ctrl-C between the renames):
            # the previous folder goes back in place and no staging folder is left behind.
            if old is not None and not _lexists(self.final):
                try:
                    os.replace(old, self.final)
                except OSError:
                    pass
            self.discard()
            raise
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
        if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
            # Started with SIGINT ignored (in the background: `&`, nohup, CI): the shell asked
            # for no Ctrl-C, so a SIGINT sent to the process group stays ignored.
            self._previous = None
            return self
        try:
            self._previous = signal.signal(signal.SIGINT, self._handler)
        except ValueError:   # not the main thread: leave the default handler
            self._previous = None
        return self

    def __exit__(self, *exc):
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
        return False
