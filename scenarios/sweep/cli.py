"""``wacrobot sweep FILE --out DIR [--workers N | --scheduler ADDRESS] [--resume]
[--engine fmu|native|inprocess]``: a robustness sweep on Dask, then its summary and figures."""
from __future__ import annotations

import sys
from pathlib import Path

__all__ = ["register", "main_sweep"]


def _error(message) -> int:
    print(f"wacrobot sweep: error: {message}", file=sys.stderr)
    return 2


def main_sweep(args) -> int:
    """``wacrobot sweep``: :func:`scenarios.api.run_sweep` with the options, then printing."""
    from ..run_output import EXIT_INTERRUPTED
    from .driver import SweepInterrupt, cluster_starting

    # The sweep file and the options are checked first (milliseconds): a refusal starts no
    # process, so it costs no cluster start and no worker can print into its one line.
    checked = _checked_inputs(args)
    if isinstance(checked, int):
        return checked
    # The local cluster starts (~1-2 s) while the folder and the FMUs are checked and the
    # FMUs built; a bad --workers starts nothing (it is refused below). SweepInterrupt: a
    # Ctrl-C is never lost in distributed's callbacks, also not while the cluster starts.
    with SweepInterrupt() as interrupt, \
            cluster_starting(args.workers, scheduler=args.scheduler,
                             start=_workers_allowed(args.workers)):
        code = _main_sweep(args, *checked)
        if interrupt.requested and code == 0:
            # Pressed while the last runs or the summary finished, its KeyboardInterrupt
            # dropped where it landed: the work is done and saved, but the user asked to stop.
            print("wacrobot sweep: interrupted; the table and the summary are complete",
                  file=sys.stderr)
            code = EXIT_INTERRUPTED
        return code


def _workers_allowed(workers) -> bool:
    """May a local cluster of ``workers`` (None: one per core) be started at all?"""
    from ..limits import check_process_count

    try:
        return workers is None or (workers >= 1 and bool(check_process_count("--workers",
                                                                             workers)))
    except ValueError:
        return False


def _checked_inputs(args):
    """(sweep, worker_wait) from the sweep file and the options, or the exit code of their
    refusal (one line printed)."""
    from .. import api
    from ..run_output import OutputError
    from .spec import SweepError

    try:
        worker_wait = api.check_worker_wait(getattr(args, "worker_wait", None))
        api.check_run_timeout(getattr(args, "run_timeout", None))
        try:
            sweep = api.load_sweep(args.file, args.samples)
        except SweepError as exc:     # --samples refused: it names the option, not the key
            if args.samples is None or exc.key != "samples":
                raise
            raise SweepError(exc.source, "--samples", exc.reason) from None
        api.check_sweep_arguments(args.engine, args.workers, args.scheduler, args.fmu_dir)
    except (SweepError, api.ArgumentError, OutputError) as exc:
        return _error(exc)
    if getattr(args, "fmi_version", None) is not None and args.engine != "native":
        return _error("--fmi-version chooses the FMI version of the native FMUs: use it with "
                      "--engine native (the pythonfmu FMUs are FMI 2.0 only)")
    return sweep, worker_wait


def _main_sweep(args, sweep, worker_wait) -> int:
    from .. import api
    from ..run_output import EXIT_INTERRUPTED, OutputError
    from ..runner import default_fmu_dir
    from .output import SAMPLES_FILE, SUMMARY_FILE, SweepStateError

    out = (args.out if args.out is not None
           else Path("results") / f"sweep-{Path(args.file).stem}")
    # The command's FMUs are under build/ in the working folder (the API's: a user cache).
    version = getattr(args, "fmi_version", None)
    fmu_dir = args.fmu_dir or default_fmu_dir(args.engine == "native", version or 2)
    try:
        result = api.run_sweep(sweep, engine=args.engine, workers=args.workers,
                               scheduler=args.scheduler, resume=args.resume, fmu_dir=fmu_dir,
                               fmi_version=version, out=out, progress=not args.quiet,
                               worker_wait=worker_wait,
                               run_timeout=getattr(args, "run_timeout", None))
    except api.FmuFolderError as exc:
        return _error(f"--fmu-dir: {exc}")
    except (SweepStateError, OutputError) as exc:
        return _error(exc)
    except ValueError as exc:    # an FMU of the wrong FMI version or kind (check_fmu)
        return _error(exc)
    except api.FmuBuildError as exc:
        print(f"wacrobot sweep: error: {exc}", file=sys.stderr)
        return 1
    except api.SummaryError as exc:
        print(f"wacrobot sweep: error: {exc}", file=sys.stderr)
        return EXIT_INTERRUPTED if exc.interrupted else 1
    except (OSError, TimeoutError) as exc:
        if args.scheduler:
            return _error(f"cannot reach the Dask scheduler {args.scheduler}: {exc}")
        print(f"wacrobot sweep: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"wacrobot sweep: interrupted; {Path(out) / SAMPLES_FILE} holds the finished runs "
              "(rerun with --resume)", file=sys.stderr)
        return EXIT_INTERRUPTED
    folder = result.folder
    summary = folder / SUMMARY_FILE
    counts = ", ".join(f"{k} {v}" for k, v in sorted(result.counts.items()))
    if result.interrupted:
        print(f"interrupted: {result.ran} runs finished this time ({counts or 'none'}); "
              f"{folder / SAMPLES_FILE} holds them and {summary} sums them up; rerun with "
              "--resume to finish", file=sys.stderr)
        return EXIT_INTERRUPTED
    if result.scheduler_lost:
        print(f"wacrobot sweep: error: lost the connection to the Dask scheduler "
              f"{args.scheduler}: the sweep ended; the runs without a result are worker-lost "
              f"rows in {folder / SAMPLES_FILE}; rerun with --resume once the scheduler is back",
              file=sys.stderr)
        return 1
    if result.no_workers:
        print(f"wacrobot sweep: error: the cluster had no worker for {worker_wait:g} s (lost, "
              f"none replaced): the sweep ended; the runs without a result are worker-lost rows "
              f"in {folder / SAMPLES_FILE}; rerun with --resume once workers are back",
              file=sys.stderr)
        return 1
    if not args.quiet:
        print(f"{result.ran} runs in {result.wall_time:.1f} s ({counts or 'nothing to run'}"
              f"{f', {result.skipped} already in the table' if result.skipped else ''}) -> "
              f"{folder / SAMPLES_FILE}, {summary}")
    return 0


def _check_scheduler_address(address):
    """Raise ValueError unless ``address`` parses as a Dask address with a known scheme (and a
    host and port for the network schemes), before anything is written or connected."""
    from distributed.comm.addressing import parse_address, parse_host_port
    from distributed.comm.registry import backends

    scheme, location = parse_address(address)
    if scheme == "inproc":
        raise ValueError("an inproc:// scheduler lives inside one process and cannot be reached "
                         "from this command; a `dask scheduler` has a tcp:// address")
    if scheme not in backends:
        raise ValueError(f"unknown scheme {scheme!r}; known: {', '.join(sorted(backends))}")
    if scheme in ("tcp", "tls", "ws", "wss"):
        parse_host_port(location)


#: Seconds to wait for a scheduler's port to accept a connection before refusing the address.
SCHEDULER_CONNECT_TIMEOUT = 10.0


def _check_scheduler_reachable(address):
    """Raise ValueError unless the scheduler's host accepts a TCP connection on its port: an
    unreachable scheduler is refused before the output folder is created."""
    import socket

    from distributed.comm.addressing import parse_address, parse_host_port

    scheme, location = parse_address(address)
    if scheme not in ("tcp", "tls", "ws", "wss"):
        return
    host, port = parse_host_port(location)
    try:
        socket.create_connection((host, port), timeout=SCHEDULER_CONNECT_TIMEOUT).close()
    except OSError as exc:
        raise ValueError(f"cannot reach {host}:{port} ({exc.strerror or exc}); is the "
                         "scheduler running?") from None


def _sweep_path(text) -> Path:
    """A path, or the name of a shipped sweep (``mismatch``)."""
    from importlib import resources

    path = Path(text)
    if path.suffix == ".toml" or path.exists():
        return path
    shipped = Path(str(resources.files("scenarios").joinpath("sweep_files", f"{text}.toml")))
    return shipped if shipped.is_file() else path


def register(subparsers):
    from ..runner import DEFAULT_FMU_DIR
    from .spec import ENGINES

    p = subparsers.add_parser(
        "sweep", help="robustness sweep of a scenario on Dask (Monte Carlo and grids)",
        description="Run a sweep file (a scenario with varied keys) on a Dask cluster; write "
                    "DIR/samples.csv as runs finish, then DIR/summary.md and figures.")
    p.add_argument("file", metavar="FILE", help="sweep file (.toml) or a shipped sweep name "
                                                "(mismatch)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output folder (default: results/sweep-<FILE stem>)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, metavar="N",
                       help="local cluster of N single-threaded worker processes "
                            "(default: one per core)")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="address of a running Dask scheduler, e.g. tcp://10.0.0.5:8786 "
                            "(default: a local cluster, see --workers)")
    p.add_argument("--samples", type=int, default=None, metavar="N",
                   help="Monte Carlo draws instead of the file's 'samples' (default: the "
                        "file's; the first N draws of the file are the same runs: a small sweep "
                        "extends with --resume; at most 1e6 runs in all)")
    p.add_argument("--resume", action="store_true",
                   help="keep DIR/samples.csv and run only the missing sample ids")
    p.add_argument("--engine", choices=ENGINES, default="fmu",
                   help="fmu: the pythonfmu plant and controller FMUs (default); native: the "
                        "native C FMUs (wacrobot build --native); inprocess: plant/ and "
                        "controller/ called directly")
    p.add_argument("--fmi-version", type=int, choices=(2, 3), default=None,
                   help="with --engine native: the FMI version of the native FMUs (default 2; "
                        "3 uses build/fmu-native-fmi3)")
    p.add_argument("--fmu-dir", default=None,
                   help=f"where the FMUs are (built there if missing or stale; default: "
                        f"{DEFAULT_FMU_DIR}, or build/fmu-native with --engine native, "
                        "build/fmu-native-fmi3 with --fmi-version 3)")
    p.add_argument("--worker-wait", type=float, default=None, metavar="SECONDS",
                   help="how long [s] a sweep whose cluster has no worker (all lost, none "
                        "replaced) waits for one before it ends with worker-lost rows and exit "
                        "1 (default 60; 5 to 86400)")
    p.add_argument("--run-timeout", type=float, default=None, metavar="SECONDS",
                   help="how long [s] one run may take before its row says timed-out and its "
                        "worker is restarted (a hung FMU); default: 60 s + 2 ms per "
                        "communication step of the run's scenario (1 to 604800)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=main_sweep)
