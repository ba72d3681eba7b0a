"""The scenario's closed loop with ``plant/`` and ``controller/`` called directly (no FMUs).

Same step, same coupling and same row convention as :class:`scenarios.engine.master.Master` with the
two FMUs (see :mod:`scenarios.engine.master`):

* Gauss-Seidel: u_k = controller(y_k, r(t_k)); y_{k+1} = plant(y_k, u_k);
* Jacobi: the plant receives the controller output of the previous communication point,
  u_init = controller(y_0, r(t0)) at k = 0 and k = 1, then u_{k-1} (one-step delay).

Row k: time t_k, the plant outputs at t_k, the references r(t_k), the torques applied over
[t_k, t_{k+1}), and the controller's calculated references computed from r(t_k). Because both
paths call the same :func:`plant.advance` and :meth:`controller.TrackingController.compute`,
the traces agree with the FMU run to rounding: the cross-check test requires 1e-9.

In the dynamic mode (``[controller] mode = "dynamic"``) the loop starts at the plan's start and
evaluates :meth:`controller.TrackingController.compute_dynamic` on the plan table the FMU run
feeds the controller (:mod:`scenarios.dynamic`); the rows then also hold the plan columns.

It is also the fast path for parameter sweeps (e.g. the stability bisection): no FMU loading.
"""
from __future__ import annotations

import math
import time as _time

import numpy as np

from plant import DEFAULT_MAX_SUBSTEP, WAcrobotModel, advance

from .results import RESULT_COLUMNS
from .spec import Scenario

__all__ = ["run_inprocess", "controller_for", "InProcessResult"]

#: Row columns: the result columns the FMU runner records too.
COLUMNS = RESULT_COLUMNS


class InProcessResult:
    """Rows of an in-process run (same columns as the FMU run) and whether it diverged."""

    def __init__(self, columns, data, error, wall_time, steps, step_size, coupling):
        self.columns, self.data, self.error = list(columns), data, error
        self.wall_time, self.steps = wall_time, steps
        self.step_size, self.coupling = step_size, coupling

    @property
    def ok(self):
        return self.error is None

    def column(self, name):
        return self.data[:, self.columns.index(name)]


def controller_for(scenario: Scenario):
    """The :class:`controller.TrackingController` the controller FMU builds for ``scenario``.

    Both call :meth:`controller.TrackingController.from_parameters` with the same values (the
    FMU's start values), so the FMU's parameter rules are applied here unchanged.
    """
    from controller import TrackingController

    return TrackingController.from_parameters(scenario.controller_start_values())


def _control_law(s: Scenario, plan, ctrl, refs):
    """The controller call of the scenario's mode: (columns, law(y, k), tail(k, out)).

    ``law`` gives the controller outputs for plant output ``y`` at step ``k``; ``tail`` the
    mode's extra cells of row ``k`` after :data:`COLUMNS` (the plan table the FMU run sets as
    inputs, and the swing-up's caught output).
    """
    from .dynamic import PLAN_COLUMNS, output_columns, plan_input_columns, plan_table

    compute = ctrl.compute
    xr, vr, ar, wr = refs
    if plan is None:
        def law(y, k):
            return compute(y, xr[k], vr[k], ar[k], wr[k])

        def tail(k, out):
            return ()
        return COLUMNS, law, tail
    if output_columns(s):   # the swing-up, on the plan table the FMU run sets as inputs
        table = [tuple(row) for row in plan_table(s, plan).tolist()]
        compute_swingup = ctrl.compute_swingup
        latch = [False]   # the controller's caught output, held between samples

        def swingup_law(y, k):
            out = compute_swingup(y, table[k], xr[k], latch[0])
            latch[0] = out[5]
            return out

        def swingup_tail(k, out):
            return (*table[k], float(out[5]))
        return (COLUMNS + plan_input_columns(s) + output_columns(s), swingup_law,
                swingup_tail)
    # the dynamic mode, on the plan table the FMU run sets as inputs
    extra = [tuple(row) for row in plan_table(s, plan).tolist()]
    compute_dynamic = ctrl.compute_dynamic

    def dynamic_law(y, k):
        p = extra[k]
        return compute_dynamic(y, p[:6], p[6], p[7], ar[k])

    def dynamic_tail(k, out):
        return extra[k]
    return COLUMNS + PLAN_COLUMNS, dynamic_law, dynamic_tail


def run_inprocess(scenario: Scenario, step=None, coupling=None, stop_time=None,
                  divergence_limit=None) -> InProcessResult:
    """Simulate the closed loop of ``scenario`` without FMUs.

    Parameters
    ----------
    step, coupling, stop_time : optional
        Override the scenario's values.
    divergence_limit : float, optional
        Stop early (``error`` set) when an arm angle from the vertical (theta2 or
        theta3_abs) leaves [-limit, limit] rad; used by the stability search, where a
        diverging run need not be finished.

    Returns
    -------
    InProcessResult
        ``error`` is a message when the state became non-finite or diverged; ``data`` keeps
        the rows up to that point.
    """
    from .dynamic import prepare

    s, plan = prepare(scenario.with_overrides(step=step, coupling=coupling, stop_time=stop_time))
    model = WAcrobotModel(s.plant_params())
    ctrl = controller_for(s)
    refs = s.references(s.times())
    refs = tuple(np.asarray(refs[k], float).tolist()
                 for k in ("x_ref", "v_ref", "arm_ref", "arm_rate_ref"))
    columns, law, tail = _control_law(s, plan, ctrl, refs)
    data, error, wall = _closed_loop(s, model, law, tail, len(columns), refs, divergence_limit)
    return InProcessResult(columns, data, error, wall, len(data) - 1, s.step, s.coupling)


def _closed_loop(s: Scenario, model: WAcrobotModel, law, tail, width: int, refs,
                 divergence_limit):
    """The sampled loop in :class:`engine.master.Master`'s row convention.

    One function on purpose: the loop body is the in-process hot path (locals, no calls
    beyond the plant, the law and the row's tail).

    Returns
    -------
    rows : ndarray
        The rows up to the last finite state.
    error : str or None
        Why the loop stopped early.
    wall : float
        Wall-clock time of the loop [s].
    """
    h, t0, n = s.step, s.start_time, s.n_steps
    derivatives = model.derivatives
    energy = model.energy
    l1 = model.params.l1
    max_substep = s.plant_parameters.get("max_substep", DEFAULT_MAX_SUBSTEP)
    xr, vr, ar, wr = refs
    jacobi = s.coupling == "jacobi"
    rows = np.full((n + 1, width), np.nan)
    y = tuple(float(v) for v in s.initial_state)
    error = None
    t_wall = _time.perf_counter()
    held = law(y, 0)     # u_init (exit initialisation)
    last_out = last_applied = held
    k = 0
    for k in range(n + 1):
        t = t0 + k * h
        if k < n:
            out = law(y, k)
            applied = held if jacobi else out
        else:   # last row: the held values of the last step
            out, applied = last_out, last_applied
        rows[k] = (t, l1 * y[0], *y, y[1] + y[2], energy(*y), xr[k], vr[k], ar[k], wr[k],
                   out[2], out[3], applied[0], applied[1], out[4], *tail(k, out))
        if k == n:
            break
        y_next = advance(derivatives, y, applied[0], applied[1], h, max_substep)
        if not all(map(math.isfinite, y_next)):
            error = f"state became non-finite at t = {t + h:.6g} s"
            k += 1
            break
        if divergence_limit is not None and max(abs(y_next[1]), abs(y_next[1] + y_next[2])) \
                > divergence_limit:
            error = (f"diverged: an arm (theta2 or theta3_abs) left +-{divergence_limit} rad "
                     f"at t = {t + h:.6g} s")
            k += 1
            break
        y = y_next
        held = out
        last_out, last_applied = out, applied
    wall = _time.perf_counter() - t_wall
    return (rows[:k + 1] if error is None else rows[:k]), error, wall
