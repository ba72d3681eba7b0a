"""Robustness sweeps: many closed-loop runs of one scenario with varied keys, on Dask.

The layer sits above the scenario runner (it calls :func:`scenarios.runner.run_scenario_fmu` or
:func:`scenarios.inprocess.run_inprocess` per run, never the master's internals):

* :mod:`.spec`: sweep files (TOML), validation, sample values from sample ids;
* :mod:`.worker`: one run -> one row (status and metrics); the FMUs as bytes on each worker;
* :mod:`.table`: ``samples.csv`` written as runs finish, read back sorted;
* :mod:`.driver`: the dask.distributed driver (LocalCluster or an existing scheduler), retries,
  Ctrl-C, resume;
* :mod:`.summary`: ``summary.md`` and figures;
* :mod:`.cli`: ``wacrobot sweep``.
"""
