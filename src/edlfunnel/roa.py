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
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np
import scipy.sparse as sparse
import sympy as sp

from ._checks import as_generator, as_positive_definite
from .ellipsoids import sample_unit_sphere
from .funnel.sdp import GramSDP
from .polynomials import evaluate_basis, monomial_exponents, monomial_index, polynomial_product
from .systems import System

__all__ = ["RegionOfAttraction", "region_of_attraction"]

METHODS = ("sampling", "multiplier")


@dataclass(frozen=True)
class RegionOfAttraction:
    """A certified sublevel set {x : xᵀ S x ≤ ρ} of an equilibrium at the origin.

    Attributes
    ----------
    rho : float
        The level ρ (units of V).
    V_shape : ndarray, shape (n, n)
        S, with V(x) = xᵀ S x.
    method : str
        ``"sampling"`` or ``"multiplier"``.
    status : str
        The solver status.
    timing : dict
        Wall times in seconds (``"total"``, ``"solver"``, and ``"sampling"`` for that method).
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
    V_shape: np.ndarray
    method: str
    status: str
    timing: dict = field(default_factory=dict)
    options: dict = field(default_factory=dict)
    n_samples: int = 0
    residual: float = 0.0

    def value(self, x):
        """V(x) = xᵀ S x for states of shape (..., n)."""
        x = np.asarray(x, dtype=float)
        return np.einsum("...i,ij,...j->...", x, self.V_shape, x)

    def contains(self, x, rtol=0.0):
        """Whether states x of shape (..., n) lie in {V ≤ ρ (1 + rtol)}."""
        return self.value(x) <= self.rho * (1.0 + rtol)


def _unit(q):
    return np.eye(q, dtype=int)


class _Polynomials:
    """Monomial coefficients of V, V̇ and (xᵀx)^d for one system and S."""

    def __init__(self, system, S, d):
        n = system.n
        degree_f = max(1, max(sp.Poly(e, *system.state).total_degree() for e in system.dynamics))
        # f is a polynomial, so its Taylor expansion of that degree at 0 is exact.
        f_exponents, f_coefficients = system.taylor(np.zeros(n), order=degree_f).to_monomials()
        self.vdot = polynomial_product((_unit(n), np.eye(n)), (f_exponents, 2.0 * S @ f_coefficients))
        self.vdot_degree = degree_f + 1
        self.degree = max(d + 1, math.ceil(self.vdot_degree / 2))  # Gram basis degree t
        self.exponents = monomial_exponents(n, 2 * self.degree)
        self.V = polynomial_product((_unit(n), np.eye(n)), (_unit(n), S), self.exponents)[1]
        norm = (self.exponents[:1], np.ones(1))
        for _ in range(d):  # (xᵀx)^d
            norm = polynomial_product(norm, (2 * _unit(n), np.ones(n)), self.exponents)
        self.norm_power = norm[1]
        self.V_times_norm = polynomial_product((self.exponents, self.V), norm, self.exponents)[1]
        self.gram_exponents = monomial_exponents(n, self.degree, min_degree=1)
        self.multiplier_degree = 2 * self.degree - self.vdot_degree

    def vdot_along_lines(self, directions):
        """Coefficients of τ ↦ V̇(τ u) for unit directions u, shape (M, deg V̇ + 1), highest first."""
        exponents, coefficients = self.vdot
        powers = exponents.sum(axis=1)
        terms = evaluate_basis(directions, exponents) * coefficients  # (M, T)
        by_power = np.stack([terms[:, powers == j].sum(axis=1) for j in range(self.vdot_degree + 1)], axis=1)
        return by_power[:, ::-1]


def _sample_variety(poly, count, rng, max_rounds=50):
    """Nonzero real points of {V̇ = 0}: real roots of V̇(τ u) along random lines, shape (M, n)."""
    n = poly.gram_exponents.shape[1]
    found = []
    total = 0
    for _ in range(max_rounds):
        directions = sample_unit_sphere(max(count, 16), n, rng)
        for u, coefficients in zip(directions, poly.vdot_along_lines(directions)):
            # V̇(τu) = τ² (…): strip the double root at the equilibrium before root finding.
            nonzero = np.flatnonzero(np.abs(coefficients) > 1e-12 * np.abs(coefficients).max())
            roots = np.roots(coefficients[nonzero[0] : nonzero[-1] + 1])
            real = roots[np.abs(roots.imag) <= 1e-9 * np.maximum(1.0, np.abs(roots))].real
            for tau in real[np.abs(real) > 1e-9]:
                found.append(tau * u)
                total += 1
        if total >= count:
            break
    if total < count:
        raise ValueError(f"found only {total} real points of the variety V̇ = 0 (wanted {count})")
    points = np.array(found)
    return points[rng.permutation(points.shape[0])[:count]]


def _identity_rank(poly, points):
    """Dimension of the degree-2 … 2t polynomials restricted to the variety (numerical HF)."""
    exponents = monomial_exponents(points.shape[1], 2 * poly.degree, min_degree=2)
    values = evaluate_basis(points, exponents)
    values /= np.linalg.norm(values, axis=0)  # column scaling: the rank, not the units
    singular = np.linalg.svd(values, compute_uv=False)
    return int(np.sum(singular > singular[0] * 1e-9))


def _check_system(system, S):
    if not isinstance(system, System):
        raise TypeError("system must be an edlfunnel System")
    if system.m or system.p:
        raise ValueError(
            f"region_of_attraction needs an autonomous system (m = p = 0), got m = {system.m}, p = {system.p}"
        )
    if not system.is_polynomial:
        raise ValueError("region_of_attraction needs polynomial dynamics f(x)")
    if np.max(np.abs(system.f(np.zeros(system.n)))) > 1e-12:
        raise ValueError("the origin must be an equilibrium: f(0) != 0")
    return as_positive_definite(S, "V", system.n)


def _solve_multiplier(poly, solver, solver_options):
    rows = poly.exponents.shape[0]
    n = poly.exponents.shape[1]
    G = poly.gram_exponents.shape[0]
    target = monomial_index(poly.exponents, poly.gram_exponents[:, None, :] + poly.gram_exponents[None, :, :])
    A_gram = sparse.csr_matrix((np.ones(G * G), (target.ravel(order="F"), np.arange(G * G))), shape=(rows, G * G))
    lam_exponents = monomial_exponents(n, poly.multiplier_degree)
    A_lam = np.stack(
        [polynomial_product((alpha[None, :], np.ones(1)), poly.vdot, poly.exponents)[1] for alpha in lam_exponents],
        axis=1,
    )
    rho, gram, lam = cp.Variable(), cp.Variable((G, G), PSD=True), cp.Variable(lam_exponents.shape[0])
    # (xᵀx)^d (V − ρ) + λ V̇ = ψᵀ Q ψ, coefficient by coefficient.
    constraint = poly.V_times_norm - rho * poly.norm_power + A_lam @ lam == A_gram @ cp.vec(gram, order="F")
    problem = cp.Problem(cp.Maximize(rho), [constraint])
    start = time.perf_counter()
    try:
        problem.solve(solver=solver, **solver_options)
        status = problem.status
    except cp.error.SolverError as err:
        status = f"solver_error: {err}"
    elapsed = time.perf_counter() - start
    if rho.value is None:
        return np.nan, status, np.inf, elapsed, {}
    residual = poly.V_times_norm - rho.value * poly.norm_power + A_lam @ lam.value - A_gram @ gram.value.ravel(order="F")
    return float(rho.value), status, float(np.sum(np.abs(residual))), elapsed, dict(gram_size=G, n_coefficients=rows)


def _solve_sampling(poly, d, n_samples, sample_factor, rng, solver, solver_options):
    start = time.perf_counter()
    pool = _sample_variety(poly, 2 * monomial_exponents(poly.gram_exponents.shape[1], 2 * poly.degree).shape[0], rng)
    hilbert = _identity_rank(poly, pool)
    count = math.ceil(sample_factor * hilbert) if n_samples is None else int(n_samples)
    points = _sample_variety(poly, count, rng)
    check = _sample_variety(poly, max(2 * hilbert, 50), rng)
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
        return np.nan, solution.status, np.inf, solution.solve_time, dict(hilbert=hilbert, rank=sdp.rank), count, sampling_time
    basis = scaled_basis(check)
    residual = values_V(check) - solution.beta - np.einsum("mi,ij,mj->m", basis, solution.gram, basis)
    residual *= np.sum(check * check, axis=1) ** d  # back to the unscaled identity
    info = dict(hilbert=hilbert, rank=sdp.rank, gram_size=sdp.gram_size)
    return solution.beta, solution.status, float(np.max(np.abs(residual))), solution.solve_time, info, count, sampling_time


def region_of_attraction(
    system,
    V,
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
    V : ndarray, shape (n, n)
        S of V(x) = xᵀ S x, symmetric positive definite (for instance the solution of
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
        Safety factor on HF for the default sample count.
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
        If the system is not autonomous, not polynomial, has no equilibrium at 0, if V is
        not positive definite, or on invalid options.
    TypeError
        If ``system`` is not a System.

    Notes
    -----
    ρ is the solver's optimum, not rounded: the variety {V̇ = 0} is not compact, so the
    identity's residual (reported as ``residual``) does not bound ρ's error as simply as on
    the funnel's spheres. Compare with the brute-force level min V over {V̇ = 0} \\ {0}.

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
    S = _check_system(system, V)
    start = time.perf_counter()
    solver_options = dict(solver_options or {})
    degree_f = max(1, max(sp.Poly(e, *system.state).total_degree() for e in system.dynamics))
    if d is None:
        d = max(1, math.ceil((degree_f + 1) / 2) - 1)
    if int(d) != d or d < 1:
        raise ValueError(f"d must be an integer >= 1 (V - rho < 0 at the origin), got {d}")
    d = int(d)
    poly = _Polynomials(system, S, d)
    options = dict(d=d, gram_degree=poly.degree, multiplier_degree=poly.multiplier_degree, solver=solver,
                   seed=seed if not isinstance(seed, np.random.Generator) else "generator")
    if method == "multiplier":
        rho, status, residual, solve_time, info = _solve_multiplier(poly, solver, solver_options)
        count, timing = 0, dict(solver=solve_time)
    else:
        rho, status, residual, solve_time, info, count, sampling_time = _solve_sampling(
            poly, d, n_samples, float(sample_factor), as_generator(seed), solver, solver_options
        )
        timing = dict(sampling=sampling_time, solver=solve_time)
    timing["total"] = time.perf_counter() - start
    options.update(info)
    return RegionOfAttraction(rho=float(rho), V_shape=S, method=method, status=status, timing=timing,
                              options=options, n_samples=count, residual=residual)
