"""SIGINT to a sweep's whole process group (issue 21, class 8), in fresh processes.

Started in the background (SIGINT ignored, as ``&``, nohup and CI do) and sent SIGINT as a
process group, a Dask worker died with a traceback, was not replaced, and the driver waited
forever (10 minutes seen). Now the workers ignore SIGINT (the local cluster's preload) and only
the driver decides: ignored, the sweep goes on to the end; a real Ctrl-C ends it with exit 130
and one line, no worker traceback.
"""
from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time

import pytest

from scenarios.sweep.table import read_rows

pytestmark = pytest.mark.skipif(not hasattr(os, "killpg"), reason="POSIX process groups")

#: Longest wait [s] for the sweep's first finished row (cluster up, workers running).
FIRST_ROW_WITHIN = 180.0


def _first_row_written(out):
    try:
        with open(out / "samples.csv") as f:
            return sum(1 for _ in f) >= 2      # header + one finished run
    except FileNotFoundError:
        return False


def _sweep_then_group_sigint(out, ignored, samples, ready=_first_row_written):
    """Start a sweep, SIGINT its process group once a run has finished, wait for the end.

    The signal goes when the first row is on disk, so the cluster and its workers are up and
    runs are in flight, whatever the machine's speed (a fixed delay was too early on a loaded
    machine and too late once sweeps got faster). ``samples`` draws of the 6-point grid must
    outlast that moment: the test fails if the sweep ended before the signal could be sent.
    """
    def start_with_sigint():
        signal.signal(signal.SIGINT, signal.SIG_IGN if ignored else signal.SIG_DFL)

    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.Popen(
        [sys.executable, "-m", "scenarios.cli", "sweep", "mismatch", "--samples", str(samples),
         "--engine", "inprocess", "--out", str(out), "--workers", "2", "--quiet"],
        start_new_session=True, preexec_fn=start_with_sigint, env=env,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + FIRST_ROW_WITHIN
    while proc.poll() is None and not ready(out) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert proc.poll() is None, "the sweep ended before it could be signalled: make it longer"
    os.killpg(proc.pid, signal.SIGINT)
    try:
        stdout, stderr = proc.communicate(timeout=240)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.communicate()
        pytest.fail("the sweep did not end within 240 s after SIGINT to its process group")
    return proc.returncode, stdout, stderr


def test_a_background_sweep_ignores_a_group_sigint_and_finishes(tmp_path):
    out = tmp_path / "sw"
    code, stdout, stderr = _sweep_then_group_sigint(out, ignored=True, samples=2)
    assert code == 0, stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    with open(out / "samples.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert sorted(int(r["sample"]) for r in rows) == list(range(12))   # 2 draws x 6 points
    assert {r["status"] for r in rows} <= {"ok", "diverged", "failed"}


def test_a_real_ctrl_c_ends_the_sweep_with_130_and_no_worker_traceback(tmp_path):
    code, stdout, stderr = _sweep_then_group_sigint(tmp_path / "sw", ignored=False, samples=20)
    assert code == 130, stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    assert len(stderr.strip().splitlines()) == 1, stderr
    assert "interrupted" in stderr     # "wacrobot sweep: interrupted" while it starts


def _folder_made(out):
    """The command has checked its inputs and holds its folder: the local cluster, started
    while the inputs were checked, is still coming up (it takes a second or more)."""
    return out.is_dir()


def test_a_ctrl_c_while_the_cluster_starts_ends_with_130_and_no_traceback(tmp_path):
    out = tmp_path / "sw"
    code, stdout, stderr = _sweep_then_group_sigint(out, ignored=False, samples=20,
                                                    ready=_folder_made)
    assert code == 130, stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    assert len(stderr.strip().splitlines()) == 1, stderr
    assert "interrupted" in stderr
    _, rows = read_rows(out / "samples.csv") if (out / "samples.csv").exists() else (None, [])
    assert len(rows) < 120                       # stopped: 20 draws x 6 points not all run
