"""What ``wacrobot run`` tells the user while it works: stages, bars and totals.

Every stage of a scenario (simulate, figures, animation) prints one line when it ends, with
the seconds it took; a stage still running after ``bar_delay`` seconds shows a tqdm bar
(on stderr, removed when the stage ends). At the end, :meth:`RunProgress.totals` states the
time the user waited from the command's start and how it splits into the stages, the
simulation's share named as such. ``quiet=True`` prints nothing at all.

The module knows nothing about the WAcrobot: the runner names the stages and adds the details.
"""
from __future__ import annotations

import sys
import time
from contextlib import contextmanager

__all__ = ["RunProgress", "Stage"]


class Stage:
    """A running stage: :meth:`update` moves its bar, :meth:`note` adds to its final line."""

    def __init__(self, bar, printer):
        self._bar = bar
        self._done = 0
        self._printer = printer
        self.notes = []

    def write(self, text):
        """Print a line now, above the bar (which is redrawn below it)."""
        if self._bar is None:
            self._printer(text)
            return
        from tqdm import tqdm

        tqdm.write(text, file=sys.stdout)

    def update(self, done, total=None):
        """``done`` of ``total`` units finished (absolute count, not an increment)."""
        if self._bar is None:
            return
        if total is not None and total != self._bar.total:
            self._bar.total = total
        self._bar.update(done - self._done)
        self._done = done

    def note(self, text):
        """Append ``text`` to the line printed when the stage ends."""
        self.notes.append(str(text))


class RunProgress:
    """Stage lines, bars and totals of one command run.

    Parameters
    ----------
    quiet : bool
        Print nothing (no lines, no bars).
    started : float, optional
        ``time.perf_counter()`` at the command's start (default: now), so that the total
        is what the user waited, start-up included.
    stream : file, optional
        Where the stage lines and totals go (default ``sys.stdout``); bars go to ``sys.stderr``.
    bar_delay : float
        Seconds a stage runs before its bar appears.
    """

    def __init__(self, quiet=False, started=None, stream=None, bar_delay=1.0):
        self.quiet = quiet
        self.started = time.perf_counter() if started is None else started
        self.stream = stream
        self.bar_delay = bar_delay
        #: stage name -> summed seconds over all scenarios, in the order first seen
        self.stage_totals: dict[str, float] = {}
        #: stage name -> summed seconds of that stage done in worker processes (overlapping)
        self.background_totals: dict[str, float] = {}

    def add_background(self, name, seconds):
        """Count ``seconds`` of stage ``name`` done in a worker process, in parallel."""
        self.background_totals[name] = self.background_totals.get(name, 0.0) + seconds

    def _print(self, text):
        if not self.quiet:
            print(text, file=self.stream or sys.stdout, flush=True)

    def heading(self, text):
        """A line announcing what comes next (e.g. the scenario about to run)."""
        self._print(text)

    @contextmanager
    def stage(self, name, label="", total=None, unit="it", times=None):
        """Time the stage ``name``; yields a :class:`Stage`.

        Parameters
        ----------
        name : str
            Stage name (``simulate``, ``figures``, ...), the key of the totals.
        label : str
            Prefix of the bar (e.g. the scenario's name).
        total : int, optional
            Units of work for the bar (steps, frames, figures).
        unit : str
            Unit shown by the bar.
        times : dict, optional
            ``times[name]`` receives the stage's seconds (e.g. a scenario's metrics).
        """
        bar = None
        if not self.quiet:
            from tqdm import tqdm

            bar = tqdm(total=total, desc=f"{label} {name}".strip(), unit=unit, leave=False,
                       file=sys.stderr, delay=self.bar_delay, mininterval=0.25,
                       dynamic_ncols=True)
        stage = Stage(bar, self._print)
        t0 = time.perf_counter()
        try:
            yield stage
        finally:
            seconds = time.perf_counter() - t0
            if bar is not None:
                bar.close()
            self.stage_totals[name] = self.stage_totals.get(name, 0.0) + seconds
            if times is not None:
                times[name] = seconds
            notes = f"  {'; '.join(stage.notes)}" if stage.notes else ""
            self._print(f"  {name:<10s}{seconds:7.2f} s{notes}")

    def elapsed(self) -> float:
        """Seconds since the command started."""
        return time.perf_counter() - self.started

    def totals(self, what="") -> dict:
        """Print and return the totals: waited, per stage, and what the stages do not cover.

        Stages of this process add up with "other" to the time waited; stages done in worker
        processes (:meth:`add_background`) overlapped them and are stated apart.

        Returns
        -------
        dict
            ``{"waited": s, "stages": {name: s}, "background": {name: s}, "other": s}`` [s].
        """
        waited = self.elapsed()
        other = max(waited - sum(self.stage_totals.values()), 0.0)
        parts = []
        for name, seconds in self.stage_totals.items():
            share = 100.0 * seconds / waited if waited > 0 else 0.0
            title = "simulation" if name == "simulate" else name
            parts.append(f"{title} {seconds:.1f} s ({share:.0f} %)")
        parts.append(f"other {other:.1f} s (start-up, FMU check, result files)")
        text = f"{what}{waited:.1f} s waited in all: " + ", ".join(parts)
        if self.background_totals:
            text += ("; in worker processes, alongside: " + ", ".join(
                f"{name} {seconds:.1f} s" for name, seconds in self.background_totals.items()))
        self._print(text)
        return {"waited": waited, "stages": dict(self.stage_totals),
                "background": dict(self.background_totals), "other": other}
