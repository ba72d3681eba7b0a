"""Equations of motion of the WAcrobot, M(q) q'' + H(q, q') + G(q) = S tau.

Generalised coordinates q = [theta1, theta2, theta3]: wheel angle (the wheel centre sits at
x = l1*theta1, rolling without slip), first-arm angle from the vertical, second-arm angle
relative to the first arm. Positive angles lean the arms towards +x.

The model follows a first-principles derivation (see docs/model.md), not the printed eq. 8:
the printed M23 omits I3, which the second arm's rotational kinetic energy
1/2 I3 (theta2' + theta3')^2 puts there.

Every matrix element is written once, in the scalar functions ``_mass_terms`` and
``_bias_terms``; the numpy accessors and the fast scalar ``derivatives`` are built from them.
"""
from __future__ import annotations

from math import cos, sin

import numpy as np

from .equilibrium import gravity_moments
from .params import WAcrobotParameters

__all__ = ["WAcrobotModel", "STATE_NAMES", "STATE_UNITS"]

#: The state, in the order every part of the project uses (theta3 relative to the first arm).
STATE_NAMES = ("theta1", "theta2", "theta3", "omega1", "omega2", "omega3")
STATE_UNITS = ("rad", "rad", "rad", "rad/s", "rad/s", "rad/s")


class WAcrobotModel:
    """Dynamics of the WAcrobot for one parameter set.

    The hot path is :meth:`derivatives`, on plain floats (no numpy), since the plant FMU calls
    it four times per RK4 substep.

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

    # -- the equations, written once ---------------------------------------------------------
    def _mass_terms(self, t2, t3):
        """The six distinct elements (M11, M12, M13, M22, M23, M33) of the symmetric M(q)."""
        c2, c23, c3 = cos(t2), cos(t2 + t3), cos(t3)
        l1, arm1, arm2, c = self._l1, self._arm1_moment, self._arm2_moment, self._elbow
        m13 = l1 * arm2 * c23
        m12 = l1 * arm1 * c2 + m13
        m23 = self._j33 + c * c3
        m22 = self._j22 + 2.0 * c * c3
        return self._m11, m12, m13, m22, m23, self._j33

    def _bias_terms(self, t2, t3, w2, w3):
        """Coriolis/centrifugal H(q, q') and gravity G(q) terms, each a 3-tuple."""
        s2, s23, s3 = sin(t2), sin(t2 + t3), sin(t3)
        l1, arm1, arm2, c, g = self._l1, self._arm1_moment, self._arm2_moment, self._elbow, self._g
        w23 = w2 + w3
        h1 = -l1 * (arm1 * s2 * w2 * w2 + arm2 * s23 * w23 * w23)
        h2 = -c * s3 * (2.0 * w2 * w3 + w3 * w3)
        h3 = c * s3 * w2 * w2
        g3 = -arm2 * g * s23
        g2 = -arm1 * g * s2 + g3
        return (h1, h2, h3), (0.0, g2, g3)

    def _generalized_forces(self, tau1, tau2):
        """S tau: the wheel torque, its reaction on the first arm (if modelled), the elbow torque."""
        return tau1, (-tau1 if self._reaction else 0.0), tau2

    # -- hot path ------------------------------------------------------------------------------
    def derivatives(self, t1, t2, t3, w1, w2, w3, tau1, tau2):
        """State derivative for the state (t1, t2, t3, w1, w2, w3) and inputs (tau1, tau2).

        The hot path of every simulation: the terms of ``_mass_terms``, ``_bias_terms`` and
        ``_generalized_forces`` inlined in one function (about twice as fast as calling them).
        :meth:`derivatives_from_terms` is the same computation through those methods; the tests
        check that both agree and that both match the symbolic derivation.

        Returns
        -------
        tuple of 6 float
            (w1, w2, w3, dw1, dw2, dw3) in rad/s and rad/s2.
        """
        c3 = cos(t3)
        s3 = sin(t3)
        t23 = t2 + t3
        s2 = sin(t2)
        s23 = sin(t23)
        l1a_c2 = self._l1_arm1 * cos(t2)
        m13 = self._l1_arm2 * cos(t23)
        m12 = l1a_c2 + m13
        cc3 = self._elbow * c3
        m33 = self._j33
        m23 = m33 + cc3
        m22 = self._j22 + cc3 + cc3
        m11 = self._m11
        w23 = w2 + w3
        cs3 = self._elbow * s3
        bg23 = self._g_arm2 * s23
        # r = S tau - H - G
        r1 = tau1 + self._l1_arm1 * s2 * w2 * w2 + self._l1_arm2 * s23 * w23 * w23
        r2 = cs3 * (w2 + w23) * w3 + self._g_arm1 * s2 + bg23
        if self._reaction:
            r2 -= tau1
        r3 = tau2 - cs3 * w2 * w2 + bg23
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

    def derivatives_from_terms(self, t1, t2, t3, w1, w2, w3, tau1, tau2):
        """:meth:`derivatives` computed through the term methods (slower; the reference path).

        A subclass that alters a term method (as the tests do to prove that the reference
        comparison catches a wrong term) can route ``derivatives`` here.
        """
        m = np.array(self.mass_matrix((t1, t2, t3)))
        (h1, h2, h3), (g1, g2, g3) = self._bias_terms(t2, t3, w2, w3)
        q1, q2, q3 = self._generalized_forces(tau1, tau2)
        acc = np.linalg.solve(m, [q1 - h1 - g1, q2 - h2 - g2, q3 - h3 - g3])
        return (w1, w2, w3, float(acc[0]), float(acc[1]), float(acc[2]))

    def energy(self, t1, t2, t3, w1, w2, w3):
        """Total energy T + V [J], with V as in the paper's eq. 3 (wheel-centre height l1 kept)."""
        m11, m12, m13, m22, m23, m33 = self._mass_terms(t2, t3)
        kinetic = 0.5 * (m11 * w1 * w1 + m22 * w2 * w2 + m33 * w3 * w3) \
            + m12 * w1 * w2 + m13 * w1 * w3 + m23 * w2 * w3
        potential = self._v0 + self._g * (self._arm1_moment * cos(t2)
                                          + self._arm2_moment * cos(t2 + t3))
        return kinetic + potential

    def input_power(self, w1, w2, w3, tau1, tau2):
        """Mechanical power [W] the actuators put into the system (dE/dt = input_power)."""
        q1, q2, q3 = self._generalized_forces(tau1, tau2)
        return q1 * w1 + q2 * w2 + q3 * w3

    # -- numpy views of the same equations ------------------------------------------------------
    def mass_matrix(self, q) -> np.ndarray:
        """M(q) as a 3x3 array [kg.m2]."""
        m11, m12, m13, m22, m23, m33 = self._mass_terms(float(q[1]), float(q[2]))
        return np.array([[m11, m12, m13], [m12, m22, m23], [m13, m23, m33]])

    def coriolis_vector(self, q, dq) -> np.ndarray:
        """H(q, q') = C(q, q') q' [N.m]."""
        h, _ = self._bias_terms(float(q[1]), float(q[2]), float(dq[1]), float(dq[2]))
        return np.array(h)

    def gravity_vector(self, q) -> np.ndarray:
        """G(q) = dV/dq [N.m]."""
        _, gv = self._bias_terms(float(q[1]), float(q[2]), 0.0, 0.0)
        return np.array(gv)

    def input_matrix(self) -> np.ndarray:
        """S, the 3x2 map from (tau1, tau2) to generalised forces."""
        return np.array([[1.0, 0.0], [-1.0 if self._reaction else 0.0, 0.0], [0.0, 1.0]])

    def gravity_jacobian(self, q) -> np.ndarray:
        """dG/dq, 3x3 [N.m/rad]."""
        c2, c23 = cos(float(q[1])), cos(float(q[1]) + float(q[2]))
        gb = -self._arm2_moment * self._g * c23
        ga = -self._arm1_moment * self._g * c2
        return np.array([[0.0, 0.0, 0.0], [0.0, ga + gb, gb], [0.0, gb, gb]])

    def state_derivative(self, x, u) -> np.ndarray:
        """Vectorised form of :meth:`derivatives` for x = [q, q'] (6,) and u = [tau1, tau2]."""
        return np.array(self.derivatives(*(float(v) for v in x), float(u[0]), float(u[1])))
