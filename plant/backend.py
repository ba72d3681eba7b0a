"""Math backends: the scalar functions the equations of ``plant`` are evaluated with.

The equations of motion (:mod:`plant.dynamics`) and of the equilibrium manifold
(:mod:`plant.equilibrium`) are written once, as arithmetic on their arguments plus the
functions of a :class:`MathBackend` passed in (as Drake templates its plant on the scalar
type). The same written terms are then evaluated

- on floats with :data:`FLOAT` (``math``): the hot path of every simulation;
- on arrays with :data:`NUMPY`: references and manifold sweeps;
- on :class:`Dual` numbers with :data:`DUAL`: exact first derivatives (forward-mode automatic
  differentiation), e.g. :meth:`plant.WAcrobotModel.gravity_jacobian`;
- on sympy expressions with the backend of ``scenarios.packaging.codegen``: the C equations of
  the native FMUs and their Jacobians (sympy is not a dependency of ``plant``).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["MathBackend", "FLOAT", "NUMPY", "DUAL", "Dual"]


@dataclass(frozen=True, slots=True)
class MathBackend:
    """The functions the equations call; everything else is ``+ - * /`` on the arguments.

    A slotted dataclass rather than a NamedTuple: the hot path looks up ``m.sin``/``m.cos``
    24 times per RK4 step, and a slot is ~9 ns faster to read than a NamedTuple field.

    Attributes
    ----------
    sin, cos, arcsin, sqrt : callable
        Elementwise functions of one argument.
    maximum : callable
        ``maximum(a, b)``, elementwise.
    clip : callable
        ``clip(v, lo, hi)``, elementwise.
    """

    sin: Callable
    cos: Callable
    arcsin: Callable
    sqrt: Callable
    maximum: Callable
    clip: Callable


def _clip_float(v, lo, hi):
    return lo if v < lo else (hi if v > hi else v)


#: Python floats (``math``): the fast scalar path.
FLOAT = MathBackend(math.sin, math.cos, math.asin, math.sqrt, max, _clip_float)

#: numpy arrays (or scalars), elementwise.
NUMPY = MathBackend(np.sin, np.cos, np.arcsin, np.sqrt, np.maximum, np.clip)


class Dual:
    """A number ``value + derivative * eps`` with ``eps**2 = 0``: forward-mode derivatives.

    Arithmetic with floats and other duals applies the product and sum rules, so evaluating
    written-once equations on duals seeded with ``derivative = 1`` for one argument gives
    the exact partial derivative with respect to it (to rounding, in the same operations as
    the equations' own terms).
    """

    __slots__ = ("value", "derivative")

    def __init__(self, value: float, derivative: float = 0.0):
        self.value, self.derivative = value, derivative

    def __add__(self, other):
        if isinstance(other, Dual):
            return Dual(self.value + other.value, self.derivative + other.derivative)
        return Dual(self.value + other, self.derivative)

    def __radd__(self, other):
        return Dual(other + self.value, self.derivative)

    def __sub__(self, other):
        if isinstance(other, Dual):
            return Dual(self.value - other.value, self.derivative - other.derivative)
        return Dual(self.value - other, self.derivative)

    def __rsub__(self, other):
        return Dual(other - self.value, -self.derivative)

    def __mul__(self, other):
        if isinstance(other, Dual):
            return Dual(self.value * other.value,
                        self.value * other.derivative + self.derivative * other.value)
        return Dual(self.value * other, self.derivative * other)

    def __rmul__(self, other):
        return Dual(other * self.value, other * self.derivative)

    def __neg__(self):
        return Dual(-self.value, -self.derivative)

    def __repr__(self):
        return f"Dual({self.value!r}, {self.derivative!r})"


def _dual_sin(x):
    if isinstance(x, Dual):
        return Dual(math.sin(x.value), math.cos(x.value) * x.derivative)
    return math.sin(x)


def _dual_cos(x):
    if isinstance(x, Dual):
        return Dual(math.cos(x.value), -math.sin(x.value) * x.derivative)
    return math.cos(x)


def _not_differentiated(name):
    def refuse(*args):
        raise NotImplementedError(f"the DUAL backend does not differentiate {name}")
    return refuse


#: :class:`Dual` numbers (and floats): the functions the equations of motion use.
DUAL = MathBackend(_dual_sin, _dual_cos, _not_differentiated("arcsin"),
                   _not_differentiated("sqrt"), _not_differentiated("maximum"),
                   _not_differentiated("clip"))
