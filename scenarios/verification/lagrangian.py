"""Independent first-principles model of the WAcrobot, derived with sympy from the geometry.

Nothing here is copied from the paper's printed equations or from ``plant/``: the energies come
from the positions of the bodies, and M, H, G from the Euler-Lagrange equations,

    M(q) = d2T/dq'2,   H_i = sum_jk (dM_ij/dq_k - 1/2 dM_jk/dq_i) q'_j q'_k,   G = dV/dq,

and the generalised forces from the actuators' power P = tau1 (theta1' - r theta2') + tau2 theta3'
(r = 1 when the wheel motor's reaction acts on the first arm), Q_i = dP/dq'_i.

Geometry (x forward, y up, angles positive when the arm leans towards +x):

* wheel centre at (l1 theta1, l1), rolling without slip; wheels spin at theta1' (inertia I1);
* first-arm centre of mass at the wheel centre + lc2 (sin theta2, cos theta2);
* elbow at the wheel centre + l2 (sin theta2, cos theta2); second-arm centre of mass at the
  elbow + lc3 (sin(theta2 + theta3), cos(theta2 + theta3)), spinning at theta2' + theta3'.

Used by :mod:`scenarios.verification.make_reference` (the reference traces) and by the plant
tests. Needs sympy (the ``reference`` extra).
"""
from __future__ import annotations

import functools
import math

import numpy as np
import sympy as sp

PARAMETER_SYMBOLS = ("m1", "m2", "m3", "l1", "l2", "l3", "lc2", "lc3", "I1", "I2", "I3", "g")


@functools.cache
def derive():
    """Symbolic M, H, G, S, T, V of the mechanism.

    Returns
    -------
    dict
        ``q``, ``dq`` (coordinate and rate symbols), ``params`` (name -> symbol), ``r`` (the
        reaction switch symbol, 0 or 1), ``M`` (3x3), ``H`` (3x1), ``G`` (3x1), ``S`` (3x2),
        ``T``, ``V`` (sympy expressions).
    """
    q = sp.symbols("theta1 theta2 theta3", real=True)
    dq = sp.symbols("omega1 omega2 omega3", real=True)
    params = {name: sp.Symbol(name, positive=True) for name in PARAMETER_SYMBOLS}
    m1, m2, m3, l1, l2, l3, lc2, lc3, I1, I2, I3, g = (params[n] for n in PARAMETER_SYMBOLS)
    r = sp.Symbol("r")
    tau1, tau2 = sp.symbols("tau1 tau2", real=True)
    t1, t2, t3 = q

    def velocity(position):
        return [sum(sp.diff(c, qi) * dqi for qi, dqi in zip(q, dq)) for c in position]

    wheel = (l1 * t1, l1)
    arm2 = (wheel[0] + lc2 * sp.sin(t2), wheel[1] + lc2 * sp.cos(t2))
    elbow = (wheel[0] + l2 * sp.sin(t2), wheel[1] + l2 * sp.cos(t2))
    arm3 = (elbow[0] + lc3 * sp.sin(t2 + t3), elbow[1] + lc3 * sp.cos(t2 + t3))

    def translational(mass, position):
        vx, vy = velocity(position)
        return sp.Rational(1, 2) * mass * (vx ** 2 + vy ** 2)

    T = (translational(m1, wheel) + sp.Rational(1, 2) * I1 * dq[0] ** 2
         + translational(m2, arm2) + sp.Rational(1, 2) * I2 * dq[1] ** 2
         + translational(m3, arm3) + sp.Rational(1, 2) * I3 * (dq[1] + dq[2]) ** 2)
    V = g * (m1 * wheel[1] + m2 * arm2[1] + m3 * arm3[1])
    T = sp.simplify(sp.expand(T))

    M = sp.Matrix(3, 3, lambda i, j: sp.simplify(sp.diff(T, dq[i], dq[j])))
    H = sp.Matrix([sp.simplify(sum(
        (sp.diff(M[i, j], q[k]) - sp.Rational(1, 2) * sp.diff(M[j, k], q[i])) * dq[j] * dq[k]
        for j in range(3) for k in range(3))) for i in range(3)])
    G = sp.Matrix([sp.simplify(sp.diff(V, qi)) for qi in q])
    power = tau1 * (dq[0] - r * dq[1]) + tau2 * dq[2]
    Q = [sp.diff(power, dqi) for dqi in dq]
    S = sp.Matrix(3, 2, lambda i, j: sp.diff(Q[i], (tau1, tau2)[j]))
    return dict(q=q, dq=dq, params=params, r=r, M=M, H=H, G=G, S=S, T=T, V=V)


@functools.cache
def numeric_functions():
    """Lambdified (plain ``math``) M, H, G, S and energy.

    Returns
    -------
    dict of callables
        ``M(q, dq, p, r)`` etc., with q, dq 3-sequences, p a tuple in
        :data:`PARAMETER_SYMBOLS` order and r the reaction switch (0 or 1); each returns nested
        lists (``energy`` a float).
    """
    d = derive()
    args = (list(d["q"]), list(d["dq"]), [d["params"][n] for n in PARAMETER_SYMBOLS], d["r"])
    out = {}
    for name in ("M", "H", "G", "S"):
        out[name] = sp.lambdify(args, d[name].tolist(), modules="math")
    out["energy"] = sp.lambdify(args, d["T"] + d["V"], modules="math")
    return out


class LagrangianModel:
    """Numerical evaluation of the derived model for one parameter set.

    Parameters
    ----------
    params : mapping
        Name -> value for every name of :data:`PARAMETER_SYMBOLS`.
    wheel_reaction : bool
        Whether the wheel motor's reaction torque acts on the first arm.
    """

    def __init__(self, params, wheel_reaction=False):
        self.p = tuple(float(params[n]) for n in PARAMETER_SYMBOLS)
        self.r = 1.0 if wheel_reaction else 0.0
        self.f = numeric_functions()

    def matrices(self, q, dq):
        """(M, H, G, S) as numpy arrays at (q, dq)."""
        args = (list(q), list(dq), self.p, self.r)
        return tuple(np.array(self.f[n](*args), dtype=float).reshape(shape)
                     for n, shape in (("M", (3, 3)), ("H", (3,)), ("G", (3,)), ("S", (3, 2))))

    def accelerations(self, q, dq, tau):
        """q'' = M^-1 (S tau - H - G)."""
        M, H, G, S = self.matrices(q, dq)
        return np.linalg.solve(M, S @ np.asarray(tau, float) - H - G)

    def rhs(self, state, tau):
        """Time derivative of the 6-state [q, q'] with torques ``tau`` = (tau1, tau2)."""
        q, dq = state[:3], state[3:]
        return np.concatenate([dq, self.accelerations(q, dq, tau)])

    def energy(self, state):
        """T + V [J] with the potential energy measured from the ground (wheel centre at l1)."""
        return float(self.f["energy"](list(state[:3]), list(state[3:]), self.p, self.r))


def is_finite(values) -> bool:
    return all(math.isfinite(v) for v in values)
