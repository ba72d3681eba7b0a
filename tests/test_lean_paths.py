"""What the fast paths leave out: the modules a native run imports (docs/performance.md).

No timing is asserted here (speed is measured in ``benchmarks/``); these tests pin the
structural reasons a run is fast, so that a change that brings the cost back fails loudly.
"""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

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


def test_only_a_command_line_run_freezes_its_objects_for_the_exit(tmp_path):
    """``wacrobot`` from the command line (argv None) leaves its objects out of the exit-time
    collections (gc.freeze: 0.2-0.3 s after a sweep); main(argv) from a program does not, as
    its caller goes on and its garbage must stay collectable."""
    script = textwrap.dedent("""
        import gc, json, sys
        from scenarios.cli import main
        sys.argv = ["wacrobot", "manifold", "--out", "fig.png"]
        code = main()
        frozen = gc.get_freeze_count()
        gc.unfreeze()
        again = main(["manifold", "--out", "fig2.png"])
        print(json.dumps([code, frozen, again, gc.get_freeze_count()]))
    """)
    done = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    code, frozen, again, frozen_after_program_call = json.loads(done.stdout.splitlines()[-1])
    assert (code, again) == (0, 0)
    assert frozen > 1000                       # the command's objects (numpy, matplotlib ...)
    assert frozen_after_program_call == 0


def _small_sweep(design_varies=True):
    from scenarios.sweep.spec import sweep_from_dict

    # Plant and controller values both vary (the controller redesigns for every draw), over
    # two steps and both couplings; one draw falls (a large m3 with a coarse step diverges).
    # Without design_varies only the plant varies: the reset controller keeps its design.
    controller = {"controller.Q2": {"distribution": "uniform", "low": 50.0, "high": 150.0}} \
        if design_varies else {}
    return sweep_from_dict({
        "scenario": "wheels-and-arm", "samples": 3, "seed": 7,
        "set": {"stop_time": 2.0, "wheel.duration": 1.5, "wheel.blend": 0.5,
                "arm.duration": 1.5, "arm.blend": 0.5},
        "vary": {"plant.m3": {"distribution": "uniform", "low": 0.8, "high": 1.2,
                              "relative": True}, **controller,
                 "step": {"values": [0.001, 0.0125]},
                 "coupling": {"values": ["gauss-seidel", "jacobi"]}}}, source="small.toml")


@pytest.mark.parametrize("engine, folder, design_varies", [
    ("native", "native_fmu_dir", True), ("native", "native_fmu_dir", False),
    ("fmu", "fmu_dir", True)])
def test_a_sweep_that_keeps_its_instances_writes_todays_table(engine, folder, design_varies,
                                                              request, monkeypatch, tmp_path):
    """samples.csv of a sweep whose worker keeps reset FMU instances and steps in C equals,
    byte for byte, the table of the same sweep run as before: fresh instances for every run,
    the Python loop. Also where only the plant varies (the reset native controller then keeps
    its gain table from run to run)."""
    import warnings

    from scenarios.engine import master, step_loop
    from scenarios.sweep.driver import run_serial

    fmu_dir = request.getfixturevalue(folder)
    paths = {n: fmu_dir / f"{n}.fmu" for n in ("WAcrobotPlant", "WAcrobotController")}
    instantiations = []
    original = master._Instance.__init__

    def counting(self, *args, **kwargs):
        original(self, *args, **kwargs)
        instantiations.append(self.reused)

    monkeypatch.setattr(master._Instance, "__init__", counting)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # the coarse step is above the known limit
        monkeypatch.setattr(master, "_idle", {})     # instances kept by earlier tests aside
        monkeypatch.setattr(master, "_MAX_IDLE", 0)              # nothing kept: as before
        monkeypatch.setenv(step_loop.DISABLE_VARIABLE, "1")
        before = run_serial(_small_sweep(design_varies), tmp_path / "before", engine=engine,
                            fmu_paths=paths)
        assert not any(instantiations)
        instantiations.clear()
        monkeypatch.setattr(master, "_MAX_IDLE", 2)
        monkeypatch.delenv(step_loop.DISABLE_VARIABLE)
        try:
            now = run_serial(_small_sweep(design_varies), tmp_path / "now", engine=engine,
                             fmu_paths=paths)
        finally:
            master._free_idle()       # the instances this test kept (in its own pool)
    table = (tmp_path / "now" / "samples.csv").read_bytes()
    assert table == (tmp_path / "before" / "samples.csv").read_bytes()
    assert before.counts == now.counts and now.counts.get("ok", 0) >= 6
    assert now.counts.get("diverged", 0) >= 1           # a failed run does not poison the pool
    # Only the first run and the runs after a failure instantiate (a failed run's instances
    # are released, never kept).
    assert sum(instantiations) >= len(instantiations) - 2 * (1 + now.counts["diverged"])


def test_the_summary_wilson_interval_is_scipys_to_the_bit():
    """The sweep summary computes the Wilson interval itself (importing scipy.stats costs a
    second); its numbers are those of scipy's binomtest for every count."""
    from scipy.stats import binomtest

    from scenarios.sweep.summary import failure_interval

    for runs in (1, 2, 3, 7, 20, 59, 200, 1201):
        for failures in sorted({0, 1, runs // 3, runs // 2, runs - 1, runs}):
            ci = binomtest(failures, runs).proportion_ci(confidence_level=0.95,
                                                         method="wilson")
            assert failure_interval(failures, runs) == (failures / runs, float(ci.low),
                                                        float(ci.high))


def test_the_summary_spearman_correlation_is_scipys_to_the_bit():
    """The sweep summary's rank correlation without scipy.stats: scipy's spearmanr statistic,
    bit for bit, on continuous samples, on samples with many ties (grid-like keys, clipped
    metrics), tiny samples, and NaN for a constant sample."""
    import math
    import warnings

    from scipy.stats import spearmanr

    from scenarios.sweep.summary import spearman

    rng = np.random.default_rng(25)
    for n in (3, 4, 5, 17, 200, 1001):
        for ties in (None, 3, n // 2 + 1):
            x = rng.standard_normal(n)
            y = x ** 3 + rng.standard_normal(n)
            if ties:
                x = np.round(x * ties) / ties
                y = np.minimum(y, np.quantile(y, 0.7))
            assert spearman(x, y) == spearmanr(x, y).statistic, (n, ties)
            assert spearman(y, x) == spearmanr(y, x).statistic, (n, ties)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # scipy warns about the constant input
        assert math.isnan(spearmanr([1.0, 1.0, 1.0], [1.0, 2.0, 3.0]).statistic)
    assert math.isnan(spearman([1.0, 1.0, 1.0], [1.0, 2.0, 3.0]))
    assert spearman([1.0, 2.0, 3.0], [3.0, 2.0, 1.0]) == -1.0
