"""Which code an FMU runs: the build fingerprint and the checks made at instantiation.

Why this exists: every pythonfmu FMU in a process shares ONE Python interpreter and therefore one
``sys.modules``. The first FMU instantiated imports ``plant``, ``controller`` and ``fmu_src`` from
its own ``resources/``; every later FMU that does ``import plant`` silently gets that copy (or the
host's installed copy, if the host imported it first), whatever version the later FMU bundles.
``wacrobot build`` therefore writes :data:`FINGERPRINT_FILE` into each FMU's resources (a SHA-256
of every bundled source file, plus the project version), and each slave checks at instantiation
that the modules it actually runs have exactly those contents. Identical code from another folder
is accepted (two FMUs of one build share one copy harmlessly); different code fails the
instantiation with a message that says which module, from where, and what to do.

The host may also lack a dependency (numpy, scipy, control). The slave scripts import their
dependencies inside ``try``/``except ImportError`` and hand the error to
:func:`record_import_error`; the slave then fails at instantiation with a message that names the
missing module, the interpreter and the requirements file, instead of pythonfmu's bare traceback.

Standard library only: this module must import in a host that lacks everything else.
"""
from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

__all__ = ["FINGERPRINT_FILE", "REQUIREMENTS_FILE", "source_manifest", "build_fingerprint",
           "bundled_code_problems", "record_import_error", "import_problem"]

#: Name of the fingerprint file in an FMU's ``resources/`` folder.
FINGERPRINT_FILE = "wacrobot_fingerprint.json"
#: Name of the pip requirements file in ``resources/`` (the name ``pythonfmu deploy`` looks for).
REQUIREMENTS_FILE = "requirements.txt"

#: slave module name -> ImportError met while importing its dependencies.
_IMPORT_ERRORS: dict = {}


def file_digest(path) -> str:
    """SHA-256 hex digest of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def source_manifest(package_dir) -> dict:
    """Relative POSIX path -> digest of every ``.py`` file below ``package_dir`` (no caches)."""
    package_dir = Path(package_dir)
    return {p.relative_to(package_dir).as_posix(): file_digest(p)
            for p in sorted(package_dir.rglob("*.py")) if "__pycache__" not in p.parts}


def build_fingerprint(model_identifier: str, version: str, script, packages: dict) -> dict:
    """The content of :data:`FINGERPRINT_FILE`.

    Parameters
    ----------
    model_identifier : str
        The FMU's model identifier.
    version : str
        The project version the FMU was built from.
    script : path
        The slave script (bundled as ``resources/<module>.py``).
    packages : dict
        Package name -> folder of the copy bundled into the FMU.
    """
    script = Path(script)
    record = {
        "model_identifier": model_identifier,
        "version": version,
        "script": {"module": script.stem, "sha256": file_digest(script)},
        "packages": {name: source_manifest(folder) for name, folder in sorted(packages.items())},
    }
    overall = hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()
    record["fingerprint"] = overall
    return record


#: Digest of every loaded source file, read the first time it is checked (right after the first
#: instance imported it). Why: an importer may delete the folder it extracted an FMU to while
#: the modules stay loaded (fmpy's simulate_fmu does, so two runs in one process would fail).
_LOADED_DIGESTS: dict = {}


def _loaded_digest(path) -> str | None:
    """Digest of the loaded source file ``path`` (cached), None if never readable."""
    key = str(path)
    if key not in _LOADED_DIGESTS:
        try:
            _LOADED_DIGESTS[key] = file_digest(path)
        except OSError:
            return None
    return _LOADED_DIGESTS[key]


def _module_dir(module) -> Path | None:
    file = getattr(module, "__file__", None)
    return Path(file).resolve().parent if file else None


def bundled_code_problems(resources, slave_module: str) -> list:
    """Compare the modules this process runs with the ones bundled in ``resources``.

    Returns a list of human-readable problems (empty: the code is the bundled code, or an
    identical copy). Without a fingerprint file (an in-process instance, not an FMU) nothing is
    checked.
    """
    if not resources:
        return []
    path = Path(resources) / FINGERPRINT_FILE
    if not path.is_file():
        return []
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        return [f"unreadable fingerprint file {path}: {exc}"]
    problems = []
    resources_dir = Path(resources).resolve()

    script = record.get("script", {})
    module = sys.modules.get(slave_module)
    file = getattr(module, "__file__", None)
    if file and script.get("sha256") and _loaded_digest(file) != script["sha256"]:
        problems.append(f"slave module '{slave_module}' was loaded from {file}, which differs "
                        f"from the script bundled in {resources_dir}")

    for package, manifest in record.get("packages", {}).items():
        loaded = sys.modules.get(package)
        if loaded is None:
            continue  # not imported (yet): it will come from this FMU's resources on sys.path
        loaded_dir = _module_dir(loaded)
        if loaded_dir is None:
            problems.append(f"package '{package}' is loaded without a source file ({loaded!r})")
            continue
        differing = []
        for rel, digest in manifest.items():
            candidate = loaded_dir / rel
            if _loaded_digest(candidate) != digest:
                differing.append(rel)
        if differing:
            origin = ("this FMU's own copy" if loaded_dir == resources_dir / package
                      else "another FMU or the host's own installation")
            problems.append(
                f"package '{package}' is already imported from {loaded_dir} ({origin}) and "
                f"{', '.join(differing)} differ(s) from the copy bundled in "
                f"{resources_dir / package}")
    return problems


def record_import_error(slave_module: str, exc: ImportError) -> None:
    """Remember that ``slave_module`` could not import a dependency (reported at instantiation)."""
    _IMPORT_ERRORS[slave_module] = exc


def import_problem(slave_module: str, resources=None) -> str | None:
    """The message for a dependency ``slave_module`` failed to import, or None."""
    exc = _IMPORT_ERRORS.get(slave_module)
    if exc is None:
        return None
    missing = getattr(exc, "name", None) or str(exc)
    where = Path(resources) / REQUIREMENTS_FILE if resources else REQUIREMENTS_FILE
    return (f"missing Python module '{missing}' ({type(exc).__name__}: {exc}). The FMU runs in "
            f"the host's Python interpreter ({sys.executable or 'embedded'}, Python "
            f"{sys.version.split()[0]}), which must provide the packages listed in {where}: "
            f"install them with `pythonfmu deploy <file.fmu>` or `pip install -r {where}`")
