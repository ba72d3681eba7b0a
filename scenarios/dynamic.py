"""The dynamic controller mode of a scenario: its plan, the run interval, the plan inputs.

In ``mode = "dynamic"`` the controller tracks a plan of :mod:`controller.planner` made for the
scenario's LSPBs on the controller's design model, u = u_ff - K(sigma) (x - x_plan). The plan
pre-actuates: the run therefore starts ``lead`` seconds (rounded up to whole steps) before the
earliest trajectory start, at rest on the manifold at the trajectories' start values, and every
result covers that whole interval (metrics.json and run.log say so).

A task without a feasible plan (the stable inversion has no bounded solution, the untracked arm
would fall, or u_ff exceeds the controller's ``tau1_max``/``tau2_max``) is refused with a
:class:`scenarios.spec.ScenarioError` before anything runs.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from controller import NO_LIMIT
from controller.modes import DYNAMIC, SWING_UP
from controller.planner import PLAN_COLUMNS, PLAN_UNITS, PlanError, plan_motion
from plant import InfeasibleEquilibrium

from .spec import ScenarioError

__all__ = ["PLAN_COLUMNS", "PLAN_UNITS", "scenario_plan", "prepare", "plan_table",
           "check_lead_override", "check_mode_and_lead", "load_with_mode_and_lead",
           "plan_metrics", "plan_input_columns", "output_columns"]

_cache: dict = {}


def _limits(scenario):
    limits = []
    for name in ("tau1_max", "tau2_max"):
        value = float(scenario.controller_parameters.get(name, math.inf))
        limits.append(math.inf if value >= NO_LIMIT else value)
    return tuple(limits)


def check_lead_override(scenario, lead) -> None:
    """Refuse ``--lead`` for a scenario whose mode does not use it (it would be ignored
    silently): only the dynamic mode's stable inversion has a pre-actuation time; the paper's
    mode plays no plan and the swing-up plan starts at the scenario's start.

    Raises
    ------
    ScenarioError
        Naming ``controller.lead``, the scenario and its mode.
    """
    if lead is None or scenario.mode == DYNAMIC.name:
        return
    why = ("whose plan starts at the scenario's start (no pre-actuation)"
           if scenario.mode == SWING_UP.name else "which plays no plan")
    raise ScenarioError(scenario.source, "controller.lead",
                        f"--lead {lead:g} s is the pre-actuation of a planned motion, but "
                        f"{scenario.name} runs in mode {scenario.mode}, {why}: add --mode "
                        "dynamic or drop --lead")


def check_mode_and_lead(scenario, lead) -> None:
    """The checks of ``--mode`` and ``--lead``, the same in every command that takes them
    (``run``, ``export-ssp``, ``cosim-check``, ``export-closed-loop``), before anything is built
    or run: ``lead`` refused where the mode ignores it (:func:`check_lead_override`), and in
    the dynamic mode the plan made, so that a lead beyond
    :data:`controller.planner.MAX_LEAD_TIME_CONSTANTS` time constants of the task's unstable
    zero (or an infeasible task) is refused (the plan is cached: the run reuses it).

    Parameters
    ----------
    scenario : Scenario
        With the ``mode`` and ``lead`` overrides already applied.
    lead : float or None
        The ``--lead`` the user gave (None: not given).

    Raises
    ------
    ScenarioError
        Naming ``controller.lead`` (or ``controller.mode`` for an infeasible task).
    """
    check_lead_override(scenario, lead)
    if scenario.mode == DYNAMIC.name:
        scenario_plan(scenario)


def load_with_mode_and_lead(source, mode=None, lead=None):
    """The scenario ``source`` (name or file) with ``--mode`` and ``--lead`` applied and
    checked (:func:`check_mode_and_lead`): what a one-scenario command starts with.

    Raises
    ------
    ScenarioError
    """
    from .spec import load_scenario

    scenario = load_scenario(source).with_overrides(mode=mode, lead=lead)
    check_mode_and_lead(scenario, lead)
    return scenario


def scenario_plan(scenario):
    """The :class:`controller.planner.MotionPlan` of ``scenario`` (computed once per task).

    Raises
    ------
    ScenarioError
        If the task has no feasible plan; the message says why.
    """
    params = scenario.design_params()
    key = (scenario.wheel, scenario.arm, scenario.tracked_arm, repr(params), scenario.lead,
           _limits(scenario))
    if key not in _cache:
        try:
            _cache[key] = plan_motion(scenario.wheel.lspb(), scenario.arm.lspb(), params,
                                      scenario.tracked_arm, lead=scenario.lead,
                                      tau_max=_limits(scenario))
        except (PlanError, InfeasibleEquilibrium) as exc:
            # The plan's own path (pre-actuation, overshoot of the untracked arm) may leave the
            # manifold even when both ends are on it: refused at load like any other bad task.
            key = "controller.lead" if str(exc).startswith("lead = ") else "controller.mode"
            raise ScenarioError(scenario.source, key, f"dynamic mode refused: {exc}") from None
    return _cache[key]


def plan_input_columns(scenario) -> tuple:
    """The plan columns the run feeds the controller (and records): the dynamic mode's plan,
    the swing-up's plan and gains, none in the quasi-static mode."""
    if scenario.mode == SWING_UP.name:
        from .swingup import GAIN_COLUMNS
        return PLAN_COLUMNS + GAIN_COLUMNS
    return PLAN_COLUMNS if scenario.mode == DYNAMIC.name else ()


def output_columns(scenario) -> tuple:
    """Controller outputs of the mode recorded after the plan columns (swing-up: ``caught``)."""
    if scenario.mode == SWING_UP.name:
        from .swingup import OUTPUT_COLUMNS
        return OUTPUT_COLUMNS
    return ()


def prepare(scenario):
    """``(scenario, plan)`` ready to run: for the dynamic mode the scenario starts at the plan's
    start (whole steps before it); the swing-up plan starts at the scenario's start; for the
    quasi-static mode ``(scenario, None)``."""
    if scenario.mode == SWING_UP.name:
        from .swingup import scenario_swingup_plan
        return scenario, scenario_swingup_plan(scenario)
    if scenario.mode != DYNAMIC.name:
        return scenario, None
    plan = scenario_plan(scenario)
    start = scenario.start_time
    if plan.t_begin < start:
        steps = math.ceil((start - plan.t_begin) / scenario.step - 1e-9)
        start = start - steps * scenario.step
        scenario = dataclasses.replace(scenario, start_time=start)
    return scenario, plan


def plan_table(scenario, plan) -> np.ndarray:
    """The plan inputs (:func:`plan_input_columns`) at every communication point of
    ``scenario``."""
    return plan.table(scenario.times())


def plan_metrics(scenario, plan, original_start) -> dict:
    """What metrics.json says about the plan: for the dynamic mode lead, run interval, plan
    figures; for the swing-up the plan's duration, peak torques and rates."""
    if scenario.mode == SWING_UP.name:
        summary = plan.summary()
        summary["note"] = (f"swing-up plan: {plan.t_begin:.6g} s to {plan.t_end:.6g} s on the "
                           "design model, then the upright")
        return summary
    summary = plan.summary(scenario.times())
    summary.update(run_start=scenario.start_time, scenario_start=original_start,
                   note=(f"dynamic mode: the run starts {original_start - scenario.start_time:.6g}"
                         f" s before the scenario's start (pre-actuation, lead {plan.lead:g} s);"
                         " every result covers the whole interval "
                         f"[{scenario.start_time:.6g}, {scenario.stop_time:.6g}] s"))
    return summary
