"""Swing-up from the pendent equilibrium: a plan made before the run, tracked, then caught.

The method (docs/controller.md, "The swing-up mode"):

1. **Plan** (:func:`plan_swingup`, before the run, on the controller's design model): a direct
   multiple-shooting trajectory optimisation (casadi + IPOPT) from the scenario's initial state
   to the upright at the scenario's wheel position, at rest, in ``duration`` seconds. The
   torques are piecewise constant over ``intervals`` equal intervals (whole communication
   steps) and limited to ``margin`` (80 %) of ``tau1_max``/``tau2_max``, so the feedback keeps
   the rest; the wheel stays within ``x_max`` of its target. The cost is the torque effort plus
   a little rate and torque-change smoothing. The dynamics are ``plant``'s own functions
   (:meth:`plant.WAcrobotModel.derivatives` inside :func:`plant.integrate.rk4_step`) evaluated
   on casadi symbols through a casadi :class:`plant.backend.MathBackend`: the physics is
   written once.
2. **Time-varying LQR** along the plan, at the communication step: the plan is replayed on
   the design model at 1 ms with the zero-order hold the plant sees (so the planned states and
   torques are exactly consistent with the sampled dynamics), linearised step by step
   (casadi's derivatives of the same RK4 step), and the discrete Riccati recursion runs backward
   from the upright's discrete LQR (same Q and R). The gains ``K(t_k)`` go into the plan table
   with the planned state and torques; the reference source plays it.
3. **Catch**: the controller switches to its upright LQR (the quasi-static law at the upright,
   angles wrapped to (-pi, pi]) when every error is inside :data:`CATCH_ENTER` and back to the
   plan only when one leaves :data:`CATCH_LEAVE` (hysteresis: no chattering). After the plan's
   end the table holds its last row (the upright, the upright's gain), so a run that is never
   caught is still regulated to the upright.

Under +-10 % error in m2, m3, I2, I3, lc3 the plan is wrong by that much; the feedback along
it absorbs this (docs/robustness.md, the swing-up study). Open-loop playback of the plan fails.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

import plant.integrate
from plant import STATE_NAMES, WAcrobotModel, WAcrobotParameters
from plant.backend import MathBackend
from plant.errors import WAcrobotError

__all__ = ["SwingUpPlan", "SwingUpError", "plan_swingup", "GAIN_COLUMNS", "GAIN_UNITS",
           "CATCH_ENTER", "CATCH_LEAVE", "catch_update", "wrap_angle",
           "DEFAULT_DURATION", "DEFAULT_INTERVALS", "PLAN_MARGIN", "DEFAULT_X_MAX",
           "SWINGUP_Q", "SWINGUP_R", "upright_target"]

#: Planned swing-up duration [s] and number of piecewise-constant torque intervals.
DEFAULT_DURATION = 2.5
DEFAULT_INTERVALS = 50
#: RK4 substeps per interval inside the optimisation (the table is then replayed at the step).
_SUBSTEPS = 5
#: Fraction of the torque limits the plan may use (the rest is the feedback's).
PLAN_MARGIN = 0.8
#: Largest planned wheel excursion from the target [m].
DEFAULT_X_MAX = 0.5
#: Weights of the swing-up scenario's tracking and catch LQR (the controller's Q and R). The
#: wheel torque is the weak actuator (0.5 N.m): with the paper's R1 = 0.1 and wheel weight 10 the
#: feedback asks it for far more than it has and saturates as soon as the model is wrong; a
#: light wheel weight and R1 = 10 leave the arms to the elbow (measured on the +-10 % corners:
#: 18 of 32 runs caught with Q = (10, 100, 100, 1, 1, 1), R = (1, 1); 32 of 32 with these).
SWINGUP_Q = (0.1, 100.0, 100.0, 0.1, 1.0, 1.0)
SWINGUP_R = (10.0, 0.1)
#: Catch hysteresis: (angle [rad], rate [rad/s], wheel position [m]) errors from the upright at
#: the wheel reference; caught when all are inside ENTER, released when one leaves LEAVE.
CATCH_ENTER = (0.1, 1.0, 0.1)
CATCH_LEAVE = (0.3, 3.0, 0.3)

#: Plan-table columns of the time-varying gain, row-major: K[i][j] -> ``K{i+1}_{state j}``.
GAIN_COLUMNS = tuple(f"K{i}_{name}" for i in (1, 2) for name in STATE_NAMES)
#: Units of the gain columns: torque per state unit.
GAIN_UNITS = tuple(("N.m/rad" if name.startswith("theta") else "N.m.s/rad")
                   for i in (1, 2) for name in STATE_NAMES)


class SwingUpError(WAcrobotError, ValueError):
    """No swing-up plan for the request; the message says why."""


def wrap_angle(a: float) -> float:
    """``a`` wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def upright_target(theta2: float) -> float:
    """The upright (a multiple of 2 pi) the plan from first-arm angle ``theta2`` ends at: the
    nearest one, so the arm turns over the shorter way."""
    return 2.0 * math.pi * round(theta2 / (2.0 * math.pi))


def catch_update(caught: bool, state, x_ref: float, l1: float) -> bool:
    """The catch latch after one sample: engage inside :data:`CATCH_ENTER`, release outside
    :data:`CATCH_LEAVE`, otherwise keep."""
    t1, t2, t3, w1, w2, w3 = state
    angle = max(abs(wrap_angle(t2)), abs(wrap_angle(t3)))
    rate = max(abs(w2), abs(w3), abs(w1) * l1)
    position = abs(l1 * t1 - x_ref)
    if caught:
        return not (angle > CATCH_LEAVE[0] or rate > CATCH_LEAVE[1] or position > CATCH_LEAVE[2])
    return angle < CATCH_ENTER[0] and rate < CATCH_ENTER[1] and position < CATCH_ENTER[2]


@dataclass
class SwingUpPlan:
    """A swing-up plan on the communication grid ``t_k = t_begin + k step``, k = 0..n.

    Attributes
    ----------
    t_begin, step : float
    states : ndarray (n + 1, 6)
        Planned state at each point (the design model under the planned torques with the zero-
        order hold and the tracking feedback, which is zero along it up to rounding).
    torques : ndarray (n, 2)
        Feed-forward torques, held over [t_k, t_k+1).
    gains : ndarray (n + 1, 2, 6)
        Time-varying LQR gains; the last is the upright's discrete LQR.
    target : ndarray (6,)
        The final state (upright, at rest, at the wheel target).
    """

    t_begin: float
    step: float
    states: np.ndarray
    torques: np.ndarray
    gains: np.ndarray
    target: np.ndarray
    tau_max: tuple
    info: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.torques)

    @property
    def t_end(self) -> float:
        return self.t_begin + self.n * self.step

    def row(self, t: float) -> tuple:
        """Planned state (6), feed-forward torques (2) and gains (12, row-major) at time ``t``;
        before the plan its first row, after it the target with zero torque and the last gain."""
        k = int(round((t - self.t_begin) / self.step))
        k = max(0, k)
        if k >= self.n:
            return (*self.target, 0.0, 0.0, *self.gains[-1].ravel())
        return (*self.states[k], *self.torques[k], *self.gains[k].ravel())

    def table(self, times) -> np.ndarray:
        """:meth:`row` at every time of ``times`` (shape (len, 20))."""
        return np.array([self.row(float(t)) for t in np.atleast_1d(times)])

    def summary(self) -> dict:
        """Figures metrics.json reports about the plan."""
        return dict(self.info, t_begin=self.t_begin, t_end=self.t_end,
                    peak_tau1_ff=float(np.max(np.abs(self.torques[:, 0]))),
                    peak_tau2_ff=float(np.max(np.abs(self.torques[:, 1]))),
                    max_plan_x_excursion=float(np.max(np.abs(
                        self.states[:, 0] - self.target[0]))) * self.info.get("l1", 1.0))


_functions: dict = {}


def _casadi_functions(params: WAcrobotParameters, step: float, h_sub: float):
    """casadi functions of one RK4 step of plant's derivatives (step ``step`` and ``h_sub``)
    and the Jacobians of the first: traced from ``plant``, not re-derived."""
    import casadi as ca

    key = (repr(params), step, h_sub)
    if key not in _functions:
        backend = MathBackend(sin=ca.sin, cos=ca.cos, arcsin=ca.asin, sqrt=ca.sqrt,
                              maximum=ca.fmax, clip=lambda v, lo, hi: ca.fmin(ca.fmax(v, lo), hi))
        model = WAcrobotModel(params)
        x = ca.SX.sym("x", 6)
        u = ca.SX.sym("u", 2)

        def derivatives(t1, t2, t3, w1, w2, w3, tau1, tau2):
            return model.derivatives(t1, t2, t3, w1, w2, w3, tau1, tau2, m=backend)

        def rk4(h):
            nxt = plant.integrate.rk4_step(derivatives, tuple(x[i] for i in range(6)), u[0],
                                           u[1], h)
            return ca.vertcat(*nxt)

        step_map = rk4(step)
        sub_map = rk4(h_sub)
        f_step = ca.Function("f_step", [x, u], [step_map])
        f_jac = ca.Function("f_jac", [x, u], [ca.jacobian(step_map, x), ca.jacobian(step_map, u)])
        f_sub = ca.Function("f_sub", [x, u], [sub_map])
        _functions[key] = (f_step, f_jac, f_sub)
    return _functions[key]


_solvers: dict = {}


def _solver(params, duration, intervals, step):
    """The IPOPT problem of a swing-up (built once per design model and grid)."""
    import casadi as ca

    key = (repr(params), duration, intervals, step)
    if key in _solvers:
        return _solvers[key]
    dt = duration / intervals
    _, _, f_sub = _casadi_functions(params, step, dt / _SUBSTEPS)
    X = [ca.SX.sym(f"x{k}", 6) for k in range(intervals + 1)]
    U = [ca.SX.sym(f"u{k}", 2) for k in range(intervals)]
    defects = []
    for k in range(intervals):
        xk = X[k]
        for _ in range(_SUBSTEPS):
            xk = f_sub(xk, U[k])
        defects.append(X[k + 1] - xk)
    effort = sum(1.0 * U[k][0] ** 2 + 0.1 * U[k][1] ** 2 for k in range(intervals)) * dt
    rates = sum(ca.sumsqr(X[k][3:]) for k in range(intervals + 1)) * dt * 1e-3
    smooth = sum(ca.sumsqr(U[k + 1] - U[k]) for k in range(intervals - 1)) * 1e-2
    nlp = {"x": ca.vertcat(*X, *U), "f": effort + rates + smooth, "g": ca.vertcat(*defects)}
    solver = ca.nlpsol("swingup", "ipopt", nlp, {
        "print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
        "ipopt.max_iter": 500, "ipopt.tol": 1e-8})
    _solvers[key] = solver
    return solver


def _discrete_lqr(A, B, Q, R):
    import scipy.linalg

    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    return P, np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


def _steps_per_interval(duration: float, intervals: int, step: float) -> int:
    """Communication steps per torque interval (SwingUpError unless a whole number >= 1)."""
    per = duration / intervals / step
    if abs(per - round(per)) > 1e-9 or round(per) < 1:
        raise SwingUpError(f"duration / intervals = {duration / intervals:g} s must be a whole "
                           f"number of communication steps ({step:g} s)")
    return int(round(per))


def _check_arguments(initial_state, tau_max, duration, intervals, margin, x_max, step):
    """The initial state and torque limits as arrays; SwingUpError on any invalid argument."""
    x0 = np.asarray(initial_state, float)
    if x0.shape != (6,) or not np.all(np.isfinite(x0)):
        raise SwingUpError(f"initial state must be 6 finite values, got {initial_state!r}")
    lim = np.array([float(v) for v in tau_max])
    if lim.shape != (2,) or not np.all(np.isfinite(lim)) or not np.all(lim > 0):
        raise SwingUpError("the swing-up needs finite positive torque limits tau1_max and "
                           f"tau2_max, got {tuple(tau_max)}")
    if not (duration > 0 and intervals >= 2 and 0 < margin <= 1 and x_max > 0 and step > 0):
        raise SwingUpError("duration, intervals, margin, x_max and step must be positive "
                           "(margin <= 1, intervals >= 2)")
    return x0, lim


def _optimise(p: WAcrobotParameters, x0, target, lim, duration, intervals, step, margin, x_max):
    """Step 1, the optimisation: states at the interval ends (N + 1, 6), torques (N, 2), stats.

    Raises SwingUpError when IPOPT finds no plan within the limits.
    """
    N = intervals
    solver = _solver(p, float(duration), int(N), float(step))
    s = np.linspace(0.0, 1.0, N + 1)
    guess = np.concatenate([(np.outer(1 - s, x0) + np.outer(s, target)).ravel(), np.zeros(2 * N)])
    big = 1e20
    lbx = np.full(6 * (N + 1), -big)
    ubx = np.full(6 * (N + 1), big)
    lbx[0::6] = target[0] - x_max / p.l1
    ubx[0::6] = target[0] + x_max / p.l1
    lbx[:6] = ubx[:6] = x0
    lbx[-6:] = ubx[-6:] = target
    ulim = np.tile(margin * lim, N)
    sol = solver(x0=guess, lbx=np.concatenate([lbx, -ulim]), ubx=np.concatenate([ubx, ulim]),
                 lbg=0.0, ubg=0.0)
    stats = solver.stats()
    if not stats.get("success", False):
        raise SwingUpError(
            f"no swing-up plan within {100 * margin:g} % of tau1_max = {lim[0]:g} N.m, tau2_max = "
            f"{lim[1]:g} N.m, |x - x_target| <= {x_max:g} m in {duration:g} s (IPOPT: "
            f"{stats.get('return_status', 'failed')})")
    w = np.asarray(sol["x"]).ravel()
    return w[:6 * (N + 1)].reshape(N + 1, 6), w[6 * (N + 1):].reshape(N, 2), stats


def _replay(nominal: WAcrobotModel, x0, nodes, torques, per: int, step: float) -> np.ndarray:
    """The plan at the communication step: RK4 under the held torques, restarted at each node."""
    n = len(torques)
    states = np.zeros((n + 1, 6))
    states[0] = x0
    for k in range(n):
        if k % per == 0:
            states[k] = nodes[k // per]
        states[k + 1] = plant.integrate.rk4_step(nominal.derivatives, tuple(states[k]),
                                                 torques[k, 0], torques[k, 1], step)
    return states


def _tracking_gains(f_jac, states, torques, target, Qm, Rm) -> np.ndarray:
    """Step 2, the time-varying LQR (n + 1, 2, 6): the discrete Riccati recursion run backward
    along the replay from the upright's discrete LQR."""
    n = len(torques)
    jac = f_jac.map(n)
    A_all, B_all = (np.asarray(m) for m in jac(states[:-1].T, torques.T))
    A_all = A_all.reshape(6, n, 6).transpose(1, 0, 2)
    B_all = B_all.reshape(6, n, 2).transpose(1, 0, 2)
    A_up, B_up = (np.asarray(m) for m in f_jac(target, np.zeros(2)))
    P, K_up = _discrete_lqr(A_up, B_up, Qm, Rm)
    gains = np.zeros((n + 1, 2, 6))
    gains[n] = K_up
    for k in range(n - 1, -1, -1):
        A, B = A_all[k], B_all[k]
        PB = P @ B
        K = np.linalg.solve(Rm + B.T @ PB, PB.T @ A)
        P = Qm + A.T @ P @ (A - B @ K)
        P = 0.5 * (P + P.T)
        gains[k] = K
    return gains


def _closed_loop(nominal: WAcrobotModel, x0, states, torques, gains, lim, step: float):
    """The sampled nominal loop from ``x0`` along the plan: its states and applied torques.

    The planned rows become exactly what the loop does (the interval-end defects of the replay
    are absorbed here), with the torques clipped to the limits as in the controller.
    """
    x = x0.copy()
    closed = np.zeros_like(states)
    closed[0] = x
    applied = np.zeros_like(torques)
    for k in range(len(torques)):
        u = np.clip(torques[k] - gains[k] @ (x - states[k]), -lim, lim)
        applied[k] = u
        x = np.array(plant.integrate.rk4_step(nominal.derivatives, tuple(x), u[0], u[1], step))
        closed[k + 1] = x
    return closed, applied


def plan_swingup(initial_state, params: WAcrobotParameters | None = None, x_target: float = 0.0,
                 tau_max=(0.5, 3.0), Q=SWINGUP_Q, R=SWINGUP_R, t_begin: float = 0.0,
                 step: float = 1e-3, duration: float = DEFAULT_DURATION,
                 intervals: int = DEFAULT_INTERVALS, margin: float = PLAN_MARGIN,
                 x_max: float = DEFAULT_X_MAX) -> SwingUpPlan:
    """Plan a swing-up from ``initial_state`` to the upright at wheel position ``x_target``.

    Parameters
    ----------
    initial_state : sequence of 6 float
        (theta1, theta2, theta3, omega1, omega2, omega3) at ``t_begin``.
    params : WAcrobotParameters
        The design model (Table 2 by default).
    x_target : float
        Wheel-centre position [m] to end at.
    tau_max : (float, float)
        Torque limits [N.m] (finite); the plan uses ``margin`` of them.
    Q, R : 6 and 2 diagonal weights
        Of the time-varying LQR and its terminal (upright) LQR.
    step : float
        Communication step [s]; ``duration / intervals`` must be a whole number of steps.

    Raises
    ------
    SwingUpError
        Invalid arguments, or IPOPT finds no plan (the message names the limits).
    """
    p = WAcrobotParameters() if params is None else params
    x0, lim = _check_arguments(initial_state, tau_max, duration, intervals, margin, x_max, step)
    per = _steps_per_interval(duration, intervals, step)
    Qm, Rm = np.diag([float(v) for v in Q]), np.diag([float(v) for v in R])
    target = np.array([x_target / p.l1, upright_target(x0[1]), upright_target(x0[2]), 0, 0, 0])
    nodes, interval_torques, stats = _optimise(p, x0, target, lim, duration, intervals, step,
                                               margin, x_max)
    torques = np.repeat(interval_torques, per, axis=0)
    _, f_jac, _ = _casadi_functions(p, float(step), float(duration / intervals / _SUBSTEPS))
    nominal = WAcrobotModel(p)
    states = _replay(nominal, x0, nodes, torques, per, step)
    gains = _tracking_gains(f_jac, states, torques, target, Qm, Rm)
    closed, applied = _closed_loop(nominal, x0, states, torques, gains, lim, step)
    end_error = float(np.max(np.abs(closed[-1] - target)))
    info = dict(duration=float(duration), intervals=int(intervals), margin=float(margin),
                x_target=float(x_target), l1=p.l1, ipopt_iterations=int(stats.get("iter_count", 0)),
                nominal_end_error=end_error,
                peak_plan_rates=[float(v) for v in np.max(np.abs(closed[:, 3:]), axis=0)],
                theta2_target=float(target[1]), theta3_target=float(target[2]))
    return SwingUpPlan(t_begin=float(t_begin), step=float(step), states=closed, torques=applied,
                       gains=gains, target=target, tau_max=tuple(lim), info=info)
