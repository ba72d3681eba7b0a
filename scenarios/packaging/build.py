"""``wacrobot build``: package the slave classes into FMI 2.0 co-simulation FMUs.

Beyond ``pythonfmu build`` this

- bundles a clean copy of each package the slave needs (no caches, no other slave scripts, no
  build tooling), so the FMU's ``resources/`` holds exactly the code it runs;
- writes ``resources/wacrobot_fingerprint.json`` (SHA-256 of every bundled source file and the
  project version), which the slave checks at instantiation (:mod:`fmu_src.runtime.provenance`);
- writes ``resources/requirements.txt`` with the Python packages the bundled code imports, the
  file ``pythonfmu deploy`` installs from.
"""
from __future__ import annotations

import json
import os
import re
import shutil
from importlib import metadata
from pathlib import Path

from pythonfmu import FmuBuilder

import plant
from fmu_src.runtime.provenance import FINGERPRINT_FILE, REQUIREMENTS_FILE, build_fingerprint
from scenarios.run_output import scratch_folder

from . import PackagingError

__all__ = ["FMU_SCRIPTS", "DEFAULT_OUT", "PACKAGE_REQUIREMENTS", "build_fmus", "requirements_for"]

SLAVES = Path(__file__).resolve().parents[2] / "fmu_src" / "slaves"
DEFAULT_OUT = Path("build") / "fmu"

#: model identifier -> (slave script, packages bundled beside it).
FMU_SCRIPTS = {
    "WAcrobotPlant": (SLAVES / "wacrobot_plant_fmu.py", ("plant", "fmu_src")),
    "WAcrobotController": (SLAVES / "wacrobot_controller_fmu.py",
                           ("plant", "controller", "fmu_src")),
    "WAcrobotReference": (SLAVES / "wacrobot_reference_fmu.py", ("controller", "plant", "fmu_src")),
    "WAcrobotWheelErrors": (SLAVES / "wacrobot_wheel_errors_fmu.py", ("plant", "fmu_src")),
}

#: bundled package -> distributions it imports (their version specifiers come from pyproject).
PACKAGE_REQUIREMENTS = {
    "plant": ("numpy",),
    "controller": ("numpy", "scipy", "control", "threadpoolctl"),
    "fmu_src": (),
}

#: The parts of ``fmu_src`` a pythonfmu FMU runs: the package marker and the runtime shim. The
#: slave scripts are the FMUs' entry points (pythonfmu places each one itself) and ``native/``
#: is C for the native build, so neither is bundled.
_FMU_SRC_RUNTIME = ("__init__.py", "runtime")

_OPTIONS = dict(canGetAndSetFMUstate=True, canSerializeFMUstate=True)


def _package_dir(name: str) -> Path:
    return Path(__import__(name).__file__).resolve().parent


def _project_version() -> str:
    # plant.__version__ is the one source (pyproject.toml reads it); installed metadata may be
    # stale in an editable install.
    return plant.__version__


def requirements_for(packages) -> list:
    """pip requirement lines for the bundled ``packages`` (specifiers as in pyproject.toml)."""
    wanted = []
    for package in packages:
        for dist in PACKAGE_REQUIREMENTS.get(package, ()):
            if dist not in wanted:
                wanted.append(dist)
    try:
        declared = metadata.requires("wacrobot") or []
    except metadata.PackageNotFoundError:
        declared = []
    specs = {}
    for line in declared:
        if "extra ==" in line:
            continue
        name = re.match(r"[A-Za-z0-9_.\-]+", line).group(0).lower()
        specs[name] = line.split(";")[0].strip()
    return [specs.get(dist, dist) for dist in wanted]


def _ignore_caches(folder, names):
    return {n for n in names if n == "__pycache__" or n.endswith((".pyc", ".pyo"))}


def _copy_package(name: str, target: Path) -> None:
    source = _package_dir(name)
    if name != "fmu_src":
        shutil.copytree(source, target, ignore=_ignore_caches)
        return
    target.mkdir()
    for part in _FMU_SRC_RUNTIME:
        if (source / part).is_dir():
            shutil.copytree(source / part, target / part, ignore=_ignore_caches)
        else:
            shutil.copy2(source / part, target / part)


def _stage(name: str, script: Path, packages, staging: Path) -> list:
    """Copy what the FMU bundles into ``staging``; return the project files for pythonfmu."""
    staged = {}
    for package in packages:
        target = staging / package
        _copy_package(package, target)
        staged[package] = target
    fingerprint = build_fingerprint(name, _project_version(), script, staged)
    (staging / FINGERPRINT_FILE).write_text(json.dumps(fingerprint, indent=1, sort_keys=True),
                                            encoding="utf-8")
    lines = ["# Python >= 3.11 packages this FMU imports (installed by `pythonfmu deploy`)"]
    lines += requirements_for(packages)
    (staging / REQUIREMENTS_FILE).write_text("\n".join(lines) + "\n", encoding="utf-8")
    return list(staged.values()) + [staging / FINGERPRINT_FILE, staging / REQUIREMENTS_FILE]


def build_fmus(out_dir=DEFAULT_OUT, names=None) -> dict:
    """Build the FMUs into ``out_dir``; return model identifier -> path of the .fmu.

    Parameters
    ----------
    out_dir : path
        Destination folder (created if needed).
    names : iterable of str, optional
        Model identifiers to build (default: every entry of :data:`FMU_SCRIPTS`).

    Raises
    ------
    ValueError
        An unknown model identifier.
    PackagingError
        A slave script of :data:`FMU_SCRIPTS` is missing (nothing is built then).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if names is not None:
        unknown = set(names) - set(FMU_SCRIPTS)
        if unknown:
            raise ValueError(f"unknown FMU(s) {sorted(unknown)}; known: {sorted(FMU_SCRIPTS)}")
    wanted = [n for n in FMU_SCRIPTS if names is None or n in names]
    missing = [f"{n} ({FMU_SCRIPTS[n][0]})" for n in wanted
               if not Path(FMU_SCRIPTS[n][0]).is_file()]
    if missing:
        raise PackagingError("slave script missing for " + ", ".join(missing)
                             + ": the installation is incomplete")
    built = {}
    for name in wanted:
        script, packages = FMU_SCRIPTS[name]
        with scratch_folder(name) as tmp:
            project_files = _stage(name, Path(script), packages, tmp)
            built[name] = _build_in_place_of(out_dir / f"{name}.fmu", script, project_files)
    return built


def _build_in_place_of(target: Path, script, project_files) -> Path:
    """Build one FMU beside ``target`` and rename it over ``target`` once it is complete.

    A build that fails or is interrupted (Ctrl-C, a full disk) leaves the FMU that was there
    untouched and no half-written archive: a host must never load a truncated FMU.
    """
    partial = target.with_name(f".{target.stem}.partial-{os.getpid()}.fmu")
    try:
        FmuBuilder.build_FMU(script, dest=partial, project_files=project_files, **_OPTIONS)
        os.replace(partial, target)
    finally:
        partial.unlink(missing_ok=True)
    return target


def register(subparsers):
    p = subparsers.add_parser(
        "build", help="build the FMUs (plant, controller, reference source, wheel errors)",
        description="Build the FMI 2.0 FMUs WAcrobotPlant.fmu, WAcrobotController.fmu, "
                    "WAcrobotReference.fmu (the reference source of the SSP export) and "
                    "WAcrobotWheelErrors.fmu (a part of the closed-loop FMU): with "
                    "pythonfmu (default), or as native C FMUs (--native: ME + CS plant, no "
                    "Python needed by the host; needs a C compiler; --fmi-version 3 builds them "
                    "as FMI 3.0 FMUs).")
    p.add_argument("--native", action="store_true",
                   help="build the native C FMUs (default folder build/fmu-native, FMI 3.0: "
                        "build/fmu-native-fmi3)")
    p.add_argument("--out", default=None,
                   help=f"output folder (default: {DEFAULT_OUT}, or build/fmu-native with "
                        "--native)")
    p.add_argument("--platforms", default=None, metavar="LIST",
                   help="with --native: the binaries every FMU carries, comma separated, of "
                        "linux64, win64 (FMI 3.0: x86_64-linux, x86_64-windows); default: "
                        "linux64, and win64 when the mingw-w64 cross compiler is installed")
    p.add_argument("--fmi-version", type=int, choices=(2, 3), default=None,
                   help="with --native: the FMI version of the FMUs (default 2; 3 builds into "
                        "build/fmu-native-fmi3)")
    p.set_defaults(func=_cli_build)


def check_build_out(out_dir, names) -> None:
    """``wacrobot build --out DIR`` writing the FMUs ``names``: the single-file rule for each
    (:func:`scenarios.run_output.check_output_file`): an existing ``DIR/NAME.fmu`` is replaced
    only if a wacrobot build made it (pythonfmu or native), never a user's own FMU or file.

    Raises
    ------
    scenarios.run_output.OutputError
        Before anything is built or written.
    """
    from scenarios.run_output import OutputError, check_out_argument, check_output_file

    out_dir = check_out_argument(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise OutputError(f"--out {out_dir}: a file, not a folder")
    for name in names:
        check_output_file(out_dir / f"{name}.fmu", BUILD_COMMAND, "--out")


#: What a wacrobot build's FMU counts as (scenarios.run_output.file_owner).
BUILD_COMMAND = "wacrobot build"


def _cli_build(args) -> int:
    import sys

    from scenarios.run_output import OutputError

    try:
        if args.native:
            from .native import DEFAULT_NATIVE_OUTS, NATIVE_MODELS
            check_build_out(args.out or DEFAULT_NATIVE_OUTS.get(args.fmi_version or 2,
                                                                 DEFAULT_NATIVE_OUTS[2]),
                            NATIVE_MODELS)
        else:
            check_build_out(args.out or DEFAULT_OUT, FMU_SCRIPTS)
    except OutputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.native:
        from .native import cli_build_native
        return cli_build_native(args.out, args.platforms, fmi_version=args.fmi_version or 2)
    if args.fmi_version not in (None, 2):
        import sys
        print("error: --fmi-version 3 is for the native FMUs: use it with --native (the "
              "pythonfmu FMUs are FMI 2.0 only)", file=sys.stderr)
        return 2
    if args.platforms is not None:
        import sys
        print("error: --platforms chooses the binaries of the native FMUs: use it with --native "
              "(the pythonfmu FMUs carry the binaries pythonfmu ships)", file=sys.stderr)
        return 2
    for name, path in build_fmus(args.out or DEFAULT_OUT).items():
        print(f"built {name}: {path}")
    return 0
