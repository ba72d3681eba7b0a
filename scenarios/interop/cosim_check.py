"""``wacrobot cosim-check``: the same scenario in libcosim (from the SSP file) and in our master.

The scenario is exported with :func:`scenarios.interop.ssp.export_ssp`, run in libcosim (Open
Simulation Platform, ``libcosimpy``; times are integer nanoseconds, the step comes from the SSD's
``osp:FixedStepAlgorithm`` annotation) and, with the very FMUs inside the archive, in our fmpy
master in Jacobi mode at the same step. Every signal must agree to the tolerance (1e-9 by
default); the command prints the largest difference per signal and exits non-zero on failure.

How the two align (see docs/importing.md, "Coupling"):

* libcosim's fixed-step algorithm is Jacobi: all FMUs step from t_k on the values transferred
  after the previous step, then outputs are transferred. Before the first step it propagates
  initial values along the connections in initialisation mode (so the plant publishes its initial
  state and the reference source r(t0) there) and transfers once more after
  exitInitializationMode, which hands the plant u_init = controller(y_0, r(t0)).
* The reference source FMU publishes r(t + h) after ``doStep(t, h)``, so the controller sees
  r(t_k) in its step from t_k, the value our master sets at t_k.
* A libcosim time-series sample j is taken after j steps (j = 0: after initialisation). For the
  plant and the reference source it is the value at t_j (master row j); the controller's torque
  sample j is the torque the plant applies over [t_j, t_j+1) (row j: the master records torques
  at the plant's inputs); the controller's calculated references in sample j + 1 were computed
  from the inputs at t_j (row j).
"""
from __future__ import annotations

import ctypes
import math
import sys
import time as _time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from plant.errors import WAcrobotError

__all__ = ["run_libcosim", "compare_with_master", "cosim_check", "CosimCheckReport",
           "SIGNALS", "DEFAULT_TOLERANCE", "LibcosimError"]

DEFAULT_TOLERANCE = 1e-9

#: result column -> (SSP component, variable, unit, alignment of libcosim samples with rows):
#: "sampled": sample j is row j, j = 0..N (values at t_j);
#: "applied": sample j is row j, j = 0..N-1 (torque applied over [t_j, t_j+1); the master's last
#: row repeats the last applied torque, libcosim's last sample is the next one);
#: "computed": sample j + 1 is row j, j = 0..N-1 (computed at the start of the step from t_j).
SIGNALS = {
    "theta1": ("plant", "theta1", "rad", "sampled"),
    "theta2": ("plant", "theta2", "rad", "sampled"),
    "theta3": ("plant", "theta3", "rad", "sampled"),
    "omega1": ("plant", "omega1", "rad/s", "sampled"),
    "omega2": ("plant", "omega2", "rad/s", "sampled"),
    "omega3": ("plant", "omega3", "rad/s", "sampled"),
    "theta3_abs": ("plant", "theta3_abs", "rad", "sampled"),
    "x": ("plant", "x", "m", "sampled"),
    "energy": ("plant", "energy", "J", "sampled"),
    "x_ref": ("reference", "x_ref", "m", "sampled"),
    "v_ref": ("reference", "v_ref", "m/s", "sampled"),
    "arm_ref": ("reference", "arm_ref", "rad", "sampled"),
    "arm_rate_ref": ("reference", "arm_rate_ref", "rad/s", "sampled"),
    "tau1": ("controller", "tau1", "N.m", "applied"),
    "tau2": ("controller", "tau2", "N.m", "applied"),
    "theta2_ref": ("controller", "theta2_ref", "rad", "computed"),
    "theta3_abs_ref": ("controller", "theta3_abs_ref", "rad", "computed"),
    "tau2_eq": ("controller", "tau2_eq", "N.m", "computed"),
}


class LibcosimError(WAcrobotError, RuntimeError):
    """libcosim could not load or run the system."""


def _last_error() -> str:
    from libcosimpy._internal import get_last_error_message

    try:
        return get_last_error_message()
    except Exception:  # pragma: no cover - the message is best effort
        return "(no message)"


def _samples(observer, slave: int, reference: int, count: int) -> tuple:
    """(steps, times_ns, values) of a real time series, starting at step 0.

    libcosimpy 0.0.6's ``time_series_real_samples`` trims its result by counting zero step
    numbers, which drops one genuine sample (step 0 is a real sample); call the C function
    directly and use the count it returns.
    """
    from libcosimpy._internal import libcosimc

    fn = libcosimc().cosim_observer_slave_get_real_samples
    fn.restype = ctypes.c_int64
    fn.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint32, ctypes.c_int64, ctypes.c_size_t,
                   ctypes.c_double * count, ctypes.c_int64 * count, ctypes.c_int64 * count]
    values = (ctypes.c_double * count)()
    steps = (ctypes.c_int64 * count)()
    times = (ctypes.c_int64 * count)()
    ptr = ctypes.cast(observer.ptr(), ctypes.c_void_p)
    n = fn(ptr, slave, reference, 0, count, values, steps, times)
    if n < 0:
        raise LibcosimError(f"reading samples failed: {_last_error()}")
    return np.array(steps[:n]), np.array(times[:n]), np.array(values[:n])


def run_libcosim(ssp_path, stop_time: float, step: float, start_time: float = 0.0) -> dict:
    """Run an SSP archive in libcosim; return sample arrays per :data:`SIGNALS` column.

    Returns
    -------
    dict
        Column -> array of the ``n_steps + 1`` samples (j = 0 after initialisation, j after j
        steps), plus ``"time"`` (seconds, from libcosim's integer nanoseconds).

    Raises
    ------
    LibcosimError
        If libcosim cannot load the system, a step fails, or the step it uses differs from
        ``step`` (i.e. it did not pick up the annotation).
    """
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)
    step_ns = round(step * 1e9)
    if step_ns <= 0 or abs(step_ns - step * 1e9) > 1e-3:
        raise LibcosimError(f"step {step} s is not a whole number of nanoseconds")
    n_steps = round((stop_time - start_time) / step)
    try:
        execution = CosimExecution.from_ssp_file(str(ssp_path))
    except AssertionError:
        raise LibcosimError(f"libcosim cannot load {ssp_path}: {_last_error()}") from None
    index = {info.name.decode(): info.index for info in execution.slave_infos()}
    refs = {name: {v.name.decode(): v.reference for v in execution.slave_variables(i)}
            for name, i in index.items()}
    observer = CosimObserver.create_time_series(buffer_size=n_steps + 2)
    execution.add_observer(observer)
    for component, variable, _, _ in SIGNALS.values():
        if component not in index or variable not in refs[component]:
            raise LibcosimError(f"the system has no {component}.{variable}")
        observer.start_time_series(index[component], refs[component][variable],
                                   CosimVariableType.REAL)
    if not execution.step():   # initialisation plus the first step
        raise LibcosimError(f"libcosim failed in the first step: {_last_error()}")
    first = execution.status().current_time - round(start_time * 1e9)
    if first != step_ns:
        raise LibcosimError(f"libcosim stepped {first} ns, expected {step_ns} ns: the "
                            "osp:FixedStepAlgorithm annotation was not used")
    stop_ns = round(start_time * 1e9) + n_steps * step_ns
    if n_steps > 1 and not execution.simulate_until(stop_ns):
        reached = execution.status().current_time * 1e-9
        raise LibcosimError(f"libcosim stopped at t = {reached:.6g} s: {_last_error()}")
    samples = {}
    times = None
    for column, (component, variable, _, _) in SIGNALS.items():
        steps, t_ns, values = _samples(observer, index[component], refs[component][variable],
                                       n_steps + 2)
        if len(values) != n_steps + 1 or steps[0] != 0 or steps[-1] != n_steps:
            raise LibcosimError(f"{component}.{variable}: got {len(values)} samples "
                                f"(steps {steps[:1]}..{steps[-1:]}), expected {n_steps + 1}")
        samples[column] = values
        times = t_ns
    samples["time"] = times * 1e-9
    return samples


@dataclass
class CosimCheckReport:
    """Largest |libcosim - master| per signal."""

    scenario: str
    step: float
    stop_time: float
    tolerance: float
    differences: dict          # column -> max abs difference
    libcosim_wall: float
    master_wall: float
    start_time: float = 0.0

    @property
    def ok(self) -> bool:
        return all(d <= self.tolerance for d in self.differences.values())

    def table(self) -> str:
        lines = [f"cosim-check {self.scenario}: libcosim (SSP, Jacobi fixed step) vs fmpy master "
                 f"(jacobi), h = {self.step:g} s, {self.start_time:g}..{self.stop_time:g} s, "
                 "tolerance "
                 f"{self.tolerance:g}",
                 f"{'signal':<16}{'unit':<7}{'max |diff|':>12}  result"]
        for column, diff in self.differences.items():
            unit = SIGNALS[column][2]
            verdict = "ok" if diff <= self.tolerance else "FAIL"
            lines.append(f"{column:<16}{unit:<7}{diff:>12.3e}  {verdict}")
        lines.append(f"wall time: libcosim {self.libcosim_wall:.2f} s, fmpy master "
                     f"{self.master_wall:.2f} s -> {'PASS' if self.ok else 'FAIL'}")
        return "\n".join(lines)


def compare_with_master(samples: dict, columns, data) -> dict:
    """Max |libcosim - master| per :data:`SIGNALS` column, rows aligned as documented above."""
    rows = len(data)
    differences = {}
    for column, (_, _, _, alignment) in SIGNALS.items():
        ours = data[:, list(columns).index(column)]
        theirs = samples[column]
        if len(theirs) != rows:
            raise ValueError(f"{column}: {len(theirs)} libcosim samples for {rows} master rows")
        if alignment == "applied":
            ours, theirs = ours[:rows - 1], theirs[:rows - 1]
        elif alignment == "computed":
            ours, theirs = ours[:rows - 1], theirs[1:]
        diff = np.abs(theirs - ours)
        differences[column] = float(np.max(diff)) if np.all(np.isfinite(diff)) else math.inf
    return differences


def _extract_fmus(ssp_path, folder: Path) -> dict:
    from scenarios.interop.ssp import INSTANCES

    paths = {}
    with zipfile.ZipFile(ssp_path) as archive:
        for model in INSTANCES.values():
            member = f"resources/{model}.fmu"
            target = folder / f"{model}.fmu"
            target.write_bytes(archive.read(member))
            paths[model] = target
    return paths


#: Why cosim-check has no FMI 3.0 variant (measured with libcosimpy 0.0.6: its SSP loader
#: answers "Unsupported feature: Unsupported FMI version for FMU ...").
FMI3_UNSUPPORTED = ("libcosim (libcosimpy 0.0.6) cannot load FMI 3.0 FMUs (it answers "
                    "'Unsupported FMI version'); cosim-check the FMI 2.0 build instead "
                    "(--native without --fmi-version)")


def _refuse_fmi3(fmu_paths: dict) -> None:
    from fmpy import read_model_description
    for path in fmu_paths.values():
        if str(read_model_description(str(path)).fmiVersion).startswith("3"):
            raise LibcosimError(f"{Path(path).name} is an FMI 3.0 FMU: {FMI3_UNSUPPORTED}")


def cosim_check(scenario, stop_time=None, ssp=None, fmu_dir=None,
                tolerance=DEFAULT_TOLERANCE, allow_large_run=False) -> CosimCheckReport:
    """Run ``scenario`` in libcosim and in the fmpy master (Jacobi) and compare.

    Parameters
    ----------
    scenario : Scenario or str
        A loaded scenario, a shipped name or a path to a scenario file.
    stop_time : float, optional
        Shorter (or longer) run than the scenario's; the SSP's DefaultExperiment keeps it.
    ssp : path, optional
        An archive exported before (default: export one now into a temporary folder).
    fmu_dir : path, optional
        FMUs to export (default: build them fresh).
    allow_large_run : bool
        Run more than :data:`scenarios.limits.MAX_STEPS` steps (``--allow-large-run``); a run
        whose rows do not fit in memory is refused anyway (:func:`scenarios.limits.check_run_size`,
        RunTooLarge, a ValueError).
    """
    from scenarios.interop.ssp import export_ssp
    from scenarios.runner import run_scenario_fmu
    from scenarios.spec import load_scenario

    if not hasattr(scenario, "references"):
        scenario = load_scenario(scenario)
    from scenarios.dynamic import prepare
    from scenarios.limits import check_run_size

    s, _ = prepare(scenario.with_overrides(stop_time=stop_time, coupling="jacobi"))
    check_run_size(s, allow_large=allow_large_run)   # --stop-time 1e6: 1e9 steps, twice
    from scenarios.run_output import scratch_folder

    with scratch_folder("cosim") as tmp:
        if ssp is None:
            ssp = export_ssp(s, tmp / f"{s.name}.ssp", fmu_dir)
        else:
            from scenarios.interop.ssp import INSTANCES
            from scenarios.limits import check_ssp
            check_ssp(ssp, list(INSTANCES.values()))   # ValueError naming what is broken
        fmu_paths = _extract_fmus(ssp, tmp)
        _refuse_fmi3(fmu_paths)
        t_wall = _time.perf_counter()
        samples = run_libcosim(ssp, s.stop_time, s.step, s.start_time)
        libcosim_wall = _time.perf_counter() - t_wall
        t_wall = _time.perf_counter()
        result = run_scenario_fmu(s, fmu_paths, coupling="jacobi")
        master_wall = _time.perf_counter() - t_wall
    if not result.ok:
        raise RuntimeError(f"fmpy master failed: {result.error}")
    differences = {"time": float(np.max(np.abs(samples["time"] - result.column("time"))))}
    differences.update(compare_with_master(samples, result.columns, result.data))
    differences.pop("time")
    return CosimCheckReport(s.name, s.step, s.stop_time, tolerance, differences,
                            libcosim_wall, master_wall, s.start_time)


def register(subparsers):
    from scenarios.cli import add_mode_options, non_negative_number

    p = subparsers.add_parser(
        "cosim-check", help="run a scenario in libcosim from its SSP and compare with fmpy",
        description="Export the scenario as SSP, run it in libcosim (OSP) and in the fmpy "
                    "master in Jacobi mode at the same step, print the largest difference per "
                    "signal and exit non-zero if any exceeds the tolerance.")
    p.add_argument("scenario", help="shipped scenario name or path to a scenario .toml file")
    p.add_argument("--stop-time", type=float,
                   help="stop time [s] (default: the scenario's, 12 s for the shipped ones)")
    p.add_argument("--ssp",
                   help="use this exported .ssp (default: export the scenario to a temporary one)")
    p.add_argument("--fmu-dir", help="export the FMUs in this folder (default: pythonfmu FMUs "
                                     "freshly built in a temporary folder)")
    add_mode_options(p)
    p.add_argument("--native", action="store_true",
                   help="check the native C FMUs (default folder build/fmu-native, built if "
                        "missing or stale) instead of freshly built pythonfmu FMUs")
    p.add_argument("--fmi-version", type=int, choices=(2, 3), default=None,
                   help="FMI version of the native FMUs (default 2; 3 is refused: libcosim "
                        "loads FMI 2.0 only)")
    p.add_argument("--allow-large-run", action="store_true",
                   help="run more than 1,000,000 steps (a run whose rows do not fit in memory "
                        "is refused anyway)")
    p.add_argument("--tolerance", type=non_negative_number, default=DEFAULT_TOLERANCE,
                   help="largest allowed difference [the signal's unit: rad, rad/s, m or "
                        "N.m] (default: %(default)g)")
    p.set_defaults(func=_cli_check)


def _cli_check(args) -> int:
    from scenarios.dynamic import load_with_mode_and_lead, prepare
    from scenarios.limits import check_run_size
    from scenarios.spec import ScenarioError

    if getattr(args, "fmi_version", None) == 3:
        print(f"cosim-check: {FMI3_UNSUPPORTED}", file=sys.stderr)
        return 2
    try:
        scenario = load_with_mode_and_lead(args.scenario, args.mode, args.lead)
        # The size check before any FMU is built (cosim_check repeats it for the API).
        given = {"stop_time": "--stop-time"} if args.stop_time is not None else None
        check_run_size(prepare(scenario.with_overrides(stop_time=args.stop_time,
                                                       coupling="jacobi", options=given))[0],
                       allow_large=getattr(args, "allow_large_run", False), options=given)
        fmu_dir = args.fmu_dir
        if getattr(args, "native", False) and not args.ssp:
            from scenarios.packaging.native import native_fmu_folder
            fmu_dir = native_fmu_folder(fmu_dir)
        report = cosim_check(scenario, args.stop_time, args.ssp, fmu_dir,
                             args.tolerance, getattr(args, "allow_large_run", False))
    except (ScenarioError, LibcosimError, RuntimeError, FileNotFoundError, ValueError) as exc:
        print(f"cosim-check: {exc}", file=sys.stderr)
        return 2
    print(report.table())
    return 0 if report.ok else 1
