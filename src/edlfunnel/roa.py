"""Regions of attraction of an equilibrium by SOS: the teaching bridge from ROAs to funnels.

For a time-invariant autonomous polynomial system ẋ = f(x) with f(0) = 0 and a quadratic
Lyapunov candidate

.. math:: V(x) = x^T S x, \\qquad S \\succ 0

(no factor ½ here, unlike the funnel slices: this is the convention of Tedrake's
*Underactuated Robotics* and of Shen & Tedrake 2020, whose Van der Pol example uses S from
the Lyapunov equation AᵀS + SA = −Q with A = ∂f/∂x(0)), the estimate of the region of
attraction is the largest sublevel set {V ≤ ρ} on which V̇ < 0 except at 0. Its level is

.. math:: \\rho^* = \\min \\{ V(x) : \\dot V(x) = 0,\\ x \\ne 0 \\}, \\qquad \\dot V = 2 x^T S f(x).

Both methods certify V − ρ ≥ 0 on the variety {V̇ = 0} with the same degree-2t identity,
t = max(d + 1, ⌈deg V̇ / 2⌉):

``"multiplier"`` (Parrilo 2000; Tedrake's notes, the equality-constrained form)
    maximise ρ s.t. (xᵀx)^d (V − ρ) + λ(x) V̇(x) = ψ(x)ᵀ Q ψ(x), Q ⪰ 0, λ a free
    polynomial of degree 2t − deg V̇, by coefficient matching. ρ enters linearly.
``"sampling"`` (Shen & Tedrake 2020)
    maximise ρ s.t. (x_iᵀx_i)^d (V(x_i) − ρ) = ψ(x_i)ᵀ Q ψ(x_i) at samples x_i of
    {V̇ = 0} \\ {0}, the nonzero real roots of V̇(τ u) along random lines τ ↦ τ u through
    the origin. As many samples as the Hilbert function of the variety at degree 2t make
    this the quotient-ring identity modulo V̇, i.e. the multiplier program with λ eliminated.

ψ is the monomials of degree 1 … t: the identity has no terms of degree below 2 (V̇
vanishes to second order at the equilibrium and d ≥ 1), so the constant is dropped (it
would be forced to zero, leaving the program without a strictly feasible point).

The true region and the level, without SOS
------------------------------------------
:func:`vdot_zero_points` finds the points of {V̇ = 0} \\ {0} on given lines through the
origin (the sampler of the ``"sampling"`` method uses it on random lines);
:func:`roa_level_brute_force` takes the smallest V over many of them, the level ρ* the
SOS programs certify; :func:`limit_cycle` integrates the periodic orbit that bounds the
true region of attraction of a planar system such as the reversed-time Van der Pol
oscillator (:func:`~edlfunnel.scenarios.van_der_pol`).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sparse
import sympy as sp

from ._checks import as_finite_array, as_generator, as_positive_definite
from .ellipsoids import Ellipsoid, sample_unit_sphere
from .sampled.certificate import gram_form
from .funnel.options import check_sdp_solver
from .funnel.result import CertificateError
from .sampled.sdp import GramSDP, timed_solve
from .sampled.varieties import independent_columns
from .polynomials import evaluate_basis, monomial_exponents, monomial_index, polynomial_product
from .systems import System

__all__ = [
    "RegionOfAttraction",
    "region_of_attraction",
    "lyapunov_derivative",
    "vdot_zero_points",
    "roa_level_brute_force",
    "limit_cycle",
    "METHODS",
]

METHODS = ("sampling", "multiplier")

#: Coefficients of V̇(τu) below this fraction of the largest are zero: V̇ has no constant or
#: linear term (f(0) = 0), and the coefficients computed from the monomial expansion carry
#: round-off of order 1e-16 there, so stripping them removes the double root τ = 0 exactly.
_COEFFICIENT_RTOL = 1e-12

#: A root τ of V̇(τu) with |Im τ| ≤ this times max(1, |τ|) is real: numpy's companion-matrix
#: roots of a well-conditioned polynomial carry imaginary parts of order 1e-15 relative,
#: genuine complex pairs are far larger.
_REAL_ROOT_RTOL = 1e-9

#: Nonzero roots: |τ| above this (the stripped double root at 0 can reappear as round-off).
_ZERO_ROOT_ATOL = 1e-9

#: f(0) larger than this (absolute) is not an equilibrium at the origin; polynomial
#: dynamics with f(0) = 0 evaluate to exactly 0 or to round-off of order 1e-16.
_EQUILIBRIUM_ATOL = 1e-12

#: Eigenvalues within this relative distance of the imaginary axis count as on it (a
#: non-hyperbolic equilibrium, whose stability a quadratic V cannot decide).
_STABILITY_RTOL = 1e-9

#: Largest relative residual of the sampled identity on fresh points (the solvers' own
#: accuracy is about 1e-8 relative on these problems; a wrong sample count gives O(1)).
_CHECK_RTOL = 1e-6

#: The fixed stream of the pool that measures the Hilbert function, so that the sample
#: count does not depend on the user's seed.
_POOL_SEED = 20_201_130


@dataclass(frozen=True)
class RegionOfAttraction:
    """A certified sublevel set {x : xᵀ S x ≤ ρ} of an equilibrium at the origin.

    Attributes
    ----------
    rho : float
        The level ρ (units of V).
    S : ndarray, shape (n, n)
        With V(x) = xᵀ S x.
    method : str
        ``"sampling"`` or ``"multiplier"``.
    status : str
        The solver status.
    timing : dict of float
        Wall times in seconds: ``"total"``, ``"solver"``, and ``"sampling"`` for that method.
    options : dict
        d, the basis degree t, the multiplier degree, the solver, the seed and, for sampling,
        the Hilbert function value and the rank of the sampled rows.
    n_samples : int
        Samples of {V̇ = 0} used (0 for the multiplier method).
    residual : float
        Largest |(xᵀx)^d (V − ρ) − ψᵀQψ| on fresh samples of the variety (sampling), or
        ‖coefficient residual‖₁ of the identity (multiplier).
    """

    rho: float
    S: np.ndarray
    method: str
    status: str
    timing: dict = field(default_factory=dict)
    options: dict = field(default_factory=dict)
    n_samples: int = 0
    residual: float = 0.0

    @property
    def V_shape(self):
        """Deprecated name of :attr:`S`."""
        warnings.warn("RegionOfAttraction.V_shape is deprecated; use RegionOfAttraction.S", DeprecationWarning,
                      stacklevel=2)
        return self.S

    @property
    def ellipsoid(self):
        """The set {xᵀ S x ≤ ρ} as an :class:`~edlfunnel.ellipsoids.Ellipsoid` ({½ xᵀ (2S/ρ) x ≤ 1})."""
        return Ellipsoid(2.0 * self.S / self.rho)

    def value(self, x):
        """V(x) = xᵀ S x for states of shape (..., n).

        Parameters
        ----------
        x : array_like, shape (..., n)
            States, relative to the equilibrium at the origin.

        Returns
        -------
        ndarray, shape (...)
        """
        x = np.asarray(x, dtype=float)
        return np.einsum("...i,ij,...j->...", x, self.S, x)

    def contains(self, x, rtol=0.0):
        """Whether states x of shape (..., n) lie in {V ≤ ρ (1 + rtol)}.

        Parameters
        ----------
        x : array_like, shape (..., n)
            States, relative to the equilibrium at the origin.
        rtol : float, optional
            Relative slack on ρ (default 0).

        Returns
        -------
        ndarray of bool, shape (...)
        """
        return self.value(x) <= self.rho * (1.0 + rtol)


def _unit(q):
    return np.eye(q, dtype=int)


def _dynamics_degree(system):
    """Total degree of the polynomial f (at least 1)."""
    return max(1, max(sp.Poly(e, *system.state).total_degree() for e in system.dynamics))


def _check_system(system):
    if not isinstance(system, System):
        raise TypeError("system must be an edlfunnel System")
    if system.m or system.p:
        raise ValueError(
            f"the system must be autonomous (m = p = 0), got m = {system.m}, p = {system.p}"
        )
    if not system.is_polynomial:
        raise ValueError("the system must have polynomial dynamics f(x)")
    if np.max(np.abs(system.f(np.zeros(system.n)))) > _EQUILIBRIUM_ATOL:
        raise ValueError("the origin must be an equilibrium: f(0) != 0")
    A = system.jacobians(np.zeros(system.n))[0]
    eigenvalues = np.linalg.eigvals(A)
    # A hyperbolic, asymptotically stable origin: every eigenvalue strictly in the left half plane.
    if np.max(eigenvalues.real) >= -_STABILITY_RTOL * max(1.0, np.max(np.abs(eigenvalues))):
        raise ValueError(f"the origin is not a hyperbolic, asymptotically stable equilibrium: the eigenvalues of "
                         f"df/dx(0) are {np.round(eigenvalues, 6).tolist()}; it has no region of attraction to estimate")
    return A


def _check_lyapunov(A, S):
    """V = xᵀSx must decrease near the origin: AᵀS + SA ≺ 0, else V̇ = 0 comes arbitrarily close to 0."""
    largest = float(np.linalg.eigvalsh(A.T @ S + S @ A)[-1])
    if largest >= -_STABILITY_RTOL * np.linalg.norm(S, 2) * max(1.0, np.linalg.norm(A, 2)):
        raise ValueError(f"V(x) = xᵀSx does not decrease near the origin (AᵀS + SA has eigenvalue {largest:.3g} "
                         ">= 0), so no sublevel set of it is certified; take S from the Lyapunov equation "
                         "AᵀS + SA = −Q")


class _Vdot:
    """V̇(x) = 2 xᵀ S f(x) as monomial coefficients, and its restriction to lines through 0."""

    def __init__(self, system, S):
        n = system.n
        self.n = n
        degree_f = _dynamics_degree(system)
        # f is a polynomial, so its Taylor expansion of that degree at 0 is exact.
        f_exponents, f_coefficients = system.taylor(np.zeros(n), order=degree_f).to_monomials()
        self.exponents, self.coefficients = polynomial_product((_unit(n), np.eye(n)), (f_exponents, 2.0 * S @ f_coefficients))
        self.degree = degree_f + 1

    def along_lines(self, directions):
        """Coefficients of τ ↦ V̇(τ u) for directions u (M, n), shape (M, deg V̇ + 1), highest first."""
        powers = self.exponents.sum(axis=1)
        terms = evaluate_basis(directions, self.exponents) * self.coefficients  # (M, T)
        by_power = np.stack([terms[:, powers == j].sum(axis=1) for j in range(self.degree + 1)], axis=1)
        return by_power[:, ::-1]

    def zero_points(self, directions):
        """Points τu ≠ 0 with V̇(τu) = 0, shape (K, n), in the order of the directions."""
        points = []
        for u, coefficients in zip(directions, self.along_lines(directions)):
            # V̇(τu) = τ² (…): strip the double root at the equilibrium before root finding.
            nonzero = np.flatnonzero(np.abs(coefficients) > _COEFFICIENT_RTOL * np.abs(coefficients).max())
            if nonzero.size < 2:  # V̇ ≡ 0 or a single power of τ: no nonzero root
                continue
            roots = np.roots(coefficients[nonzero[0] : nonzero[-1] + 1])
            real = roots[np.abs(roots.imag) <= _REAL_ROOT_RTOL * np.maximum(1.0, np.abs(roots))].real
            points.extend(tau * u for tau in real[np.abs(real) > _ZERO_ROOT_ATOL])
        return np.array(points).reshape(-1, self.n)


def lyapunov_derivative(system, S, x):
    """V̇(x) = 2 xᵀ S f(x) for V(x) = xᵀ S x, at states of shape (M, n); shape (M,).

    Parameters
    ----------
    system : System
        Autonomous.
    S : ndarray, shape (n, n)
    x : ndarray, shape (M, n)

    Returns
    -------
    ndarray, shape (M,)

    Examples
    --------
    >>> from edlfunnel.scenarios import van_der_pol
    >>> lyapunov_derivative(van_der_pol(), np.eye(2), np.array([[1.0, 0.0], [0.0, 1.0]])).tolist()
    [0.0, -2.0]
    """
    x = np.atleast_2d(np.asarray(x, dtype=float))
    return 2.0 * np.einsum("mi,ij,mj->m", x, np.asarray(S, dtype=float), system.f(x))


def vdot_zero_points(system, S, directions):
    """Nonzero real points of the variety {V̇ = 0} on lines τ ↦ τ u through the origin.

    V̇(τ u) = 2 τ² uᵀ S f(τ u) is a polynomial in τ of degree deg f + 1, whose coefficients
    follow exactly from the monomial expansion of V̇; its nonzero real roots τ give the
    points τ u. This is the sampler of ``region_of_attraction(..., "sampling")`` and of
    :func:`roa_level_brute_force`.

    Parameters
    ----------
    system : System
        Autonomous and polynomial, f(0) = 0.
    S : ndarray, shape (n, n)
        V(x) = xᵀ S x, symmetric positive definite.
    directions : ndarray, shape (M, n)
        Directions u of the lines (need not be unit vectors).

    Returns
    -------
    ndarray, shape (K, n)
        Points of {V̇ = 0} \\ {0}, grouped by direction in the order of the directions
        (a line may meet the variety several times, or not at all).

    Raises
    ------
    ValueError, TypeError
        As :func:`region_of_attraction` for the system and S.

    Examples
    --------
    >>> from edlfunnel.scenarios import van_der_pol
    >>> points = vdot_zero_points(van_der_pol(), np.eye(2), np.array([[1.0, 1.0]]))
    >>> points.round(6).tolist()
    [[-1.0, -1.0], [1.0, 1.0]]
    """
    _check_system(system)
    S = as_positive_definite(S, "S", system.n)
    directions = as_finite_array(np.atleast_2d(directions), "directions", shape=(None, system.n))
    return _Vdot(system, S).zero_points(directions)


def roa_level_brute_force(system, S, n_directions=20_001, seed=0):
    """min V over {V̇ = 0} \\ {0} by a dense search over lines: the level the SOS programs certify.

    Parameters
    ----------
    system : System
        Autonomous and polynomial, f(0) = 0.
    S : ndarray, shape (n, n)
        V(x) = xᵀ S x.
    n_directions : int
        Lines through the origin: evenly spaced angles in [0, π) in 2-D (τ covers both
        halves of each line), uniformly random directions otherwise. The default 20 001
        angles are 1.6e-4 rad apart; V on the variety is quadratic about its minimiser, so
        in 2-D the level is found to about 1e-8 relative.
    seed : int or numpy.random.Generator
        For the random directions (n > 2).

    Returns
    -------
    float
        The smallest V(x) found on the variety: an upper bound on ρ*, exact in the limit of
        many directions; ``inf`` if no line meets the variety.

    Examples
    --------
    >>> from scipy.linalg import solve_continuous_lyapunov
    >>> from edlfunnel.scenarios import van_der_pol
    >>> vdp = van_der_pol()
    >>> S = solve_continuous_lyapunov(vdp.jacobians(np.zeros(2))[0].T, -np.eye(2))
    >>> round(roa_level_brute_force(vdp, S, n_directions=2001), 4)
    2.3045
    """
    _check_system(system)
    S = as_positive_definite(S, "S", system.n)
    if system.n == 2:
        angle = np.linspace(0.0, np.pi, int(n_directions), endpoint=False)
        directions = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    else:
        directions = sample_unit_sphere(int(n_directions), system.n, as_generator(seed))
    points = _Vdot(system, S).zero_points(directions)
    if points.shape[0] == 0:
        return math.inf
    return float(np.min(np.einsum("mi,ij,mj->m", points, S, points)))


def limit_cycle(system, x0, reverse=False, t_settle=30.0, rtol=1e-9, n_points=400):
    """One period of the attracting periodic orbit reached from x0 (planar systems).

    The system is integrated for ``t_settle`` (in reversed time when ``reverse``), then
    until two more upward crossings of x2 = 0, and the last full period is returned. For
    the reversed-time Van der Pol oscillator, ``reverse=True`` gives the forward-time
    limit cycle: the boundary of the true region of attraction.

    Parameters
    ----------
    system : System
        Autonomous, n = 2.
    x0 : array_like, shape (2,)
    reverse : bool
        Integrate ẋ = −f(x).
    t_settle : float
        Transient duration (units of the system's time, s); the default 30 is several
        periods of the Van der Pol cycle (6.66 for μ = 1), after which x0 = (2, 0) is on it
        to the integrator's tolerance.
    rtol : float
        Relative tolerance of the integrator (the absolute one is 1e-3 times smaller, for
        orbits of amplitude of order one).
    n_points : int
        Points of the returned period.

    Returns
    -------
    t : ndarray, shape (n_points,)
        Times since the start of the period; t[-1] is the period.
    x : ndarray, shape (n_points, 2)
        The orbit.

    Raises
    ------
    ValueError
        If the system is not planar and autonomous, or no periodic orbit is reached within
        ten times ``t_settle`` after the transient.
    """
    from scipy.integrate import solve_ivp

    if not isinstance(system, System) or system.n != 2 or system.m or system.p:
        raise ValueError("limit_cycle needs an autonomous System with n = 2")
    if not t_settle > 0:
        raise ValueError(f"t_settle must be positive, got {t_settle}")
    x0 = as_finite_array(x0, "x0", shape=(2,))
    sign = -1.0 if reverse else 1.0
    atol = 1e-3 * rtol

    def rhs(_, x):
        return sign * system.f(x)

    settled = solve_ivp(rhs, (0.0, t_settle), x0, rtol=rtol, atol=atol).y[:, -1]

    def crossing(_, x):
        return x[1]

    crossing.direction = 1.0
    crossing.terminal = 2  # stop at the second upward crossing: one full period between them
    # Ten transients is ample time for two crossings of any orbit the transient reached.
    run = solve_ivp(rhs, (0.0, 10.0 * t_settle), settled, rtol=rtol, atol=atol, events=crossing, dense_output=True)
    events = run.t_events[0]
    if events.size < 2:
        raise ValueError("no periodic orbit reached: fewer than two crossings of x2 = 0")
    t = np.linspace(events[0], events[1], int(n_points))
    return t - t[0], run.sol(t).T


class _Polynomials:
    """Monomial coefficients of V, V̇ and (xᵀx)^d for one system and S."""

    def __init__(self, system, S, d):
        n = system.n
        self.vdot = _Vdot(system, S)
        self.degree = max(d + 1, math.ceil(self.vdot.degree / 2))  # Gram basis degree t
        self.exponents = monomial_exponents(n, 2 * self.degree)
        self.V = polynomial_product((_unit(n), np.eye(n)), (_unit(n), S), self.exponents)[1]
        norm = (self.exponents[:1], np.ones(1))
        for _ in range(d):  # (xᵀx)^d
            norm = polynomial_product(norm, (2 * _unit(n), np.ones(n)), self.exponents)
        self.norm_power = norm[1]
        self.V_times_norm = polynomial_product((self.exponents, self.V), norm, self.exponents)[1]
        self.gram_exponents = monomial_exponents(n, self.degree, min_degree=1)
        self.multiplier_degree = 2 * self.degree - self.vdot.degree


def _sample_variety(vdot, count, rng, max_rounds=50):
    """``count`` nonzero real points of {V̇ = 0}, from random lines, in random order; shape (count, n).

    Lines are drawn in rounds of max(count, 16) (16: enough lines per round even for a
    handful of points, on varieties that only some lines meet); ``max_rounds`` bounds the
    search on a variety that almost no line meets.
    """
    found = []
    for _ in range(max_rounds):
        found.append(vdot.zero_points(sample_unit_sphere(max(count, 16), vdot.n, rng)))
        if sum(block.shape[0] for block in found) >= count:
            break
    points = np.concatenate(found)
    lines = max_rounds * max(count, 16)
    if points.shape[0] == 0:
        raise ValueError(f"V̇ = 2 xᵀ S f(x) vanishes nowhere but at the origin on {lines} random lines: V decreases "
                         "along every trajectory away from 0, so every sublevel set {xᵀ S x ≤ ρ} lies in the region "
                         "of attraction (global for this V, as for linear dynamics) and there is no largest level "
                         "to certify; compare roa_level_brute_force, which returns inf there")
    if points.shape[0] < count:
        raise ValueError(f"found only {points.shape[0]} real points of the variety V̇ = 0 on {lines} random lines "
                         f"(wanted {count}): too few lines meet it to sample it; use method='multiplier', which "
                         "needs no samples")
    return points[rng.permutation(points.shape[0])[:count]]


def _identity_rank(poly, points):
    """Dimension of the degree-2 … 2t polynomials restricted to the variety (numerical HF).

    Rows are scaled to unit norm (points far from the origin otherwise swamp the near ones:
    a monomial of degree j grows like |x|^j) and then columns; the rank is the library's
    one rank rule (RANK_RTOL).
    """
    exponents = monomial_exponents(points.shape[1], 2 * poly.degree, min_degree=2)
    values = evaluate_basis(points, exponents)
    values /= np.linalg.norm(values, axis=1, keepdims=True)
    values /= np.linalg.norm(values, axis=0)
    return int(independent_columns(values).size)


def _hypersurface_count(poly):
    """HF of {V̇ = 0} at degrees 2 … 2t for a square-free V̇ whose real points are Zariski dense.

    The polynomials of degree 2 … 2t restricted to the hypersurface: all of them,
    C(n + 2t, n) − 1 − n, less the multiples g·h of g = V̇ (deg h ≤ 2t − deg g; g has no
    terms below degree 2, so each such multiple lies in that space), C(n + 2t − deg g, n).
    """
    n, t, d = poly.exponents.shape[1], poly.degree, poly.vdot.degree
    multiples = math.comb(n + 2 * t - d, n) if 2 * t >= d else 0
    return math.comb(n + 2 * t, n) - 1 - n - multiples


def _solve_multiplier(poly, solver, solver_options):
    import cvxpy as cp  # on first use: importing cvxpy takes seconds
    rows = poly.exponents.shape[0]
    n = poly.exponents.shape[1]
    G = poly.gram_exponents.shape[0]
    target = monomial_index(poly.exponents, poly.gram_exponents[:, None, :] + poly.gram_exponents[None, :, :])
    A_gram = sparse.csr_matrix((np.ones(G * G), (target.ravel(order="F"), np.arange(G * G))), shape=(rows, G * G))
    lam_exponents = monomial_exponents(n, poly.multiplier_degree)
    vdot = (poly.vdot.exponents, poly.vdot.coefficients)
    A_lam = np.stack(
        [polynomial_product((alpha[None, :], np.ones(1)), vdot, poly.exponents)[1] for alpha in lam_exponents],
        axis=1,
    )
    rho, gram, lam = cp.Variable(), cp.Variable((G, G), PSD=True), cp.Variable(lam_exponents.shape[0])
    # (xᵀx)^d (V − ρ) + λ V̇ = ψᵀ Q ψ, coefficient by coefficient.
    constraint = poly.V_times_norm - rho * poly.norm_power + A_lam @ lam == A_gram @ cp.vec(gram, order="F")
    problem = cp.Problem(cp.Maximize(rho), [constraint])
    status, elapsed = timed_solve(problem, solver, solver_options)
    if rho.value is None:
        return np.nan, status, np.inf, elapsed, {}
    residual = poly.V_times_norm - rho.value * poly.norm_power + A_lam @ lam.value - A_gram @ gram.value.ravel(order="F")
    return float(rho.value), status, float(np.sum(np.abs(residual))), elapsed, dict(gram_size=G, n_coefficients=rows)


def _solve_sampling(poly, d, n_samples, sample_factor, rng, solver, solver_options):
    start = time.perf_counter()
    # The sample count must not depend on the user's seed: the Hilbert function is measured
    # on a pool drawn from a fixed stream (twice as many generic points as monomials of the
    # identity reveal the full rank), and never taken below the hypersurface count (an
    # under-counted rank would let the SDP fit a false identity on too few samples).
    pool = _sample_variety(poly.vdot, 2 * poly.exponents.shape[0], np.random.default_rng(_POOL_SEED))
    hilbert = max(_identity_rank(poly, pool), _hypersurface_count(poly))
    count = math.ceil(sample_factor * hilbert) if n_samples is None else int(n_samples)
    points = _sample_variety(poly.vdot, count, rng)
    # Fresh points for the check: twice HF (an overdetermined test of the identity), at least
    # 50 so that a tiny HF still gets a meaningful check.
    check = _sample_variety(poly.vdot, max(2 * hilbert, 50), rng)
    sampling_time = time.perf_counter() - start

    def scaled_basis(x):
        # Row i divided by |x_i|^{2d}: the identity (x'x)^d (V - rho) = psi'Q psi at x_i becomes
        # V - rho = psi~'Q psi~ with psi~ = psi / |x_i|^d, the form GramSDP solves (same feasible set).
        return evaluate_basis(x, poly.gram_exponents) / np.sum(x * x, axis=1)[:, None] ** (d / 2)

    def values_V(x):
        return evaluate_basis(x, poly.exponents) @ poly.V

    sdp = GramSDP(scaled_basis(points), "lower", solver, solver_options)
    solution = sdp.solve(values_V(points))
    if not np.isfinite(solution.beta):
        raise CertificateError(f"the sampled region-of-attraction SDP failed (status {solution.status}, "
                               f"{count} samples, HF {hilbert})")
    basis = scaled_basis(check)
    # Residual of V − ρ = ψ̃ᵀQψ̃ at fresh points, relative to the size of its terms there
    # (the variety is unbounded, so an absolute residual says nothing).
    form = gram_form([basis], solution.gram)
    residual = values_V(check) - solution.beta - form
    relative = float(np.max(np.abs(residual) / (np.abs(values_V(check)) + abs(solution.beta) + np.abs(form))))
    if relative > _CHECK_RTOL:
        raise CertificateError(f"the region-of-attraction certificate does not hold on fresh samples of V̇ = 0 "
                               f"(relative residual {relative:.3g} > {_CHECK_RTOL:g}, {count} samples, HF {hilbert})")
    info = dict(hilbert=hilbert, rank=sdp.rank, gram_size=sdp.gram_size)
    return solution.beta, solution.status, relative, solution.solve_time, info, count, sampling_time


def region_of_attraction(
    system,
    S,
    method="sampling",
    *,
    d=None,
    n_samples=None,
    sample_factor=1.5,
    seed=0,
    solver="CLARABEL",
    solver_options=None,
):
    """The largest certified sublevel set {xᵀ S x ≤ ρ} in the region of attraction of x = 0.

    Parameters
    ----------
    system : System
        Autonomous (m = p = 0) with polynomial f and f(0) = 0.
    S : ndarray, shape (n, n)
        V(x) = xᵀ S x, symmetric positive definite (for instance the solution of
        AᵀS + SA = −Q, ``scipy.linalg.solve_continuous_lyapunov(A.T, -Q)``).
    method : {"sampling", "multiplier"}
        Shen & Tedrake's sampled quotient-ring program, or coefficient matching with a free
        multiplier of V̇ (module docstring).
    d : int, optional
        Exponent of the multiplier (xᵀx)^d, d ≥ 1; default the smallest d ≥ 1 with
        2d + 2 ≥ deg V̇ (d = 1 for a cubic f). The Gram basis has degree
        t = max(d + 1, ⌈deg V̇/2⌉) and λ degree 2t − deg V̇.
    n_samples : int, optional
        Samples of {V̇ = 0} (sampling only); default ⌈sample_factor · HF⌉ with HF the
        dimension of the identity's polynomials restricted to the variety.
    sample_factor : float
        Safety factor on HF for the default sample count (1.5: enough surplus rows for the
        rank to be reached with probability one, as in the funnel solvers).
    seed : int or numpy.random.Generator
        Seed of the random lines (sampling only).
    solver : str
        cvxpy solver (default Clarabel).
    solver_options : dict, optional

    Returns
    -------
    RegionOfAttraction

    Raises
    ------
    ValueError
        If the system is not autonomous, not polynomial, has no equilibrium at 0, if S is
        not positive definite, if V̇ vanishes nowhere but at the origin (every level is
        then in the region of attraction: nothing to certify), or on invalid options
        (a solver that cannot solve SDPs, named).
    TypeError
        If ``system`` is not a System.

    Notes
    -----
    The programs are solved for S / ‖S‖₂ and ρ scaled back (ρ*(cS) = c ρ*(S)), so the
    result does not depend on the scale of S. ρ is the solver's optimum, not rounded: the variety {V̇ = 0} is not compact, so the
    identity's residual (reported as ``residual``) does not bound ρ's error as simply as on
    the funnel's spheres. Compare with :func:`roa_level_brute_force`, the brute-force level
    min V over {V̇ = 0} \\ {0}.

    References
    ----------
    Shen2020, TedrakeUnderactuated, Parrilo2000

    Examples
    --------
    Van der Pol in reversed time:

    >>> from scipy.linalg import solve_continuous_lyapunov
    >>> x1, x2 = sp.symbols("x1 x2")
    >>> vdp = System.from_sympy([x1, x2], [], [-x2, x1 + (x1**2 - 1) * x2])
    >>> S = solve_continuous_lyapunov(np.array([[0, -1], [1, -1]]).T, -np.eye(2))
    >>> roa = region_of_attraction(vdp, S, "multiplier")
    >>> roa.status, round(roa.rho, 2)
    ('optimal', 2.3)
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    check_sdp_solver(solver, allow_ipm=False)
    A = _check_system(system)
    S = as_positive_definite(S, "S", system.n)
    _check_lyapunov(A, S)
    if n_samples is not None and (isinstance(n_samples, bool) or int(n_samples) != n_samples or n_samples < 1):
        raise ValueError(f"n_samples must be a positive integer, got {n_samples!r}")
    if not (np.isfinite(sample_factor) and sample_factor >= 1):
        raise ValueError(f"sample_factor must be >= 1 (fewer samples than HF cannot certify), got {sample_factor!r}")
    start = time.perf_counter()
    solver_options = dict(solver_options or {})
    if d is None:
        d = max(1, math.ceil((_dynamics_degree(system) + 1) / 2) - 1)
    if int(d) != d or d < 1:
        raise ValueError(f"d must be an integer >= 1 (V - rho < 0 at the origin), got {d}")
    d = int(d)
    # ρ*(cS) = c ρ*(S): the variety {V̇ = 0} does not depend on the scale of S. The programs
    # are solved for S of unit norm, whose numbers the solvers' absolute tolerances suit
    # (at ‖S‖ = 1e-6 they would stop with a residual of 1e-5 relative), and ρ scaled back.
    scale = float(np.linalg.norm(S, 2))
    poly = _Polynomials(system, S / scale, d)
    options = dict(d=d, gram_degree=poly.degree, multiplier_degree=poly.multiplier_degree, solver=solver,
                   seed=seed if not isinstance(seed, np.random.Generator) else "generator")
    if method == "multiplier":
        # A variety without real points leaves ρ unbounded: say why before the SDP does.
        _sample_variety(poly.vdot, 1, np.random.default_rng(_POOL_SEED))
        rho, status, residual, solve_time, info = _solve_multiplier(poly, solver, solver_options)
        if not np.isfinite(rho) or status not in ("optimal", "optimal_inaccurate"):
            raise CertificateError(f"the multiplier region-of-attraction SDP failed (status {status}); try "
                                   "method='sampling', or another solver")
        residual *= scale  # the identity in the given S
        count, timing = 0, dict(solver=solve_time)
    else:
        rho, status, residual, solve_time, info, count, sampling_time = _solve_sampling(
            poly, d, n_samples, float(sample_factor), as_generator(seed), solver, solver_options
        )
        timing = dict(sampling=sampling_time, solver=solve_time)
    timing["total"] = time.perf_counter() - start
    options.update(info)
    return RegionOfAttraction(rho=scale * float(rho), S=S, method=method, status=status, timing=timing,
                              options=options, n_samples=count, residual=residual)
