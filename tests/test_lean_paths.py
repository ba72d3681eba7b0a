"""What the fast paths leave out: the modules a native run imports (docs/performance.md).

No timing is asserted here (speed is measured in ``benchmarks/``); these tests pin the
structural reasons a run is fast, so that a change that brings the cost back fails loudly.
"""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap

#: Top-level packages a native ``run --no-figures --no-animation`` has no use for: the
#: controller design (python-control, which pulls in scipy.signal), drawing, sweeps, symbolic
#: code generation. Each costs from 0.1 s to over 1 s to import.
HEAVY = ("control", "scipy", "matplotlib", "dask", "distributed", "sympy", "pandas")


def _modules_after(argv, cwd) -> tuple[int, list[str]]:
    """Exit code and the sorted top-level modules loaded after ``wacrobot <argv>``, run in a
    fresh interpreter (the test process has imported everything already)."""
    script = textwrap.dedent(f"""
        import json, sys
        from scenarios.cli import main
        code = main({argv!r})
        print(json.dumps([code, sorted({{m.split('.')[0] for m in sys.modules}})]))
    """)
    done = subprocess.run([sys.executable, "-c", script], cwd=cwd, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    code, modules = json.loads(done.stdout.strip().splitlines()[-1])
    return code, modules


def test_native_run_without_drawing_imports_no_heavy_module(native_fmu_dir, tmp_path):
    code, modules = _modules_after(
        ["run", "wheels", "--native", "--fmu-dir", str(native_fmu_dir), "--no-figures",
         "--no-animation", "--quiet", "--out", str(tmp_path / "out")], tmp_path)
    assert code == 0
    # The run did happen (so the modules below are those of a complete run, not of an error).
    metrics = json.loads((tmp_path / "out" / "wheels" / "metrics.json").read_text())
    assert metrics["status"] == "ok" and metrics["rows"] == 12001
    assert "numpy" in modules and "fmpy" in modules        # the probe sees real imports
    assert [m for m in HEAVY if m in modules] == []


def test_cli_help_imports_no_heavy_module(tmp_path):
    """Listing the commands imports every command module: none may pull in a heavy one."""
    script = textwrap.dedent("""
        import json, sys
        from scenarios.cli import build_parser
        build_parser()
        print(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))
    """)
    done = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    modules = json.loads(done.stdout)
    assert [m for m in HEAVY if m in modules] == []
