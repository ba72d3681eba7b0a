"""Linearisation of the WAcrobot about a point of the equilibrium manifold.

State x = [theta1, theta2, theta3, omega1, omega2, omega3] (theta3 relative), input
u = [tau1, tau2]. At an equilibrium q' = 0 and S tau_eq = G(q_eq), so the Coriolis terms
(quadratic in q') and the derivative of M^-1 (multiplying S tau - G = 0) drop out exactly:

    A = [[0, I], [-M^-1 dG/dq, 0]],   B = [[0], [M^-1 S]].
"""
from __future__ import annotations

import numpy as np

from .dynamics import WAcrobotModel
from .equilibrium import Equilibrium

__all__ = ["linearize_equilibrium"]


def linearize_equilibrium(model: WAcrobotModel, eq: Equilibrium):
    """Exact Jacobians (A, B) of the state derivative at the equilibrium ``eq``.

    Parameters
    ----------
    model : WAcrobotModel
    eq : Equilibrium
        A scalar equilibrium (e.g. from :func:`plant.equilibrium_first_arm`).

    Returns
    -------
    A : ndarray, shape (6, 6)
    B : ndarray, shape (6, 2)
    """
    q = (0.0, float(eq.theta2), float(eq.theta3))
    m = model.mass_matrix(q)
    minv_dg = np.linalg.solve(m, model.gravity_jacobian(q))
    minv_s = np.linalg.solve(m, model.input_matrix())
    a = np.zeros((6, 6))
    a[:3, 3:] = np.eye(3)
    a[3:, :3] = -minv_dg
    b = np.zeros((6, 2))
    b[3:, :] = minv_s
    return a, b
