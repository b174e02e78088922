"""Trajectories and their simulation: open-loop rollouts and the closed loop of a tracking controller.

Time is discretised at knots t_1 < … < t_N. The control u[k] acts on [t_k, t_{k+1})
(zero-order hold), and every integration uses the classical fourth-order Runge–Kutta
scheme (RK4), ``substeps`` steps per knot interval.

Two closed loops are available in :func:`simulate_closed_loop`, because a funnel is only
meaningful for the controller the vehicle really runs:

``"tracking"`` (default)
    u(t) = u*_k − K_k (x(t) − x*(t)), where the reference x*(t) inside the step is
    integrated alongside x under u*_k from x*_k. This is continuous feedback on the
    reference's own motion.
``"zoh"``
    u(t) = u*_k − K_k (x(t_k) − x*_k), held over the step: what a flight computer
    sampling at the knots does.

Holding x*_k fixed while x moves over the step (u = u*_k − K_k (x(t) − x*_k)) is *not*
offered: that law fights the reference's own motion and leaves any funnel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._checks import as_finite_array, read_only

__all__ = ["Trajectory", "rk4_step", "rk4_stages", "tracking_rk4_step", "rollout", "simulate_closed_loop", "closed_loop_step", "CONTROLLERS"]

CONTROLLERS = ("tracking", "zoh")


@dataclass(frozen=True)
class Trajectory:
    """A state and control trajectory on a time grid.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Strictly increasing knot times (units of the system, s for SI models).
    x : ndarray, shape (N, n)
        States at the knots.
    u : ndarray, shape (N, m)
        Controls; u[k] acts on [t_k, t_{k+1}); the last row is the value held at t_N.

    Raises
    ------
    ValueError
        If shapes disagree, data are not finite, or times do not increase.

    Examples
    --------
    >>> traj = Trajectory(np.array([0.0, 1.0]), np.zeros((2, 3)), np.zeros((2, 1)))
    >>> traj.n_knots, traj.n, traj.m
    (2, 3, 1)
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray

    def __post_init__(self):
        t = as_finite_array(self.t, "t", ndim=1)
        if t.size < 2:
            raise ValueError(f"t must have at least two knots, got {t.size}")
        if np.any(np.diff(t) <= 0):
            k = int(np.argmax(np.diff(t) <= 0))
            raise ValueError(f"t must be strictly increasing (t[{k + 1}] <= t[{k}])")
        x = as_finite_array(self.x, "x", ndim=2)
        u = np.asarray(self.u, dtype=float)
        if u.ndim == 1 and u.size == 0:
            u = np.zeros((t.size, 0))
        u = as_finite_array(u, "u", ndim=2)
        for name, array in (("x", x), ("u", u)):
            if array.shape[0] != t.size:
                raise ValueError(f"{name} must have {t.size} rows (one per knot), got {array.shape[0]}")
        for name, value in (("t", t), ("x", x), ("u", u)):
            object.__setattr__(self, name, read_only(value))

    @property
    def n_knots(self):
        """Number of knots N."""
        return self.t.size

    @property
    def n(self):
        """State dimension."""
        return self.x.shape[1]

    @property
    def m(self):
        """Control dimension."""
        return self.u.shape[1]

    @property
    def dt(self):
        """Step lengths t_{k+1} − t_k, shape (N − 1,)."""
        return np.diff(self.t)


def rk4_stages(derivative, x, h):
    """The stage states of one classical RK4 step of ẋ = derivative(x, i), and the state after it.

    The one RK4 of the package: every integrator (rollouts, the tracking closed loop, its
    Taylor models in the funnels) is this function on its own arithmetic.

    Parameters
    ----------
    derivative : callable
        ``derivative(state, i)`` returns ẋ at the state of stage i = 0, 1, 2, 3, in the
        arithmetic of ``x``.
    x : ndarray, shape (..., n), or any vector with ``+`` and multiplication by ``h``
        State at the start of the step (a
        :class:`~edlfunnel.taylor_models.ModelVector` of Taylor models, say).
    h : float or ndarray broadcastable against ``x``
        Step, in the time units of ``derivative`` (s for SI models).

    Returns
    -------
    stages : list of 4 states
        The states at which ``derivative`` was evaluated: x, x + h k₁/2, x + h k₂/2, x + h k₃.
    x_next : state
        x + h (k₁ + 2 k₂ + 2 k₃ + k₄) / 6.
    """
    stages, slopes = [x], []
    for i, fraction in enumerate((0.5, 0.5, 1.0)):
        slopes.append(derivative(stages[-1], i))
        stages.append(x + fraction * h * slopes[-1])
    slopes.append(derivative(stages[-1], 3))
    return stages, x + (h / 6.0) * (slopes[0] + 2.0 * slopes[1] + 2.0 * slopes[2] + slopes[3])


def rk4_step(derivative, x, h):
    """One classical RK4 step of ẋ = derivative(x) with step h (vectorised over leading axes).

    Parameters
    ----------
    derivative : callable
        ``derivative(x)`` returns ẋ, an array of the shape of ``x``.
    x : ndarray, shape (..., n)
        States at the start of the step.
    h : float or ndarray broadcastable against ``x``
        Step, in the time units of ``derivative`` (s for SI models).

    Returns
    -------
    ndarray, shape (..., n)
        States after the step.
    """
    return rk4_stages(lambda state, _: derivative(state), x, h)[1]


def tracking_rk4_step(closed_loop, reference_derivative, x, x_ref, h):
    """One RK4 step of a tracking closed loop, the reference integrated in the same stages, for any arithmetic.

    The feedback u = u*_k − K_k (x − x_ref) sees the reference's own motion inside the
    step: the reference's RK4 stages from x*_k under u*_k are computed first, and stage i
    of x is evaluated against the reference's stage i.

    Parameters
    ----------
    closed_loop : callable
        ``closed_loop(x_stage, reference_stage)`` returns ẋ of the closed loop.
    reference_derivative : callable
        ``reference_derivative(reference_stage)`` returns ẋ* = f(x*, u*_k).
    x : state (see :func:`rk4_stages`)
        The closed loop's state at t_k.
    x_ref : ndarray, shape (..., n)
        The reference at t_k.
    h : float or ndarray
        Step (s).

    Returns
    -------
    x_next, x_ref_next
        Both at t_{k+1}.
    """
    references, x_ref_next = rk4_stages(lambda state, _: reference_derivative(state), x_ref, h)
    x_next = rk4_stages(lambda state, i: closed_loop(state, references[i]), x, h)[1]
    return x_next, x_ref_next


def check_substeps(substeps):
    """``substeps`` as an int ≥ 1, or a ValueError naming it (0 would skip the integration)."""
    if isinstance(substeps, bool) or int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
    return int(substeps)


def _check_system_data(system, t, u, w, count):
    t = as_finite_array(t, "t", ndim=1)
    if np.any(np.diff(t) <= 0):
        raise ValueError("t must be strictly increasing")
    u = as_finite_array(np.zeros((t.size, 0)) if u is None else u, "u", shape=(t.size, system.m))
    if w is not None:
        w = as_finite_array(w, "w")
        if w.shape[-1] != system.p:
            raise ValueError(f"w must have last dimension {system.p}, got shape {w.shape}")
        if w.ndim == 2 and count is not None and w.shape[0] != count:
            raise ValueError(f"w must have one row per initial state ({count}), got {w.shape[0]}")
    return t, u, w


def rollout(system, x0, t, u=None, w=None, substeps=1, stop=None):
    """Simulate the open loop with zero-order-hold controls, optionally until an event.

    Parameters
    ----------
    system : System
    x0 : ndarray, shape (n,)
        Initial state.
    t : ndarray, shape (N,)
        Knot times.
    u : ndarray, shape (N, m)
        Controls, u[k] held on [t_k, t_{k+1}).
    w : ndarray, shape (p,), optional
        Constant disturbance (default nominal 0).
    substeps : int
        RK4 steps per knot interval.
    stop : callable, optional
        An event ``stop(x) -> float`` of the state: the rollout ends in the first interval
        where it becomes ≤ 0. That last interval is shortened to the fraction
        e_k / (e_k − e_{k+1}) of its length (the root of the event interpolated linearly
        between its values e_k, e_{k+1} at the two knots) and integrated again, so the
        final state lies on the event up to the interpolation error, of second order in
        the step. Without ``stop`` (or if the event never fires) the whole grid is simulated.

    Returns
    -------
    Trajectory
        On the knots t_1 … t_N, or, when ``stop`` fired in [t_k, t_{k+1}), on
        t_1 … t_k and the shortened end time, the control of that interval held at the end.

    Raises
    ------
    ValueError
        If ``stop(x0) <= 0`` (the initial state is already past the event), or on bad input.
    FloatingPointError
        If the state becomes non-finite.

    Examples
    --------
    A body falling from 100 m, stopped at the ground (exact time √(200 / 9.81) = 4.515 s;
    with 0.1 s steps the interpolated end lies within g Δt² / 8 ≈ 1 cm of it):

    >>> import sympy as sp
    >>> from edlfunnel.systems import System
    >>> h, v = sp.symbols("h v")
    >>> fall = System.from_sympy([h, v], [], [v, -9.81 + 0 * h])
    >>> traj = rollout(fall, np.array([100.0, 0.0]), np.linspace(0.0, 10.0, 101), stop=lambda x: x[0])
    >>> round(float(traj.t[-1]), 2), bool(abs(traj.x[-1, 0]) < 0.01)
    (4.52, True)
    """
    x0 = as_finite_array(x0, "x0", shape=(system.n,))
    t, u, w = _check_system_data(system, t, u, w, None)
    substeps = check_substeps(substeps)
    if stop is not None and not stop(x0) > 0:
        raise ValueError(f"stop(x0) must be positive (the event fires when it becomes <= 0), got {stop(x0)}")

    def interval(state, k, length):
        h = length / substeps
        for _ in range(substeps):
            state = rk4_step(lambda s: system.f(s, u[k], w), state, h)
        return state

    x = np.empty((t.size, system.n))
    x[0] = x0
    for k in range(t.size - 1):
        x[k + 1] = interval(x[k], k, t[k + 1] - t[k])
        if stop is not None and stop(x[k + 1]) <= 0:
            before, after = stop(x[k]), stop(x[k + 1])
            fraction = before / (before - after)  # in (0, 1]: before > 0 >= after
            x[k + 1] = interval(x[k], k, fraction * (t[k + 1] - t[k]))
            times = np.append(t[: k + 1], t[k] + fraction * (t[k + 1] - t[k]))
            _check_finite_states(x[: k + 2])
            return Trajectory(times, x[: k + 2], np.concatenate([u[: k + 1], u[k : k + 1]]))
    _check_finite_states(x)
    return Trajectory(t, x, u)


def _check_finite_states(x):
    if not np.all(np.isfinite(x)):
        k = int(np.argmax(~np.all(np.isfinite(x), axis=1)))
        raise FloatingPointError(f"rollout diverged: non-finite state at knot {k}")


def simulate_closed_loop(system, reference, K, x0, w=None, controller="tracking", substeps=1):
    """Simulate many closed-loop trajectories around a reference at once.

    Parameters
    ----------
    system : System
    reference : Trajectory
    K : ndarray, shape (N, m, n)
        Feedback gains, u = u* − K (x − x*).
    x0 : ndarray, shape (S, n)
        Initial states (absolute, not deviations).
    w : ndarray, shape (S, p) or (p,), optional
        Disturbance held constant along each trajectory (default 0).
    controller : {"tracking", "zoh"}
        Which feedback law is simulated; see the module docstring.
    substeps : int
        RK4 steps per knot interval.

    Returns
    -------
    x : ndarray, shape (N, S, n)
        States at the knots.
    """
    if controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {CONTROLLERS}, got {controller!r}")
    substeps = check_substeps(substeps)
    x0 = as_finite_array(np.atleast_2d(x0), "x0", shape=(None, system.n))
    _, _, w = _check_system_data(system, reference.t, reference.u, w, x0.shape[0])
    K = as_finite_array(K, "K", shape=(reference.n_knots, system.m, system.n))
    n, count = system.n, x0.shape[0]
    states = np.empty((reference.n_knots, count, n))
    states[0] = x0
    for k in range(reference.n_knots - 1):
        states[k + 1] = closed_loop_step(system, reference, K, k, states[k], w, controller, substeps)
    return states


def closed_loop_step(system, reference, K, k, x, w=None, controller="tracking", substeps=1):
    """States at t_{k+1} of closed-loop trajectories at x (S, n) at t_k; see :func:`simulate_closed_loop`.

    Parameters
    ----------
    system : System
    reference : Trajectory
    K : ndarray, shape (N, m, n)
        Feedback gains, u = u* − K (x − x*).
    k : int
        Knot of the step k → k+1.
    x : ndarray, shape (S, n)
        Absolute states at t_k (not deviations), in the units of the system.
    w : ndarray, shape (S, p) or (p,), optional
        Disturbance held constant over the step (default 0).
    controller : {"tracking", "zoh"}
        Which feedback law is simulated; see the module docstring.
    substeps : int
        RK4 steps over the interval.

    Returns
    -------
    ndarray, shape (S, n)
        States at t_{k+1}.
    """
    substeps = check_substeps(substeps)
    h = (reference.t[k + 1] - reference.t[k]) / substeps
    u_ref, gain = reference.u[k], K[k]
    if controller == "zoh":
        u_held = u_ref - (x - reference.x[k]) @ gain.T
        for _ in range(substeps):
            x = rk4_step(lambda s: system.f(s, u_held, w), x, h)
        return x
    x_ref = reference.x[k][None, :]
    for _ in range(substeps):
        x, x_ref = tracking_rk4_step(lambda xs, xr: system.f(xs, u_ref - (xs - xr) @ gain.T, w),
                                     lambda xr: system.f(xr, u_ref), x, x_ref, h)
    return x
