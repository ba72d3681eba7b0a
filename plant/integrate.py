"""The fixed-substep integrator shared by the plant FMU and every in-process simulation.

Inputs are held constant over a communication step (zero-order hold, as an FMI importer
applies them); the step is cut into equal RK4 substeps no longer than ``max_substep``.
Running the FMU and the in-process loop through this one function is what makes their traces
agree to rounding.
"""
from __future__ import annotations

import math

from .errors import WAcrobotError

__all__ = ["rk4_step", "advance", "substep_count", "DEFAULT_MAX_SUBSTEP", "MAX_SUBSTEP_LIMIT",
           "MAX_SUBSTEPS", "TooManySubsteps", "MAX_SUBSTEP_RULE", "check_max_substep"]

#: Longest RK4 substep [s]. At 1 ms the local error on the fastest open-loop mode
#: (~17 1/s) is ~(0.017)^5/120 ~ 1e-11 relative: far below every tolerance used here.
DEFAULT_MAX_SUBSTEP = 1e-3

#: Longest substep [s] the plant FMU and scenario files accept. At 10 ms the RK4 local error on
#: the ~17 1/s mode is ~(0.17)^5/120 ~ 1.3e-6 relative per substep (~1e-4 per second of motion):
#: acceptable next to the ~1e-3 rad tracking errors, and the error grows with the fifth power of
#: the substep (32x per doubling), so longer substeps are refused rather than silently inaccurate.
MAX_SUBSTEP_LIMIT = 1e-2

#: Most RK4 substeps one communication step may take (100 s at the default 1 ms substep, a few
#: seconds of CPU). A longer step is refused at once instead of computing for ages
#: (doStep(t, 1e300) would plan ~1e303 substeps).
MAX_SUBSTEPS = 100_000


class TooManySubsteps(WAcrobotError, ValueError):
    """A communication step needs more than :data:`MAX_SUBSTEPS` substeps."""


#: The rule on the plant's ``max_substep`` parameter, as its error message (``{value}`` is the
#: refused value): the plant slave and scenario files apply it through
#: :func:`check_max_substep`, and ``codegen`` writes the native plant's check and message
#: from :data:`MAX_SUBSTEP_LIMIT` and this text.
MAX_SUBSTEP_RULE = ("max_substep = {value} s is out of range: it must satisfy "
                    "0 < max_substep <= {limit:g} s (RK4 accuracy on the ~17 1/s open-loop mode)")


def check_max_substep(value) -> float:
    """``value`` as a float if 0 < value <= :data:`MAX_SUBSTEP_LIMIT` [s].

    Raises
    ------
    plant.ParameterError
        Otherwise (also for NaN), with :data:`MAX_SUBSTEP_RULE` as the message.
    """
    from .params import ParameterError

    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"max_substep must be a number, got {value!r}")
    if not 0.0 < value <= MAX_SUBSTEP_LIMIT:
        raise ParameterError(MAX_SUBSTEP_RULE.format(value=value, limit=MAX_SUBSTEP_LIMIT))
    return float(value)


def substep_count(step: float, max_substep: float) -> int:
    """Number of equal substeps so that each is at most ``max_substep`` (1 ms in 1 ms: one)."""
    if not step > 0.0:
        raise ValueError(f"communication step must be positive, got {step}")
    if not max_substep > 0.0:
        raise ValueError(f"max_substep must be positive, got {max_substep}")
    if not math.isfinite(step):
        raise TooManySubsteps(f"communication step {step} s is not finite")
    # The 1e-9 slack keeps 1e-3/1e-3 from becoming 2 through rounding.
    n = max(1, math.ceil(step / max_substep - 1e-9))
    if n > MAX_SUBSTEPS:
        raise TooManySubsteps(
            f"communication step {step:g} s needs {n:.3g} substeps of at most {max_substep:g} s; "
            f"the limit is {MAX_SUBSTEPS} per step (at most {MAX_SUBSTEPS * max_substep:g} s): "
            "use shorter communication steps")
    return n


def rk4_step(derivatives, state, tau1, tau2, h):
    """One classical Runge-Kutta step of size ``h`` for a 6-tuple state (plain floats).

    Written out per component (no loops, no temporaries beyond floats): this is the FMU's
    inner loop.
    """
    t1, t2, t3, w1, w2, w3 = state
    h2 = 0.5 * h
    a1, a2, a3, a4, a5, a6 = derivatives(t1, t2, t3, w1, w2, w3, tau1, tau2)
    b1, b2, b3, b4, b5, b6 = derivatives(t1 + h2 * a1, t2 + h2 * a2, t3 + h2 * a3,
                                         w1 + h2 * a4, w2 + h2 * a5, w3 + h2 * a6, tau1, tau2)
    c1, c2, c3, c4, c5, c6 = derivatives(t1 + h2 * b1, t2 + h2 * b2, t3 + h2 * b3,
                                         w1 + h2 * b4, w2 + h2 * b5, w3 + h2 * b6, tau1, tau2)
    d1, d2, d3, d4, d5, d6 = derivatives(t1 + h * c1, t2 + h * c2, t3 + h * c3,
                                         w1 + h * c4, w2 + h * c5, w3 + h * c6, tau1, tau2)
    h6 = h / 6.0
    return (t1 + h6 * (a1 + 2.0 * (b1 + c1) + d1),
            t2 + h6 * (a2 + 2.0 * (b2 + c2) + d2),
            t3 + h6 * (a3 + 2.0 * (b3 + c3) + d3),
            w1 + h6 * (a4 + 2.0 * (b4 + c4) + d4),
            w2 + h6 * (a5 + 2.0 * (b5 + c5) + d5),
            w3 + h6 * (a6 + 2.0 * (b6 + c6) + d6))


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
    if n == 1:
        return rk4_step(derivatives, state, tau1, tau2, step)
    h = step / n
    for _ in range(n):
        state = rk4_step(derivatives, state, tau1, tau2, h)
    return state
