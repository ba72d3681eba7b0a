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
    from .driver import cluster_starting

    # The local cluster starts (~2 s) while the sweep file, the folder and the FMUs are
    # checked; a bad --workers starts nothing (it is refused below).
    with cluster_starting(args.workers, scheduler=args.scheduler,
                          start=_workers_allowed(args.workers)):
        return _main_sweep(args)


def _workers_allowed(workers) -> bool:
    """May a local cluster of ``workers`` (None: one per core) be started at all?"""
    from ..limits import check_process_count

    try:
        return workers is None or (workers >= 1 and bool(check_process_count("--workers",
                                                                             workers)))
    except ValueError:
        return False


def _main_sweep(args) -> int:
    from ..run_output import EXIT_INTERRUPTED, OutputError
    from .output import SweepStateError, check_folder, sweep_output
    from .spec import SweepError

    try:
        sweep = _load(args)
    except SweepError as exc:
        return _error(exc)
    if args.workers is not None and args.workers < 1:
        return _error(f"--workers must be >= 1, got {args.workers}")
    if args.workers is not None:
        from ..limits import check_process_count
        try:
            check_process_count("--workers", args.workers)
        except ValueError as exc:
            return _error(f"{exc}; a larger cluster is reached with --scheduler")
    if args.scheduler is not None:
        try:
            _check_scheduler_address(args.scheduler)
        except ValueError as exc:
            return _error(f"--scheduler {args.scheduler!r} is not a Dask scheduler address "
                          f"({exc}); give e.g. tcp://10.0.0.5:8786")
        try:
            _check_scheduler_reachable(args.scheduler)
        except ValueError as exc:
            return _error(f"--scheduler {args.scheduler}: {exc}")
    if getattr(args, "fmi_version", None) is not None and args.engine != "native":
        return _error("--fmi-version chooses the FMI version of the native FMUs: use it with "
                      "--engine native (the pythonfmu FMUs are FMI 2.0 only)")
    if args.fmu_dir and Path(args.fmu_dir).exists() and not Path(args.fmu_dir).is_dir():
        return _error(f"--fmu-dir {args.fmu_dir}: a file, not a folder")
    out = (args.out if args.out is not None
           else Path("results") / f"sweep-{Path(args.file).stem}")
    try:
        # Refused at once, before anything is written, if the folder is held or does not fit.
        with sweep_output(out, check=lambda folder: check_folder(
                sweep, folder, args.engine, args.resume)) as folder:
            return _sweep_in(sweep, folder, args)
    except (SweepStateError, OutputError) as exc:
        return _error(exc)
    except KeyboardInterrupt:
        print(f"wacrobot sweep: interrupted; {Path(out) / 'samples.csv'} holds the finished runs "
              "(rerun with --resume)", file=sys.stderr)
        return EXIT_INTERRUPTED


def _load(args):
    """The sweep of ``args.file`` with ``--samples`` applied (SweepError if it is invalid)."""
    from .spec import load_sweep

    sweep = load_sweep(_sweep_path(args.file))
    return sweep.with_draws(args.samples) if args.samples is not None else sweep


def _sweep_in(sweep, out, args) -> int:
    """The sweep and its summary in the checked, locked folder ``out``."""
    from ..run_output import EXIT_INTERRUPTED, OutputError
    from ..runner import CONTROLLER, DEFAULT_FMU_DIR, PLANT, ensure_fmus
    from .driver import run_sweep
    from .output import SUMMARY_FILE
    from .summary import write_summary

    fmu_paths = None
    try:
        if args.engine == "fmu":
            fmu_paths = ensure_fmus(args.fmu_dir or DEFAULT_FMU_DIR, quiet=args.quiet)
        elif args.engine == "native":
            from ..limits import check_fmu
            from ..packaging.native import ensure_native_fmus
            version = getattr(args, "fmi_version", None)
            fmu_paths = ensure_native_fmus(args.fmu_dir, names=(PLANT, CONTROLLER),
                                           quiet=args.quiet, fmi_version=version or 2)
            for name, path in fmu_paths.items():
                check_fmu(path, name, native=True, fmi_version=version)
    except OutputError as exc:   # --fmu-dir cannot be created or written
        return _error(f"--fmu-dir: {exc}")
    except ValueError as exc:    # an FMU of the wrong FMI version or kind (check_fmu)
        return _error(exc)
    except Exception as exc:
        print(f"wacrobot sweep: error: could not build the FMUs: {exc}", file=sys.stderr)
        return 1
    if not args.quiet:
        where = args.scheduler or f"a local cluster of {args.workers or 'one worker per core'}"
        print(f"sweep {sweep.source}: {sweep.size} runs ({sweep.draws} draws x "
              f"{sweep.grid_size} grid points), engine {args.engine}, on {where} -> {out}",
              flush=True)
    try:
        outcome = run_sweep(sweep, out, engine=args.engine, fmu_paths=fmu_paths,
                            workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                            progress=not args.quiet, lock=False)
    except (OSError, TimeoutError) as exc:
        if args.scheduler:
            return _error(f"cannot reach the Dask scheduler {args.scheduler}: {exc}")
        print(f"wacrobot sweep: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    had_summary = (out / SUMMARY_FILE).is_file()
    try:
        summary = write_summary(sweep, out)
    except (Exception, KeyboardInterrupt) as exc:
        interrupted = isinstance(exc, KeyboardInterrupt)
        why = "interrupted" if interrupted else f"{type(exc).__name__}: {exc}".splitlines()[0]
        kept = (f"{out / SUMMARY_FILE} and the figures are the previous ones" if had_summary
                else f"no {SUMMARY_FILE} was written")
        print(f"wacrobot sweep: error: could not write the summary ({why}); {kept}; "
              f"{out / 'samples.csv'} holds the runs (--resume writes the summary again)",
              file=sys.stderr)
        return EXIT_INTERRUPTED if interrupted or outcome.interrupted else 1
    counts = ", ".join(f"{k} {v}" for k, v in sorted(outcome.counts.items()))
    if outcome.interrupted:
        print(f"interrupted: {outcome.ran} runs finished this time ({counts or 'none'}); "
              f"{out / 'samples.csv'} holds them and {summary} sums them up; rerun with "
              "--resume to finish", file=sys.stderr)
        return EXIT_INTERRUPTED
    if not args.quiet:
        print(f"{outcome.ran} runs in {outcome.wall_time:.1f} s ({counts or 'nothing to run'}"
              f"{f', {outcome.skipped} already in the table' if outcome.skipped else ''}) -> "
              f"{out / 'samples.csv'}, {summary}")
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
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=main_sweep)
