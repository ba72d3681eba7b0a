"""The controller modes, enumerated once.

Every place that names a mode reads it from :data:`CONTROLLER_MODES`: the scenario key
``[controller] mode`` and ``--mode`` (:attr:`ControllerMode.name`), the Integer FMU parameter
``mode`` of the controller and the reference FMUs (:attr:`ControllerMode.value`) with its
description (:func:`controller_mode_description`, :func:`reference_mode_description`) and its
refusal message (:func:`invalid_mode_message`), and the C constants of the native FMUs
(:func:`c_mode_constants`, written into the generated ``*_variables.h`` by
``scenarios/packaging/codegen.py``). Adding a mode is one entry here plus its law.
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ControllerMode", "CONTROLLER_MODES", "QUASI_STATIC", "DYNAMIC", "SWING_UP", "MODES",
           "MODE_VALUES", "DEFAULT_MODE", "TRACKING_MODES", "mode_named", "mode_valued",
           "mode_choices", "invalid_mode_message", "controller_mode_description",
           "reference_mode_description", "c_mode_constants"]


@dataclass(frozen=True)
class ControllerMode:
    """One controller mode.

    Attributes
    ----------
    value : int
        The Integer FMU parameter ``mode`` of the controller and the reference FMUs.
    name : str
        Scenario key ``[controller] mode`` and the CLI's ``--mode``.
    law : str
        The controller FMU's description of the law (in the ``mode`` variable's description).
    source : str
        What the reference FMU outputs in this mode (in its ``mode`` description).
    plays_plan : bool
        The run feeds the controller a plan made before it (the reference FMU plays the plan
        table ``resources/plan.csv``; result.csv holds the plan columns).
    tracks_lspb : bool
        The mode tracks the scenario's LSPB tasks (``wacrobot compare-modes`` compares these).
    """

    value: int
    name: str
    law: str
    source: str
    plays_plan: bool
    tracks_lspb: bool = True

    @property
    def c_name(self) -> str:
        """The C constant of the mode: ``WAC_MODE_QUASI_STATIC`` for ``quasi-static``."""
        return "WAC_MODE_" + self.name.upper().replace("-", "_")


#: The paper's law: references and feed-forward from the equilibrium manifold.
QUASI_STATIC = ControllerMode(
    1, "quasi-static",
    law="the paper's: u = u_eq(sigma) - K(sigma)(x - x_ref), references from the equilibrium "
        "manifold",
    source="LSPB outputs only, plan outputs 0", plays_plan=False)
#: A planned motion the robot can make, with its torques fed forward (controller/planner.py).
DYNAMIC = ControllerMode(
    2, "dynamic",
    law="u = u_ff - K(sigma)(x - x_plan) with the inputs *_plan, tau1_ff, tau2_ff; theta2_ref "
        "and theta3_abs_ref then output the planned angles",
    source="also play the plan table resources/{plan_file} written by wacrobot",
    plays_plan=True)

#: From the pendent equilibrium to the upright: a plan with its time-varying LQR gains, then the
#: upright LQR (controller/swingup.py).
SWING_UP = ControllerMode(
    3, "swing-up",
    law="u = u_ff - K(t)(x - x_plan) with the inputs *_plan, tau1_ff, tau2_ff and the plan's "
        "time-varying gains K1_theta1 .. K2_omega3; once caught (output caught, with "
        "hysteresis) the upright LQR at x_ref, angles wrapped",
    source="also play the swing-up plan table resources/{plan_file}, gains included, written "
           "by wacrobot",
    plays_plan=True, tracks_lspb=False)

#: Every mode, in value order (values 1, 2, ... without gaps).
CONTROLLER_MODES = (QUASI_STATIC, DYNAMIC, SWING_UP)
#: FMU value -> name.
MODES = {m.value: m.name for m in CONTROLLER_MODES}
#: Name -> FMU value.
MODE_VALUES = {m.name: m.value for m in CONTROLLER_MODES}
#: The mode of a scenario that names none (the paper's).
DEFAULT_MODE = QUASI_STATIC
#: Names of the modes that track the LSPB tasks.
TRACKING_MODES = tuple(m.name for m in CONTROLLER_MODES if m.tracks_lspb)

assert [m.value for m in CONTROLLER_MODES] == list(range(1, len(CONTROLLER_MODES) + 1))


def mode_named(name: str) -> ControllerMode:
    """The mode called ``name`` (KeyError naming the valid names otherwise)."""
    for mode in CONTROLLER_MODES:
        if mode.name == name:
            return mode
    raise KeyError(f"unknown controller mode {name!r}: use " + mode_choices(values=False))


def mode_valued(value) -> ControllerMode:
    """The mode of FMU value ``value`` (ValueError with :func:`invalid_mode_message`)."""
    if not isinstance(value, bool):
        for mode in CONTROLLER_MODES:
            if mode.value == value:
                return mode
    raise ValueError(invalid_mode_message(value))


def mode_choices(values: bool = True) -> str:
    """``1 (quasi-static) or 2 (dynamic)``; with ``values=False`` ``"quasi-static" or ...``."""
    items = [f"{m.value} ({m.name})" if values else f'"{m.name}"' for m in CONTROLLER_MODES]
    return ", ".join(items[:-1]) + " or " + items[-1] if len(items) > 1 else items[0]


def invalid_mode_message(value) -> str:
    """The refusal of an FMU ``mode`` value, as both FMU flavours word it."""
    return f"mode = {value!r} is invalid: use {mode_choices()}"


def controller_mode_description() -> str:
    """Description of the controller FMU's ``mode`` parameter."""
    return "Control law: " + ", ".join(f"{m.value} = {m.name} ({m.law})" for m in CONTROLLER_MODES)


def reference_mode_description(plan_file: str) -> str:
    """Description of the reference FMU's ``mode`` parameter."""
    return ", ".join(f"{m.value} = {m.name} ({m.source.format(plan_file=plan_file)})"
                     for m in CONTROLLER_MODES)


def c_mode_constants() -> list:
    """C preprocessor lines: one constant per mode, the valid range, the refusal's choices and
    which modes play a plan (the native FMUs use these, never literals)."""
    lines = [f"#define {m.c_name} {m.value}" for m in CONTROLLER_MODES]
    plays = " || ".join(f"(m) == {m.c_name}" for m in CONTROLLER_MODES if m.plays_plan) or "0"
    choices = mode_choices().replace("\\", "\\\\").replace('"', '\\"')
    lines += [f"#define WAC_MODE_VALID(m) ((m) >= {CONTROLLER_MODES[0].c_name} && "
              f"(m) <= {CONTROLLER_MODES[-1].c_name})",
              f"#define WAC_MODE_PLAYS_PLAN(m) ({plays})",
              f'#define WAC_MODE_CHOICES "{choices}"']
    return lines
