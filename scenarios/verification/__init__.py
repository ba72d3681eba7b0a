"""Plant-FMU verification against reference traces.

Modules, one job each:

* :mod:`.cases` -- the case format (JSON), loading, the shipped cases (``reference/``);
* :mod:`.traces` -- trace CSV I/O (FMI cross-check format);
* :mod:`.plants` -- what a case drives: the plant FMU (on the engine's
  :class:`~scenarios.engine.stepper.FmuStepper`) or the model in-process, and :func:`simulate`;
* :mod:`.compare` -- running the cases and the per-signal comparison;
* :mod:`.reports` -- console table, JUnit XML, JSON;
* :mod:`.make_reference` with :mod:`.lagrangian` -- the independent reference generator (sympy);
* :mod:`.cross_check` -- export in the FMI cross-check layout;
* :mod:`.cli` -- ``verify-plant``, ``make-reference``, ``export-cross-check``.
"""
