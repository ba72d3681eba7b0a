"""Functions a reader holds in one screen: the rule, in one place.

No function or method of ``plant/``, ``controller/``, ``fmu_src/`` or ``scenarios/`` has more
than :data:`MAX_LINES` lines of code, counted with ``ast`` from its ``def`` (decorators not
included) to its last line, without its docstring: a public function's numpydoc reference
(Parameters, Raises, doctested Examples) is documentation, not code to hold in one's head. A
nested function counts in its own length and in its parent's.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("plant", "controller", "fmu_src", "scenarios")
MAX_LINES = 80

#: "path::qualified.name" -> why it may be longer. Only a hot loop written out for speed, with
#: the benchmark figure that justifies it (issue 22); empty today.
EXCEPTIONS: dict[str, str] = {}


def code_lines(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """Lines from ``def`` to the function's last line, less the lines of its docstring."""
    total = node.end_lineno - node.lineno + 1
    first = node.body[0]
    if (isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant)
            and isinstance(first.value.value, str)):
        total -= first.end_lineno - first.lineno + 1
    return total


def functions(source: str):
    """(qualified name, line, code lines) of every function and method in ``source``."""
    found = []

    def visit(node, prefix):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                name = f"{prefix}{child.name}"
                found.append((name, child.lineno, code_lines(child)))
                visit(child, f"{name}.")
            elif isinstance(child, ast.ClassDef):
                visit(child, f"{prefix}{child.name}.")
            else:
                visit(child, prefix)

    visit(ast.parse(source), "")
    return found


def project_functions():
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            for name, line, length in functions(path.read_text(encoding="utf-8")):
                yield f"{rel}::{name}", line, length


def test_no_function_is_longer_than_a_screen():
    too_long = [f"{key} (line {line}): {length} lines" for key, line, length in project_functions()
                if length > MAX_LINES and key not in EXCEPTIONS]
    assert not too_long, (f"functions over {MAX_LINES} lines of code (split them into pieces "
                          "with one job each): " + "; ".join(too_long))


def test_every_exception_is_still_needed():
    lengths = {key: length for key, _, length in project_functions()}
    stale = [key for key in EXCEPTIONS if lengths.get(key, 0) <= MAX_LINES]
    assert not stale, f"exceptions for functions that are gone or short now: {stale}"


def _function(statements: int, docstring_lines: int = 0) -> str:
    """Source of ``def f():`` with a docstring of that many lines and ``statements`` lines."""
    doc = []
    if docstring_lines == 1:
        doc = ['    """One line."""']
    elif docstring_lines:
        doc = ['    """First.'] + ["    more"] * (docstring_lines - 2) + ['    """']
    return "\n".join(["def f():", *doc] + ["    x = 1"] * statements) + "\n"


@pytest.mark.parametrize("statements, doc, expected", [(79, 0, 80), (80, 0, 81), (80, 1, 81),
                                                 (80, 30, 81), (3, 100, 4)])
def test_the_count(statements, doc, expected):
    """The ``def`` line plus the statements, whatever the docstring's length."""
    ((name, line, length),) = functions(_function(statements, doc))
    assert (name, line, length) == ("f", 1, expected)


def test_methods_and_nested_functions_are_named_and_counted():
    source = ("class A:\n"
              "    def m(self):\n"
              "        def inner():\n"
              "            return 1\n"
              "        return inner\n")
    assert functions(source) == [("A.m", 2, 4), ("A.m.inner", 3, 2)]
