"""Variable tables of ``docs/importing.md``, generated from the FMUs' model descriptions.

``python -m scenarios.packaging.doc_tables`` builds the FMUs into a temporary folder (or reads
``--fmu-dir``) and rewrites every block between ``<!-- BEGIN variables MODEL -->`` and
``<!-- END variables MODEL -->`` of the document (the block ``WAcrobotClosedLoop``: the
interface of ``wacrobot export-closed-loop``'s FMU, made from freshly built native FMUs);
``--check`` only reports whether the document is up to date (tests run that check, so the
tables cannot drift from the FMUs).
Build tooling only: not bundled into the FMUs.
"""
from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

__all__ = ["DOC", "CLOSED_LOOP_BLOCK", "CLOSED_LOOP_SCENARIO", "variable_table",
           "generated_blocks", "update_doc"]

DOC = Path(__file__).resolve().parents[2] / "docs" / "importing.md"
_BLOCK = re.compile(r"(<!-- BEGIN variables (\w+) -->\n)(.*?)(<!-- END variables \2 -->)", re.S)
_ORDER = {"input": 0, "output": 1, "parameter": 2}


def _cell(text) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _start(v) -> str:
    if v.start is None:
        return ""
    if v.type == "Real":
        return f"{float(v.start):.10g}"
    return str(v.start)


def variable_table(fmu_path) -> str:
    """Markdown table (name, causality, type, unit, default, description) of one FMU."""
    from fmpy import read_model_description

    md = read_model_description(str(fmu_path))
    variables = sorted(md.modelVariables,
                       key=lambda v: (_ORDER.get(v.causality, 3), v.valueReference))
    lines = ["| name | causality | type | unit | default | description |",
             "|---|---|---|---|---|---|"]
    for v in variables:
        unit = v.unit or ("" if v.type != "Real" else "1")
        lines.append(f"| `{v.name}` | {v.causality} | {v.type} | {_cell(unit)} | "
                     f"{_cell(_start(v))} | {_cell(v.description or '')} |")
    return "\n".join(lines) + "\n"


def generated_blocks(fmu_dir) -> dict:
    """Model identifier -> table, for every FMU found in ``fmu_dir``."""
    return {p.stem: variable_table(p) for p in sorted(Path(fmu_dir).glob("*.fmu"))}


#: The block of the closed-loop FMU's interface (``wacrobot export-closed-loop``), shown for
#: this scenario.
CLOSED_LOOP_BLOCK = "WAcrobotClosedLoop"
CLOSED_LOOP_SCENARIO = "wheels-and-arm"


def update_doc(fmu_dir, doc=DOC, check=False, closed_loop=None) -> list:
    """Rewrite (or with ``check`` only compare) the generated blocks of ``doc``.

    ``closed_loop``: the closed-loop FMU of :data:`CLOSED_LOOP_SCENARIO` for the block
    :data:`CLOSED_LOOP_BLOCK`; without it that block is left as it is (it needs the native
    FMUs; ``tests/test_closed_loop_fmu.py`` checks it).

    Returns the model identifiers whose block was (or would be) changed. A block naming a model
    without an FMU in ``fmu_dir`` is an error.
    """
    doc = Path(doc)
    text = doc.read_text(encoding="utf-8")
    tables = generated_blocks(fmu_dir)
    if closed_loop is not None:
        tables[CLOSED_LOOP_BLOCK] = variable_table(closed_loop)
    changed = []

    def replace(match):
        model = match.group(2)
        if model == CLOSED_LOOP_BLOCK and closed_loop is None:
            return match.group(0)
        if model not in tables:
            raise ValueError(f"{doc}: block for {model} but no {model}.fmu in {fmu_dir}")
        if match.group(3) != tables[model]:
            changed.append(model)
        return match.group(1) + tables[model] + match.group(4)

    new = _BLOCK.sub(replace, text)
    if not check and new != text:
        doc.write_text(new, encoding="utf-8")
    return changed


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m scenarios.packaging.doc_tables",
                                     description="Regenerate the variable tables of "
                                                 "docs/importing.md from the FMUs.")
    parser.add_argument("--fmu-dir", help="read these FMUs (default: build fresh ones)")
    parser.add_argument("--doc", default=str(DOC), help="document to update (default: %(default)s)")
    parser.add_argument("--check", action="store_true", help="only report stale tables")
    args = parser.parse_args(argv)
    from scenarios.run_output import scratch_folder

    with scratch_folder("doc") as tmp:
        fmu_dir = args.fmu_dir
        if fmu_dir is None:
            from scenarios.packaging.build import build_fmus

            build_fmus(tmp)
            fmu_dir = tmp
        from scenarios.packaging.closed_loop import export_closed_loop

        closed_loop = export_closed_loop(CLOSED_LOOP_SCENARIO, Path(tmp) / "closed-loop.fmu",
                                         Path(tmp) / "native")
        changed = update_doc(fmu_dir, args.doc, check=args.check, closed_loop=closed_loop)
    if args.check:
        if changed:
            print(f"{args.doc}: stale variable tables for {', '.join(changed)}; run "
                  "`python -m scenarios.packaging.doc_tables`")
            return 1
        print(f"{args.doc}: variable tables up to date")
        return 0
    print(f"{args.doc}: updated {', '.join(changed) or 'nothing (already up to date)'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
