"""Linear segments with parabolic blends (LSPB), the paper's reference trajectories (3.4).

A move from ``start`` to ``end`` that begins at ``t0`` and lasts ``duration``: a constant
acceleration for ``blend`` seconds, a cruise at constant velocity, and a constant deceleration
for the last ``blend`` seconds. Before ``t0`` the profile holds ``start``, after
``t0 + duration`` it holds ``end``. Position and velocity are continuous everywhere; the
acceleration jumps at the four blend boundaries.

With D = end - start, T = duration and b = blend, the cruise velocity is V = D / (T - b) and
the blend acceleration a = V / b; the two blends plus the cruise cover D exactly.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["LSPB"]


def _finite(name, value):
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"LSPB {name} must be a number, got {value!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"LSPB {name} = {value} must be finite")
    return value


class LSPB:
    """Linear segment with parabolic blends from ``start`` to ``end``.

    Parameters
    ----------
    start, end : float
        Initial and final value (any unit: m for the wheels, rad for an arm).
    t0 : float
        Time the move begins [s].
    duration : float
        Length of the move [s], positive.
    blend : float
        Length of each parabolic blend [s], 0 < blend <= duration / 2 (equality: no cruise,
        a triangular velocity profile).

    Raises
    ------
    ValueError
        For a non-finite value, a non-positive duration or blend, or blend > duration / 2.

    Examples
    --------
    >>> p = LSPB(0.0, 1.5, duration=10.0, blend=2.0)
    >>> p.evaluate(10.0)
    (1.5, 0.0, 0.0)
    """

    def __init__(self, start: float, end: float, t0: float = 0.0, duration: float = 10.0,
                 blend: float = 2.0):
        self.start = _finite("start", start)
        self.end = _finite("end", end)
        self.t0 = _finite("t0", t0)
        self.duration = _finite("duration", duration)
        self.blend = _finite("blend", blend)
        if self.duration <= 0.0:
            raise ValueError(f"LSPB duration = {self.duration} s must be positive")
        if self.blend <= 0.0:
            raise ValueError(f"LSPB blend = {self.blend} s must be positive "
                             f"(0 < blend <= duration/2 = {self.duration / 2:g} s)")
        if self.blend > 0.5 * self.duration * (1.0 + 1e-12):
            raise ValueError(f"LSPB blend = {self.blend} s is longer than half the duration "
                             f"({self.duration / 2:g} s): the blends would overlap")
        self.blend = min(self.blend, 0.5 * self.duration)
        distance = self.end - self.start
        #: Cruise velocity V = D / (T - b) [unit/s].
        self.velocity = distance / (self.duration - self.blend)
        #: Blend acceleration a = V / b [unit/s2].
        self.acceleration = self.velocity / self.blend
        #: End of the move, t0 + duration [s].
        self.t_end = self.t0 + self.duration

    @classmethod
    def from_velocity(cls, start: float, end: float, t0: float, duration: float,
                      velocity: float) -> LSPB:
        """The LSPB that cruises at ``velocity``; the blend follows as b = T - D / V.

        Parameters
        ----------
        velocity : float
            Cruise speed; its magnitude is used and it must satisfy
            |D| / T < |V| <= 2 |D| / T (the slowest leaves no blend, the fastest no cruise).
            When start == end the velocity is irrelevant and the profile is constant.

        Raises
        ------
        ValueError
            If the speed cannot cover the distance in the duration with valid blends.
        """
        start, end = _finite("start", start), _finite("end", end)
        duration, velocity = _finite("duration", duration), _finite("velocity", velocity)
        if duration <= 0.0:
            raise ValueError(f"LSPB duration = {duration} s must be positive")
        distance = abs(end - start)
        if distance == 0.0:
            return cls(start, end, t0, duration, 0.5 * duration)
        speed = abs(velocity)
        low, high = distance / duration, 2.0 * distance / duration
        if not (low < speed <= high * (1.0 + 1e-12)):
            raise ValueError(
                f"LSPB cruise velocity {speed:g} cannot move {distance:g} in {duration:g} s: "
                f"it must lie in ({low:g}, {high:g}] (|D|/T, 2|D|/T]")
        return cls(start, end, t0, duration, min(duration - distance / speed, 0.5 * duration))

    def evaluate(self, t):
        """Position, velocity and acceleration at time ``t`` (float or array).

        Returns
        -------
        (position, velocity, acceleration) : floats for a scalar ``t``, else arrays of t's shape
        """
        if np.ndim(t) == 0:
            return self._scalar(float(t))
        return self._array(np.asarray(t, dtype=float))

    __call__ = evaluate

    def _scalar(self, t):
        s = t - self.t0
        b, T, a, V = self.blend, self.duration, self.acceleration, self.velocity
        if s <= 0.0:
            return self.start, 0.0, 0.0
        if s >= T:
            return self.end, 0.0, 0.0
        if s < b:
            return self.start + 0.5 * a * s * s, a * s, a
        if s <= T - b:
            return self.start + V * (s - 0.5 * b), V, 0.0
        r = T - s   # time left: the final blend mirrors the first one about the end
        return self.end - 0.5 * a * r * r, a * r, -a

    def _array(self, t):
        s = t - self.t0
        b, T, a, V = self.blend, self.duration, self.acceleration, self.velocity
        r = T - s
        before, after = s <= 0.0, s >= T
        rising = ~before & (s < b)
        falling = ~after & (s > T - b)
        cruise = ~(before | after | rising | falling)
        pos = np.select([before, after, rising, falling, cruise],
                        [self.start, self.end, self.start + 0.5 * a * s * s,
                         self.end - 0.5 * a * r * r, self.start + V * (s - 0.5 * b)])
        vel = np.select([rising, falling, cruise], [a * s, a * r, V], 0.0)
        acc = np.select([rising, falling], [a, -a], 0.0)
        return pos, vel, acc

    def __repr__(self):
        return (f"LSPB(start={self.start!r}, end={self.end!r}, t0={self.t0!r}, "
                f"duration={self.duration!r}, blend={self.blend!r})")
