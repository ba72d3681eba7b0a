"""Shared benchmark helpers: timing, and the FMI plumbing floor of a trivial pythonfmu FMU.

Other benchmarks import this to report their FMU's cost per step against the floor of the same
call sequence (setReal of the inputs + doStep + getReal of the outputs):

    from benchmarks.common import plumbing_floor, time_fmu_steps
    floor = plumbing_floor(n_inputs=10, n_outputs=5)
    cost = time_fmu_steps(my_fmu, inputs=[...], outputs=[...])

Timings are the median over ``repeat`` batches of the per-call mean (robust to a busy machine);
they are not assertions, only numbers to report.
"""
from __future__ import annotations

import functools
import shutil
import statistics
import tempfile
import time
from pathlib import Path

# Imported before any FMU is instantiated: each pythonfmu instance prepends its resources folder
# (which holds a copy of pythonfmu without the binaries) to sys.path, and a later first import
# of pythonfmu.builder from there builds FMUs without binaries.
from pythonfmu import FmuBuilder

HERE = Path(__file__).resolve().parent
TRIVIAL_SCRIPT = HERE / "trivial_fmu.py"

__all__ = ["time_call", "build_trivial_fmu", "trivial_fmu", "time_fmu_steps", "plumbing_floor",
           "format_seconds"]


def time_call(fn, number=10000, repeat=7) -> float:
    """Median over ``repeat`` batches of the mean time [s] of one ``fn()`` call."""
    fn()                                    # warm-up (imports, caches)
    batches = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        batches.append((time.perf_counter() - t0) / number)
    return statistics.median(batches)


def build_trivial_fmu(out_dir) -> Path:
    """Build ``TrivialFmu.fmu`` from :mod:`benchmarks.trivial_fmu` into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return Path(FmuBuilder.build_FMU(TRIVIAL_SCRIPT, dest=out_dir / "TrivialFmu.fmu"))


@functools.cache
def trivial_fmu() -> Path:
    """Path of a TrivialFmu.fmu built once per process into a temporary folder."""
    folder = Path(tempfile.mkdtemp(prefix="wacrobot_bench_"))
    import atexit
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    return build_trivial_fmu(folder)


class _Instance:
    """An initialised fmpy FMU2Slave (logging on, default printing logger) for timing."""

    def __init__(self, fmu_path, start_values=None):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        md = read_model_description(str(fmu_path))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.dir = extract(str(fmu_path), unzipdir=tempfile.mkdtemp(prefix="wacrobot_bench_"))
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self.dir,
                             modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName="bench")
        self.fmu.instantiate(loggingOn=True)
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        if start_values:
            self.fmu.setReal([self.vr[k] for k in start_values], list(start_values.values()))
        self.fmu.exitInitializationMode()

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.dir, ignore_errors=True)


def time_fmu_steps(fmu_path, inputs, outputs, step=1e-3, input_values=None,
                   start_values=None, number=2000, repeat=7) -> float:
    """Seconds per (setReal(inputs) + doStep(step) + getReal(outputs)) on ``fmu_path``.

    Parameters
    ----------
    fmu_path : path
    inputs, outputs : sequence of str
        Variable names set and read every step.
    step : float
        Communication step [s].
    input_values : sequence of float, optional
        Values set every step (default zeros).
    start_values : dict, optional
        Set in initialisation mode (parameters, initial state).
    """
    inst = _Instance(fmu_path, start_values)
    try:
        fmu = inst.fmu
        in_vrs = [inst.vr[n] for n in inputs]
        out_vrs = [inst.vr[n] for n in outputs]
        values = list(input_values) if input_values is not None else [0.0] * len(in_vrs)
        clock = [0.0]
        set_real, do_step, get_real = fmu.setReal, fmu.doStep, fmu.getReal

        def one_step():
            set_real(in_vrs, values)
            do_step(clock[0], step)
            get_real(out_vrs)
            clock[0] += step

        return time_call(one_step, number=number, repeat=repeat)
    finally:
        inst.close()


def plumbing_floor(n_inputs, n_outputs, step=1e-3, number=2000, repeat=7) -> float:
    """Seconds per step of the same call sequence on the trivial FMU (n_inputs, n_outputs <= 16)."""
    if not (0 <= n_inputs <= 16 and 0 <= n_outputs <= 16):
        raise ValueError(f"the trivial FMU has 16 inputs and 16 outputs; asked for "
                         f"{n_inputs} inputs and {n_outputs} outputs")
    return time_fmu_steps(trivial_fmu(), [f"u{i}" for i in range(n_inputs)],
                          [f"y{i}" for i in range(n_outputs)], step=step, number=number,
                          repeat=repeat)


def format_seconds(seconds: float) -> str:
    """'12.3 us' style."""
    for unit, scale in (("s", 1.0), ("ms", 1e-3), ("us", 1e-6), ("ns", 1e-9)):
        if seconds >= scale:
            return f"{seconds / scale:.3g} {unit}"
    return f"{seconds:.3g} s"
