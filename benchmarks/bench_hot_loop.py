"""What a Python method per FMI call would cost the master's hot loop (issue 22).

Run from the repository root: ``python benchmarks/bench_hot_loop.py [--fmu-dir DIR]`` (the
native FMUs of ``wacrobot build --native``; built into a temporary folder without it).

The master's loop (``scenarios/engine/master.py``, ``_Run._python_loop``) calls the FMI
functions in place through ready ctypes prototypes. This times, on the native plant FMU in one
process, alternating, median of rounds: (1) ``f_get(*get_args)`` as the loop calls it, and (2) the
same call through a small method (``inst.get_outputs()``-style: a bound-method call that looks
the function and arguments up on the instance). The difference is what writing the loop as
method calls would add per FMI call; a master step makes six (set, step, get per FMU).
Numbers only, nothing asserted.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import timeit
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from scenarios.engine.master import FMUSpec, Master  # noqa: E402


class _Calls:
    """The instance's call, once in place and once through a method."""

    def __init__(self, inst):
        self.inst = inst

    def get_outputs(self):
        inst = self.inst
        return inst.f_get(*inst.get_args)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu-dir", help="native FMUs (default: build into a temp dir)")
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args(argv)
    if args.fmu_dir:
        folder = Path(args.fmu_dir)
    else:
        from scenarios.packaging.native import build_native_fmus
        folder = Path(tempfile.mkdtemp(prefix="wacrobot_bench_hot_"))
        build_native_fmus(folder, names=["WAcrobotPlant"])
    plant = folder / "WAcrobotPlant.fmu"
    master = Master([FMUSpec("plant", str(plant))], [], ["plant.tau1", "plant.tau2"],
                    [("x", "plant.x")], 1e-3, 1e-3)
    captured: dict = {}

    # One run to get a bound, initialised instance; keep it to time its calls.
    import numpy as np

    from scenarios.engine import master as master_module
    original = master_module._Run.step_all

    def grab(self):
        inst = self.instances[0]
        calls = _Calls(inst)
        f_get, get_args = inst.f_get, inst.get_args
        inplace, method = [], []
        for _ in range(args.rounds):
            inplace.append(min(timeit.repeat(lambda: f_get(*get_args), number=20000,
                                             repeat=3)) / 20000)
            method.append(min(timeit.repeat(calls.get_outputs, number=20000, repeat=3)) / 20000)
        captured["times"] = (statistics.median(inplace), statistics.median(method))
        return original(self)

    master_module._Run.step_all = grab
    try:
        master.run(np.zeros((2, 2)))
    finally:
        master_module._Run.step_all = original
    t_in, t_method = captured["times"]
    extra = t_method - t_in
    print(f"fmi2GetReal of 9 outputs in place {t_in * 1e6:.3f} us, through a method "
          f"{t_method * 1e6:.3f} us: +{extra * 1e6:.3f} us per call "
          f"({extra / t_in:.0%} of the call; x6 calls per master step = {6 * extra * 1e6:.2f} us)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
