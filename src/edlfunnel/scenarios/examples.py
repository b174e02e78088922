"""Small ready problems for the foundation chapters, the tests and the benchmarks.

* :func:`van_der_pol`: the Van der Pol oscillator, by default in reversed time, the
  standard test of region-of-attraction estimates (:mod:`edlfunnel.roa`);
* :func:`random_linear`: a random linear funnel problem, whose levels have a closed form
  (:func:`~edlfunnel.funnel.linear_stage_levels`) every solver must reproduce;
* :func:`drag_cart`: a cart with quadratic drag in the airspeed, whose stage function is
  not affine in the disturbance (the paper's Newton sampler of O(x̄) has work to do);
* :func:`chain`: an n-state polynomial chain, the scaling family of ``benchmarks/``.

Every function states its choices in its docstring and returns a System or a
:class:`~edlfunnel.funnel.FunnelProblem`.
"""

from __future__ import annotations

import numpy as np
import sympy as sp

from .._checks import as_finite_array, as_generator
from ..ellipsoids import Ellipsoid
from ..funnel.problem import FunnelProblem
from ..lqr import tvlqr
from ..systems import System
from ..trajectory import Trajectory, rollout

__all__ = ["van_der_pol", "random_linear", "drag_cart", "chain"]


def _check_count(name, value, minimum):
    if isinstance(value, bool) or int(value) != value or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def van_der_pol(mu=1.0, reversed_time=True):
    """The Van der Pol oscillator as an autonomous :class:`~edlfunnel.systems.System`, state (x1, x2).

    Forward time: ẋ1 = x2, ẋ2 = −x1 + μ (1 − x1²) x2 (an unstable origin inside a stable
    limit cycle). Reversed time (the default) negates the vector field: the origin is then
    asymptotically stable and its region of attraction is bounded by the limit cycle
    (:func:`~edlfunnel.roa.limit_cycle`).

    Parameters
    ----------
    mu : float
        μ > 0.
    reversed_time : bool

    Returns
    -------
    System

    Raises
    ------
    ValueError
        If μ is not positive.

    Examples
    --------
    >>> van_der_pol().f(np.array([1.0, 2.0]))
    array([-2.,  1.])
    """
    if not mu > 0:
        raise ValueError(f"mu must be positive, got {mu}")
    x1, x2 = sp.symbols("x1 x2")
    forward = [x2, -x1 + mu * (1 - x1**2) * x2]
    sign = -1 if reversed_time else 1
    name = "van der pol (reversed time)" if reversed_time else "van der pol"
    return System.from_sympy([x1, x2], [], [sign * e for e in forward], name=name)


def _random_spd(rng, n):
    """G Gᵀ + n I with a standard normal G: eigenvalues ≥ n, so well conditioned for any seed."""
    G = rng.standard_normal((n, n))
    return G @ G.T + n * np.eye(n)


def random_linear(seed=0, n=3, n_knots=12, dt=0.02):
    """A random linear funnel problem: ẋ = A x + B u, x* = 0, random P_k ≻ 0, K_k and M_1.

    A and B have standard normal entries (one control); P_k and the initial shape M_1 are
    G Gᵀ + n I with standard normal G, the gains K_k standard normal. The shapes are not
    TVLQR's: the point is a stage condition whose levels have a closed form,
    :func:`~edlfunnel.funnel.linear_stage_levels`, not a good controller. A and B are
    ``problem.system.jacobians(np.zeros(n), np.zeros(1))[:2]``.

    Parameters
    ----------
    seed : int or numpy.random.Generator
    n : int
        State dimension (≥ 1).
    n_knots : int
        Knots N (≥ 2).
    dt : float
        Knot spacing (s).

    Returns
    -------
    FunnelProblem

    Examples
    --------
    >>> problem = random_linear(seed=1, n=2, n_knots=4)
    >>> problem.P.shape, problem.K.shape
    ((4, 2, 2), (4, 1, 2))
    """
    n = _check_count("n", n, 1)
    n_knots = _check_count("n_knots", n_knots, 2)
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt}")
    rng = as_generator(seed)
    A = rng.standard_normal((n, n))
    B = rng.standard_normal((n, 1))
    reference = Trajectory(dt * np.arange(n_knots), np.zeros((n_knots, n)), np.zeros((n_knots, 1)))
    P = np.stack([_random_spd(rng, n) for _ in range(n_knots)])
    K = rng.standard_normal((n_knots, 1, n))
    return FunnelProblem(System.linear(A, B), reference, P, K, Ellipsoid(_random_spd(rng, n)))


def drag_cart(n_knots=41, horizon=4.0, drag=0.5, wind=0.4, initial_deviation=(0.1, 0.1)):
    """A cart with drag quadratic in the airspeed: a stage function that is not affine in w.

    State (q, v) (m, m/s), control u (m/s²), wind w (m/s) with |w| ≤ ``wind``:

    .. math:: \\dot q = v, \\qquad \\dot v = u - c\\,(v - w)^2 .

    The reference is the open-loop rollout from (0, 0.3) of
    u*(t) = c·0.3² + 0.2 cos(π t / T): the thrust that holds 0.3 m/s against the drag, plus
    a half cosine of 0.2 m/s² that speeds the cart up and then slows it down, so that the
    speed, and with it the critical wind, varies along the reference. TVLQR with Q = I,
    R = 1, Q_f = I. The drag is the polynomial (v − w)², a toy valid while the airspeed
    v − w is positive. Since ∂f/∂w = 2c (v − w) e_2, the critical disturbances of the
    paper's Appendix B are w = v = v*_k + v̄ for every x̄ with (P_k x̄)_2 ≠ 0.

    Parameters
    ----------
    n_knots : int
        Knots N (≥ 2).
    horizon : float
        T (s).
    drag : float
        c (1/m).
    wind : float
        Bound on |w| (m/s), > 0.
    initial_deviation : tuple of 2 floats
        Semi-axes of the initial ellipsoid (m, m/s).

    Returns
    -------
    FunnelProblem

    Examples
    --------
    >>> cart = drag_cart(n_knots=5)
    >>> cart.system.p, cart.disturbance_set.dim
    (1, 1)
    """
    n_knots = _check_count("n_knots", n_knots, 2)
    for name, value in (("horizon", horizon), ("wind", wind)):
        if not value > 0:
            raise ValueError(f"{name} must be positive, got {value}")
    semi_axes = as_finite_array(initial_deviation, "initial_deviation", shape=(2,))
    if np.any(semi_axes <= 0):
        raise ValueError(f"initial_deviation must be two positive numbers, got {initial_deviation}")
    q, v, u, w = sp.symbols("q v u w")
    system = System.from_sympy([q, v], [u], [v, u - drag * (v - w) ** 2], disturbance=[w], name="cart with drag")
    t = np.linspace(0.0, horizon, n_knots)
    cruise = 0.3  # m/s, the speed the trim thrust c·cruise² holds
    u_ref = (drag * cruise**2 + 0.2 * np.cos(np.pi * t / horizon))[:, None]
    reference = rollout(system, np.array([0.0, cruise]), t, u_ref)
    P, K = tvlqr(system, reference, np.eye(2), np.eye(1), np.eye(2))
    # Semi-axes a_i of {½ xᵀ M x ≤ 1} give M = diag(2 / a_i²) (the ½ of the slices).
    return FunnelProblem(system, reference, P, K, Ellipsoid(np.diag(2.0 / semi_axes**2)),
                         Ellipsoid(np.array([[2.0 / wind**2]])))


def chain(n, n_knots=6, horizon=1.0, coupling=0.3, initial_deviation=0.05):
    """An n-state polynomial chain with one input, tracked by TVLQR: the scaling family.

    .. math::
        \\dot x_i = x_{i+1} - x_i + c\\, x_i x_{i+1} \\;(i < n), \\qquad
        \\dot x_n = u - x_n + c\\, x_1^2 ,

    with c = ``coupling``. The reference starts at x = 0.2·𝟙 under
    u*(t) = 0.5 sin(2π t / T) (one period of a moderate input, so the reference moves
    away from the equilibrium and back), rolled out with RK4; TVLQR with Q = Q_f = I,
    R = 1; the initial set is the ball of radius ``initial_deviation``. The dynamics are
    quadratic, so every n gives the same kind of SOS program, only larger.

    Parameters
    ----------
    n : int
        State dimension, ≥ 2.
    n_knots : int
        Knots N (≥ 2).
    horizon : float
        T (s).
    coupling : float
        c.
    initial_deviation : float
        Radius of the initial ball.

    Returns
    -------
    FunnelProblem

    Examples
    --------
    >>> chain(4, n_knots=3).P.shape
    (3, 4, 4)
    """
    n = _check_count("n", n, 2)
    n_knots = _check_count("n_knots", n_knots, 2)
    for name, value in (("horizon", horizon), ("initial_deviation", initial_deviation)):
        if not value > 0:
            raise ValueError(f"{name} must be positive, got {value}")
    x = sp.symbols(f"x0:{n}")
    u = sp.Symbol("u")
    dynamics = [x[i + 1] - x[i] + coupling * x[i] * x[i + 1] for i in range(n - 1)]
    dynamics.append(u - x[-1] + coupling * x[0] ** 2)
    system = System.from_sympy(x, [u], dynamics, name=f"chain-{n}")
    t = np.linspace(0.0, horizon, n_knots)
    reference = rollout(system, 0.2 * np.ones(n), t, (0.5 * np.sin(2.0 * np.pi * t / horizon))[:, None])
    P, K = tvlqr(system, reference, np.eye(n), np.eye(1), np.eye(n))
    # The ball of radius a is {½ xᵀ (2 / a²) I x ≤ 1} (the ½ of the slices).
    return FunnelProblem(system, reference, P, K, Ellipsoid(2.0 / initial_deviation**2 * np.eye(n)))
