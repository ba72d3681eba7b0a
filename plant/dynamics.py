"""Equations of motion of the WAcrobot, M(q) q'' + H(q, q') + G(q) = S tau.

Generalised coordinates q = [theta1, theta2, theta3]: wheel angle (the wheel centre sits at
x = l1*theta1, rolling without slip), first-arm angle from the vertical, second-arm angle
relative to the first arm. Positive angles lean the arms towards +x.

The model follows a first-principles derivation (see docs/model.md), not the printed eq. 8:
the printed M23 omits I3, which the second arm's rotational kinetic energy
1/2 I3 (theta2' + theta3')^2 puts there.

Every term is written once, in ``_mass_terms`` (M(q)) and ``_forces`` (S tau - H - G), on a
math backend passed in (:mod:`plant.backend`): the fast float ``derivatives``, the numpy
accessors, the exact ``gravity_jacobian`` (dual numbers) and the generated C of the native FMUs
(sympy, ``scenarios/packaging/codegen.py``) all evaluate those two methods.
"""
from __future__ import annotations

import numpy as np

from .backend import DUAL, FLOAT, Dual, MathBackend
from .equilibrium import gravity_moments
from .params import WAcrobotParameters

__all__ = ["WAcrobotModel", "STATE_NAMES", "STATE_UNITS"]

#: The state, in the order every part of the project uses (theta3 relative to the first arm).
STATE_NAMES = ("theta1", "theta2", "theta3", "omega1", "omega2", "omega3")
STATE_UNITS = ("rad", "rad", "rad", "rad/s", "rad/s", "rad/s")


class WAcrobotModel:
    """Dynamics of the WAcrobot for one parameter set.

    The hot path is :meth:`derivatives`, on plain floats (no numpy), since the plant FMU calls
    it four times per RK4 substep. The coefficients below are plain arithmetic on the
    parameters, so ``params`` may hold sympy symbols (``codegen`` builds the model that way).

    Parameters
    ----------
    params : WAcrobotParameters, optional
        Physical parameters; Table 2 by default.
    """

    def __init__(self, params: WAcrobotParameters | None = None):
        p = WAcrobotParameters() if params is None else params
        self.params = p
        # Coefficients that the configuration does not change.
        self._m11 = (p.m1 + p.m2 + p.m3) * p.l1 ** 2 + p.I1
        # Gravity moments / g of the arms (the manifold's constants, see plant.equilibrium).
        self._arm1_moment, self._arm2_moment = gravity_moments(p)
        self._elbow = p.m3 * p.l2 * p.lc3              # elbow coupling
        self._j22 = p.m2 * p.lc2 ** 2 + p.m3 * (p.l2 ** 2 + p.lc3 ** 2) + p.I2 + p.I3
        self._j33 = p.m3 * p.lc3 ** 2 + p.I3
        self._v0 = (p.m1 + p.m2 + p.m3) * p.l1 * p.g   # constant of the paper's eq. 3
        self._g = p.g
        self._l1 = p.l1
        self._reaction = p.wheel_reaction
        # Products the hot path uses.
        self._l1_arm1 = p.l1 * self._arm1_moment
        self._l1_arm2 = p.l1 * self._arm2_moment
        self._g_arm1 = self._arm1_moment * p.g
        self._g_arm2 = self._arm2_moment * p.g

    # -- the equations, written once --------------------------------------------------------
    # Each term is plain arithmetic on its arguments and the model's coefficients plus the
    # functions of the backend ``m`` (plant.backend): floats for the hot path, duals for exact
    # Jacobians, sympy expressions for the generated C. The evaluation order of every sum is
    # part of the result (the FMUs' output is compared bit for bit), so it is written here only.
    def _mass_terms(self, m: MathBackend, t2, t3):
        """The six distinct elements (M11, M12, M13, M22, M23, M33) of the symmetric M(q)."""
        cos = m.cos
        m13 = self._l1_arm2 * cos(t2 + t3)
        m12 = self._l1_arm1 * cos(t2) + m13
        cc3 = self._elbow * cos(t3)
        m33 = self._j33
        return self._m11, m12, m13, self._j22 + 2 * cc3, m33 + cc3, m33

    def _forces(self, m: MathBackend, t2, t3, w2, w3, tau1, tau2):
        """r = S tau - H(q, q') - G(q): the generalised forces that accelerate M(q), a 3-tuple.

        S tau is the wheel torque ``tau1``, its reaction ``-tau1`` on the first arm (only with
        ``wheel_reaction``) and the elbow torque ``tau2``; H the Coriolis/centrifugal and G the
        gravity terms (:meth:`coriolis_vector`, :meth:`gravity_vector` take them apart).
        """
        sin = m.sin
        s3 = sin(t3)
        s2 = sin(t2)
        s23 = sin(t2 + t3)
        w23 = w2 + w3
        cs3 = self._elbow * s3
        bg23 = self._g_arm2 * s23
        r1 = tau1 + self._l1_arm1 * s2 * w2 * w2 + self._l1_arm2 * s23 * w23 * w23
        r2 = cs3 * (w2 + w23) * w3 + self._g_arm1 * s2 + bg23
        if self._reaction:
            r2 = r2 - tau1
        r3 = tau2 - cs3 * w2 * w2 + bg23
        return r1, r2, r3

    # -- hot path ------------------------------------------------------------------------------
    def derivatives(self, t1, t2, t3, w1, w2, w3, tau1, tau2, m: MathBackend = FLOAT):
        """State derivative for the state (t1, t2, t3, w1, w2, w3) and inputs (tau1, tau2).

        The hot path of every simulation (floats, :data:`plant.backend.FLOAT`); with another
        backend ``m`` the same terms are evaluated on its numbers (``codegen`` passes sympy's).

        Returns
        -------
        tuple of 6
            (w1, w2, w3, dw1, dw2, dw3) in rad/s and rad/s2.
        """
        m11, m12, m13, m22, m23, m33 = self._mass_terms(m, t2, t3)
        r1, r2, r3 = self._forces(m, t2, t3, w2, w3, tau1, tau2)
        # Symmetric 3x3 solve by cofactors: no allocation, ~3x faster than numpy here.
        A11 = m22 * m33 - m23 * m23
        A12 = m13 * m23 - m12 * m33
        A13 = m12 * m23 - m13 * m22
        inv_det = 1.0 / (m11 * A11 + m12 * A12 + m13 * A13)
        A22 = m11 * m33 - m13 * m13
        A23 = m12 * m13 - m11 * m23
        A33 = m11 * m22 - m12 * m12
        return (w1, w2, w3,
                (A11 * r1 + A12 * r2 + A13 * r3) * inv_det,
                (A12 * r1 + A22 * r2 + A23 * r3) * inv_det,
                (A13 * r1 + A23 * r2 + A33 * r3) * inv_det)

    def energy(self, t1, t2, t3, w1, w2, w3, m: MathBackend = FLOAT):
        """Total energy T + V [J], with V as in the paper's eq. 3 (wheel-centre height l1 kept)."""
        m11, m12, m13, m22, m23, m33 = self._mass_terms(m, t2, t3)
        kinetic = 0.5 * (m11 * w1 * w1 + m22 * w2 * w2 + m33 * w3 * w3) \
            + m12 * w1 * w2 + m13 * w1 * w3 + m23 * w2 * w3
        potential = self._v0 + self._g * (self._arm1_moment * m.cos(t2)
                                          + self._arm2_moment * m.cos(t2 + t3))
        return kinetic + potential

    def input_power(self, w1, w2, w3, tau1, tau2):
        """Mechanical power [W] the actuators put into the system (dE/dt = input_power)."""
        q1, q2, q3 = self._generalized_forces(tau1, tau2)
        return q1 * w1 + q2 * w2 + q3 * w3

    def _generalized_forces(self, tau1, tau2):
        """S tau [N.m]: :meth:`_forces` with the torques less without, upright and at rest
        (where H and G are exactly zero, so the difference is exact)."""
        driven = self._forces(FLOAT, 0.0, 0.0, 0.0, 0.0, tau1, tau2)
        at_rest = self._forces(FLOAT, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        # + 0.0: a -0.0 difference reads as 0.0.
        return tuple(d - r + 0.0 for d, r in zip(driven, at_rest))

    def gravity(self, t2, t3, m: MathBackend = FLOAT):
        """G(q) = dV/dq [N.m], a 3-tuple: minus the forces at rest without torques."""
        r1, r2, r3 = self._forces(m, t2, t3, 0.0, 0.0, 0.0, 0.0)
        return -r1, -r2, -r3

    # -- numpy views of the same equations ------------------------------------------------------
    def mass_matrix(self, q) -> np.ndarray:
        """M(q) as a 3x3 array [kg.m2]."""
        m11, m12, m13, m22, m23, m33 = self._mass_terms(FLOAT, float(q[1]), float(q[2]))
        return np.array([[m11, m12, m13], [m12, m22, m23], [m13, m23, m33]])

    def coriolis_vector(self, q, dq) -> np.ndarray:
        """H(q, q') = C(q, q') q' [N.m]: minus the forces without torques, less G (so, to
        rounding; the hot path never separates the two)."""
        t2, t3 = float(q[1]), float(q[2])
        moving = self._forces(FLOAT, t2, t3, float(dq[1]), float(dq[2]), 0.0, 0.0)
        return -np.array(moving) - np.array(self.gravity(t2, t3))

    def gravity_vector(self, q) -> np.ndarray:
        """G(q) = dV/dq [N.m]."""
        return np.array(self.gravity(float(q[1]), float(q[2])))

    def input_matrix(self) -> np.ndarray:
        """S, the 3x2 map from (tau1, tau2) to generalised forces."""
        return np.array([self._generalized_forces(1.0, 0.0),
                         self._generalized_forces(0.0, 1.0)]).T

    def gravity_jacobian(self, q) -> np.ndarray:
        """dG/dq, 3x3 [N.m/rad]: :meth:`gravity` differentiated exactly on dual numbers.

        G does not depend on the wheel angle theta1, so its column is zero.
        """
        t2, t3 = float(q[1]), float(q[2])
        columns = [np.zeros(3)]
        for seed2, seed3 in ((1.0, 0.0), (0.0, 1.0)):
            g = self.gravity(Dual(t2, seed2), Dual(t3, seed3), DUAL)
            # + 0.0: a derivative that is -0.0 (a zero term times a negative) reads as 0.0.
            columns.append(np.array([gi.derivative for gi in g]) + 0.0)
        return np.array(columns).T

    def state_derivative(self, x, u) -> np.ndarray:
        """Vectorised form of :meth:`derivatives` for x = [q, q'] (6,) and u = [tau1, tau2]."""
        t1, t2, t3, w1, w2, w3 = (float(v) for v in x)
        return np.array(self.derivatives(t1, t2, t3, w1, w2, w3, float(u[0]), float(u[1])))
