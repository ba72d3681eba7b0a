"""The fixed-substep integrator shared by the plant FMU and every in-process simulation.

Inputs are held constant over a communication step (zero-order hold, as an FMI importer
applies them); the step is cut into equal RK4 substeps no longer than ``max_substep``.
Running the FMU and the in-process loop through this one function is what makes their traces
agree to rounding.
"""
from __future__ import annotations

import math

__all__ = ["rk4_step", "advance", "substep_count", "DEFAULT_MAX_SUBSTEP"]

#: Longest RK4 substep [s]. At 1 ms the local error on the fastest open-loop mode
#: (~17 1/s) is ~(0.017)^5/120 ~ 1e-11 relative: far below every tolerance used here.
DEFAULT_MAX_SUBSTEP = 1e-3


def substep_count(step: float, max_substep: float) -> int:
    """Number of equal substeps so that each is at most ``max_substep`` (1 ms in 1 ms: one)."""
    if not step > 0.0:
        raise ValueError(f"communication step must be positive, got {step}")
    if not max_substep > 0.0:
        raise ValueError(f"max_substep must be positive, got {max_substep}")
    # The 1e-9 slack keeps 1e-3/1e-3 from becoming 2 through rounding.
    return max(1, math.ceil(step / max_substep - 1e-9))


def rk4_step(derivatives, state, tau1, tau2, h):
    """One classical Runge-Kutta step of size ``h`` for a 6-tuple state (plain floats)."""
    t1, t2, t3, w1, w2, w3 = state
    k1 = derivatives(t1, t2, t3, w1, w2, w3, tau1, tau2)
    h2 = 0.5 * h
    k2 = derivatives(t1 + h2 * k1[0], t2 + h2 * k1[1], t3 + h2 * k1[2],
                     w1 + h2 * k1[3], w2 + h2 * k1[4], w3 + h2 * k1[5], tau1, tau2)
    k3 = derivatives(t1 + h2 * k2[0], t2 + h2 * k2[1], t3 + h2 * k2[2],
                     w1 + h2 * k2[3], w2 + h2 * k2[4], w3 + h2 * k2[5], tau1, tau2)
    k4 = derivatives(t1 + h * k3[0], t2 + h * k3[1], t3 + h * k3[2],
                     w1 + h * k3[3], w2 + h * k3[4], w3 + h * k3[5], tau1, tau2)
    h6 = h / 6.0
    return tuple(s + h6 * (a + 2.0 * b + 2.0 * c + d)
                 for s, a, b, c, d in zip(state, k1, k2, k3, k4))


def advance(derivatives, state, tau1, tau2, step, max_substep=DEFAULT_MAX_SUBSTEP):
    """Advance ``state`` over one communication step with the torques held.

    Parameters
    ----------
    derivatives : callable
        ``derivatives(t1, t2, t3, w1, w2, w3, tau1, tau2) -> 6-tuple``, e.g.
        :meth:`plant.WAcrobotModel.derivatives`.
    state : tuple of 6 float
        (theta1, theta2, theta3, omega1, omega2, omega3).
    tau1, tau2 : float
        Wheel and elbow torques [N.m], held over the step.
    step : float
        Communication step [s], positive.
    max_substep : float
        Longest RK4 substep [s].

    Returns
    -------
    tuple of 6 float
    """
    n = substep_count(step, max_substep)
    h = step / n
    for _ in range(n):
        state = rk4_step(derivatives, state, tau1, tau2, h)
    return state
