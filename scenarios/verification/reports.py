"""Reports of a verification: the console table, JUnit XML and JSON for CI systems.

JUnit XML (read by GitLab, Jenkins, GitHub test-report actions, Azure): one ``<testcase>`` per
reference case; a failing case has a ``<failure>`` whose message names the worst signal, the time
of its largest error, the error and the tolerance; an FMU that stopped with an FMI error gives
an ``<error>`` with the FMU's own messages.
"""
from __future__ import annotations

import datetime as _dt
import json
import math
import xml.etree.ElementTree as ET

from .compare import CaseResult, ComparisonRow, Verification

__all__ = ["format_table", "failure_message", "summary", "junit_xml", "write_junit",
           "as_json", "write_json"]


def format_table(rows) -> str:
    """Fixed-width table: case, signal, max error, tolerance, window, verdict."""
    header = (f"{'case':<22} {'signal':<11} {'max error':>11} {'at t [s]':>9} "
              f"{'tolerance':>10} {'window [s]':>10}  result")
    lines = [header, "-" * len(header)]
    for r in rows:
        at = f"{r.time:>9.4f}" if math.isfinite(r.time) else f"{'-':>9}"
        lines.append(f"{r.case:<22} {r.signal:<11} {r.max_error:>11.3e} {at} "
                     f"{r.tolerance:>10.1e} {r.window_end:>10.3f}  "
                     f"{'pass' if r.passed else 'FAIL'}" + (f"  ({r.note})" if r.note else ""))
    return "\n".join(lines)


def _row_message(r: ComparisonRow) -> str:
    if r.tolerance == 0.0:          # an input check
        return f"{r.signal}: {r.note}"
    at = f" at t = {r.time:.6g} s" if math.isfinite(r.time) else ""
    text = (f"{r.signal}: max error {r.max_error:.3e}{at} exceeds the tolerance "
            f"{r.tolerance:.1e} (window [0, {r.window_end:g}] s)")
    return text + (f" ({r.note})" if r.note else "")


def failure_message(result: CaseResult) -> str:
    """One line: the worst failing signal with time, error and tolerance, then the others."""
    if result.error:
        return f"the FMU stopped: {result.error}"
    failed = result.failed_rows
    if not failed:
        return ""
    text = _row_message(failed[0])
    if len(failed) > 1:
        text += "; also failing: " + ", ".join(r.signal for r in failed[1:])
    return text


def summary(verification: Verification) -> str:
    rows = verification.rows
    failed = [r for r in verification.results if not r.passed]
    n_failed_rows = sum(not r.passed for r in rows)
    text = f"{len(rows) - n_failed_rows}/{len(rows)} checks passed"
    errors = [r.case.name for r in verification.results if r.error]
    if errors:
        text += f"; the FMU stopped in {', '.join(errors)}"
    if failed:
        text += f"; FAILED: {', '.join(r.case.name for r in failed)}"
    return text


def junit_xml(verification: Verification) -> ET.ElementTree:
    """The verification as a JUnit XML tree (one testsuite, one testcase per case)."""
    model = verification.fmu.stem
    results = verification.results
    n_err = sum(1 for r in results if r.error)
    n_fail = sum(1 for r in results if not r.passed and not r.error)
    total = sum(r.wall_time for r in results)
    root = ET.Element("testsuites", name="wacrobot verify-plant", tests=str(len(results)),
                      failures=str(n_fail), errors=str(n_err), time=f"{total:.3f}")
    suite = ET.SubElement(root, "testsuite", name=f"verify-plant.{model}",
                          tests=str(len(results)), failures=str(n_fail), errors=str(n_err),
                          skipped="0", time=f"{total:.3f}",
                          timestamp=_dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"))
    props = ET.SubElement(suite, "properties")
    ET.SubElement(props, "property", name="fmu", value=str(verification.fmu))
    ET.SubElement(props, "property", name="reference_dir", value=str(verification.reference_dir))
    for r in results:
        case = ET.SubElement(suite, "testcase", classname=f"verify-plant.{model}",
                             name=r.case.name, time=f"{r.wall_time:.3f}")
        if r.error:
            el = ET.SubElement(case, "error", message=failure_message(r), type="FMIError")
            el.text = r.error
        elif not r.passed:
            el = ET.SubElement(case, "failure", message=failure_message(r),
                               type="ToleranceExceeded")
            el.text = "\n".join(_row_message(row) for row in r.failed_rows)
        out = ET.SubElement(case, "system-out")
        out.text = ((r.case.description + "\n" + format_table(r.rows)) if r.rows
                    else r.case.description)
    ET.indent(root)
    return ET.ElementTree(root)


def write_junit(path, verification: Verification):
    """Write the JUnit report (through a temporary file: a reader never sees half of it)."""
    from ..run_output import StagedFiles

    with StagedFiles() as staged:
        junit_xml(verification).write(staged.file(path), encoding="utf-8", xml_declaration=True)


def _number(x):
    return x if math.isfinite(x) else None     # JSON has no inf/nan: null


def as_json(verification: Verification) -> dict:
    """The verification as plain data (inf and NaN become null)."""
    return dict(
        fmu=str(verification.fmu), reference_dir=str(verification.reference_dir),
        passed=verification.passed, summary=summary(verification),
        cases=[dict(name=r.case.name, description=r.case.description, passed=r.passed,
                    error=r.error or None, message=failure_message(r) or None,
                    window_end=r.case.window_end, wall_time=round(r.wall_time, 6),
                    signals=[dict(signal=row.signal, max_error=_number(row.max_error),
                                  time=_number(row.time), tolerance=row.tolerance,
                                  passed=row.passed, note=row.note or None)
                             for row in r.rows])
               for r in verification.results])


def write_json(path, verification: Verification):
    """Write the JSON report (through a temporary file), marked as this command's."""
    from ..run_output import FILE_MARK_KEY, write_text_atomic

    data = {FILE_MARK_KEY: "wacrobot verify-plant", **as_json(verification)}
    write_text_atomic(path, json.dumps(data, indent=2) + "\n")
