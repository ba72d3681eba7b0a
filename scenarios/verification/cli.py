"""The verification commands: ``verify-plant``, ``make-reference``, ``export-cross-check``.

Exit codes (all three): 0 success, 1 the plant failed a check (verify-plant only), 2 bad input
(missing or wrong FMU, malformed case, missing sympy, unwritable report); bad input is one line
on stderr, never a traceback.
"""
from __future__ import annotations

import sys
from pathlib import Path

from ..input_files import missing_file_reason

__all__ = ["register", "DEFAULT_FMU"]

DEFAULT_FMU = Path("build") / "fmu" / "WAcrobotPlant.fmu"


def _error(message) -> int:
    print(f"error: {message}", file=sys.stderr)
    return 2


#: The command whose mark the report files carry (scenarios.run_output.file_owner).
REPORT_COMMAND = "wacrobot verify-plant"


def _writable(path, option):
    """Refuse a report path that cannot be written before the cases run (minutes, for ME)."""
    import os

    parent = Path(path).resolve().parent
    if not parent.is_dir():
        raise FileNotFoundError(f"{option} {path}: folder {parent} does not exist")
    if Path(path).is_dir():
        raise FileNotFoundError(f"{option} {path}: is a folder; give the report's file name")
    if not os.access(parent, os.W_OK):
        raise FileNotFoundError(f"{option} {path}: folder {parent} is not writable")


def register(subparsers):
    p = subparsers.add_parser(
        "verify-plant", help="compare a plant FMU with the reference traces",
        description="Run the plant FMU through every reference case with fmpy and print the "
                    "max error per signal against its tolerance. Exit code 0 if every check "
                    "passes, 1 if any fails, 2 for bad input (FMU or references missing or "
                    "wrong). The cases shipped with the package are used unless "
                    "--reference-dir is given.")
    p.add_argument("fmu", nargs="?", default=str(DEFAULT_FMU),
                   help="plant FMU (default: %(default)s)")
    p.add_argument("--reference-dir", default=None, metavar="DIR",
                   help="folder of <case>.json + <case>.csv, e.g. made by make-reference "
                        "(default: the cases shipped with wacrobot)")
    p.add_argument("--case", action="append", dest="cases", metavar="NAME",
                   help="run only this case (repeatable; default: every case)")
    p.add_argument("--junit-xml", metavar="FILE",
                   help="also write a JUnit XML report (one test case per reference case; "
                        "default: none)")
    p.add_argument("--json", metavar="FILE", help="also write the results as JSON (default: none)")
    p.add_argument("--model-exchange", action="store_true",
                   help="drive the FMU's Model Exchange interface, integrated by fmpy's CVode "
                        "(rtol 1e-12), instead of co-simulation (the native plant has both)")
    p.set_defaults(func=_cli_verify)

    p = subparsers.add_parser(
        "make-reference", help="integrate case definitions into reference traces",
        description="Integrate each case definition (JSON: initial state, torque laws, step, "
                    "stop time, parameters; see docs/ci.md) with the independent sympy-derived "
                    "model (scipy DOP853, rtol = atol = 1e-12) and write <name>.json and "
                    "<name>.csv into DIR, for `verify-plant --reference-dir DIR`. Needs sympy "
                    "(pip install \"wacrobot[reference]\"). Exit code 2 for bad input.")
    p.add_argument("definitions", nargs="+", metavar="CASE.json", help="case definition(s)")
    p.add_argument("-o", "--out", required=True, metavar="DIR", help="output folder")
    p.set_defaults(func=_cli_make_reference)

    p = subparsers.add_parser(
        "export-cross-check", help="write plant FMUs in the FMI cross-check layout",
        description="Write plant FMU(s) as fmus/2.0/<cs|me>/<platform>/<tool>/<version>/<Model>/ "
                    "(one folder per platform the FMU has a binary for) with <Model>.fmu, "
                    "_in.csv, _ref.csv, _ref.opt and ReadMe.md below DIR, for "
                    "an experiment the FMU's own defaults and the input file define; check it "
                    "with `python -m fmpy.cross_check --simulate --fmus_dir DIR`. Needs sympy. "
                    "Exit code 2 for bad input.")
    p.add_argument("out", metavar="DIR", help="repository root to write into")
    p.add_argument("--fmu", action="append", dest="fmus", metavar="FMU",
                   help=f"plant FMU to export (repeatable; default: {DEFAULT_FMU})")
    p.add_argument("--type", action="append", dest="types", choices=("cs", "me"),
                   help="FMI type(s) to export where the FMU has them (default: both)")
    p.add_argument("--platform", action="append", dest="platforms",
                   choices=("linux64", "win64", "darwin64"),
                   help="platform folder(s) to write, each needing the FMU's binary for it "
                        "(repeatable; default: every platform the FMU carries a binary for, "
                        "e.g. linux64 and win64 for a native FMU built with mingw-w64)")
    p.add_argument("--tool", help="tool folder name (default: from generationTool)")
    p.add_argument("--tool-version", help="tool version folder (default: from generationTool)")
    p.add_argument("--step-size", type=float, default=None, metavar="S",
                   help="communication step [s] (default: the FMU's DefaultExperiment step, "
                        "doubled up to 1000 steps, as fmpy's cross-check runner does)")
    p.add_argument("--stop-time", type=float, default=None, metavar="S",
                   help="stop time [s] (default: the FMU's DefaultExperiment, else 5)")
    p.set_defaults(func=_cli_export)


def _cli_verify(args) -> int:
    from ..engine.stepper import FmuContractError
    from .cases import CaseError
    from .compare import verify_fmu
    from .reports import format_table, summary, write_json, write_junit
    from .traces import TraceError

    fmu = Path(args.fmu)
    if missing_file_reason(fmu):
        hint = " (run `wacrobot build` first)" if not fmu.exists() else ""
        return _error(f"plant FMU {fmu}: {missing_file_reason(fmu)}{hint}")
    from ..run_output import OutputError, check_output_files

    try:
        reports = {"--junit-xml": args.junit_xml, "--json": args.json}
        for option, path in reports.items():
            if path:
                _writable(path, option)
        # Only an earlier report of this command is replaced (the single-file rule).
        check_output_files(REPORT_COMMAND, reports)
        if getattr(args, "model_exchange", False):
            from .verify_me import verify_fmu_me
            result = verify_fmu_me(fmu, args.reference_dir, args.cases, echo=sys.stdout)
        else:
            result = verify_fmu(fmu, args.reference_dir, args.cases, echo=sys.stdout)
    except (FileNotFoundError, CaseError, TraceError, FmuContractError, ValueError,
            OutputError) as exc:
        return _error(exc)
    print(f"plant FMU: {fmu}\nreference: {result.reference_dir} ({len(result.results)} cases)")
    print(format_table(result.rows))
    for r in result.results:
        if r.error:
            print(f"{r.case.name}: the FMU stopped: {r.error}")
    print(summary(result))
    try:
        if args.junit_xml:
            write_junit(args.junit_xml, result)
        if args.json:
            write_json(args.json, result)
    except OSError as exc:
        return _error(f"cannot write the report: {exc}")
    return 0 if result.passed else 1


def _cli_make_reference(args) -> int:
    from ..run_output import FolderRules, OutputError, OutputLock, prepare_output_folder
    from .cases import CaseError, _read_json, load_case
    from .make_reference import ReferenceUnavailable, make_reference, prepare_case

    for definition in args.definitions:
        if not Path(definition).is_file():
            return _error(f"case definition not found: {definition}")
    try:
        written = {}         # case name -> the definition that writes it
        for definition in args.definitions:
            name = load_case(definition, require_window=False).name
            try:            # every value checked before the folder is created or claimed
                prepare_case(_read_json(Path(definition)))
            except CaseError as exc:
                raise CaseError(f"{definition}: {exc}") from None
            if name in written:
                return _error(f"{definition}: case {name!r} is also defined by "
                              f"{written[name]}: both would write {name}.json and {name}.csv")
            written[name] = definition
        rules = FolderRules("wacrobot make-reference",
                            names=[f"{n}{ext}" for n in written for ext in (".json", ".csv")])
        out = prepare_output_folder(args.out, rules)
        with OutputLock(out, command=rules.command, rules=rules):
            for definition in args.definitions:
                make_reference(definition, out, echo=sys.stdout)
    except (CaseError, ReferenceUnavailable, OutputError, OSError) as exc:
        return _error(exc)
    except RuntimeError as exc:
        return _error(exc)
    return 0


def _cli_export(args) -> int:
    from ..engine.stepper import FmuContractError
    from .cases import CaseError
    from .cross_check import FMI_TYPES, export_cross_check
    from .make_reference import ReferenceUnavailable

    fmus = args.fmus or [str(DEFAULT_FMU)]
    for fmu in fmus:
        if missing_file_reason(fmu):
            hint = " (run `wacrobot build` first)" if not Path(fmu).exists() else ""
            return _error(f"FMU {fmu}: {missing_file_reason(fmu)}{hint}")
    try:
        exported = export_cross_check(
            args.out, fmus, fmi_types=tuple(args.types or FMI_TYPES), tool=args.tool,
            tool_version=args.tool_version,
            step_size=args.step_size,
            stop_time=args.stop_time, platforms=args.platforms)
    except (FileNotFoundError, FmuContractError, CaseError, ReferenceUnavailable, ValueError,
            RuntimeError, OSError) as exc:
        return _error(exc)
    for item in exported:
        print(f"{item.fmi_type}: {item.folder}")
    return 0
