"""Figures and animations of finished runs, in worker processes while the next run simulates.

A run's figures and animation take longer than its simulation (matplotlib is pure-Python
work per axis and text), and they need nothing but the run's rows: :class:`Renderer` hands
them to a small process pool, so that on two cores the next scenario simulates while the last
one is drawn. With ``jobs=0`` everything is drawn in this process, stage by stage, each with its
own bar.

The pool uses the ``spawn`` start method and is started (with a warm-up that imports
matplotlib) before the first FMU is instantiated: a pythonfmu instance prepends its resources
folder to ``sys.path``, which a worker started later would inherit.
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path

__all__ = ["Renderer", "render_outputs"]


def render_outputs(scenario, columns, data, out_dir, figures=True, animation=True,
                   progress=None, label=""):
    """Write a run's figures and/or animation into ``out_dir``.

    Parameters
    ----------
    scenario : Scenario
    columns : sequence of str
    data : ndarray
        The run's rows.
    out_dir : path-like
        The scenario's folder.
    figures, animation : bool
        Which outputs to write.
    progress : scenarios.progress.RunProgress, optional
        Reports the stages as they happen (in this process); without it they are only timed.
    label : str
        Bar prefix (the scenario's name).

    Returns
    -------
    dict
        ``{"figures": [paths], "animation": [paths], "stage_seconds": {stage: s}}`` with
        paths as strings (only the stages that ran).
    """
    out = Path(out_dir)
    result = {"stage_seconds": {}}
    if figures:
        from .figures import figure_names, scenario_figures

        with _stage(progress, "figures", label, len(figure_names(columns)), "figure",
                    result["stage_seconds"]) as stage:
            paths = scenario_figures(scenario, columns, data, out, progress=stage.update)
            stage.note(", ".join(p.name for p in paths))
        result["figures"] = [str(p) for p in paths]
    if animation:
        from .animate import animate_scenario

        with _stage(progress, "animation", label, None, "frame",
                    result["stage_seconds"]) as stage:
            paths = animate_scenario(scenario, columns, data, out, progress=stage.update)
            stage.note(", ".join(p.name for p in paths))
        result["animation"] = [str(p) for p in paths]
    return result


def _stage(progress, name, label, total, unit, times):
    if progress is not None:
        return progress.stage(name, label, total=total, unit=unit, times=times)
    from .progress import RunProgress

    return RunProgress(quiet=True).stage(name, label, total=total, unit=unit, times=times)


def _warm_up():
    """Import what rendering needs (runs once per worker, overlapping the first simulation)."""
    from . import animate, figures  # noqa: F401

    return True


class Renderer:
    """Draws each finished run's figures and animation, in worker processes or inline.

    Parameters
    ----------
    progress : scenarios.progress.RunProgress
        Where the stage lines go.
    jobs : int
        Worker processes; 0 draws in this process (stage by stage, with bars).
    """

    def __init__(self, progress, jobs=0):
        self.progress = progress
        self.jobs = max(int(jobs), 0)
        self._pool = None
        self._pending = []              # (scenario name, metrics, future)
        if self.jobs:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            self._pool = ProcessPoolExecutor(self.jobs,
                                             mp_context=multiprocessing.get_context("spawn"))
            self._warm = [self._pool.submit(_warm_up) for _ in range(self.jobs)]

    def submit(self, scenario, columns, data, out_dir, metrics, figures=True, animation=True,
               write=None):
        """Draw the outputs of one run; ``metrics`` gets their paths and stage seconds.

        ``write(metrics)`` is called once they are in (to rewrite ``metrics.json``).
        """
        if not (figures or animation):
            return
        if self._pool is None:
            done = render_outputs(scenario, columns, data, out_dir, figures, animation,
                                  progress=self.progress, label=scenario.name)
            self._merge(metrics, done, write)
            return
        # The worker draws into a hidden staging folder beside the scenario's; the files move
        # into the scenario folder together once all are drawn, so Ctrl-C or a failure never
        # leaves an ``ok`` folder with some of its figures (a killed run's staging folder is
        # removed by the next run, as any ``.NAME.partial-*``).
        out_dir = Path(out_dir)
        staging = out_dir.parent / f".{out_dir.name}.partial-render-{os.getpid()}"
        shutil.rmtree(staging, ignore_errors=True)
        staging.mkdir()
        try:
            future = self._pool.submit(render_outputs, scenario, columns, data, str(staging),
                                       figures, animation)
        except BaseException:        # a broken pool, Ctrl-C: the staging folder goes too
            shutil.rmtree(staging, ignore_errors=True)
            raise
        self._pending.append((scenario.name, metrics, future, write, staging, out_dir))

    def _merge(self, metrics, done, write):
        seconds = done.pop("stage_seconds")
        metrics.update(done)
        metrics.setdefault("stage_seconds", {}).update(seconds)
        if write is not None:
            write(metrics)
        return seconds

    def _collect(self, entry, printer):
        """Merge a finished drawing into its metrics and report it (or its failure)."""
        name, metrics, future, write, staging, out_dir = entry
        try:
            done = future.result()
            for stage in ("figures", "animation"):
                if stage in done:       # all drawn: into the scenario folder together
                    moved = []
                    for path in done[stage]:
                        final = out_dir / Path(path).name
                        os.replace(path, final)
                        moved.append(str(final))
                    done[stage] = moved
        except Exception as exc:        # the run's own files are written; say what is missing
            metrics["render_error"] = f"{type(exc).__name__}: {exc}"
            if write is not None:
                write(metrics)
            printer(f"  {name}: figures/animation FAILED in the worker process: "
                    f"{metrics['render_error']}")
            return
        finally:
            shutil.rmtree(staging, ignore_errors=True)
        seconds = self._merge(metrics, done, write)
        parts = []
        for stage, s in seconds.items():
            files = ", ".join(Path(p).name for p in metrics.get(stage, ()))
            parts.append(f"{stage} {s:.2f} s ({files})")
            self.progress.add_background(stage, s)
        printer(f"  {name}: " + "; ".join(parts) + " [worker process]")

    def poll(self):
        """Report the drawings finished so far (call between stages, not inside a bar)."""
        still = []
        for entry in self._pending:
            if entry[2].done():
                self._collect(entry, self.progress.heading)
            else:
                still.append(entry)
        self._pending = still

    def finish(self):
        """Wait for every drawing (a bar while waiting), report them, stop the workers."""
        if self._pool is None:
            return
        try:
            self.poll()
            if self._pending:
                from concurrent.futures import FIRST_COMPLETED, wait

                with self.progress.stage("waiting", "figures and animations",
                                         total=len(self._pending), unit="scenario") as stage:
                    finished = 0
                    while self._pending:
                        wait([entry[2] for entry in self._pending], return_when=FIRST_COMPLETED)
                        for entry in [e for e in self._pending if e[2].done()]:
                            self._pending.remove(entry)
                            self._collect(entry, stage.write)
                            finished += 1
                            stage.update(finished)
                    stage.note("for the worker processes to finish the figures and "
                               "animations")
        finally:
            self.close()

    def close(self):
        """Stop the workers; a drawing not collected (Ctrl-C) is discarded whole and its
        scenario's ``metrics.json`` says why its figures are missing."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        pending, self._pending = self._pending, []
        for _name, metrics, _future, write, staging, _out_dir in pending:
            shutil.rmtree(staging, ignore_errors=True)
            metrics["render_error"] = ("not drawn: the command was stopped (Ctrl-C) before "
                                       "the figures and animation were finished")
            if write is not None:
                try:
                    write(metrics)
                except OSError:
                    pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
