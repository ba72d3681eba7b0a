"""Build tooling of the native (C) FMUs: compiling, packaging, ``wacrobot build --native``.

Nothing here goes inside an FMU; the C sources that do live in ``fmu_src/native/``.
"""
from __future__ import annotations

import hashlib
import shutil
import subprocess
import uuid
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from plant.errors import WAcrobotError

from . import stale_fmus
from .platforms import (
    PLATFORMS,
    CompilerMissing,
    binary_folder,
    check_windows_dll,
    resolve_platforms,
)
from .platforms import find_compiler as _find_compiler

__all__ = ["NATIVE_SRC", "NATIVE_MODELS", "DEFAULT_NATIVE_OUT", "CompilerMissing",
           "NativeModelMissing", "find_compiler", "compile_shared_library", "model_sources",
           "model_description", "build_native_fmu", "build_native_fmus", "cli_build_native",
           "ensure_native_fmus", "native_fmu_folder", "FMI_VERSIONS", "DEFAULT_NATIVE_OUTS",
           "folder_fmi_version"]

NATIVE_SRC = Path(__file__).resolve().parents[2] / "fmu_src" / "native"

#: Flags of every native build, on every platform: C99, optimised but IEEE-exact (no
#: -ffast-math, no FMA contraction), so that the C arithmetic rounds like Python's floats. Each
#: platform adds its own (``platforms.PLATFORMS``: -fPIC on Linux, a static libgcc on Windows).
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-fvisibility=hidden", "-Wall", "-Wextra")


def find_compiler(platform: str = "linux64") -> str:
    """Path of the C compiler of ``platform`` (``$CC``, else ``cc``/``gcc``/``clang`` on PATH
    for ``linux64``; ``$CC_WIN64``, else ``x86_64-w64-mingw32-gcc`` for ``win64``).

    Raises
    ------
    CompilerMissing
        With one line naming what to install.
    """
    return _find_compiler(platform)


def compile_shared_library(sources, out_file, include_dirs=(), defines=(), cache_dir=None,
                           extra_flags=(), platform="linux64"):
    """Compile C ``sources`` into the shared library ``out_file`` of ``platform`` (libc and
    libm only; on Windows KERNEL32 and msvcrt only).

    Only symbols marked for export (the FMI API) are visible; ``extra_flags`` (e.g.
    ``("-fvisibility=default",)`` for a test library of the equations) come last and win.

    With ``cache_dir``, the library is kept there under the SHA-256 of the sources, headers,
    flags and compiler, and copied to ``out_file`` when nothing changed (no recompilation).

    Returns
    -------
    Path of ``out_file``.

    Raises
    ------
    CompilerMissing
        If there is no compiler.
    RuntimeError
        If compilation fails (the compiler's message included).
    """
    compiler = find_compiler(platform)
    sources = [Path(s) for s in sources]
    out_file = Path(out_file)
    args = (list(CFLAGS) + list(PLATFORMS[platform].flags)
            + [f"-I{d}" for d in include_dirs] + [f"-D{d}" for d in defines] + list(extra_flags))
    cached = None
    if cache_dir is not None:
        digest = hashlib.sha256()
        digest.update(compiler.encode())
        digest.update(" ".join(args).encode())
        headers = sorted({h for d in include_dirs for h in Path(d).glob("*.h")}
                         | {h for s in sources for h in s.parent.glob("*.h")})
        for path in sources + headers:
            digest.update(path.name.encode())
            digest.update(path.read_bytes())
        cached = Path(cache_dir) / digest.hexdigest()[:24] / out_file.name
        if cached.is_file():
            out_file.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(cached, out_file)
            return out_file
    out_file.parent.mkdir(parents=True, exist_ok=True)
    cmd = [compiler, *args, "-shared", "-o", str(out_file), *map(str, sources), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"compiling {out_file.name} failed: {' '.join(cmd)}\n{proc.stderr}")
    if cached is not None:
        cached.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(out_file, cached)
    return out_file


# -- packaging -----------------------------------------------------------------------------------
DEFAULT_NATIVE_OUT = Path("build") / "fmu-native"

#: The FMI versions the native FMUs are built for (``--fmi-version``); 2 is the default.
FMI_VERSIONS = (2, 3)

#: Default output folder of each FMI version.
DEFAULT_NATIVE_OUTS = {2: DEFAULT_NATIVE_OUT, 3: Path("build") / "fmu-native-fmi3"}

#: The FMI headers compiled against, per version (shipped in each FMU's sources/ so that the FMU
#: compiles anywhere): fmpy's copy of the Modelica Association's standard headers
#: (BSD-2-Clause).
FMI_HEADERS_OF = {
    2: ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"),
    3: ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h"),
}
FMI_HEADERS = FMI_HEADERS_OF[2]

#: model identifier -> (source folders under fmu_src/native, Model Exchange too?). Every .c and
#: .h of a folder goes into the FMU; the generated equations only where the model uses them.
NATIVE_MODELS = {
    "WAcrobotPlant": (("fmi", "plant"), True),
    "WAcrobotController": (("fmi", "controller"), False),
    "WAcrobotReference": (("fmi", "reference"), False),
    "WAcrobotWheelErrors": (("fmi", "wheel_errors"), False),
}

#: Units the native flavour adds to the pythonfmu UnitDefinitions (the ME derivatives).
_EXTRA_UNITS = {"rad/s2": {"rad": "1", "s": "-2"}}


class NativeModelMissing(WAcrobotError, RuntimeError):
    """A native model's C sources are not there (yet)."""


def fmi_header_dir() -> Path:
    """fmpy's folder of FMI headers (``fmpy/c-code``)."""
    import fmpy
    return Path(fmpy.__file__).resolve().parent / "c-code"


def model_sources(name: str, model_files=None, fmi_version: int = 2) -> list:
    """The C sources and headers of model ``name`` that go into its FMU (flat names).

    Parameters
    ----------
    name : str
        Model identifier (its interface: the variables of the pythonfmu slave of that name).
    model_files : list of path, optional
        Other model sources for the same interface instead of ``fmu_src/native/<model>/``
        (the benchmark's do-nothing models of the same shape).
    fmi_version : {2, 3}
        Which FMI shim (``fmu_src/native/fmi/fmi<version>/``) goes beside the version-neutral
        core (``fmu_src/native/fmi/``); the model sources are the same for both.

    Raises
    ------
    NativeModelMissing
        If the model's folder has no FMI model (a ``const WacModel wac_model``) yet.
    """
    from . import codegen
    folders, _ = NATIVE_MODELS[name]
    layer = NATIVE_SRC / "fmi"
    files = sorted(p for p in layer.glob("*.[ch]") if p.is_file())
    files += sorted(p for p in (layer / f"fmi{fmi_version}").glob("*.[ch]") if p.is_file())
    if model_files is None:
        for folder in folders[1:]:
            files += sorted(p for p in (NATIVE_SRC / folder).glob("*.[ch]") if p.is_file())
    else:
        files += [Path(p) for p in model_files]
    model_files = [p for p in files if layer not in p.parents]
    if not any("const WacModel wac_model" in p.read_text(encoding="utf-8")
               for p in model_files):
        raise NativeModelMissing(
            f"{name}: fmu_src/native/{folders[-1]}/ defines no FMI model yet (no "
            "'const WacModel wac_model', see fmu_src/native/fmi/model_api.h)")
    generated = codegen.OUT_DIR
    files.append(generated / f"{name}_variables.h")
    text = "".join(p.read_text(encoding="utf-8") for p in model_files)
    if "wacrobot_equations.h" in text:
        files += [generated / codegen.HEADER_NAME, generated / codegen.SOURCE_NAME]
    if codegen.CONTROLLER_HEADER_NAME in text:
        files.append(generated / codegen.CONTROLLER_HEADER_NAME)
    names = [p.name for p in files]
    duplicates = {n for n in names if names.count(n) > 1}
    if duplicates:
        raise RuntimeError(f"{name}: source names must be unique in sources/: {duplicates}")
    return files


def _guid(name: str, files, description_xml: bytes) -> str:
    """A GUID that changes whenever a source or the model description changes."""
    digest = hashlib.sha256(name.encode())
    for path in files:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    digest.update(description_xml)
    return "{" + str(uuid.UUID(bytes=digest.digest()[:16], version=5)) + "}"


def model_description(name: str, sources, guid: str | None = None) -> ET.Element:
    """modelDescription.xml of the native FMU ``name``: the pythonfmu slave's variables, units,
    descriptions, start values, DefaultExperiment and ModelStructure, with the native
    capabilities (ME for the plant, FMU state, directional derivatives) and SourceFiles."""
    from . import codegen
    slave = codegen.slave_instance(name)
    root = slave.to_xml()
    _, has_me = NATIVE_MODELS[name]
    root.set("guid", guid or "{00000000-0000-0000-0000-000000000000}")
    root.set("generationTool", "wacrobot native build (scenarios/packaging/native.py, C99)")
    root.attrib.pop("generationDateAndTime", None)
    cs = root.find("CoSimulation")
    for key in list(cs.attrib):
        del cs.attrib[key]
    cs.attrib.update({
        "modelIdentifier": name, "needsExecutionTool": "false",
        "canHandleVariableCommunicationStepSize": "true", "canInterpolateInputs": "false",
        "maxOutputDerivativeOrder": "0", "canRunAsynchronuously": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canNotUseMemoryManagementFunctions": "true", "canGetAndSetFMUstate": "true",
        "canSerializeFMUstate": "true", "providesDirectionalDerivative": "false"})
    c_files = [p.name for p in sources if p.suffix == ".c"]

    def add_sources(element):
        files = ET.SubElement(element, "SourceFiles")
        for file_name in c_files:
            ET.SubElement(files, "File", {"name": file_name})

    add_sources(cs)
    variables = root.find("ModelVariables")
    n_declared = len(variables)
    if has_me:
        me = ET.Element("ModelExchange", {
            "modelIdentifier": name, "needsExecutionTool": "false",
            "completedIntegratorStepNotNeeded": "true",
            "canBeInstantiatedOnlyOncePerProcess": "false",
            "canNotUseMemoryManagementFunctions": "true", "canGetAndSetFMUstate": "true",
            "canSerializeFMUstate": "true", "providesDirectionalDerivative": "true"})
        add_sources(me)
        root.insert(list(root).index(cs), me)
        index = {v.get("name"): i + 1 for i, v in enumerate(variables)}
        units = root.find("UnitDefinitions")
        present = {u.get("name") for u in units}
        for unit, base in _EXTRA_UNITS.items():
            if unit not in present:
                ET.SubElement(ET.SubElement(units, "Unit", {"name": unit}), "BaseUnit", base)
        derivatives = []
        for k, (var_name, unit, desc, state) in enumerate(
                codegen.NATIVE_EXTRA_VARIABLES.get(name, ())):
            sv = ET.SubElement(variables, "ScalarVariable", {
                "name": var_name, "valueReference": str(n_declared + k), "description": desc,
                "causality": "local", "variability": "continuous", "initial": "calculated"})
            ET.SubElement(sv, "Real", {"unit": unit, "derivative": str(index[state])})
            derivatives.append((n_declared + k + 1, state))
        structure = root.find("ModelStructure")
        der_node = ET.Element("Derivatives")
        for der_index, state in derivatives:
            attrib = {"index": str(der_index)}
            if state.startswith("theta"):   # der(theta_i) = omega_i
                attrib.update(dependencies=str(index["omega" + state[-1]]),
                              dependenciesKind="dependent")
            ET.SubElement(der_node, "Unknown", attrib)
        initial = structure.find("InitialUnknowns")
        structure.insert(list(structure).index(initial), der_node)
        for der_index, _ in derivatives:
            ET.SubElement(initial, "Unknown", {"index": str(der_index)})
    ET.indent(root)
    return root


def _xml_bytes(root: ET.Element) -> bytes:
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")


def _check_fmi_version(fmi_version) -> int:
    if fmi_version not in FMI_VERSIONS:
        raise ValueError(f"FMI version {fmi_version!r} is not built; known: "
                         f"{', '.join(map(str, FMI_VERSIONS))}")
    return int(fmi_version)


def _descriptions(name: str, sources, fmi_version: int) -> tuple:
    """(modelDescription.xml bytes, GUID / instantiation token, extra files under sources/).

    The token hashes the sources and the description, so that a binary and a description of
    different builds refuse each other at instantiation."""
    from .descriptions import build_description, fmi3_model_description
    draft = model_description(name, sources)
    if fmi_version == 3:
        draft = fmi3_model_description(draft, "{draft}", NATIVE_MODELS[name][1])
    guid = _guid(name, sources, _xml_bytes(draft))
    fmi2 = model_description(name, sources, guid)
    if fmi_version == 2:
        return _xml_bytes(fmi2), guid, {}
    c_files = [p.name for p in sources if p.suffix == ".c"]
    return (_xml_bytes(fmi3_model_description(fmi2, guid, NATIVE_MODELS[name][1])), guid,
            {"buildDescription.xml": _xml_bytes(build_description(name, c_files))})


def build_native_fmu(name: str, out_dir=None, cache_dir=None, model_files=None,
                     platforms=None, fmi_version: int = 2) -> Path:
    """Build the native FMU ``name`` into ``out_dir``/``name``.fmu; return its path.

    ``model_files``: other model sources of the same interface (see :func:`model_sources`).
    ``platforms``: the binaries it carries (names of :data:`platforms.PLATFORMS`); default:
    Linux, and Windows when the mingw-w64 cross compiler is installed. Each Windows DLL is
    checked (:func:`platforms.check_windows_dll`) before it goes in.
    ``fmi_version``: 2 (default; ``out_dir`` defaults to ``build/fmu-native``) or 3
    (``build/fmu-native-fmi3``): the same model sources with the FMI 3.0 shim, an FMI 3.0
    model description and ``sources/buildDescription.xml``.

    Raises
    ------
    NativeModelMissing, CompilerMissing, RuntimeError, ValueError
    """
    from scenarios.run_output import scratch_folder

    if name not in NATIVE_MODELS:
        raise ValueError(f"unknown native FMU {name!r}; known: {sorted(NATIVE_MODELS)}")
    fmi_version = _check_fmi_version(fmi_version)
    targets, _ = resolve_platforms(platforms)
    sources = model_sources(name, model_files, fmi_version)
    headers = [fmi_header_dir() / h for h in FMI_HEADERS_OF[fmi_version]]
    md, guid, extra_sources = _descriptions(name, sources, fmi_version)
    out_dir = Path(out_dir) if out_dir is not None else DEFAULT_NATIVE_OUTS[fmi_version]
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"{name}.fmu"
    with scratch_folder(f"native_{name}") as stage:
        src_dir = stage / "sources"
        src_dir.mkdir()
        for path in sources + headers:
            shutil.copy2(path, src_dir / path.name)
        (src_dir / "wacrobot_guid.h").write_text(
            "/* GENERATED by scenarios/packaging/native.py: the GUID of this build's "
            "modelDescription.xml */\n#define WAC_GUID \"" + guid + "\"\n", encoding="utf-8")
        for file_name, data in extra_sources.items():
            (src_dir / file_name).write_bytes(data)
        (stage / "modelDescription.xml").write_bytes(md)
        version_text = f"{fmi_version}.0"
        for platform in targets:
            binary = (stage / "binaries" / binary_folder(platform, version_text)
                      / f"{name}{PLATFORMS[platform].suffix}")
            compile_shared_library(sorted(src_dir.glob("*.c")), binary, include_dirs=[src_dir],
                                   cache_dir=cache_dir, platform=platform)
            if platform == "win64":
                check_windows_dll(binary, version_text)
        tmp_fmu = out_dir / f".{name}.fmu.part"
        with zipfile.ZipFile(tmp_fmu, "w", zipfile.ZIP_DEFLATED) as zf:
            for path in sorted(stage.rglob("*")):
                if path.is_file():
                    zf.write(path, path.relative_to(stage).as_posix())
        tmp_fmu.replace(target)
    return target


def build_native_fmus(out_dir=None, names=None, cache_dir=None, platforms=None,
                      fmi_version: int = 2):
    """Build every native FMU whose model exists, with the binaries of ``platforms`` (default:
    see :func:`build_native_fmu`), for FMI ``fmi_version`` (2 or 3).

    Returns
    -------
    built : dict
        model identifier -> path of the .fmu
    missing : dict
        model identifier -> why it was not built (its C model is not written yet)
    """
    built, missing = {}, {}
    for name in (names or NATIVE_MODELS):
        try:
            built[name] = build_native_fmu(name, out_dir, cache_dir=cache_dir,
                                           platforms=platforms, fmi_version=fmi_version)
        except NativeModelMissing as exc:
            if names is not None:
                raise
            missing[name] = str(exc)
    return built, missing


def cli_build_native(out=None, platforms=None, cache_dir=None, fmi_version: int = 2) -> int:
    """``wacrobot build --native [--platforms linux64,win64] [--fmi-version 2|3]``: one line per
    FMU; exit 2 without a compiler for a platform asked for (the line names the package to
    install). ``cache_dir``: see :func:`compile_shared_library` (the tests' build cache)."""
    import sys
    try:
        fmi_version = _check_fmi_version(fmi_version)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = Path(out) if out else DEFAULT_NATIVE_OUTS[fmi_version]
    try:
        targets, skipped = resolve_platforms(platforms)
        if skipped:
            print(f"note: the FMUs carry {', '.join(targets)} binaries only: no compiler for "
                  + "; ".join(f"{p} (install {PLATFORMS[p].package})" for p in skipped),
                  file=sys.stderr)
        built, missing = build_native_fmus(out, platforms=targets, cache_dir=cache_dir,
                                           fmi_version=fmi_version)
    except (CompilerMissing, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(f"error: {str(exc).splitlines()[0]}", file=sys.stderr)
        print(str(exc), file=sys.stderr)
        return 1
    # The binaries/ folder names of the FMU's own version, as a user finds them in the archive.
    folders = [t if fmi_version == 2 else PLATFORMS[t].fmi3_folder for t in targets]
    for name, path in built.items():
        print(f"built {name} (native, FMI {fmi_version}.0, {', '.join(folders)}): {path}")
    for why in missing.values():
        print(f"not built: {why}", file=sys.stderr)
    return 1 if missing else 0


def _newest_native_source() -> float:
    """mtime of the newest file the native FMUs are made of (C sources, the declarations)."""
    root = NATIVE_SRC.parent
    files = [p for p in NATIVE_SRC.rglob("*.[ch]")]
    files += list((root / "slaves").glob("*.py")) + list((root / "runtime").glob("*.py"))
    files.append(Path(__file__))
    return max(p.stat().st_mtime for p in files)


def folder_fmi_version(fmu_dir, names=tuple(NATIVE_MODELS)):
    """The FMI major version (2, 3) of the FMUs ``names`` already in ``fmu_dir``, None if there
    is none (or none readable); the first one found decides."""
    for name in names:
        path = Path(fmu_dir) / f"{name}.fmu"
        try:
            with zipfile.ZipFile(path) as zf:
                root = ET.fromstring(zf.read("modelDescription.xml"))
        except (OSError, KeyError, zipfile.BadZipFile, ET.ParseError):
            continue
        version = root.get("fmiVersion", "")
        if version[:1].isdigit():
            return int(version[:1])
    return None


def ensure_native_fmus(fmu_dir=None, names=tuple(NATIVE_MODELS), quiet=False,
                       fmi_version=None) -> dict:
    """Paths of the native FMUs of FMI ``fmi_version`` in ``fmu_dir`` (default: that version's
    :data:`DEFAULT_NATIVE_OUTS` folder), (re)built first if missing or stale.

    ``fmi_version`` None: the version of the FMUs already in ``fmu_dir`` (a folder of FMI 3.0
    FMUs is rebuilt as FMI 3.0), else 2.

    Raises
    ------
    NativeModelMissing
        If a requested model has no C sources yet (the message names it).
    CompilerMissing
        If a build is needed and there is no C compiler.
    ValueError
        ``fmu_dir`` holds FMUs of the other FMI version than ``fmi_version`` (they are not
        replaced).
    """
    found = folder_fmi_version(fmu_dir, names) if fmu_dir is not None else None
    if fmi_version is None:
        fmi_version = found or 2
    fmi_version = _check_fmi_version(fmi_version)
    if found is not None and found != fmi_version:
        raise ValueError(f"{fmu_dir} holds FMI {found}.0 FMUs, not FMI {fmi_version}.0 ones "
                         f"(--fmi-version {fmi_version}); give a folder of FMI "
                         f"{fmi_version}.0 FMUs or another --fmu-dir")
    fmu_dir = Path(fmu_dir) if fmu_dir is not None else DEFAULT_NATIVE_OUTS[fmi_version]
    newest = _newest_native_source()
    stale = stale_fmus(fmu_dir, names, newest)
    if stale:
        from scenarios.packaging import check_rebuildable
        from scenarios.run_output import prepare_output_folder
        check_rebuildable(fmu_dir, stale, "native")      # never over a user's own FMU
        prepare_output_folder(fmu_dir)   # a file, an unwritable place: OutputError, one line
        if not quiet:
            print(f"building native {', '.join(stale)} (FMI {fmi_version}.0) into {fmu_dir} ...",
                  flush=True)
        for name in stale:
            build_native_fmu(name, fmu_dir, fmi_version=fmi_version)
    return {n: fmu_dir / f"{n}.fmu" for n in names}


def native_fmu_folder(fmu_dir=None, quiet=True, fmi_version=None) -> Path:
    """The folder of native FMUs a ``--native`` command uses: ``fmu_dir`` as given, else the
    default folder of ``fmi_version`` (:data:`DEFAULT_NATIVE_OUTS`) with the FMUs
    (re)built there if missing or stale."""
    if fmu_dir is not None:
        return Path(fmu_dir)
    fmi_version = _check_fmi_version(fmi_version or 2)
    ensure_native_fmus(None, quiet=quiet, fmi_version=fmi_version)
    return DEFAULT_NATIVE_OUTS[fmi_version]
