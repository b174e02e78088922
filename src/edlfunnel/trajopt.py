r"""Trajectory optimisation by sequential convex programming (SCvx with a trust region).

The paper computes its entry reference with ALTRO, an augmented-Lagrangian iLQR. We
use the other standard family for entry, *successive convexification* (SCvx,
Mao, Szmuk & Açıkmeşe 2016-2018) on cvxpy + Clarabel, for these reasons:

* the entry problem is dominated by constraints (bank-angle and bank-rate bounds,
  heat-rate and g-load path constraints, three terminal equalities, a free final
  time); SCP imposes all of them, linearised, inside each convex subproblem, so
  there is no penalty/multiplier schedule to tune and terminal constraints are met
  to solver precision;
* virtual controls on the dynamics and slacks on the path constraints (both
  penalised exactly, in the L1 norm) keep every subproblem feasible, even from a
  poor initial guess; the trust region with an actual/predicted-decrease ratio test
  makes the iteration monotone in the penalised cost, and deterministic; each
  candidate is *projected* onto the dynamics by re-simulating its controls (the
  subproblem is a multiple-shooting linearisation, the iterate a single-shooting
  trajectory), so the iterates are exact rollouts and the L1 kink of the defect
  penalty cannot stall the trust region;
* the subproblem is a small QP (≈ 1 900 variables for 121 knots), parametrised once
  for cvxpy (DPP) so that each iteration costs milliseconds to tens of milliseconds.

On a linear system with quadratic cost and no active constraints, the linearisation is
exact, the first step is the optimum and the second iteration only confirms it: this
is the analogue of iLQR's one-step convergence on LQR, and it is tested against the
discrete Riccati recursion.

Transcription
-------------
Knots :math:`t_k = k\,t_f/(N-1)`, :math:`k = 0 … N-1`; states :math:`x_k`; controls
:math:`u_k` held constant on :math:`[t_k, t_{k+1})` (zero-order hold); the dynamics are
one RK4 step per interval, :math:`x_{k+1} = \Phi(x_k, u_k, t_f/(N-1))`, the same
discretisation as :func:`edlfunnel.trajectory.rollout`. The final time :math:`t_f` is
a decision variable when ``final_time_bounds`` is given (time dilation on a fixed-step
grid), fixed otherwise. The cost is discrete:

.. math::
   :label: trajopt_cost

   J = \sum_{k=0}^{N-2} \tfrac12\big[(x_k - x_r)^T Q (x_k - x_r) + u_k^T R u_k\big]
       + \tfrac12 (x_{N-1} - x_r)^T Q_f (x_{N-1} - x_r)
       + \sum_{k=0}^{N-3} \tfrac12 \Delta u_k^T R_\Delta \Delta u_k + c_t\, t_f,

subject to :math:`u_{lo} ≤ u_k ≤ u_{hi}`, :math:`|u_{k+1} - u_k| ≤ \dot u_{max} t_f/(N-1)`,
path constraints :math:`c_j(x_k) ≤ \bar c_j` at every knot and terminal equalities
:math:`x_{N-1,i} = x^{target}_i` on chosen components.

Each SCvx iteration linearises Φ and the :math:`c_j` about the current iterate,
adds virtual controls :math:`\nu_k`, slacks :math:`s_{jk} ≥ 0` and a terminal
slack :math:`s_f`, penalised by :math:`\lambda(\sum\|\nu_k\|_1 + \sum s_{jk} + \|s_f\|_1)`, bounds the step by an L∞ trust region
(in the variables normalised by ``state_scale``, ``control_scale`` and the initial
final time), and accepts or rejects the step by the ratio of actual to predicted
decrease of the penalised cost.

Because every iterate is a rollout, it meets the RK4 transcription to round-off whatever
the grid; feasibility is therefore judged against the continuous dynamics instead. The
reported ``dynamics_defect`` compares every knot with the exact flow of its interval's
control from the previous knot (an independent DOP853 integration,
:func:`dynamics_defects`), in units of ``state_scale``, and a solve converges only when
it is at most ``defect_tolerance`` (the cached MSL reference: 5.1e-6, at most 0.5 mm/s
of speed per interval).

References
----------
Howell2019 : T. A. Howell, B. E. Jackson, Z. Manchester, "ALTRO: A Fast Solver for
Constrained Trajectory Optimization", IROS 2019 (the solver of the paper, for comparison).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ._checks import PSD_RTOL, as_finite_array
from .trajectory import Trajectory, rk4_stages, rk4_step, rollout

__all__ = [
    "PathConstraint",
    "TrajOptProblem",
    "TrajOptOptions",
    "ConvergenceReport",
    "TrajOptResult",
    "solve_trajopt",
    "rk4_step_jacobians",
    "dynamics_defects",
]

logger = logging.getLogger(__name__)

#: Trust-region update on the ratio r = actual / predicted decrease of the penalised cost:
#: shrink the radius below SHRINK_RATIO, grow it above GROW_RATIO, keep it in between.
#: Nocedal & Wright (2006, Algorithm 4.1; cite Nocedal2006) shrink below 1/4 and grow above
#: 3/4; SCvx (Mao, Szmuk & Açıkmeşe) uses the same three-band test with (ρ₀, ρ₁, ρ₂) =
#: (0, 0.25, 0.7), which these are (ρ₀ is ACCEPT_RATIO).
SHRINK_RATIO = 0.25
GROW_RATIO = 0.7

#: A step is accepted when its ratio exceeds this (or when no decrease was predicted):
#: any actual decrease of the penalised cost, Nocedal & Wright's η = 0 (Algorithm 4.1
#: allows η ∈ [0, 1/4)); with it the iteration is monotone in the penalised cost.
ACCEPT_RATIO = 0.0

#: Factor by which the radius shrinks or grows (Nocedal & Wright grow by 2 and shrink by
#: 4; here 2 both ways). Not critical: measured on the MSL reference, factors 1.5, 2 and 4
#: all converge in 35 iterations to trajectories within 3e-11 (scaled units) of each other.
RADIUS_FACTOR = 2.0

#: A guess's time span may differ from a fixed final_time by this fraction: round-off of
#: t[-1] − t[0] for grids built by np.linspace (≈ 1e-16 relative), with room for grids
#: stored in single-step sums, while a real mismatch (a different t_f) is refused.
FINAL_TIME_RTOL = 1e-9

#: Relative tolerance (and, times ``state_scale``, absolute) of the DOP853 integration
#: that :func:`dynamics_defects` compares a trajectory with: six orders of magnitude below
#: the default ``defect_tolerance``, so the reference flow's own error does not show. On the
#: cached MSL reference it agrees with 64 RK4 substeps per interval to 2e-13 of
#: ``state_scale`` (both give a largest defect of 5.0877e-6).
FLOW_RTOL = 1e-12


@dataclass(frozen=True)
class PathConstraint:
    """A scalar state constraint c(x) ≤ upper imposed at every knot.

    Parameters
    ----------
    name : str
        Label used in reports.
    function : callable
        ``function(x) -> (values, gradients)`` for states ``x`` of shape (N, n):
        values shape (N,), gradients shape (N, n).
    upper : float
        Bound, in the units of ``function``.
    scale : float
        Typical magnitude used to normalise the constraint (default ``upper``).
    """

    name: str
    function: Callable
    upper: float
    scale: float | None = None


@dataclass(frozen=True)
class TrajOptProblem:
    """A trajectory optimisation problem on a fixed-step grid (eq. (trajopt_cost)).

    Parameters
    ----------
    system : System
        Dynamics ẋ = f(x, u) (disturbance set to zero).
    x0 : ndarray, shape (n,)
        Initial state (fixed).
    num_knots : int
        N ≥ 3.
    final_time : float
        Final time if fixed, else its initial guess.
    final_time_bounds : tuple of float, optional
        (lower, upper) to make t_f a decision variable.
    Q, R, Qf, R_rate : ndarray, optional
        Weights (default zero state weights, R = 0, R_rate = 0), shapes (n, n), (m, m),
        (n, n), (m, m), positive semi-definite.
    x_ref : ndarray, shape (n,), optional
        State reference of the Q, Qf terms (default zero).
    final_time_weight : float
        c_t.
    u_lower, u_upper : ndarray, shape (m,), optional
        Control bounds.
    rate_max : ndarray, shape (m,), optional
        Bound on |u_{k+1} − u_k| / Δt.
    terminal_indices : tuple of int
        State components fixed at the last knot.
    terminal_values : ndarray
        Their values.
    path_constraints : tuple of PathConstraint
    state_scale, control_scale : ndarray, optional
        Typical step sizes used to normalise the variables and the trust region
        (default ones).
    final_time_scale : float, optional
        The same for t_f (default the initial final time).
    """

    system: object
    x0: np.ndarray
    num_knots: int
    final_time: float
    final_time_bounds: tuple | None = None
    Q: np.ndarray | None = None
    R: np.ndarray | None = None
    Qf: np.ndarray | None = None
    R_rate: np.ndarray | None = None
    x_ref: np.ndarray | None = None
    final_time_weight: float = 0.0
    u_lower: np.ndarray | None = None
    u_upper: np.ndarray | None = None
    rate_max: np.ndarray | None = None
    terminal_indices: tuple = ()
    terminal_values: np.ndarray | None = None
    path_constraints: tuple = ()
    state_scale: np.ndarray | None = None
    control_scale: np.ndarray | None = None
    final_time_scale: float | None = None


@dataclass(frozen=True)
class TrajOptOptions:
    """Options of :func:`solve_trajopt`.

    Parameters
    ----------
    max_iterations : int
    trust_radius : float
        Initial L∞ trust radius in normalised units.
    min_trust_radius, max_trust_radius : float
    penalty : float
        λ, weight of the L1 penalties on virtual controls and slacks.
    tolerance : float
        Stop when the predicted decrease is below ``tolerance · (1 + |cost|)``.
    feasibility_tolerance : float
        Largest accepted normalised path and terminal constraint violation.
    defect_tolerance : float
        Largest accepted dynamics defect (:func:`dynamics_defects`): how far, in units of
        ``state_scale`` per knot interval, the one-RK4-step transcription may be from the
        exact flow of ẋ = f(x, u). A property of the grid, not of the iterate: if it is
        exceeded when the iteration has converged, the solve stops unconverged and more
        knots are needed. The default 1e-5 is twice the cached MSL reference's 5.1e-6
        (0.5 mm/s of speed per 2.07 s interval).
    solver : str
        cvxpy solver name.
    verbose : bool
        Print a log line per iteration (they also go to the ``edlfunnel.trajopt`` logger).
    """

    max_iterations: int = 60
    trust_radius: float = 1.0
    min_trust_radius: float = 1e-6
    max_trust_radius: float = 100.0
    penalty: float = 1e4
    tolerance: float = 1e-6
    feasibility_tolerance: float = 1e-6
    defect_tolerance: float = 1e-5
    solver: str = "CLARABEL"
    verbose: bool = False


@dataclass(frozen=True)
class ConvergenceReport:
    """What :func:`solve_trajopt` did.

    Attributes
    ----------
    method : str
    success : bool
        The iteration converged: the predicted decrease fell below ``options.tolerance``,
        the path and terminal violation is within ``options.feasibility_tolerance``, and the
        RK4 transcription is within ``options.defect_tolerance`` of the exact flow.
    status : str
    iterations : int
    cost : float
        J of eq. (trajopt_cost) at the returned trajectory.
    constraint_violation : float
        Largest normalised path/terminal violation of the returned (re-simulated) trajectory.
    dynamics_defect : float
        Largest defect of the returned trajectory against the exact flow,
        max_{k,i} |x_{k+1,i} − φ_k(x_k)_i| / state_scale_i, with φ_k the flow of
        ẋ = f(x, u_k) over the interval computed by an independent integrator
        (:func:`dynamics_defects`). The transcription's one RK4 step per interval is met to
        round-off by construction (every iterate is a rollout); this measures how well
        that step represents the continuous dynamics, in units of ``state_scale``.
        ``success`` requires it to be at most ``options.defect_tolerance``.
    time_s : float
        Wall-clock time.
    history : tuple of dict
        One entry per iteration (cost, penalised cost, defect against the exact flow,
        violation, radius, ratio, accepted).
    """

    method: str
    success: bool
    status: str
    iterations: int
    cost: float
    constraint_violation: float
    dynamics_defect: float
    time_s: float
    history: tuple = field(repr=False, default=())


@dataclass(frozen=True)
class TrajOptResult:
    """Optimised trajectory and its report.

    Attributes
    ----------
    trajectory : Trajectory
        Re-simulated with :func:`~edlfunnel.trajectory.rollout` from ``x0`` under the optimal controls (so
        exactly consistent with the discretisation); ``u`` has N rows, the last one
        repeating the last interval's control.
    final_time : float
    report : ConvergenceReport
    problem : TrajOptProblem
    options : TrajOptOptions
    """

    trajectory: Trajectory
    final_time: float
    report: ConvergenceReport
    problem: TrajOptProblem = field(repr=False)
    options: TrajOptOptions = field(repr=False)


def _step(system, x, u, h):
    """One RK4 step under zero-order-hold u, batched over leading axes (h scalar)."""
    return rk4_step(lambda s: system.f(s, u), x, h)


def dynamics_defects(problem, trajectory):
    """Defects of a trajectory against the exact flow of its controls, per knot interval.

    For every interval k the flow φ_k of ẋ = f(x, u_k) (zero-order hold, w = 0) is
    integrated from x_k over [t_k, t_{k+1}] by scipy's DOP853 at relative tolerance
    :data:`FLOW_RTOL`, an integrator independent of the transcription's single RK4 step,
    and compared with x_{k+1}. For a rollout (every iterate and result of
    :func:`solve_trajopt`) this is the local error of the RK4 transcription; for states
    that are not a rollout of their controls it is the mismatch itself.

    Parameters
    ----------
    problem : TrajOptProblem
        Supplies the system and ``state_scale`` (default ones).
    trajectory : Trajectory
        Knot times (N,), states (N, n) and controls (N or N − 1, m) in the units of the
        system; u_k acts on [t_k, t_{k+1}).

    Returns
    -------
    ndarray, shape (N − 1, n)
        (x_{k+1} − φ_k(x_k)) / state_scale, dimensionless.

    Examples
    --------
    A double integrator under piecewise-constant thrust: one RK4 step is exact, and a
    position moved by 0.1 at knot 3 shows up in the interval that ends there and in the
    one that starts there.

    >>> import sympy as sp
    >>> from edlfunnel.systems import System
    >>> q, v, a = sp.symbols("q v a")
    >>> prob = TrajOptProblem(System.from_sympy([q, v], [a], [v, a]), np.zeros(2), 6, 1.0)
    >>> traj = rollout(prob.system, np.zeros(2), np.linspace(0.0, 1.0, 6), np.ones((6, 1)))
    >>> bool(np.abs(dynamics_defects(prob, traj)).max() < 1e-12)
    True
    >>> x = traj.x.copy()
    >>> x[3, 0] += 0.1
    >>> np.abs(dynamics_defects(prob, Trajectory(traj.t, x, traj.u))).max(axis=1).round(6).tolist()
    [0.0, 0.0, 0.1, 0.1, 0.0]
    """
    from scipy.integrate import solve_ivp

    system = problem.system
    n = system.n
    xs = np.ones(n) if problem.state_scale is None else as_finite_array(problem.state_scale, "state_scale", shape=(n,))
    t = np.asarray(trajectory.t, float)
    X = np.asarray(trajectory.x, float)
    U = np.asarray(trajectory.u, float)[: len(t) - 1]
    h = np.diff(t)[:, None]
    count = len(t) - 1

    def rhs(_, flat):
        # All intervals at once, each on its own clock: τ ∈ [0, 1] ↦ t_k + τ h_k.
        return (h * system.f(flat.reshape(count, n), U)).ravel()

    solution = solve_ivp(rhs, (0.0, 1.0), X[:-1].ravel(), method="DOP853", rtol=FLOW_RTOL,
                         atol=FLOW_RTOL * np.tile(xs, count))
    if not solution.success:
        raise FloatingPointError(f"the reference integration of the flow failed: {solution.message}")
    return (X[1:] - solution.y[:, -1].reshape(count, n)) / xs


class _Tangent:
    """Values (..., k) with their derivatives (..., k, q) along q inputs: forward-mode differentiation.

    Adds, and multiplies by numbers or by another tangent (product rule), so that
    :func:`~edlfunnel.trajectory.rk4_stages` differentiates the RK4 step it computes.
    """

    __array_ufunc__ = None

    def __init__(self, value, derivative):
        self.value, self.derivative = value, derivative

    def __add__(self, other):
        return _Tangent(self.value + other.value, self.derivative + other.derivative)

    def __mul__(self, other):
        if isinstance(other, _Tangent):
            return _Tangent(self.value * other.value, self.derivative * other.value[..., None]
                            + self.value[..., None] * other.derivative)
        return _Tangent(other * self.value, other * self.derivative)

    __rmul__ = __mul__

    def __truediv__(self, number):
        return _Tangent(self.value / number, self.derivative / number)


def rk4_step_jacobians(system, x, u, h):
    """RK4 step and its exact derivatives with respect to x, u and h (chain rule).

    The step is :func:`~edlfunnel.trajectory.rk4_stages` itself, run on values carrying
    their derivatives along (x, u, h).

    Parameters
    ----------
    system : System
        Dynamics ẋ = f(x, u), evaluated at w = 0.
    x : ndarray, shape (..., n)
        States at the start of the step.
    u : ndarray, shape (..., m)
        Controls, held over the step.
    h : float or ndarray, shape (...)
        Steps, in the time units of the system.

    Returns
    -------
    x_next : ndarray, shape (..., n)
    A : ndarray, shape (..., n, n)
    B : ndarray, shape (..., n, m)
    c : ndarray, shape (..., n)
        ∂x_next/∂h.
    """
    x = np.asarray(x, float)
    u = np.asarray(u, float)
    hh = np.broadcast_to(np.asarray(h, float), x.shape[:-1])
    n, m = x.shape[-1], u.shape[-1]
    q = n + m + 1  # derivatives along (x, u, h)
    seed = np.eye(q)
    state = _Tangent(x, np.broadcast_to(seed[:n], x.shape[:-1] + (n, q)))
    control = np.broadcast_to(seed[n : n + m], x.shape[:-1] + (m, q))
    step = _Tangent(hh[..., None], np.broadcast_to(seed[n + m :], x.shape[:-1] + (1, q)))

    def derivative(stage, _):
        A, B, _ = system.jacobians(stage.value, u)
        return _Tangent(system.f(stage.value, u), A @ stage.derivative + B @ control)

    x_next = rk4_stages(derivative, state, step)[1]
    return x_next.value, x_next.derivative[..., :n], x_next.derivative[..., n : n + m], x_next.derivative[..., -1]


def _psd_root(matrix, name, size):
    matrix = as_finite_array(matrix, name, shape=(size, size))
    matrix = 0.5 * (matrix + matrix.T)
    vals, vecs = np.linalg.eigh(matrix)
    if vals[0] < -PSD_RTOL * max(1.0, abs(vals[-1])):
        raise ValueError(f"{name} must be positive semi-definite (smallest eigenvalue {vals[0]:.3g})")
    return vecs * np.sqrt(np.clip(vals, 0.0, None))  # matrix = L Lᵀ


class _Evaluator:
    """Nonlinear cost, defects and violations of an iterate (normalised)."""

    def __init__(self, problem, xs, us):
        self.p = problem
        self.xs, self.us = xs, us
        n, m = problem.system.n, problem.system.m
        self.n, self.m = n, m
        z = np.zeros
        self.Q = z((n, n)) if problem.Q is None else np.asarray(problem.Q, float)
        self.R = z((m, m)) if problem.R is None else np.asarray(problem.R, float)
        self.Qf = z((n, n)) if problem.Qf is None else np.asarray(problem.Qf, float)
        self.Rr = z((m, m)) if problem.R_rate is None else np.asarray(problem.R_rate, float)
        self.xr = z(n) if problem.x_ref is None else np.asarray(problem.x_ref, float)

    def cost(self, X, U, tf):
        dx = X - self.xr
        du = np.diff(U, axis=0)
        return float(
            0.5 * np.einsum("ki,ij,kj->", dx[:-1], self.Q, dx[:-1])
            + 0.5 * np.einsum("ki,ij,kj->", U, self.R, U)
            + 0.5 * dx[-1] @ self.Qf @ dx[-1]
            + 0.5 * np.einsum("ki,ij,kj->", du, self.Rr, du)
            + self.p.final_time_weight * tf
        )

    def defects(self, X, U, tf):
        h = tf / (self.p.num_knots - 1)
        return (_step(self.p.system, X[:-1], U, h) - X[1:]) / self.xs

    def path_violation(self, X):
        out = []
        for c in self.p.path_constraints:
            vals, _ = c.function(X)
            scale = abs(c.upper) if c.scale is None else c.scale
            out.append(np.maximum(vals - c.upper, 0.0) / scale)
        return np.array(out) if out else np.zeros((0, len(X)))

    def terminal_violation(self, X):
        if not len(self.p.terminal_indices):
            return np.zeros(0)
        idx = list(self.p.terminal_indices)
        return np.abs(X[-1, idx] - np.asarray(self.p.terminal_values, float)) / self.xs[idx]

    def violation(self, X):
        return max(float(self.path_violation(X).max(initial=0.0)), float(self.terminal_violation(X).max(initial=0.0)))

    def penalised(self, X, U, tf, penalty):
        return self.cost(X, U, tf) + penalty * (
            np.abs(self.defects(X, U, tf)).sum() + self.path_violation(X).sum() + self.terminal_violation(X).sum()
        )


def _validate(problem):
    sys = problem.system
    n, m = sys.n, sys.m
    if not isinstance(problem.num_knots, (int, np.integer)) or problem.num_knots < 3:
        raise ValueError(f"num_knots must be an integer >= 3, got {problem.num_knots}")
    as_finite_array(problem.x0, "x0", shape=(n,))
    if not (np.isfinite(problem.final_time) and problem.final_time > 0):
        raise ValueError(f"final_time must be positive and finite, got {problem.final_time}")
    if problem.final_time_bounds is not None:
        lo, hi = problem.final_time_bounds
        if not (0 < lo <= problem.final_time <= hi):
            raise ValueError("final_time_bounds must satisfy 0 < lower <= final_time <= upper")
    if len(problem.terminal_indices):
        vals = as_finite_array(problem.terminal_values, "terminal_values", shape=(len(problem.terminal_indices),))
        if any(not 0 <= i < n for i in problem.terminal_indices):
            raise ValueError(f"terminal_indices must lie in [0, {n})")
        del vals
    for name, size in (("u_lower", m), ("u_upper", m), ("rate_max", m)):
        value = getattr(problem, name)
        if value is not None:
            as_finite_array(value, name, shape=(size,))
    if problem.rate_max is not None and np.any(np.asarray(problem.rate_max) <= 0):
        raise ValueError("rate_max must be positive")


def _build_subproblem(problem, xs, us, tf0):
    """The parametrised convex subproblem (DPP), built once per solve."""
    import cvxpy as cp  # on first use: importing cvxpy takes seconds
    sys = problem.system
    n, m, N = sys.n, sys.m, problem.num_knots
    X = cp.Variable((N, n))
    U = cp.Variable((N - 1, m))
    T = cp.Variable()
    nu = cp.Variable((N - 1, n))
    par = {
        "A": [[cp.Parameter(N - 1) for _ in range(n)] for _ in range(n)],
        "B": [[cp.Parameter(N - 1) for _ in range(m)] for _ in range(n)],
        "c": cp.Parameter((N - 1, n)),
        "d": cp.Parameter((N - 1, n)),
        "Xbar": cp.Parameter((N, n)),
        "Ubar": cp.Parameter((N - 1, m)),
        "Tbar": cp.Parameter(),
        "radius": cp.Parameter(nonneg=True),
        "G": [],
        "e": [],
    }
    cons = [X[0] == problem.x0 / xs]
    for i in range(n):
        rhs = par["d"][:, i] + nu[:, i] + cp.multiply(par["c"][:, i], T)
        for j in range(n):
            rhs = rhs + cp.multiply(par["A"][i][j], X[:-1, j])
        for j in range(m):
            rhs = rhs + cp.multiply(par["B"][i][j], U[:, j])
        cons.append(X[1:, i] == rhs)
    slacks = []
    for _ in problem.path_constraints:
        G = [cp.Parameter(N) for _ in range(n)]
        e = cp.Parameter(N)
        s = cp.Variable(N, nonneg=True)
        par["G"].append(G)
        par["e"].append(e)
        slacks.append(s)
        cons.append(sum(cp.multiply(G[i], X[:, i]) for i in range(n)) <= e + s)
    if len(problem.terminal_indices):
        idx = list(problem.terminal_indices)
        # Exact L1 penalty on the terminal miss, so that a subproblem whose trust region
        # does not yet reach the target stays feasible.
        terminal_slack = cp.Variable(len(idx))
        slacks.append(cp.abs(terminal_slack))
        cons.append(X[N - 1, idx] == np.asarray(problem.terminal_values, float) / xs[idx] + terminal_slack)
    if problem.u_lower is not None:
        cons.append(U >= (np.asarray(problem.u_lower, float) / us)[None, :])
    if problem.u_upper is not None:
        cons.append(U <= (np.asarray(problem.u_upper, float) / us)[None, :])
    if problem.rate_max is not None:
        step = np.asarray(problem.rate_max, float) * tf0 / (N - 1) / us
        dU = U[1:] - U[:-1]
        for j in range(m):
            cons += [dU[:, j] <= step[j] * T, -dU[:, j] <= step[j] * T]
    if problem.final_time_bounds is None:
        cons.append(T == problem.final_time / tf0)
    else:
        lo, hi = problem.final_time_bounds
        cons += [T >= lo / tf0, T <= hi / tf0]
    cons += [
        cp.abs(X - par["Xbar"]) <= par["radius"],
        cp.abs(U - par["Ubar"]) <= par["radius"],
        cp.abs(T - par["Tbar"]) <= par["radius"],
    ]

    ev = _Evaluator(problem, xs, us)
    Xp = cp.multiply(X, xs[None, :]) - ev.xr[None, :]
    Up = cp.multiply(U, us[None, :])
    cost = 0
    for weight, expr in ((ev.Q, Xp[:-1]), (ev.Qf, Xp[N - 1:N]), (ev.R, Up), (ev.Rr, Up[1:] - Up[:-1])):
        if np.any(weight):
            L = _psd_root(weight, "weight", weight.shape[0])
            cost = cost + 0.5 * cp.sum_squares(expr @ L)
    if problem.final_time_weight:
        cost = cost + problem.final_time_weight * tf0 * T
    penalty = cp.Parameter(nonneg=True)
    par["penalty"] = penalty
    pen = cp.sum(cp.abs(nu))
    for s in slacks:
        pen = pen + cp.sum(s)
    prob = cp.Problem(cp.Minimize(cost + penalty * pen), cons)
    return prob, (X, U, T), par


def solve_trajopt(problem, initial_guess=None, options=TrajOptOptions()):
    """Solve a :class:`TrajOptProblem` by SCvx (see the module docstring).

    Parameters
    ----------
    problem : TrajOptProblem
    initial_guess : Trajectory, optional
        States (N, n) and controls (N or N−1, m) on the problem's grid; its final
        time is taken from ``t[-1]``. Default: a rollout of zero control over
        ``problem.final_time``.
    options : TrajOptOptions

    Returns
    -------
    TrajOptResult

    Raises
    ------
    ValueError
        On malformed problems or guesses (naming the argument).

    Examples
    --------
    A double integrator steered to the origin (one SCvx step solves it):

    >>> import sympy as sp
    >>> from edlfunnel.systems import System
    >>> q, v, a = sp.symbols("q v a")
    >>> sys = System.from_sympy([q, v], [a], [v, a])
    >>> prob = TrajOptProblem(sys, np.array([1.0, 0.0]), 11, 1.0, R=np.eye(1),
    ...                       terminal_indices=(0, 1), terminal_values=np.zeros(2))
    >>> res = solve_trajopt(prob, options=TrajOptOptions(trust_radius=100.0))
    >>> res.report.success, res.report.iterations <= 2
    (True, True)
    >>> bool(np.allclose(res.trajectory.x[-1], 0.0, atol=1e-6))
    True
    """
    import cvxpy as cp  # on first use: importing cvxpy takes seconds
    start = time.perf_counter()
    _validate(problem)
    sys = problem.system
    n, m, N = sys.n, sys.m, problem.num_knots
    xs = np.ones(n) if problem.state_scale is None else as_finite_array(problem.state_scale, "state_scale", shape=(n,))
    us = np.ones(m) if problem.control_scale is None else as_finite_array(problem.control_scale, "control_scale", shape=(m,))
    if np.any(xs <= 0) or np.any(us <= 0):
        raise ValueError("state_scale and control_scale must be positive")
    x0 = np.asarray(problem.x0, float)
    if initial_guess is None:
        tf = float(problem.final_time)
        Ubar = np.zeros((N - 1, m))
        Xbar = _shoot(sys, x0, Ubar, tf, N)
    else:
        Xbar = as_finite_array(initial_guess.x, "initial_guess.x", shape=(N, n))
        Ug = as_finite_array(initial_guess.u, "initial_guess.u", ndim=2)
        if Ug.shape not in ((N, m), (N - 1, m)):
            raise ValueError(f"initial_guess.u must have shape ({N}, {m}) or ({N - 1}, {m}), got {Ug.shape}")
        Ubar = Ug[: N - 1].copy()
        tf = float(np.asarray(initial_guess.t, float)[-1] - np.asarray(initial_guess.t, float)[0])
        if not tf > 0:
            raise ValueError("initial_guess.t must be increasing")
        if problem.final_time_bounds is None and abs(tf - problem.final_time) > FINAL_TIME_RTOL * problem.final_time:
            raise ValueError("initial_guess.t must span the fixed final_time")
    tf0 = tf if problem.final_time_scale is None else float(problem.final_time_scale)
    if not tf0 > 0:
        raise ValueError("final_time_scale must be positive")
    ev = _Evaluator(problem, xs, us)
    subproblem, (Xv, Uv, Tv), par = _build_subproblem(problem, xs, us, tf0)
    par["penalty"].value = options.penalty
    radius = options.trust_radius
    history = []
    status = "max_iterations"
    success = False
    phi = ev.penalised(Xbar, Ubar, tf, options.penalty)
    iteration = 0
    _log(options, f"SCvx: N={N}, n={n}, m={m}, {len(problem.path_constraints)} path constraints, "
                  f"free final time: {problem.final_time_bounds is not None}")
    _log(options, " iter        cost   penalised     defect  violation    radius   ratio")
    for iteration in range(1, options.max_iterations + 1):
        h = tf / (N - 1)
        Phi, A, B, c = rk4_step_jacobians(sys, Xbar[:-1], Ubar, h)
        c = c / (N - 1)  # ∂/∂t_f
        d = Phi - np.einsum("kij,kj->ki", A, Xbar[:-1]) - np.einsum("kij,kj->ki", B, Ubar) - c * tf
        for i in range(n):
            for j in range(n):
                par["A"][i][j].value = A[:, i, j] * xs[j] / xs[i]
            for j in range(m):
                par["B"][i][j].value = B[:, i, j] * us[j] / xs[i]
        par["c"].value = c * tf0 / xs[None, :]
        par["d"].value = d / xs[None, :]
        for pc, G, e in zip(problem.path_constraints, par["G"], par["e"]):
            vals, grads = pc.function(Xbar)
            scale = abs(pc.upper) if pc.scale is None else pc.scale
            for i in range(n):
                G[i].value = grads[:, i] * xs[i] / scale
            e.value = (pc.upper - vals + np.einsum("ki,ki->k", grads, Xbar)) / scale
        par["Xbar"].value = Xbar / xs
        par["Ubar"].value = Ubar / us
        par["Tbar"].value = tf / tf0
        par["radius"].value = radius
        try:
            subproblem.solve(solver=options.solver)
        except cp.error.SolverError as err:
            status = f"subproblem solver error: {err}"
            break
        if subproblem.status not in ("optimal", "optimal_inaccurate"):
            status = f"subproblem {subproblem.status}"
            break
        Un = Uv.value * us
        tfn = float(Tv.value) * tf0
        # Projection: the candidate is the rollout of the new controls, so every iterate
        # is dynamically exact and only the terminal and path violations remain.
        Xn = _shoot(sys, x0, Un, tfn, N)
        predicted = phi - subproblem.value
        phi_new = ev.penalised(Xn, Un, tfn, options.penalty)
        actual = phi - phi_new
        ratio = actual / predicted if predicted > 0 else 1.0
        defect = _flow_defect(problem, Xn, Un, tfn)
        viol = ev.violation(Xn)
        accepted = ratio > ACCEPT_RATIO or predicted <= 0
        history.append(dict(iteration=iteration, cost=ev.cost(Xn, Un, tfn), penalised=phi_new, defect=defect,
                            violation=viol, radius=radius, ratio=ratio, accepted=accepted))
        _log(options, f"{iteration:5d} {ev.cost(Xn, Un, tfn):11.5g} {phi_new:11.5g} {defect:10.2e} "
                      f"{viol:10.2e} {radius:9.2e} {ratio:7.3f}{'' if accepted else ' rejected'}")
        small = predicted <= options.tolerance * (1.0 + abs(phi))
        if accepted:
            Xbar, Ubar, tf, phi = Xn, Un, tfn, phi_new
        if ratio < SHRINK_RATIO:
            radius = max(radius / RADIUS_FACTOR, options.min_trust_radius)
        elif ratio > GROW_RATIO:
            radius = min(radius * RADIUS_FACTOR, options.max_trust_radius)
        if small and ev.violation(Xbar) <= options.feasibility_tolerance:
            # Converged on the grid. The iterate meets the one-step RK4 transcription by
            # construction; what can still fail is the transcription itself.
            flow = _flow_defect(problem, Xbar, Ubar, tf)
            if flow <= options.defect_tolerance:
                success, status = True, "converged"
            else:
                status = (f"converged on the grid, but its RK4 transcription is {flow:.3g} (in state_scale units "
                          f"per interval) from the exact flow, above defect_tolerance {options.defect_tolerance:g}: "
                          "use more knots")
            break
        if radius <= options.min_trust_radius and not accepted:
            status = "trust region collapsed"
            break
    # Re-simulate under the optimal controls so the reference is exactly a rollout.
    X = _shoot(sys, x0, Ubar, tf, N)
    defect = _flow_defect(problem, X, Ubar, tf)
    viol = ev.violation(X)
    t = np.linspace(0.0, tf, N)
    traj = Trajectory(t=t, x=X, u=np.vstack([Ubar, Ubar[-1:]]))
    elapsed = time.perf_counter() - start
    report = ConvergenceReport(
        method="SCvx (trust region, L1 exact penalty, cvxpy/" + options.solver + ")",
        success=success,
        status=status,
        iterations=iteration,
        cost=ev.cost(X, Ubar, tf),
        constraint_violation=viol,
        dynamics_defect=defect,
        time_s=elapsed,
        history=tuple(history),
    )
    _log(options, f"SCvx {status} after {iteration} iterations in {elapsed:.2f} s; "
                  f"cost {report.cost:.6g}, violation {viol:.2e}")
    return TrajOptResult(trajectory=traj, final_time=tf, report=report, problem=problem, options=options)


def _flow_defect(problem, X, U, tf):
    """Largest |dynamics_defects| of knot states X (N, n) under interval controls U (N − 1, m)."""
    t = np.linspace(0.0, tf, problem.num_knots)
    return float(np.abs(dynamics_defects(problem, Trajectory(t, X, np.vstack([U, U[-1:]])))).max())


def _shoot(system, x0, U, tf, N):
    t = np.linspace(0.0, tf, N)
    return rollout(system, x0, t, np.vstack([U, U[-1:]])).x


def _log(options, message):
    logger.info(message)
    if options.verbose:
        print(message, flush=True)
