"""A dynamically feasible plan for the LSPB tasks: stable inversion of the zero dynamics.

The paper's references are standstills of the equilibrium manifold. Here the task outputs
y = (theta1, sigma), the wheel angle (x / l1) and the tracked arm angle (theta2, or theta3_abs =
theta2 + theta3), follow their LSPBs **exactly**, and the planner finds the motion of the one
remaining coordinate z (the untracked arm: theta3 relative for tracked_arm = 1, theta2 for
tracked_arm = 2) and the torques u_ff(t) that make this motion happen.

The internal (zero) dynamics. Two torques, two outputs of relative degree two: at any state the
plant's accelerations are affine in the torques, q'' = a(q, q') + B(q) u (``plant``'s forward
dynamics, evaluated three times). Asking the outputs to accelerate as the LSPBs do,
C q'' = y''(t), fixes u (a 2x2 solve), and what is left is one second-order ODE for z,

    z'' = f(t, z, z')       (the z-component of a + B u).

Linearised at a rest point of the manifold it is z'' = lambda^2 (z - z_eq): for the WAcrobot
lambda^2 > 0, a saddle with rates +-lambda that are exactly the transmission zeros of the
linearisation from (tau1, tau2) to the task outputs (+-4.64 1/s upright for (x, theta2)). The
positive zero makes the system non-minimum phase: integrating the ODE forward from rest blows
up. Stable inversion takes the bounded, non-causal solution instead: z starts moving ``lead``
seconds before the outputs do (pre-actuation) and settles ``post`` seconds after they stop.

On the finite interval [t_a, t_b] = [t_first - lead, t_last + post] this is a two-point
boundary-value problem with the characteristic conditions of the saddles at its ends,

    z'(t_a) = +lambda_a (z(t_a) - z_eq,a)    (on the unstable manifold of the start rest point)
    z'(t_b) = -lambda_b (z(t_b) - z_eq,b)    (on the stable manifold of the end rest point),

which the infinite-horizon solution satisfies up to terms of order exp(-lambda lead). It is
solved with ``scipy.integrate.solve_bvp``. The LSPB accelerations jump at the blend boundaries,
so the interval is cut there into smooth segments, each mapped onto [0, 1] and stacked into one
system with continuity conditions between them (a multipoint BVP in solve_bvp's two-point form):
every collocation interval then sees a smooth right-hand side.

The default ``lead`` (and ``post``) is :data:`LEAD_TIME_CONSTANTS` time constants of the
slowest unstable zero along the task, so the plan starts and ends within about exp(-8) = 3e-4
of the distance the internal coordinate travels from rest (upright, Table 2: 1/4.64 s, 1.8 s).

The physics comes from ``plant`` (forward dynamics, equilibrium manifold, linearisation); this
module only poses the inversion.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from plant import (
    WAcrobotModel,
    WAcrobotParameters,
    equilibrium_first_arm,
    equilibrium_second_arm,
    linearize_equilibrium,
)
from plant.errors import WAcrobotError

from .reference import TRACKED_ARMS, check_tracked_arm
from .trajectory import LSPB

__all__ = ["MotionPlan", "PlanError", "plan_motion", "zero_dynamics_rate", "transmission_zeros",
           "default_lead", "LEAD_TIME_CONSTANTS", "MAX_LEAD_TIME_CONSTANTS", "PLAN_COLUMNS",
           "PLAN_UNITS"]

#: Pre-/post-actuation time in units of the slowest unstable zero's time constant 1/lambda.
LEAD_TIME_CONSTANTS = 8.0
#: Longest pre-/post-actuation, in time constants 1/lambda of the task's unstable zero. The plan
#: on [t_first - lead, t_last + post] differs from the infinite-horizon stable inversion by
#: terms of order exp(-lambda lead); at 36 time constants exp(-36) = 2.3e-16 is below double
#: precision (2.2e-16 relative), so a longer lead cannot change the plan, only start the run
#: earlier (``--lead 1000`` simulated 1000 s more, about 120 s of wall time).
MAX_LEAD_TIME_CONSTANTS = 36.0
#: Relative tolerance of the collocation residual (solve_bvp ``tol``).
BVP_TOLERANCE = 1e-6
#: Largest |untracked arm angle| [rad] a plan may reach: the arm stays above the horizontal.
ARM_LIMIT = 0.5 * math.pi
#: Columns of :meth:`MotionPlan.table`, with units (the planned state, then u_ff).
PLAN_COLUMNS = ("theta1_plan", "theta2_plan", "theta3_plan", "omega1_plan", "omega2_plan",
                "omega3_plan", "tau1_ff", "tau2_ff")
PLAN_UNITS = ("rad", "rad", "rad", "rad/s", "rad/s", "rad/s", "N.m", "N.m")


class PlanError(WAcrobotError, ValueError):
    """No dynamically feasible plan for the task; the message says why."""


# -- the coordinates -------------------------------------------------------------------------------
def _split_matrices(tracked_arm):
    """(C, e): outputs y = C q, internal z = e q, for q = (theta1, theta2, theta3 relative)."""
    if tracked_arm == 1:
        return np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), np.array([0.0, 0.0, 1.0])
    return np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]]), np.array([0.0, 1.0, 0.0])


def _joint(tracked_arm, y0, sigma, z):
    """Joint coordinates (theta1, theta2, theta3 relative) from outputs and internal coordinate."""
    if tracked_arm == 1:
        return y0, sigma, z
    return y0, z, sigma - z


def _equilibrium(tracked_arm, sigma, params):
    branch = equilibrium_first_arm if tracked_arm == 1 else equilibrium_second_arm
    return branch(sigma, params)


def _rest_internal(tracked_arm, sigma, params):
    """The internal coordinate z at the manifold point of the tracked angle ``sigma``."""
    eq = _equilibrium(tracked_arm, sigma, params)
    return eq.theta3 if tracked_arm == 1 else eq.theta2


class _Inversion:
    """The inverse dynamics of the outputs: torques and z'' for given outputs and z."""

    def __init__(self, model: WAcrobotModel, tracked_arm: int):
        self.model = model
        self.tracked_arm = tracked_arm
        self.C, self.e = _split_matrices(tracked_arm)

    def solve(self, y, yd, ydd, z, zd):
        """(z'', tau1, tau2) for outputs (y, y', y'') (2-sequences) and internal (z, z').

        Plain floats (it runs for every collocation point): the accelerations are affine in the
        torques, q'' = a + b1 tau1 + b2 tau2, with a, b1, b2 from three forward-dynamics calls.
        """
        first = self.tracked_arm == 1
        if first:
            q, qd = (y[0], y[1], z), (yd[0], yd[1], zd)
        else:
            q, qd = (y[0], z, y[1] - z), (yd[0], zd, yd[1] - zd)
        f = self.model.derivatives
        _, _, _, a0, a1, a2 = f(*q, *qd, 0.0, 0.0)
        _, _, _, p0, p1, p2 = f(*q, *qd, 1.0, 0.0)
        _, _, _, r0, r1, r2 = f(*q, *qd, 0.0, 1.0)
        p0, p1, p2, r0, r1, r2 = p0 - a0, p1 - a1, p2 - a2, r0 - a0, r1 - a1, r2 - a2
        if first:   # outputs theta1'', theta2''; internal theta3''
            c, d, ca, e, ep, er = (p1, r1, a1, a2, p2, r2)
        else:       # outputs theta1'', theta2'' + theta3''; internal theta2''
            c, d, ca, e, ep, er = (p1 + p2, r1 + r2, a1 + a2, a1, p1, r1)
        det = p0 * d - r0 * c
        if not abs(det) > 1e-12 * max(1.0, abs(p0), abs(r0), abs(c), abs(d)) ** 2:
            raise PlanError(f"the torques cannot steer the task outputs independently at "
                            f"theta2 = {q[1]:.4g}, theta3 = {q[2]:.4g} rad (decoupling matrix "
                            "singular)")
        g0, g1 = ydd[0] - a0, ydd[1] - ca
        tau1 = (d * g0 - r0 * g1) / det
        tau2 = (p0 * g1 - c * g0) / det
        return e + ep * tau1 + er * tau2, tau1, tau2


def zero_dynamics_rate(sigma, params: WAcrobotParameters | None = None, tracked_arm: int = 1):
    """lambda(sigma) [1/s]: the unstable zero of the task outputs at the manifold point sigma.

    The internal dynamics linearised at rest, z'' = lambda^2 (z - z_eq), give the zeros +-lambda;
    returns nan where lambda^2 <= 0 (no saddle: stable inversion does not apply).
    """
    params = WAcrobotParameters() if params is None else params
    tracked_arm = check_tracked_arm(tracked_arm)
    inv = _Inversion(WAcrobotModel(params), tracked_arm)
    out = []
    for s in np.atleast_1d(np.asarray(sigma, float)):
        z0 = _rest_internal(tracked_arm, s, params)
        dz = 1e-6
        zdd_p = inv.solve((0.0, s), (0.0, 0.0), (0.0, 0.0), z0 + dz, 0.0)[0]
        zdd_m = inv.solve((0.0, s), (0.0, 0.0), (0.0, 0.0), z0 - dz, 0.0)[0]
        lam2 = (zdd_p - zdd_m) / (2 * dz)
        out.append(math.sqrt(lam2) if lam2 > 0.0 else math.nan)
    return out[0] if np.ndim(sigma) == 0 else np.array(out)


def transmission_zeros(sigma, params: WAcrobotParameters | None = None, tracked_arm: int = 1):
    """Invariant zeros of the linearisation at sigma from (tau1, tau2) to the task outputs.

    Computed from ``plant.linearize_equilibrium`` as the finite generalised eigenvalues of the
    Rosenbrock pencil [[A, B], [C, 0]] - s [[I, 0], [0, 0]]: an independent check of
    :func:`zero_dynamics_rate` (which comes from the nonlinear inversion).
    """
    from scipy.linalg import eigvals

    params = WAcrobotParameters() if params is None else params
    tracked_arm = check_tracked_arm(tracked_arm)
    A, B = linearize_equilibrium(WAcrobotModel(params),
                                 _equilibrium(tracked_arm, float(sigma), params))
    C = np.zeros((2, 6))
    C[:, :3] = _split_matrices(tracked_arm)[0]
    n, m = A.shape[0], B.shape[1]
    pencil = np.block([[A, B], [C, np.zeros((2, m))]])
    E = np.zeros_like(pencil)
    E[:n, :n] = np.eye(n)
    zeros = eigvals(pencil, E)
    zeros = zeros[np.isfinite(zeros) & (np.abs(zeros) < 1e6)]
    return np.sort_complex(zeros)


def _path_zero_rate(arm: LSPB, params, tracked_arm) -> float:
    """Slowest unstable zero [1/s] on the tracked arm's path (PlanError where none exists)."""
    lo, hi = sorted((arm.start, arm.end))
    sigmas = np.linspace(lo, hi, 9) if hi > lo else np.array([lo])
    rates = zero_dynamics_rate(sigmas, params, tracked_arm)
    if not np.all(np.isfinite(rates)):
        bad = float(sigmas[~np.isfinite(rates)][0])
        raise PlanError(f"the zero dynamics at {TRACKED_ARMS[tracked_arm]} = {bad:.4g} rad are "
                        "not hyperbolic (no unstable zero): stable inversion does not apply")
    return float(rates.min())


def default_lead(wheel: LSPB, arm: LSPB, params: WAcrobotParameters | None = None,
                 tracked_arm: int = 1) -> float:
    """Pre-actuation time [s]: :data:`LEAD_TIME_CONSTANTS` / (slowest unstable zero on the
    task's path), rounded up to 0.1 s (1.8 s upright with Table 2)."""
    return _lead_from_rate(_path_zero_rate(
        arm, WAcrobotParameters() if params is None else params, check_tracked_arm(tracked_arm)))


# -- the plan -------------------------------------------------------------------------------------
@dataclass
class MotionPlan:
    """A planned motion: full state x_plan(t) and feed-forward torques u_ff(t).

    Outside [t_begin, t_end] the plan is at rest: on the manifold at the trajectories' start
    values before, at their end values after.

    Attributes
    ----------
    tracked_arm : int
    wheel, arm : LSPB
        The task outputs (wheel-centre position [m], tracked arm angle [rad]).
    t_begin, t_end : float
        Planned interval [s] (first trajectory start - lead, last trajectory end + post).
    lead, post : float
        Pre- and post-actuation times [s].
    zero_rate : float
        Slowest unstable zero on the task's path [1/s].
    boundary_residual : float
        Distance of the plan's ends from rest, max over both ends of |z - z_eq| + |z'| / lambda
        [rad] (order exp(-lambda lead) times the internal excursion).
    """

    tracked_arm: int
    params: WAcrobotParameters
    wheel: LSPB
    arm: LSPB
    t_begin: float
    t_end: float
    lead: float
    post: float
    zero_rate: float
    boundary_residual: float = 0.0
    _spline: Callable | None = field(default=None, repr=False)
    _inversion: Any = field(default=None, repr=False)   # the _Inversion, always given

    @property
    def untracked_name(self) -> str:
        """Name of the untracked arm's absolute angle: ``theta3_abs`` or ``theta2``."""
        return "theta3_abs" if self.tracked_arm == 1 else "theta2"

    def _internal(self, t):
        t = np.atleast_1d(np.asarray(t, float))
        sigma_start = _rest_internal(self.tracked_arm, self.arm.start, self.params)
        sigma_end = _rest_internal(self.tracked_arm, self.arm.end, self.params)
        z = np.where(t < self.t_begin, sigma_start, sigma_end).astype(float)
        zd = np.zeros_like(z)
        inside = (t >= self.t_begin) & (t <= self.t_end)
        if self._spline is not None and inside.any():
            z[inside], zd[inside] = self._spline(t[inside])
        return z, zd

    def evaluate(self, t) -> dict:
        """The plan at time(s) ``t``: a dict of :data:`PLAN_COLUMNS` (arrays of t's shape) plus
        ``x_ref v_ref arm_ref arm_rate_ref`` (the LSPBs) and ``theta3_abs_plan``."""
        t_arr = np.atleast_1d(np.asarray(t, float))
        l1 = self.params.l1
        x, v, a = self.wheel.evaluate(t_arr)
        s, sd, sdd = self.arm.evaluate(t_arr)
        z, zd = self._internal(t_arr)
        tau = np.empty((len(t_arr), 2))
        inv = self._inversion
        for k in range(len(t_arr)):
            # At a blend boundary the LSPB gives one side's acceleration; either is exact.
            _, tau[k, 0], tau[k, 1] = inv.solve((x[k] / l1, s[k]), (v[k] / l1, sd[k]),
                                                (a[k] / l1, sdd[k]), z[k], zd[k])
        q = _joint(self.tracked_arm, x / l1, s, z)
        qd = _joint(self.tracked_arm, v / l1, sd, zd)
        cols = dict(zip(PLAN_COLUMNS, (*q, *qd, tau[:, 0], tau[:, 1])))
        cols.update(x_ref=x, v_ref=v, arm_ref=s, arm_rate_ref=sd,
                    theta3_abs_plan=cols["theta2_plan"] + cols["theta3_plan"])
        if np.ndim(t) == 0:
            return {k: float(np.asarray(val)[0]) for k, val in cols.items()}
        return {k: np.asarray(val, float).reshape(np.shape(t)) for k, val in cols.items()}

    def derivative_residual(self, t) -> np.ndarray:
        """Plant state derivative under u_ff minus the plan's own derivative, rows per time.

        Zero up to the BVP tolerance: a check that the plan is a motion of ``plant``.
        """
        t = np.atleast_1d(np.asarray(t, float))
        cols = self.evaluate(t)
        h = 1e-6
        ahead, behind = self.evaluate(t + h), self.evaluate(t - h)
        model = WAcrobotModel(self.params)
        out = np.empty((len(t), 6))
        for k in range(len(t)):
            state = [cols[n][k] for n in PLAN_COLUMNS[:6]]
            f = model.state_derivative(state, (cols["tau1_ff"][k], cols["tau2_ff"][k]))
            own = [(ahead[n][k] - behind[n][k]) / (2 * h) for n in PLAN_COLUMNS[:6]]
            out[k] = np.subtract(f, own)
        return out

    def table(self, times) -> np.ndarray:
        """(len(times), 8) array: the :data:`PLAN_COLUMNS` at ``times``."""
        cols = self.evaluate(np.asarray(times, float))
        return np.column_stack([cols[n] for n in PLAN_COLUMNS])

    def summary(self, times=None) -> dict:
        """Peak feed-forward torques, the untracked arm's excursion from the manifold, timing."""
        if times is None:
            times = np.linspace(self.t_begin, self.t_end, 4001)
        cols = self.evaluate(np.asarray(times, float))
        from .reference import ManifoldReference

        ref = ManifoldReference(self.params, self.tracked_arm).ref(
            cols["x_ref"], cols["v_ref"], cols["arm_ref"], cols["arm_rate_ref"])
        untracked = cols[f"{self.untracked_name}_plan"]
        manifold = ref.theta3_abs_ref if self.tracked_arm == 1 else ref.theta2_ref
        return {"lead": self.lead, "post": self.post, "t_begin": self.t_begin,
                "t_end": self.t_end, "zero_rate": self.zero_rate,
                "boundary_residual": self.boundary_residual,
                "peak_tau1_ff": float(np.abs(cols["tau1_ff"]).max()),
                "peak_tau2_ff": float(np.abs(cols["tau2_ff"]).max()),
                "untracked_arm": self.untracked_name,
                "untracked_excursion": float(np.abs(untracked - manifold).max()),
                "untracked_range": [float(untracked.min()), float(untracked.max())]}


def _moving(profile: LSPB) -> bool:
    return profile.end != profile.start


def _breakpoints(profile: LSPB):
    b, t0, T = profile.blend, profile.t0, profile.duration
    return (t0, t0 + b, t0 + T - b, t0 + T) if _moving(profile) else ()


def _lead_from_rate(rate: float) -> float:
    """:data:`LEAD_TIME_CONSTANTS` time constants of the unstable zero ``rate``, up to 0.1 s."""
    return math.ceil(10.0 * LEAD_TIME_CONSTANTS / rate - 1e-9) / 10.0


def _check_horizon(lead: float, post: float, rate: float, default: float) -> None:
    """PlanError for a ``lead`` or ``post`` beyond :data:`MAX_LEAD_TIME_CONSTANTS` time
    constants of the unstable zero ``rate``: it cannot improve the plan, only lengthen the run."""
    longest = MAX_LEAD_TIME_CONSTANTS / rate
    for name, value in (("lead", lead), ("post", post)):
        if value > longest:
            raise PlanError(
                f"{name} = {value:g} s is longer than {MAX_LEAD_TIME_CONSTANTS:g} time constants "
                f"of the task's unstable zero ({MAX_LEAD_TIME_CONSTANTS:g} / {rate:.3g} 1/s = "
                f"{longest:.3g} s): the plan's truncation error exp(-lambda {name}) is then "
                f"below double precision, so a longer {name} cannot change the plan, only "
                f"lengthen the run; give at most {math.floor(longest * 100) / 100:g} s (the "
                f"default is {default:g} s)")


def _segment_edges(moving: list[LSPB], t_a: float, t_b: float) -> np.ndarray:
    """The cuts of [t_a, t_b] at the blend boundaries of the moving profiles (> 1e-9 apart)."""
    cuts = sorted({t_a, t_b, *(c for p in moving for c in _breakpoints(p) if t_a < c < t_b)})
    cuts = [c for i, c in enumerate(cuts) if i == 0 or c - cuts[i - 1] > 1e-9]
    return np.array(cuts)


class _StackedInversion:
    """The stable inversion on [t_a, t_b] as one stacked two-point BVP for ``solve_bvp``.

    Segment ``i`` of the cut interval, [edges[i], edges[i + 1]], is mapped onto tau in [0, 1];
    its (z, z') are rows 2 i and 2 i + 1 of the stacked state. Within a segment the output
    accelerations are constant (their value at the segment's midpoint), so every collocation
    interval sees a smooth right-hand side.
    """

    def __init__(self, wheel: LSPB, arm: LSPB, params: WAcrobotParameters, tracked_arm: int,
                 inversion: _Inversion, edges: np.ndarray):
        self.wheel, self.arm, self.params, self.tracked_arm = wheel, arm, params, tracked_arm
        self.inversion = inversion
        self.edges = edges
        self.widths = np.diff(edges)
        self.n_seg = len(self.widths)
        self.l1 = params.l1
        mids = 0.5 * (edges[:-1] + edges[1:])
        self.acc = np.array([[wheel.evaluate(m)[2] / self.l1, arm.evaluate(m)[2]] for m in mids])
        self.z_a = _rest_internal(tracked_arm, arm.start, params)
        self.z_b = _rest_internal(tracked_arm, arm.end, params)
        rates = zero_dynamics_rate(np.array([arm.start, arm.end]), params, tracked_arm)
        self.lam_a, self.lam_b = float(rates[0]), float(rates[1])

    def _outputs(self, t):
        """The task outputs (theta1, sigma) and their rates at ``t``."""
        x, v, _ = self.wheel.evaluate(t)
        s, sd, _ = self.arm.evaluate(t)
        return (x / self.l1, s), (v / self.l1, sd)

    def internal_rhs(self, i, t, z, zd):
        """z'' of segment ``i`` at time ``t`` and internal state (z, z')."""
        y, yd = self._outputs(t)
        return self.inversion.solve(y, yd, self.acc[i], z, zd)[0]

    def fun(self, tau, Y):
        """The stacked right-hand side (``solve_bvp``'s ``fun``)."""
        dY = np.empty_like(Y)
        for i in range(self.n_seg):
            t = self.edges[i] + tau * self.widths[i]
            z, zd = Y[2 * i], Y[2 * i + 1]
            dY[2 * i] = self.widths[i] * zd
            dY[2 * i + 1] = self.widths[i] * np.array(
                [self.internal_rhs(i, t[k], z[k], zd[k]) for k in range(len(tau))])
        return dY

    def fun_jac(self, tau, Y):
        """Its Jacobian by forward differences of step 1e-7 (``solve_bvp``'s ``fun_jac``)."""
        m = len(tau)
        J = np.zeros((2 * self.n_seg, 2 * self.n_seg, m))
        h = 1e-7
        for i in range(self.n_seg):
            w = self.widths[i]
            t = self.edges[i] + tau * w
            z, zd = Y[2 * i], Y[2 * i + 1]
            J[2 * i, 2 * i + 1] = w
            for k in range(m):
                f0 = self.internal_rhs(i, t[k], z[k], zd[k])
                J[2 * i + 1, 2 * i, k] = w * (self.internal_rhs(i, t[k], z[k] + h, zd[k]) - f0) / h
                J[2 * i + 1, 2 * i + 1, k] = w * (
                    self.internal_rhs(i, t[k], z[k], zd[k] + h) - f0) / h
        return J

    def bc(self, Ya, Yb):
        """The saddles' characteristic conditions at the ends, continuity between segments."""
        res = [Ya[1] - self.lam_a * (Ya[0] - self.z_a)]
        for i in range(self.n_seg - 1):
            res += [Yb[2 * i] - Ya[2 * i + 2], Yb[2 * i + 1] - Ya[2 * i + 3]]
        res.append(Yb[2 * self.n_seg - 1] + self.lam_b * (Yb[2 * self.n_seg - 2] - self.z_b))
        return np.array(res)

    def initial_guess(self, tau) -> np.ndarray:
        """The quasi-static motion: the manifold point of the LSPB at each instant."""
        arm, params, tracked_arm = self.arm, self.params, self.tracked_arm
        guess = np.empty((2 * self.n_seg, len(tau)))
        for i in range(self.n_seg):
            t = self.edges[i] + tau * self.widths[i]
            s, sd, _ = arm.evaluate(t)
            guess[2 * i] = _rest_internal(tracked_arm, s, params)
            ds = 1e-6 * np.sign(arm.end - arm.start)
            slope = ((_rest_internal(tracked_arm, s + ds, params) - _rest_internal(
                tracked_arm, s, params)) / ds) if ds else 0.0
            guess[2 * i + 1] = slope * sd
        return guess

    def solve(self, tol: float):
        """``solve_bvp``'s solution; PlanError if it fails or does not converge."""
        from scipy.integrate import solve_bvp  # only the dynamic mode plans: not at import

        tau = np.linspace(0.0, 1.0, 41)
        try:
            sol = solve_bvp(self.fun, self.bc, tau, self.initial_guess(tau),
                            fun_jac=self.fun_jac, tol=tol, max_nodes=5000)
        except PlanError:
            raise
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            raise PlanError(f"the stable inversion failed ({exc}): the task is probably too "
                            "fast for the robot") from None
        if sol.status != 0:
            raise PlanError(f"the stable inversion did not converge ({sol.message}): no bounded "
                            "motion of the untracked arm realises this task; make it slower "
                            "(longer duration or blend) or smaller")
        return sol

    def interpolant(self, sol) -> Callable:
        """(z, z') at times t through ``solve_bvp``'s own C1 cubic, segment by segment."""
        edges, widths, n_seg = self.edges, self.widths, self.n_seg

        def interpolant(t):
            t = np.asarray(t, float)
            seg = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, n_seg - 1)
            z, zd = np.empty_like(t), np.empty_like(t)
            for i in np.unique(seg):
                sel = seg == i
                Y = sol.sol((t[sel] - edges[i]) / widths[i])
                z[sel], zd[sel] = Y[2 * i], Y[2 * i + 1]
            return z, zd

        return interpolant

    def boundary_residual(self, sol) -> float:
        """How far the solution's ends are from the rest points (in rad)."""
        return max(abs(sol.y[0, 0] - self.z_a) + abs(sol.y[1, 0]) / self.lam_a,
                   abs(sol.y[-2, -1] - self.z_b) + abs(sol.y[-1, -1]) / self.lam_b)


def plan_motion(wheel: LSPB, arm: LSPB, params: WAcrobotParameters | None = None,
                tracked_arm: int = 1, lead: float | None = None, post: float | None = None,
                tau_max=(math.inf, math.inf), tol: float = BVP_TOLERANCE) -> MotionPlan:
    """Plan the motion whose task outputs follow ``wheel`` (x [m]) and ``arm`` exactly.

    Parameters
    ----------
    wheel, arm : LSPB
        Wheel-centre position and tracked arm angle trajectories.
    params : WAcrobotParameters, optional
        The model the plan is made for (the controller's design model).
    tracked_arm : int
        1 (arm is theta2) or 2 (arm is theta3_abs).
    lead, post : float, optional
        Pre-/post-actuation [s] (>= 0); default :func:`default_lead`.
    tau_max : (float, float)
        Torque limits [N.m]; a plan that needs more is refused.
    tol : float
        Collocation tolerance of ``solve_bvp``.

    Raises
    ------
    PlanError
        If the zero dynamics are not hyperbolic, the boundary-value problem has no solution
        (the task is too fast for the robot), the untracked arm would fall below the horizontal,
        or u_ff exceeds ``tau_max``; the message says which and where.
    """
    params = WAcrobotParameters() if params is None else params
    tracked_arm = check_tracked_arm(tracked_arm)
    path_rate = _path_zero_rate(arm, params, tracked_arm)
    for name, value in (("lead", lead), ("post", post)):
        if value is not None and not (math.isfinite(value) and value >= 0.0):
            raise PlanError(f"{name} = {value} s must be a finite number >= 0")
    auto = _lead_from_rate(path_rate)
    lead = auto if lead is None else float(lead)
    post = auto if post is None else float(post)
    _check_horizon(lead, post, path_rate, auto)
    inversion = _Inversion(WAcrobotModel(params), tracked_arm)
    moving = [p for p in (wheel, arm) if _moving(p)]
    if not moving:
        return MotionPlan(tracked_arm, params, wheel, arm, wheel.t0, wheel.t0, 0.0, 0.0,
                          path_rate, 0.0, None, inversion)
    t_a = min(p.t0 for p in moving) - lead
    t_b = max(p.t_end for p in moving) + post
    bvp = _StackedInversion(wheel, arm, params, tracked_arm, inversion,
                            _segment_edges(moving, t_a, t_b))
    sol = bvp.solve(tol)
    plan = MotionPlan(tracked_arm, params, wheel, arm, t_a, t_b, lead, post, path_rate,
                      float(bvp.boundary_residual(sol)), bvp.interpolant(sol), inversion)
    _check_plan(plan, tau_max)
    return plan


def _check_plan(plan: MotionPlan, tau_max):
    times = np.linspace(plan.t_begin, plan.t_end, 2001)
    cols = plan.evaluate(times)
    untracked = cols[f"{plan.untracked_name}_plan"]
    worst = int(np.argmax(np.abs(untracked)))
    if not np.all(np.isfinite(untracked)) or abs(untracked[worst]) >= ARM_LIMIT:
        raise PlanError(f"the plan needs {plan.untracked_name} = {untracked[worst]:.4g} rad at "
                        f"t = {times[worst]:.4g} s: the untracked arm would fall below the "
                        "horizontal; make the task slower or smaller")
    for j, name in enumerate(("tau1", "tau2")):
        peak = np.abs(cols[f"{name}_ff"])
        k = int(np.argmax(peak))
        if not peak[k] <= tau_max[j]:
            raise PlanError(f"the plan needs {name} = {cols[f'{name}_ff'][k]:.4g} N.m at "
                            f"t = {times[k]:.4g} s, beyond {name}_max = {tau_max[j]:g} N.m; make "
                            "the task slower or raise the limit")
