"""The forced-equilibrium manifold of the WAcrobot (paper eqs. 11-20).

At rest (q' = q'' = 0) the torques must balance gravity, G(q_eq) = S tau_eq. G1 = 0 gives
tau1_eq = 0; G2 = 0 (the passive joint) ties the arms together,

    m3 lc3 sin(theta3_abs) + (m3 l2 + m2 lc2) sin(theta2) = 0,   theta3_abs = theta2 + theta3,

so with C = (m3 l2 + m2 lc2) / (m3 lc3) (eq. 15):

* first-arm branch (eq. 14): theta3_abs = arcsin(-C sin theta2), exists while |C sin theta2| <= 1;
* second-arm branch (eq. 18): theta2 = arcsin(-sin(theta3_abs) / C), exists while
  |sin theta3_abs| <= C;

and tau2_eq = G3 = -m3 lc3 g sin(theta3_abs) = (m3 l2 + m2 lc2) g sin(theta2) (eqs. 13, 17).
Both branches take the principal arcsin value: the other arm stays above the horizontal.

The functions accept floats or numpy arrays.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .backend import NUMPY, MathBackend
from .errors import WAcrobotError
from .params import WAcrobotParameters

__all__ = ["Equilibrium", "InfeasibleEquilibrium", "gravity_moments", "infeasible", "parameter_C",
           "first_arm_limit", "second_arm_limit", "equilibrium_first_arm", "equilibrium_second_arm",
           "first_arm_slope", "second_arm_slope", "manifold_point"]


class InfeasibleEquilibrium(WAcrobotError, ValueError):
    """No equilibrium exists for the requested angle; the message gives the feasible range."""


@dataclass(frozen=True)
class Equilibrium:
    """A point of the equilibrium manifold (floats, or arrays of equal shape).

    Attributes
    ----------
    theta2 : first-arm angle from the vertical [rad]
    theta3 : second-arm angle relative to the first arm [rad]
    theta3_abs : second-arm angle from the vertical, theta2 + theta3 [rad]
    tau1 : wheel torque, always 0 [N.m]
    tau2 : elbow torque that holds the arms [N.m]
    """

    theta2: float | np.ndarray
    theta3: float | np.ndarray
    theta3_abs: float | np.ndarray
    tau1: float | np.ndarray
    tau2: float | np.ndarray

    def state(self, theta1: float = 0.0) -> tuple:
        """Full state (theta1, theta2, theta3, 0, 0, 0) at the wheel angle ``theta1``."""
        return (theta1, self.theta2, self.theta3, 0.0, 0.0, 0.0)


def _default(params):
    return WAcrobotParameters() if params is None else params


def gravity_moments(params: WAcrobotParameters | None = None) -> tuple:
    """Gravity moments / g of the first and second arm: (m3 l2 + m2 lc2, m3 lc3) [kg.m].

    The constants of the manifold: C is their ratio, tau2_eq their product with g and the
    sine of the arm's angle (eqs. 13, 15, 17); the dynamics' G(q) is built from them too.
    """
    p = _default(params)
    return p.m3 * p.l2 + p.m2 * p.lc2, p.m3 * p.lc3


def parameter_C(params: WAcrobotParameters | None = None) -> float:
    """C = (m3 l2 + m2 lc2) / (m3 lc3), eq. 15 (0.7963 for Table 2; the paper prints 0.763)."""
    arm1, arm2 = gravity_moments(params)
    return arm1 / arm2


def first_arm_limit(params: WAcrobotParameters | None = None) -> float:
    """Largest |theta2| [rad] with an equilibrium: pi/2 when C <= 1 (every angle), else arcsin(1/C).

    With C <= 1 the branch exists for every theta2; pi/2 is returned because beyond it the
    first arm is below the horizontal and the manifold repeats itself.
    """
    c = parameter_C(params)
    return math.pi / 2 if c <= 1.0 else math.asin(1.0 / c)


def second_arm_limit(params: WAcrobotParameters | None = None) -> float:
    """Largest |theta3_abs| [rad] with an equilibrium: arcsin(C) when C < 1, else pi/2."""
    c = parameter_C(params)
    return math.asin(c) if c < 1.0 else math.pi / 2


def infeasible(name: str, value: float, limit: float, c: float) -> InfeasibleEquilibrium:
    """The error for a tracked angle ``name`` = ``value`` outside ``|name| <= limit`` (C = c)."""
    digits = 6 if f"{abs(value):.6g}" != f"{limit:.6g}" else 17   # near the limit: every digit
    return InfeasibleEquilibrium(
        f"no equilibrium for {name} = {value:.{digits}g} rad: with C = {c:.6g} the feasible range "
        f"is |{name}| <= {limit:.{digits}g} rad ({math.degrees(limit):.4g} deg)")


def _check(name, value, limit, c):
    # The one feasibility rule of both branches, shared by the scenario check, the controller's
    # references and the plant: |angle| <= limit. Beyond pi/2 (possible when the arcsin exists
    # for every angle) the held arm is below the horizontal and the manifold repeats itself, so
    # the controller refuses it too; the 1e-12 slack accepts the limit itself after rounding.
    bad = ~(np.abs(value) <= limit + 1e-12)   # also refuses NaN
    if np.any(bad):
        worst = float(np.asarray(value)[bad].flat[0]) if np.ndim(value) else float(value)
        raise infeasible(name, worst, limit, c)


def manifold_point(branch: str, angle, params: WAcrobotParameters | None = None,
                   m: MathBackend = NUMPY):
    """The manifold's equations, written once: (ratio, theta2, theta3_abs, tau2) at ``angle``.

    ``branch`` ``"first_arm"``: the arm held at theta2 = ``angle`` (eqs. 13-14);
    ``"second_arm"``: the second arm held at theta3_abs = ``angle`` (eqs. 17-18). ``ratio`` is
    the sine the arcsin inverts; an equilibrium exists where |ratio| <= 1. Nothing is checked
    (see :func:`equilibrium_first_arm`); ``m`` is the math backend (:mod:`plant.backend`), so
    ``codegen`` evaluates the same equations on sympy symbols.
    """
    p = _default(params)
    c = parameter_C(p)
    arm1, arm2 = gravity_moments(p)
    if branch == "first_arm":
        ratio = -c * m.sin(angle)
        theta3_abs = m.arcsin(m.clip(ratio, -1.0, 1.0))
        return ratio, angle, theta3_abs, arm1 * p.g * m.sin(angle)
    if branch == "second_arm":
        ratio = -m.sin(angle) / c
        theta2 = m.arcsin(m.clip(ratio, -1.0, 1.0))
        return ratio, theta2, angle, -arm2 * p.g * m.sin(angle)
    raise ValueError(f"branch must be 'first_arm' or 'second_arm', got {branch!r}")


def equilibrium_first_arm(theta2, params: WAcrobotParameters | None = None) -> Equilibrium:
    """Equilibrium that holds the first arm at ``theta2`` (eqs. 13-14).

    Raises
    ------
    InfeasibleEquilibrium
        If |theta2| > :func:`first_arm_limit` (arcsin(1/C) when C > 1, else pi/2); the message
        states the range.
    """
    p = _default(params)
    _check("theta2", theta2, first_arm_limit(p), parameter_C(p))
    _, theta2, theta3_abs, tau2 = manifold_point("first_arm", theta2, p)
    return _equilibrium(theta2, theta3_abs, tau2)


def equilibrium_second_arm(theta3_abs, params: WAcrobotParameters | None = None) -> Equilibrium:
    """Equilibrium that holds the second arm at the absolute angle ``theta3_abs`` (eqs. 17-18).

    Raises
    ------
    InfeasibleEquilibrium
        If |theta3_abs| > :func:`second_arm_limit` (arcsin(C) when C < 1, else pi/2; Table 2,
        C = 0.796: |theta3_abs| <= 0.921 rad).
    """
    p = _default(params)
    _check("theta3_abs", theta3_abs, second_arm_limit(p), parameter_C(p))
    _, theta2, theta3_abs, tau2 = manifold_point("second_arm", theta3_abs, p)
    return _equilibrium(theta2, theta3_abs, tau2)


def _equilibrium(theta2, theta3_abs, tau2):
    if np.ndim(theta2) == 0 and np.ndim(theta3_abs) == 0:
        theta2, theta3_abs, tau2 = float(theta2), float(theta3_abs), float(tau2)
        return Equilibrium(theta2, theta3_abs - theta2, theta3_abs, 0.0, tau2)
    theta2, theta3_abs = np.broadcast_arrays(np.asarray(theta2, float),
                                             np.asarray(theta3_abs, float))
    return Equilibrium(theta2, theta3_abs - theta2, theta3_abs, np.zeros_like(theta2),
                       np.asarray(tau2))


def first_arm_slope(theta2, params: WAcrobotParameters | None = None, m: MathBackend = NUMPY):
    """d theta3_abs / d theta2 along the first-arm branch, for the chain rule on references."""
    c = parameter_C(params)
    s = c * m.sin(theta2)
    return -c * m.cos(theta2) / m.sqrt(m.maximum(1.0 - s * s, 1e-300))


def second_arm_slope(theta3_abs, params: WAcrobotParameters | None = None,
                     m: MathBackend = NUMPY):
    """d theta2 / d theta3_abs along the second-arm branch."""
    c = parameter_C(params)
    s = m.sin(theta3_abs) / c
    return -m.cos(theta3_abs) / c / m.sqrt(m.maximum(1.0 - s * s, 1e-300))
