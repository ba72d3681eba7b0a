"""Full state references from the tracked quantities, via the equilibrium manifold (3.1, 3.3).

The tracked angle must lie in the branch's feasible range |sigma| <= limit
(``plant.first_arm_limit``: pi/2 when C <= 1, beyond which the first arm is below the horizontal;
``plant.second_arm_limit``: arcsin(C) = 0.921 rad for Table 2).

The user prescribes the wheel position x(t) with its velocity and ONE arm angle with its rate:

* ``tracked_arm = 1``: the first-arm angle theta2 (eqs. 13-14 give theta3_abs and tau2_eq);
* ``tracked_arm = 2``: the absolute second-arm angle theta3_abs (eqs. 17-18 give theta2).

The other arm's "calculated" angle comes from the manifold, its rate by the chain rule with the
manifold slope (``plant.first_arm_slope`` / ``plant.second_arm_slope``), and the elbow torque
tau2_eq holds the arms at that point (tau1_eq = 0). The reference state is

    (x_ref / l1, theta2_ref, theta3_abs_ref - theta2_ref,
     v_ref / l1, omega2_ref, omega3_abs_ref - omega2_ref)        (theta3 and omega3 relative).

Arrays go through ``plant``'s manifold functions. The scalar path (the one the FMU uses every
step) evaluates the same closed forms inline on floats with the constants ``plant`` computes,
because the numpy versions cost more than the whole rest of a controller step; the tests pin
the two paths to each other and to G(q_eq) = S tau_eq.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from plant import (
    InfeasibleEquilibrium,
    WAcrobotParameters,
    equilibrium_first_arm,
    equilibrium_second_arm,
    first_arm_limit,
    first_arm_slope,
    gravity_moments,
    infeasible,
    parameter_C,
    second_arm_limit,
    second_arm_slope,
)

__all__ = ["Reference", "ManifoldReference", "TRACKED_ARMS"]

#: tracked_arm value -> name of the tracked angle.
TRACKED_ARMS = {1: "theta2", 2: "theta3_abs"}


class Reference(NamedTuple):
    """A reference point; floats, or arrays of the inputs' shape.

    Attributes
    ----------
    state : tuple of 6
        (theta1, theta2, theta3 relative [rad], omega1, omega2, omega3 relative [rad/s]).
    theta2_ref : first-arm angle [rad] (tracked or calculated)
    theta3_abs_ref : absolute second-arm angle [rad] (calculated or tracked)
    tau2_eq : elbow torque holding the arms at the reference angles [N.m]
    sigma : scheduling variable = the tracked arm's reference angle [rad]
    """

    state: tuple
    theta2_ref: float | np.ndarray
    theta3_abs_ref: float | np.ndarray
    tau2_eq: float | np.ndarray
    sigma: float | np.ndarray


def check_tracked_arm(tracked_arm) -> int:
    """Return ``tracked_arm`` as int 1 or 2, or raise ValueError naming the valid values."""
    if isinstance(tracked_arm, bool) or tracked_arm not in TRACKED_ARMS:
        raise ValueError(f"tracked_arm = {tracked_arm!r} is invalid: use 1 (first-arm angle "
                         "theta2) or 2 (absolute second-arm angle theta3_abs)")
    return int(tracked_arm)


class ManifoldReference:
    """Builds the full state reference for one parameter set and one tracked arm.

    Parameters
    ----------
    params : WAcrobotParameters, optional
        Design model (Table 2 by default).
    tracked_arm : int
        1: the tracked angle is theta2; 2: it is theta3_abs.
    """

    def __init__(self, params: WAcrobotParameters | None = None, tracked_arm: int = 1):
        self.params = WAcrobotParameters() if params is None else params
        self.tracked_arm = check_tracked_arm(tracked_arm)
        p = self.params
        self._inv_l1 = 1.0 / p.l1
        self._c = parameter_C(p)
        arm1, arm2 = gravity_moments(p)
        self._first_moment_g = arm1 * p.g    # eq. 13 coefficient
        self._second_moment_g = arm2 * p.g   # eq. 17 coefficient
        #: Largest |tracked angle| [rad] with an equilibrium.
        self.limit = first_arm_limit(p) if self.tracked_arm == 1 else second_arm_limit(p)
        self.tracked_name = TRACKED_ARMS[self.tracked_arm]

    @property
    def feasible_range(self) -> tuple:
        """(min, max) of the tracked angle [rad] for which the manifold has a point."""
        return (-self.limit, self.limit)

    def _infeasible(self, value) -> InfeasibleEquilibrium:
        return infeasible(self.tracked_name, value, self.limit, self._c)

    def ref(self, x_ref, v_ref, arm_ref, arm_rate_ref) -> Reference:
        """Reference for wheel position/velocity [m, m/s] and tracked angle/rate [rad, rad/s].

        Raises
        ------
        plant.InfeasibleEquilibrium
            If the tracked angle has no equilibrium; the message gives the feasible range.
        """
        if all(np.ndim(v) == 0 for v in (x_ref, v_ref, arm_ref, arm_rate_ref)):
            state, theta2, theta3_abs, tau2 = self.scalar(
                float(x_ref), float(v_ref), float(arm_ref), float(arm_rate_ref))
            return Reference(state, theta2, theta3_abs, tau2, float(arm_ref))
        return self._array(x_ref, v_ref, arm_ref, arm_rate_ref)

    __call__ = ref

    def _array(self, x_ref, v_ref, arm_ref, arm_rate_ref):
        x_ref, v_ref, arm_ref, arm_rate_ref = np.broadcast_arrays(
            *(np.asarray(v, dtype=float) for v in (x_ref, v_ref, arm_ref, arm_rate_ref)))
        outside = ~(np.abs(arm_ref) <= self.limit)
        if np.any(outside):
            raise self._infeasible(float(arm_ref[outside].flat[0]))
        if self.tracked_arm == 1:
            eq = equilibrium_first_arm(arm_ref, self.params)
            omega2 = arm_rate_ref
            omega3_abs = first_arm_slope(arm_ref, self.params) * arm_rate_ref
        else:
            eq = equilibrium_second_arm(arm_ref, self.params)
            omega3_abs = arm_rate_ref
            with np.errstate(invalid="ignore"):
                omega2 = np.where(arm_rate_ref == 0.0, 0.0,
                                  second_arm_slope(arm_ref, self.params) * arm_rate_ref)
            self._check_rate(np.abs(np.sin(arm_ref)) >= self._c, arm_ref, arm_rate_ref)
        state = (x_ref * self._inv_l1, np.asarray(eq.theta2), np.asarray(eq.theta3),
                 v_ref * self._inv_l1, np.asarray(omega2), omega3_abs - omega2)
        return Reference(state, np.asarray(eq.theta2), np.asarray(eq.theta3_abs),
                         np.asarray(eq.tau2), arm_ref)

    def _check_rate(self, at_limit, arm_ref, arm_rate_ref):
        # At the edge of the second-arm branch d theta2 / d theta3_abs is infinite: only a
        # resting reference is still an equilibrium trajectory there.
        bad = np.asarray(at_limit) & (np.asarray(arm_rate_ref) != 0.0)
        if np.any(bad):
            value = float(np.asarray(arm_ref)[bad].flat[0]) if np.ndim(bad) else float(arm_ref)
            raise InfeasibleEquilibrium(
                f"theta3_abs = {value:.6g} rad is at the edge of the feasible range "
                f"|theta3_abs| <= {self.limit:.6g} rad, where the first arm's rate would be "
                "unbounded: arm_rate_ref must be 0 there")

    def scalar(self, x_ref: float, v_ref: float, arm_ref: float, arm_rate_ref: float):
        """Fast path on floats: (state 6-tuple, theta2_ref, theta3_abs_ref, tau2_eq).

        Same closed forms as ``plant.equilibrium_first_arm`` / ``equilibrium_second_arm`` and
        their slopes, evaluated with ``math``.
        """
        c = self._c
        if not -self.limit <= arm_ref <= self.limit:   # also refuses nan
            raise self._infeasible(arm_ref)
        if self.tracked_arm == 1:
            theta2, omega2 = arm_ref, arm_rate_ref
            s2 = math.sin(theta2)
            ratio = -c * s2
            ratio = max(-1.0, min(1.0, ratio))
            theta3_abs = math.asin(ratio)
            # d theta3_abs / d theta2 = -C cos theta2 / sqrt(1 - C^2 sin^2 theta2)
            omega3_abs = -c * math.cos(theta2) / math.sqrt(max(1.0 - ratio * ratio, 1e-300)) \
                * omega2
            tau2 = self._first_moment_g * s2
        else:
            theta3_abs, omega3_abs = arm_ref, arm_rate_ref
            s3 = math.sin(theta3_abs)
            ratio = -s3 / c
            ratio = max(-1.0, min(1.0, ratio))
            theta2 = math.asin(ratio)
            root = 1.0 - ratio * ratio
            if root > 0.0:
                omega2 = -math.cos(theta3_abs) / c / math.sqrt(root) * omega3_abs
            elif omega3_abs == 0.0:
                omega2 = 0.0
            else:
                self._check_rate(True, theta3_abs, omega3_abs)
            tau2 = -self._second_moment_g * s3
        inv_l1 = self._inv_l1
        state = (x_ref * inv_l1, theta2, theta3_abs - theta2,
                 v_ref * inv_l1, omega2, omega3_abs - omega2)
        return state, theta2, theta3_abs, tau2
