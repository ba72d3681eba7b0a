"""One BLAS thread for the controller design: the limit the LQR family is designed under.

The gain schedule is 25 Riccati solves and eigen/singular-value decompositions on 6x6
matrices. For matrices that small a BLAS thread pool only costs: OpenBLAS wakes its threads for
every call, and on a busy machine they spin waiting for a core. Measured on 2 shared cores
(benchmarks/bench_blas.py, docs/performance.md): the default schedule took 7.5-8.4 times longer
(median; single rounds 2-15) with OpenBLAS's default thread pool than with one thread, with
nothing else started or with the other core busy.
The number of threads does not change a single bit of the gains (tests/test_controller_blas.py).

:func:`single_blas_thread` limits every BLAS library loaded in the process (numpy's and scipy's
OpenBLAS, or MKL, BLIS) to one thread with ``threadpoolctl`` and restores the previous limits
afterwards. Every design path uses it (:class:`controller.GainSchedule`,
:func:`controller.survey_manifold`), so the pythonfmu controller FMU, the in-process engine and
the sweeps all get it. The limit is process-wide while it holds: nested and concurrent users
(threads) share one limit, set by the first to enter and restored by the last to leave, so a
thread leaving early never lifts the limit under another one still designing.

One OpenBLAS (pthreads) behaviour, measured with numpy 2.4 / scipy 1.17's OpenBLAS 0.3.30:
once the MAIN thread has set a thread count, a change made from any other thread is ignored
(threadpoolctl itself is documented for use from the main thread). Designs in the main thread,
the usual case (fmpy master, in-process engine, a Dask worker whose nanny already sets
``OPENBLAS_NUM_THREADS=1``), are limited; a design in a worker thread after the main thread set
a count runs unlimited (same gains, slower), and :func:`blas_limit_problem` says so. For the
same reason a limit set by the main thread and released last by another thread is not lifted.

Without ``threadpoolctl`` (a foreign host's Python may lack it) the design runs unlimited, with
the same gains, only slower; :func:`blas_limit_problem` then says why, once, for a log.
"""
from __future__ import annotations

import contextlib
import threading

__all__ = ["single_blas_thread", "blas_limit_problem"]

_lock = threading.Lock()
_users = 0              # callers inside single_blas_thread() right now (all threads)
_limiter = None         # threadpoolctl's limiter while _users > 0, None when not limiting
_controller = None      # threadpoolctl.ThreadpoolController, found once (library scan ~1 ms)
_problem = None         # why the limit could not be applied, for a log


def blas_limit_problem() -> str | None:
    """None if the latest limit worked; else one line saying why BLAS was not limited.

    Describes the most recent outermost :func:`single_blas_thread` (threadpoolctl missing or
    failing, or a library that ignored the limit); None before any design ran.
    """
    return _problem


def _threadpool_controller():
    """threadpoolctl's view of the BLAS libraries in this process, found once and kept.

    It is looked up at the first design, after ``controller`` imported numpy and scipy (and so
    loaded the BLAS libraries the design calls); a library loaded later by someone else is not
    limited, which does not matter for the design.
    """
    global _controller
    if _controller is None:
        from threadpoolctl import ThreadpoolController
        _controller = ThreadpoolController()
    return _controller


def _acquire() -> None:
    global _users, _limiter, _problem
    with _lock:
        _users += 1
        if _users > 1:
            return                  # already limited by an enclosing or concurrent user
        try:
            controller = _threadpool_controller()
            _limiter = controller.limit(limits=1, user_api="blas")
            ignored = [lib.prefix for lib in controller.lib_controllers
                       if lib.user_api == "blas" and lib.num_threads != 1]
            _problem = None if not ignored else (
                f"BLAS is not limited to one thread during the LQR design: "
                f"{', '.join(ignored)} ignored the limit (OpenBLAS ignores a thread-count change "
                f"made from a non-main thread once the main thread has set one); the gains are "
                f"the same, but each design can be several times slower on a busy machine")
        except ImportError as exc:
            _problem = (f"BLAS is not limited to one thread during the LQR design: threadpoolctl "
                        f"is not installed ({exc}); the gains are the same, but each design can "
                        f"be several times slower on a busy machine (pip install threadpoolctl)")
        except Exception as exc:    # a performance aid must never break a design
            _problem = (f"BLAS is not limited to one thread during the LQR design: threadpoolctl "
                        f"failed ({type(exc).__name__}: {exc}); the gains are the same, but each "
                        f"design can be several times slower on a busy machine")


def _release() -> None:
    global _users, _limiter, _problem
    with _lock:
        _users -= 1
        if _users or _limiter is None:
            return
        limiter, _limiter = _limiter, None
        try:
            limiter.restore_original_limits()
        except Exception as exc:    # same rule as in _acquire
            _problem = (f"threadpoolctl could not restore the BLAS thread limits after the LQR "
                        f"design ({type(exc).__name__}: {exc})")


@contextlib.contextmanager
def single_blas_thread():
    """Run the enclosed code with every BLAS library limited to one thread.

    Re-entrant and thread-safe (one process-wide limit, held while any caller is inside);
    without ``threadpoolctl`` it does nothing and :func:`blas_limit_problem` says so.

    Examples
    --------
    >>> with single_blas_thread():
    ...     K, S, E = control.lqr(A, B, Q, R)     # doctest: +SKIP
    """
    _acquire()
    try:
        yield
    finally:
        _release()
