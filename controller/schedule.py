"""The LQR family along the equilibrium manifold and its gain schedule (paper 3.2-3.3).

At every grid point sigma_j of the tracked arm's angle the plant is linearised exactly at the
manifold point (``plant.linearize_equilibrium``), the linearisation is checked to be
stabilisable, and an LQR gain K_j is designed with ``control.lqr`` for

    J = integral( dx' Q dx + du' R du ) dt,   dx = x - x_eq,  du = u - u_eq,

on the state x = [theta1, theta2, theta3, omega1, omega2, omega3] (theta3 RELATIVE to the
first arm; the weights apply to these states) and u = [tau1, tau2]. Between grid points the
gain is interpolated linearly in sigma; outside the grid it is held at the end values.
"""
from __future__ import annotations

import math

import numpy as np

from plant import (
    InfeasibleEquilibrium,
    WAcrobotModel,
    WAcrobotParameters,
    equilibrium_first_arm,
    equilibrium_second_arm,
    linearize_equilibrium,
    parameter_C,
)

from .blas import single_blas_thread
from .reference import TRACKED_ARMS, ManifoldReference, check_tracked_arm

__all__ = ["GainSchedule", "DEFAULT_Q", "DEFAULT_R", "DEFAULT_SCHEDULE", "DEFAULT_POINTS",
           "STABILISABILITY_TOL", "weight_matrix", "stabilisability_margin", "design_lqr",
           "survey_manifold", "MAX_POINTS"]

#: The paper's state weights (3.4), on [theta1, theta2, theta3 rel, omega1, omega2, omega3].
DEFAULT_Q = (10.0, 100.0, 100.0, 0.0, 0.0, 0.0)
#: The paper's input weights on [tau1, tau2].
DEFAULT_R = (0.1, 0.1)
#: Default schedule range [rad] per tracked arm: the first arm covers the paper's 0..1 rad
#: scenarios with margin; the second arm stays well inside its existence limit 0.921 rad
#: (Table 2), where the calculated first-arm angle goes to -pi/2 and its rate is unbounded.
DEFAULT_SCHEDULE = {1: (-1.2, 1.2), 2: (-0.8, 0.8)}
#: Default number of grid points (0.1 rad spacing on the first arm's default range).
DEFAULT_POINTS = 25
#: Upper bound on schedule_points (a 1 ms design budget is irrelevant; memory is not).
MAX_POINTS = 2001
#: A mode is taken as uncontrollable when sigma_min/sigma_max of the PBH matrix
#: [A - lambda I, B] falls below this; rounding alone gives ~1e-15, the WAcrobot's smallest
#: value along its whole manifold is 5.7e-4 (upright).
STABILISABILITY_TOL = 1e-8


def weight_matrix(name: str, value, size: int, definite: bool) -> np.ndarray:
    """Validate an LQR weight given as ``size`` diagonal entries or a (size, size) matrix.

    Parameters
    ----------
    name : str
        "Q" or "R", used in messages (diagonal entries are named Q1..Q6, R1, R2).
    definite : bool
        True: positive definite required (R); False: positive semi-definite (Q).

    Raises
    ------
    ValueError
        Naming the entry or the property that fails.
    """
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {size} numbers or a {size}x{size} matrix, "
                         f"got {value!r}") from None
    if arr.shape == (size,):
        for i, w in enumerate(arr, 1):
            if not math.isfinite(w):
                raise ValueError(f"{name}{i} = {w} must be finite")
            if w < 0.0 or (definite and w <= 0.0):
                need = "positive" if definite else "non-negative"
                raise ValueError(f"{name}{i} = {w:g} must be {need} "
                                 f"({name} must be positive {'' if definite else 'semi-'}definite)")
        return np.diag(arr)
    if arr.shape != (size, size):
        raise ValueError(f"{name} must be {size} diagonal weights or a {size}x{size} matrix, "
                         f"got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} has non-finite entries")
    scale = max(float(np.max(np.abs(arr))), 1e-300)
    if not np.allclose(arr, arr.T, rtol=0.0, atol=1e-12 * scale):
        raise ValueError(f"{name} must be symmetric")
    arr = 0.5 * (arr + arr.T)
    low = float(np.min(np.linalg.eigvalsh(arr))) if np.any(arr) else 0.0
    if definite and not low > 1e-12 * scale:
        raise ValueError(f"{name} must be positive definite (smallest eigenvalue {low:g})")
    if not definite and low < -1e-12 * scale:
        raise ValueError(f"{name} must be positive semi-definite (smallest eigenvalue {low:g})")
    return arr


def stabilisability_margin(A, B) -> float:
    """Smallest relative PBH singular value over the modes that need control.

    For each eigenvalue lambda of A with Re(lambda) >= 0 (unstable or marginal modes),
    sigma_min / sigma_max of [A - lambda I, B]; (A, B) is stabilisable iff all are non-zero.
    The ratio is scale-free in the sense that a common scaling of A and B leaves it unchanged,
    and it is compared with :data:`STABILISABILITY_TOL`, far above rounding.
    """
    A, B = np.asarray(A, float), np.asarray(B, float)
    margin = math.inf
    n = A.shape[0]
    for lam in np.linalg.eigvals(A):
        if lam.real < -1e-9 * max(1.0, abs(lam)):
            continue
        s = np.linalg.svd(np.hstack([A - lam * np.eye(n), B]), compute_uv=False)
        margin = min(margin, float(s[-1] / s[0]))
    return margin


def _equilibrium(tracked_arm, sigma, params):
    fn = equilibrium_first_arm if tracked_arm == 1 else equilibrium_second_arm
    return fn(float(sigma), params)


def design_lqr(model: WAcrobotModel, tracked_arm: int, sigma: float, Q, R):
    """LQR design at one manifold point.

    Runs under the caller's BLAS threading; a loop over many points belongs inside
    :func:`controller.blas.single_blas_thread` (as :class:`GainSchedule` does).

    Returns
    -------
    K : ndarray (2, 6)
    poles : ndarray (6,) closed-loop eigenvalues of A - B K
    margin : float, :func:`stabilisability_margin` of the linearisation

    Raises
    ------
    ValueError
        If the linearisation is not stabilisable, LQR has no stabilising solution, or the
        closed loop is not asymptotically stable.
    """
    name = TRACKED_ARMS[tracked_arm]
    A, B = linearize_equilibrium(model, _equilibrium(tracked_arm, sigma, model.params))
    margin = stabilisability_margin(A, B)
    if not margin > STABILISABILITY_TOL:
        raise ValueError(f"the linearisation at {name} = {sigma:.6g} rad is not stabilisable "
                         f"(PBH margin {margin:.3g} <= {STABILISABILITY_TOL:g})")
    # python-control (with scipy.signal, ~1 s to import) only where a design needs it: a run
    # with the native FMUs designs in C and never imports it.
    import control

    try:
        K, _, poles = control.lqr(A, B, Q, R)
    except Exception as exc:   # python-control/slycot raise several types
        raise ValueError(f"LQR design failed at {name} = {sigma:.6g} rad: {exc} "
                         "(is every unstable or marginal mode seen by Q?)") from None
    K = np.asarray(K, dtype=float)
    poles = np.linalg.eigvals(A - B @ K)
    if not (np.all(np.isfinite(K)) and np.max(poles.real) < 0.0):
        raise ValueError(f"LQR at {name} = {sigma:.6g} rad gives no stable closed loop "
                         f"(largest pole real part {np.max(poles.real):.3g})")
    return K, poles, margin


class GainSchedule:
    """LQR gains on a uniform grid of the tracked arm's reference angle, linearly interpolated.

    Parameters
    ----------
    params : WAcrobotParameters, optional
        Design model (Table 2 by default).
    tracked_arm : int
        1 (schedule on theta2) or 2 (schedule on theta3_abs).
    Q : 6 diagonal weights or (6, 6) array
        State weight (PSD) on [theta1, theta2, theta3 rel, omega1, omega2, omega3].
    R : 2 diagonal weights or (2, 2) array
        Input weight (PD) on [tau1, tau2].
    schedule_min, schedule_max : float, optional
        Grid range [rad]; default :data:`DEFAULT_SCHEDULE` of the tracked arm. Must lie in the
        feasible range of the manifold branch.
    schedule_points : int, optional
        Number of grid points (default :data:`DEFAULT_POINTS`); 1 (a single fixed gain)
        requires schedule_min == schedule_max.

    Raises
    ------
    ValueError
        For an invalid Q, R, tracked_arm, range or point count, or a grid point where the
        linearisation is not stabilisable or the LQR design fails.

    Attributes
    ----------
    grid : ndarray (n,)
    gains : ndarray (n, 2, 6)
    poles : ndarray (n, 6) closed-loop eigenvalues at each grid point
    margins : ndarray (n,) PBH stabilisability margins
    """

    def __init__(self, params: WAcrobotParameters | None = None, tracked_arm: int = 1,
                 Q=DEFAULT_Q, R=DEFAULT_R, schedule_min=None, schedule_max=None,
                 schedule_points=None):
        self.params = WAcrobotParameters() if params is None else params
        (self.tracked_arm, self.Q, self.R, lo, hi, n) = self.check_arguments(
            self.params, tracked_arm, Q, R, schedule_min, schedule_max, schedule_points)
        self.schedule_min, self.schedule_max, self.schedule_points = lo, hi, int(n)
        self.grid = np.linspace(lo, hi, int(n)) if n > 1 else np.array([lo])
        model = WAcrobotModel(self.params)
        with single_blas_thread():   # 6x6 solves: BLAS threads only cost (controller/blas.py)
            designs = [design_lqr(model, self.tracked_arm, s, self.Q, self.R) for s in self.grid]
        self.gains = np.array([d[0] for d in designs])
        self.poles = np.array([d[1] for d in designs])
        self.margins = np.array([d[2] for d in designs])
        self._prepare_interpolation()

    @classmethod
    def check_arguments(cls, params, tracked_arm=1, Q=DEFAULT_Q, R=DEFAULT_R, schedule_min=None,
                        schedule_max=None, schedule_points=None):
        """Validate the arguments of the class without designing any gain (cheap).

        Returns
        -------
        tuple
            ``(tracked_arm, Q, R, schedule_min, schedule_max, schedule_points)`` with the
            defaults filled in and Q, R as matrices.

        Raises
        ------
        ValueError
            As the class does for an invalid argument (not for a failing LQR design).
        """
        tracked_arm = check_tracked_arm(tracked_arm)
        Q = weight_matrix("Q", Q, 6, definite=False)
        R = weight_matrix("R", R, 2, definite=True)
        lo_default, hi_default = DEFAULT_SCHEDULE[tracked_arm]
        lo = lo_default if schedule_min is None else float(schedule_min)
        hi = hi_default if schedule_max is None else float(schedule_max)
        n = DEFAULT_POINTS if schedule_points is None else schedule_points
        cls._check_range(params, tracked_arm, lo, hi, n)
        return tracked_arm, Q, R, lo, hi, n

    @staticmethod
    def _check_range(params, tracked_arm, lo, hi, n):
        name = TRACKED_ARMS[tracked_arm]
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= MAX_POINTS:
            raise ValueError(f"schedule_points = {n!r} must be an integer in 1..{MAX_POINTS}")
        for label, v in (("schedule_min", lo), ("schedule_max", hi)):
            if not math.isfinite(v):
                raise ValueError(f"{label} = {v} must be finite")
        limit = ManifoldReference(params, tracked_arm).limit
        if not (-limit <= lo <= hi <= limit):
            raise ValueError(
                f"schedule range [{lo:g}, {hi:g}] rad must satisfy "
                f"-{limit:.6g} <= schedule_min <= schedule_max <= {limit:.6g} rad: the feasible "
                f"range of {name} on the manifold (C = {parameter_C(params):.6g})")
        if n == 1 and lo != hi:
            raise ValueError("schedule_points = 1 (a fixed gain) needs "
                             "schedule_min == schedule_max")
        if n > 1 and not lo < hi:
            raise ValueError(f"schedule_points = {n} needs schedule_min < schedule_max, got "
                             f"[{lo:g}, {hi:g}]")

    def _prepare_interpolation(self):
        # Per interval: the gain at its left end and the difference to its right end, as plain
        # float tuples, so the per-step evaluation is a few multiply-adds on floats.
        flat = [tuple(float(v) for v in k.ravel()) for k in self.gains]
        if len(flat) == 1:
            self._base, self._delta = flat, [(0.0,) * len(flat[0])]
            self._inv_spacing, self._intervals = 0.0, 1
        else:
            self._base = flat[:-1]
            self._delta = [tuple(b - a for a, b in zip(k0, k1)) for k0, k1 in zip(flat, flat[1:])]
            self._inv_spacing = (len(flat) - 1) / (self.schedule_max - self.schedule_min)
            self._intervals = len(flat) - 1
        self._lo = self.schedule_min

    def locate(self, sigma: float):
        """(interval index, fraction in [0, 1]) of ``sigma`` on the grid, clamped at the ends."""
        pos = (sigma - self._lo) * self._inv_spacing
        if pos <= 0.0:
            return 0, 0.0
        if pos >= self._intervals:
            return self._intervals - 1, (1.0 if self._inv_spacing else 0.0)
        i = int(pos)
        return i, pos - i

    def interval(self, sigma: float):
        """The grid interval of ``sigma``: ``(fraction, base, delta)``, clamped at the ends.

        ``base`` is the gain K_i at the interval's left end and ``delta`` = K_{i+1} - K_i, both
        as 12 plain floats (row-major K, tau1 row first), so that
        K(sigma) = base + fraction * delta. This is the per-step path of the tracking law.
        """
        i, f = self.locate(sigma)
        return f, self._base[i], self._delta[i]

    def gain(self, sigma):
        """K(sigma): (2, 6) array for a scalar, (..., 2, 6) for an array of sigma."""
        if np.ndim(sigma) == 0:
            f, base, delta = self.interval(float(sigma))
            return np.array([b + f * d for b, d in zip(base, delta)]).reshape(2, 6)
        sigma = np.asarray(sigma, dtype=float)
        if len(self.grid) == 1:
            return np.broadcast_to(self.gains[0], sigma.shape + (2, 6)).copy()
        flat = self.gains.reshape(len(self.grid), 12)
        out = np.stack([np.interp(sigma, self.grid, flat[:, j]) for j in range(12)], axis=-1)
        return out.reshape(sigma.shape + (2, 6))

    def __repr__(self):
        return (f"GainSchedule(tracked_arm={self.tracked_arm}, range=[{self.schedule_min:g}, "
                f"{self.schedule_max:g}] rad, points={self.schedule_points})")


def survey_manifold(params: WAcrobotParameters | None = None, tracked_arm: int = 1,
                    Q=DEFAULT_Q, R=DEFAULT_R, samples: int = 201):
    """Stabilisability and LQR quality along a whole manifold branch (for docs and tests).

    Returns
    -------
    dict with arrays ``sigma`` (samples over the feasible range), ``margin`` (PBH margin),
    ``max_real_pole`` (largest closed-loop real part, nan where the design fails), and
    ``feasible_limit``.
    """
    params = WAcrobotParameters() if params is None else params
    tracked_arm = check_tracked_arm(tracked_arm)
    q, r = weight_matrix("Q", Q, 6, False), weight_matrix("R", R, 2, True)
    limit = ManifoldReference(params, tracked_arm).limit
    model = WAcrobotModel(params)
    sigma = np.linspace(-limit, limit, samples)
    margin = np.empty(samples)
    worst = np.full(samples, np.nan)
    with single_blas_thread():
        for j, s in enumerate(sigma):
            try:
                _, poles, margin[j] = design_lqr(model, tracked_arm, s, q, r)
                worst[j] = float(np.max(poles.real))
            except InfeasibleEquilibrium:
                margin[j] = np.nan
            except ValueError:
                A, B = linearize_equilibrium(model, _equilibrium(tracked_arm, s, params))
                margin[j] = stabilisability_margin(A, B)
    return dict(sigma=sigma, margin=margin, max_real_pole=worst, feasible_limit=limit)
