"""The gain-scheduled tracking law u = u_eq(sigma) - K(sigma) (x - x_ref), optional saturation.

Two modes share the gains: ``quasi-static`` (the paper's, :meth:`TrackingController.compute`:
references and feed-forward from the equilibrium manifold) and ``dynamic``
(:meth:`TrackingController.compute_dynamic`: u = u_ff - K(sigma) (x - x_plan) along a plan of
:mod:`controller.planner`). The ``swing-up`` mode (:meth:`TrackingController.compute_swingup`)
tracks a plan of :mod:`controller.swingup` with its own time-varying gains and catches with the
upright gain.

``TrackingController.output`` is the per-step hot path of the controller FMU: everything that
does not depend on the inputs (the LQR family, the interpolation slopes, the manifold
constants) is prepared in the constructor, and a call is ~30 multiply-adds on plain floats.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import NamedTuple

from plant import WAcrobotParameters

from .parameters import CONTROLLER_PARAMETER_DEFAULTS, NO_LIMIT
from .reference import ManifoldReference
from .schedule import DEFAULT_Q, DEFAULT_R, GainSchedule
from .swingup import catch_update, wrap_angle

__all__ = ["ControlOutput", "TrackingController", "arm_tracking_errors"]



class ControlOutput(NamedTuple):
    """Controller outputs (the controller FMU's output variables).

    Attributes
    ----------
    tau1 : wheel torque [N.m]
    tau2 : elbow torque [N.m]
    theta2_ref : first-arm reference angle [rad] (tracked or calculated)
    theta3_abs_ref : absolute second-arm reference angle [rad] (calculated or tracked)
    tau2_eq : feed-forward elbow torque of the manifold point [N.m]
    """

    tau1: float
    tau2: float
    theta2_ref: float
    theta3_abs_ref: float
    tau2_eq: float


def arm_tracking_errors(state, theta2_ref, theta3_abs_ref, omega2_ref, omega3_ref):
    """The arms' tracking errors as ``result.csv`` defines them (``scenarios/results.py``).

    Parameters
    ----------
    state : sequence of 6 float
        Measured state (theta1, theta2, theta3 rel, omega1, omega2, omega3 rel).
    theta2_ref, theta3_abs_ref : float
        The controller's reference angles [rad] (its outputs of the same sample).
    omega2_ref, omega3_ref : float
        Rate references [rad/s] of the first arm and of the second arm relative to it (the
        manifold reference's state[4], state[5]; the plan's rates in the dynamic modes).

    Returns
    -------
    (theta2_error, omega2_error, theta3_abs_error, omega3_abs_error) : measured - reference,
    with theta3_abs = theta2 + theta3 and omega3_abs = omega2 + omega3 (the same roundings as
    the plant's outputs and the result file's columns).
    """
    _, t2, t3, _, w2, w3 = state
    return (t2 - theta2_ref, w2 - omega2_ref, (t2 + t3) - theta3_abs_ref,
            (w2 + w3) - (omega2_ref + omega3_ref))


def _getter(values):
    """``get(name, default)`` on a mapping or on an object's attributes."""
    if isinstance(values, Mapping):
        return values.get
    return lambda name, default: getattr(values, name, default)


def _limit(name, value):
    value = float(value)
    if not value > 0.0:   # also refuses nan
        raise ValueError(f"{name} = {value} N.m must be positive (use inf for no limit)")
    return value


class TrackingController:
    """Gain-scheduled LQR tracking controller of the WAcrobot (paper 3.3).

    Parameters
    ----------
    params : WAcrobotParameters, optional
        Design model (Table 2 by default); it may differ from the simulated plant.
    tracked_arm : int
        1: track theta2, calculate theta3_abs (eq. 14); 2: track theta3_abs, calculate theta2
        (eq. 18). The tracked reference angle is the scheduling variable sigma.
    Q, R : weights
        LQR weights on [theta1, theta2, theta3 rel, omega1, omega2, omega3] and [tau1, tau2]
        (6 / 2 diagonal entries or full matrices); the paper's values by default.
    schedule_min, schedule_max, schedule_points
        Gain grid, see :class:`controller.GainSchedule` (defaults per tracked arm).
    tau1_max, tau2_max : float
        Torque limits [N.m]: the commanded torque is clipped to [-max, max]. ``inf`` (default)
        disables the limit.

    Raises
    ------
    ValueError
        For any invalid argument (the message names it and its valid range).
    """

    def __init__(self, params: WAcrobotParameters | None = None, tracked_arm: int = 1,
                 Q=DEFAULT_Q, R=DEFAULT_R, schedule_min=None, schedule_max=None,
                 schedule_points=None, tau1_max: float = math.inf, tau2_max: float = math.inf):
        self.params = WAcrobotParameters() if params is None else params
        self.tau1_max = _limit("tau1_max", tau1_max)
        self.tau2_max = _limit("tau2_max", tau2_max)
        self.reference = ManifoldReference(self.params, tracked_arm)
        self.schedule = GainSchedule(self.params, tracked_arm, Q, R, schedule_min, schedule_max,
                                     schedule_points)
        self.tracked_arm = self.reference.tracked_arm
        self._saturate = math.isfinite(self.tau1_max) or math.isfinite(self.tau2_max)

    @classmethod
    def from_parameters(cls, values) -> TrackingController:
        """The controller for a set of controller-FMU parameter values; the one home of their rules.

        Parameters
        ----------
        values : mapping or object
            Values by FMU variable name (a mapping, or an object with those attributes such
            as the controller slave): the design model (see
            :meth:`plant.WAcrobotParameters.from_values`) and
            :data:`CONTROLLER_PARAMETER_NAMES`. A name that is missing takes its default.
            The FMU conventions: ``schedule_min = schedule_max = 0`` with
            ``schedule_points > 1`` selects the tracked arm's default range
            (:data:`controller.DEFAULT_SCHEDULE`); a torque limit >= :data:`NO_LIMIT` means no
            limit.

        Raises
        ------
        ValueError
            For any invalid value (see the class).
        """
        return cls(**cls._arguments(values))

    @classmethod
    def check_parameters(cls, values) -> None:
        """Apply the rules of :meth:`from_parameters` without designing the gains (cheap): a
        scenario is refused before any FMU starts.

        Raises
        ------
        ValueError
            For any invalid value (not for an LQR design that fails at a grid point).
        """
        args = cls._arguments(values)
        _limit("tau1_max", args.pop("tau1_max"))
        _limit("tau2_max", args.pop("tau2_max"))
        GainSchedule.check_arguments(**args)

    @staticmethod
    def _arguments(values) -> dict:
        """The constructor's keyword arguments for a set of controller-FMU parameter values."""
        read = _getter(values)

        def get(name):
            return read(name, CONTROLLER_PARAMETER_DEFAULTS[name])

        lo, hi = get("schedule_min"), get("schedule_max")
        n = get("schedule_points")
        if lo == 0.0 and hi == 0.0 and n > 1:
            lo = hi = None   # the tracked arm's default range
        tau1_max, tau2_max = (math.inf if v >= NO_LIMIT else v for v in
                              (get("tau1_max"), get("tau2_max")))
        return dict(params=WAcrobotParameters.from_values(values),
                    tracked_arm=get("tracked_arm"),
                    Q=[get(f"Q{i}") for i in range(1, 7)],
                    R=[get(f"R{i}") for i in range(1, 3)],
                    schedule_min=lo, schedule_max=hi, schedule_points=n,
                    tau1_max=tau1_max, tau2_max=tau2_max)

    def output(self, state, x_ref, v_ref, arm_ref, arm_rate_ref) -> ControlOutput:
        """Control torques and calculated references for one state and reference.

        Parameters
        ----------
        state : sequence of 6 float
            (theta1, theta2, theta3 rel [rad], omega1, omega2, omega3 rel [rad/s]).
        x_ref, v_ref : float
            Wheel-centre position [m] and velocity [m/s] references.
        arm_ref, arm_rate_ref : float
            Tracked arm angle [rad] and rate [rad/s] references.

        Raises
        ------
        plant.InfeasibleEquilibrium
            If ``arm_ref`` has no equilibrium (the message gives the feasible range).
        """
        return ControlOutput(*self.compute(state, x_ref, v_ref, arm_ref, arm_rate_ref))

    __call__ = output

    def compute(self, state, x_ref, v_ref, arm_ref, arm_rate_ref) -> tuple:
        """:meth:`output` as a plain 5-tuple (tau1, tau2, theta2_ref, theta3_abs_ref, tau2_eq)."""
        r, theta2_ref, theta3_abs_ref, tau2_eq = self.reference.scalar(
            x_ref, v_ref, arm_ref, arm_rate_ref)
        k1, k2 = self._feedback(state, r, arm_ref)
        tau1, tau2 = -k1, tau2_eq - k2
        if self._saturate:
            tau1, tau2 = self._limited(tau1, tau2)
        return tau1, tau2, theta2_ref, theta3_abs_ref, tau2_eq

    def _feedback(self, state, target, sigma):
        """K(sigma) (state - target) on plain floats: K_i e + f (K_{i+1} - K_i) e, both rows."""
        t1, t2, t3, w1, w2, w3 = state
        r0, r1, r2, r3, r4, r5 = target
        e0, e1, e2, e3, e4, e5 = t1 - r0, t2 - r1, t3 - r2, w1 - r3, w2 - r4, w3 - r5
        f, base, delta = self.schedule.interval(sigma)
        a0, a1, a2, a3, a4, a5, b0, b1, b2, b3, b4, b5 = base
        c0, c1, c2, c3, c4, c5, d0, d1, d2, d3, d4, d5 = delta
        return ((a0 * e0 + a1 * e1 + a2 * e2 + a3 * e3 + a4 * e4 + a5 * e5
                 + f * (c0 * e0 + c1 * e1 + c2 * e2 + c3 * e3 + c4 * e4 + c5 * e5)),
                (b0 * e0 + b1 * e1 + b2 * e2 + b3 * e3 + b4 * e4 + b5 * e5
                 + f * (d0 * e0 + d1 * e1 + d2 * e2 + d3 * e3 + d4 * e4 + d5 * e5)))

    def _limited(self, tau1, tau2):
        """The torques clipped to [-max, max]."""
        return (max(-self.tau1_max, min(self.tau1_max, tau1)),
                max(-self.tau2_max, min(self.tau2_max, tau2)))

    def compute_dynamic(self, state, plan_state, tau1_ff, tau2_ff, arm_ref) -> tuple:
        """The dynamic mode, u = u_ff - K(sigma) (x - x_plan), as a plain 5-tuple.

        Parameters
        ----------
        state, plan_state : sequence of 6 float
            Measured and planned state (theta1, theta2, theta3 rel, omega1, omega2, omega3 rel).
        tau1_ff, tau2_ff : float
            Feed-forward torques of the plan [N.m] (:mod:`controller.planner`).
        arm_ref : float
            Tracked arm reference angle [rad]: the scheduling variable (the plan follows it).

        Returns
        -------
        (tau1, tau2, theta2_plan, theta3_abs_plan, tau2_eq) : the torques, the planned arm
        angles (the references of this mode) and the manifold's holding torque at ``arm_ref``.

        Raises
        ------
        plant.InfeasibleEquilibrium
            If ``arm_ref`` has no equilibrium (the gain schedule is defined on the manifold).
        """
        tau2_eq = self.reference.scalar(0.0, 0.0, arm_ref, 0.0)[3]
        k1, k2 = self._feedback(state, plan_state, arm_ref)
        tau1, tau2 = tau1_ff - k1, tau2_ff - k2
        if self._saturate:
            tau1, tau2 = self._limited(tau1, tau2)
        return tau1, tau2, plan_state[1], plan_state[1] + plan_state[2], tau2_eq

    def compute_swingup(self, state, plan_row, x_ref, caught) -> tuple:
        """The swing-up mode (:mod:`controller.swingup`) as a plain 6-tuple.

        Tracking (not caught): u = u_ff - K(t) (x - x_plan) with the plan's time-varying gain.
        Caught: the upright LQR, :meth:`compute` at the upright and the wheel reference, on the
        state with theta2 and theta3 wrapped to [-pi, pi). The latch is updated first, from
        ``state``, with the hysteresis of :func:`controller.swingup.catch_update`.

        Parameters
        ----------
        state : sequence of 6 float
            Measured state.
        plan_row : sequence of 20 float
            Planned state (6), feed-forward torques (2) and gain K (12, row-major), one row of
            :meth:`controller.swingup.SwingUpPlan.table`.
        x_ref : float
            Wheel-centre position [m] the catch holds.
        caught : bool
            The latch before this sample.

        Returns
        -------
        (tau1, tau2, theta2_ref, theta3_abs_ref, tau2_eq, caught) : the torques (clipped to the
        limits), the planned arm angles (when caught, the upright they are held at), the
        upright's holding torque (0) and the latch after this sample.
        """
        caught = catch_update(caught, state, x_ref, self.params.l1)
        if caught:
            t1, t2, t3, w1, w2, w3 = state
            e2, e3 = wrap_angle(t2), wrap_angle(t3)
            tau1, tau2, _, _, tau2_eq = self.compute((t1, e2, e3, w1, w2, w3), x_ref, 0.0, 0.0,
                                                     0.0)
            # The references are the upright the arms are held at (a multiple of 2 pi).
            return tau1, tau2, t2 - e2, t2 - e2 + t3 - e3, tau2_eq, True
        t1, t2, t3, w1, w2, w3 = state
        p0, p1, p2, p3, p4, p5, tau1, tau2 = plan_row[:8]
        e = (t1 - p0, t2 - p1, t3 - p2, w1 - p3, w2 - p4, w3 - p5)
        k = plan_row[8:]
        tau1 -= (k[0] * e[0] + k[1] * e[1] + k[2] * e[2] + k[3] * e[3] + k[4] * e[4]
                 + k[5] * e[5])
        tau2 -= (k[6] * e[0] + k[7] * e[1] + k[8] * e[2] + k[9] * e[3] + k[10] * e[4]
                 + k[11] * e[5])
        if self._saturate:
            tau1, tau2 = self._limited(tau1, tau2)
        return tau1, tau2, p1, p1 + p2, 0.0, False

    def reference_state(self, x_ref, v_ref, arm_ref, arm_rate_ref):
        """The full reference (see :meth:`controller.ManifoldReference.ref`)."""
        return self.reference.ref(x_ref, v_ref, arm_ref, arm_rate_ref)
