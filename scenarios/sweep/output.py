"""A sweep's output folder: one command at a time, only a sweep's own files, one sweep's rows.

The guarantees of ``wacrobot run``'s folder (:mod:`scenarios.run_output`) applied to a sweep:

* **One command per folder.** :func:`sweep_output` holds :class:`~scenarios.run_output.OutputLock`
  (``OUT/.wacrobot.lock``) for the whole sweep: a second sweep, or a ``wacrobot run``, into
  the same folder is refused at once, naming the holder; a lock left by a killed process is
  taken over.
* **Only a sweep's folder.** :func:`open_sweep_folder` refuses a ``--out`` that is a file, that
  holds a ``wacrobot run`` result, or that holds a sweep's file names (``summary.md``, a
  figure, ``samples.csv``) without the state file ``sweep.json`` that every sweep writes first:
  nothing there is the sweep's to replace.
* **One sweep's rows.** :func:`check_table` refuses a ``samples.csv`` that does not belong to
  the sweep being resumed: other columns (another sweep's keys), a sample id twice, an id beyond
  the sweep's size, a status the sweep never writes, or a key value that is not the one the
  sweep gives that sample id. Rows are never silently mixed or dropped (only a last line cut
  off by a hard kill is dropped, see :mod:`.table`).
* **Every path inside OUT** (:func:`~scenarios.run_output.inside`), also through symbolic
  links; the state file, ``summary.md`` and the figures are replaced atomically
  (:class:`~scenarios.run_output.StagedFiles`).
"""
from __future__ import annotations

import json
from contextlib import contextmanager
from pathlib import Path

from plant.errors import WAcrobotError

from ..run_output import (
    SWEEP_STATE_FILE,
    FolderRules,
    OutputLock,
    check_out_argument,
    inside,
    prepare_output_folder,
    run_result_marks,
    write_text_atomic,
)
from .spec import Sweep
from .table import TableError, columns_for, format_value, read_rows
from .worker import STATUSES

__all__ = ["SweepStateError", "SAMPLES_FILE", "STATE_FILE", "SUMMARY_FILE", "FIGURE_FILES",
           "SWEEP_FILES", "open_sweep_folder", "sweep_output", "check_folder", "sweep_state",
           "read_state", "write_state", "check_table"]

SAMPLES_FILE = "samples.csv"
STATE_FILE = SWEEP_STATE_FILE
SUMMARY_FILE = "summary.md"
#: Every figure a summary can write (the ones a summary does not write again are removed).
FIGURE_FILES = ("error_histograms.png", "error_vs_keys.png", "pass_fail_map.png")
#: The names a sweep writes in its folder (besides the lock and its temporary files).
SWEEP_FILES = (SAMPLES_FILE, STATE_FILE, SUMMARY_FILE) + FIGURE_FILES
#: The rule every folder-writing command follows (:class:`~scenarios.run_output.FolderRules`).
SWEEP_RULES = FolderRules("wacrobot sweep", names=SWEEP_FILES)


class SweepStateError(WAcrobotError, RuntimeError):
    """The output folder does not fit the request (the message is one line for the user)."""


def open_sweep_folder(out) -> Path:
    """Prove ``out`` can hold this sweep (new, empty, or a sweep's folder); return it resolved.

    Raises
    ------
    SweepStateError
        ``out`` is a file, holds a ``wacrobot run`` result, holds a sweep's file names but no
        ``sweep.json``, or one of those names is a folder. Nothing is changed then.
    OutputError
        ``out`` cannot be created or written, or one of the sweep's file names is a link to
        a place outside ``out``.
    """
    path = check_out_argument(out)
    if path.exists() and not path.is_dir():
        raise SweepStateError(f"--out {path} is a file, not a folder: give a folder for the "
                              "sweep")
    marks = run_result_marks(path)
    if marks:
        raise SweepStateError(f"--out {path} holds a wacrobot run result ({', '.join(marks[:4])}"
                              f"{', ...' if len(marks) > 4 else ''}), not a sweep: give another "
                              "--out")
    if path.is_dir() and not (path / STATE_FILE).is_file():
        found = [name for name in SWEEP_FILES if (path / name).exists()]
        if found:
            raise SweepStateError(f"--out {path} holds {', '.join(found)} but no {STATE_FILE}: "
                                  "not a folder a sweep made; give another --out")
    folder = prepare_output_folder(path, SWEEP_RULES)
    for name in SWEEP_FILES:     # a link out of OUT, or a folder in a file's place
        target = inside(folder, folder / name)
        if target.exists() and not target.is_file():
            raise SweepStateError(f"{folder / name} is not a file: move it away or give another "
                                  "--out")
    return folder


@contextmanager
def sweep_output(out, check=None):
    """``with sweep_output(out) as folder:`` the checked folder, locked for this sweep.

    Parameters
    ----------
    out : path-like
    check : callable, optional
        ``check(folder)`` under the lock before anything is written (e.g. a partial
        :func:`check_folder`): a refusal leaves the folder byte for byte as it was.

    Raises
    ------
    SweepStateError, OutputError
        See :func:`open_sweep_folder`; :class:`OutputError` also when another command holds
        the folder (the message names it and its process id).
    """
    folder = open_sweep_folder(out)
    with OutputLock(folder, command="wacrobot sweep", check=check, rules=SWEEP_RULES):
        yield folder


def check_folder(sweep: Sweep, folder, engine: str, resume: bool, models=None) -> list:
    """What the (opened) ``folder`` holds fits this sweep: return the rows to keep.

    Reads only. With ``resume`` the state file must be this sweep's (fingerprint and engine,
    and the ``models`` of :func:`model_fingerprints` when given: :func:`check_models`) and the
    table this sweep's rows (:func:`check_table`); without, the table must have no row.

    Raises
    ------
    SweepStateError
        Why the folder does not fit, in one line.
    """
    folder = Path(folder)
    table = inside(folder, folder / SAMPLES_FILE)
    old = read_state(inside(folder, folder / STATE_FILE))
    if not resume:
        count = len(read_rows(table)[1])
        if count:
            raise SweepStateError(f"{table} already holds {count} rows: add --resume to "
                                  "finish that sweep, or choose another --out")
        return []
    if old is not None:
        new = sweep_state(sweep, engine)
        for key in ("fingerprint", "engine"):
            if old.get(key) != new[key]:
                raise SweepStateError(f"--resume: {folder} was made by a different sweep ({key} "
                                      f"{old.get(key)!r}, this one {new[key]!r})")
        if models is not None:
            check_models(folder, models)
    return check_table(sweep, table)


def sweep_state(sweep: Sweep, engine: str, models=None) -> dict:
    """The content of ``sweep.json``: which sweep, engine and models made the table."""
    state = {"sweep": sweep.source, "fingerprint": sweep.fingerprint, "engine": engine,
             "keys": list(sweep.keys), "samples": sweep.size}
    if models is not None:
        state["models"] = dict(models)
    return state


def model_fingerprints(engine: str, fmu_paths=None) -> dict:
    """What computes the rows, as ``name -> SHA-256``: for the FMU engines each FMU's model
    (a pythonfmu build's source fingerprint, a native FMU's ``sources/``, else its bytes), for
    ``inprocess`` the Python sources of ``plant`` and ``controller``. Part of ``sweep.json``:
    ``--resume`` with other models (FMUs rebuilt from changed sources, other FMUs) would mix
    rows of two models in one table."""
    import hashlib
    import zipfile

    from ..packaging import PYTHONFMU_PROOF

    if engine == "inprocess":
        digest = hashlib.sha256()
        for package in ("plant", "controller"):
            root = Path(__import__(package).__file__).resolve().parent
            for path in sorted(root.rglob("*.py")):
                digest.update(f"{package}/{path.relative_to(root).as_posix()}\0".encode())
                digest.update(path.read_bytes())
        return {"plant+controller sources": digest.hexdigest()}
    models = {}
    for name, path in sorted((fmu_paths or {}).items()):
        digest = hashlib.sha256()
        with zipfile.ZipFile(path) as archive:
            names = set(archive.namelist())
            if PYTHONFMU_PROOF in names:
                digest.update(json.loads(archive.read(PYTHONFMU_PROOF))["fingerprint"].encode())
            elif any(n.startswith("sources/") for n in names):
                for member in sorted(n for n in names if n.startswith("sources/")):
                    digest.update(member.encode() + b"\0" + archive.read(member))
            else:
                digest.update(Path(path).read_bytes())
        models[name] = digest.hexdigest()
    return models


def check_models(folder, models) -> None:
    """Refuse (:class:`SweepStateError`) to resume a table that other models made (its
    ``sweep.json`` names them; a table from before models were recorded is accepted)."""
    old = read_state(inside(Path(folder), Path(folder) / STATE_FILE))
    recorded = (old or {}).get("models")
    if recorded is None or recorded == models:
        return
    differ = sorted(k for k in set(recorded) | set(models) if recorded.get(k) != models.get(k))
    raise SweepStateError(
        f"--resume: {folder} was made with other models ({', '.join(differ)} differ: rebuilt "
        "from changed sources, or other FMUs): its rows and the new ones would come from two "
        "models; give another --out, or run the whole sweep again there without --resume "
        "after removing the table")


def read_state(path):
    """The state file's dict, or None when there is none.

    Raises
    ------
    SweepStateError
        The file exists but is not a sweep's state (unreadable, not JSON, no fingerprint).
    """
    path = Path(path)
    if not path.exists():
        return None
    try:
        state = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise SweepStateError(f"{path} is not a sweep's state file ({exc}): give another "
                              "--out, or remove the folder") from None
    if not isinstance(state, dict) or not isinstance(state.get("fingerprint"), str):
        raise SweepStateError(f"{path} is not a sweep's state file (no fingerprint): give "
                              "another --out, or remove the folder")
    return state


def write_state(out, state: dict):
    """Replace ``out/sweep.json`` atomically."""
    write_text_atomic(inside(out, Path(out) / STATE_FILE), json.dumps(state, indent=2) + "\n")


def check_table(sweep: Sweep, path) -> list:
    """The rows of ``path`` (a ``samples.csv``) after proving they are rows of ``sweep``.

    Parameters
    ----------
    sweep : Sweep
        The sweep being resumed.
    path : path-like
        Its table.

    Returns
    -------
    list of dict
        The rows (strings), sorted by sample id; empty when there is no table or no row.

    Raises
    ------
    SweepStateError
        The first disagreement found, in one line: a damaged line, a sample id twice, other
        columns, an id beyond ``sweep.size``, an unknown status, or a key value that this sweep
        does not give that sample id.
    """
    path = Path(path)
    try:
        columns, rows = read_rows(path, strict=True)
    except TableError as exc:
        raise SweepStateError(f"{path}: {exc}: not a table this sweep wrote; give another "
                              "--out") from None
    if not rows:
        return rows
    expected = columns_for(sweep.keys)
    if columns != expected:
        theirs = [c for c in columns if c not in expected]
        ours = [c for c in expected if c not in columns]
        what = (f"columns {', '.join(theirs) or '-'} instead of {', '.join(ours) or '-'}"
                if theirs or ours else "its columns in another order")
        raise SweepStateError(f"{path} has {what}: it is another sweep's table; give another "
                              "--out")
    last = max(int(r["sample"]) for r in rows)
    if last >= sweep.size:
        draws = last // sweep.grid_size + 1
        raise SweepStateError(
            f"{path} holds sample {last}, beyond this sweep's {sweep.size} runs (ids 0.."
            f"{sweep.size - 1}): it was made with more draws; resume with --samples {draws} or "
            "more, or give another --out")
    grid_keys = {a.key for a in sweep.grid_axes}
    expected = {}      # sample i is draw i // grid_size at grid point i % grid_size: the random
    #                    values depend on the draw alone, the grid values on the point alone

    def value(key, sample):
        draw, cell = divmod(sample, sweep.grid_size)
        first = cell if key in grid_keys else draw * sweep.grid_size
        if first not in expected:
            expected[first] = sweep.values(first)
        return expected[first][key]

    for row in rows:
        sample = int(row["sample"])
        if row["status"] not in STATUSES:
            raise SweepStateError(f"{path}: sample {sample} has status {row['status']!r}, not "
                                  f"one of {', '.join(STATUSES)}: not a table this sweep wrote")
        values = {key: value(key, sample) for key in sweep.keys}
        for key in sweep.keys:
            if row[key] != format_value(values[key]):
                raise SweepStateError(
                    f"{path}: sample {sample} has {key} = {row[key]}, but this sweep gives "
                    f"{format_value(values[key])}: the table was made by another sweep; give "
                    "another --out")
    return rows

