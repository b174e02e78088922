"""Book helpers for the chapters on sampling, disturbances and the discussion.

Small computations the chapters show but that do not belong to the solvers: the paper's
rescaling onto a slice boundary, Hilbert-function tables and singular-value spectra of
evaluation matrices, the polynomials that vanish on a variety, a tiny Gram bound on given
samples (to show what the slack of the lifted ball does), a toy system whose stage
function is not affine in the disturbance, and the linearised contraction of a step.
Plotting helpers return ``(fig, ax)`` and change no global style.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pandas as pd
import sympy as sp
from scipy.linalg import eigh

from .ellipsoids import Ellipsoid
from .funnel.problem import FunnelProblem
from .funnel.sdp import GramSDP
from .funnel.varieties import SphereProduct, sphere_hilbert_function
from .lqr import tvlqr
from .polynomials import evaluate_basis, monomial_exponents
from .systems import System
from .trajectory import rollout

__all__ = [
    "rescale_to_boundary",
    "whitened_to_boundary",
    "hilbert_table",
    "evaluation_singular_values",
    "vanishing_polynomials",
    "gram_bound",
    "drag_cart_problem",
    "finite_difference_gradient",
    "linear_step_contraction",
]


def rescale_to_boundary(x_tilde, P, rho):
    """The paper's rescaling (eq. sampling_x_bar) of arbitrary points onto B_k.

    Parameters
    ----------
    x_tilde : ndarray, shape (M, n)
        Nonzero points of R^n.
    P : ndarray, shape (n, n)
        P_k.
    rho : float
        ρ_k.

    Returns
    -------
    ndarray, shape (M, n)
        x̄ = x̃ / √(½ x̃ᵀ (P_k/ρ_k) x̃), so that ½ x̄ᵀ P_k x̄ = ρ_k.
    """
    x_tilde = np.atleast_2d(np.asarray(x_tilde, dtype=float))
    scale = np.sqrt(0.5 * np.einsum("mi,ij,mj->m", x_tilde, P / rho, x_tilde))
    return x_tilde / scale[:, None]


def whitened_to_boundary(z, P, rho):
    """Points of B_k from points of the unit sphere: x̄ = √(2ρ_k) C_k⁻ᵀ z, P_k = C_k C_kᵀ.

    Parameters
    ----------
    z : ndarray, shape (M, n)
        Points with zᵀz = 1.
    P : ndarray, shape (n, n)
    rho : float

    Returns
    -------
    ndarray, shape (M, n)
    """
    chol = np.linalg.cholesky(P)
    return math.sqrt(2.0 * rho) * np.linalg.solve(chol.T, np.atleast_2d(z).T).T


def hilbert_table(dims, degrees, seed=0):
    """HF of the sphere S^{n−1}: rank of the evaluation matrix against the closed form.

    Parameters
    ----------
    dims : sequence of int
        Ambient dimensions n.
    degrees : sequence of int
        Degrees m.
    seed : int

    Returns
    -------
    pandas.DataFrame
        Columns n, m, monomials (C(n+m, m)), numeric (rank), closed_form.
    """
    rows = []
    for n in dims:
        for m in degrees:
            rows.append(dict(n=n, m=m, monomials=math.comb(n + m, m),
                             numeric=SphereProduct((n,)).hilbert_function(m, seed=seed),
                             closed_form=sphere_hilbert_function(n, m)))
    return pd.DataFrame(rows)


def evaluation_singular_values(variety, degree, n_points=None, seed=0):
    """Singular values of the evaluation matrix of all monomials of degree ≤ ``degree``.

    The monomials are evaluated (as Hermite products, for conditioning) at random points
    of ``variety``; the number of singular values above round-off is HF_V(degree).

    Parameters
    ----------
    variety : SphereProduct
    degree : int
    n_points : int, optional
        Default twice the number of monomials.
    seed : int

    Returns
    -------
    ndarray, shape (number of monomials,)
        Singular values divided by the largest one, decreasing.
    """
    exponents = monomial_exponents(variety.n_coords, degree)
    points = variety.sample(n_points or 2 * exponents.shape[0], seed)
    singular = np.linalg.svd(evaluate_basis(points, exponents, "hermite"), compute_uv=False)
    return singular / singular[0]


def vanishing_polynomials(variety, degree, names=None, seed=0, rtol=1e-9):
    """Polynomials of degree ≤ ``degree`` that vanish on the variety, as sympy expressions.

    The null space of the monomial evaluation matrix at random points of the variety;
    each basis vector is normalised so that its largest coefficient is 1 and rounded.

    Parameters
    ----------
    variety : SphereProduct
    degree : int
    names : sequence of str, optional
        Coordinate names (default z0, z1, …).
    seed : int
    rtol : float
        Relative threshold on the singular values.

    Returns
    -------
    list of sympy.Expr
    """
    exponents = monomial_exponents(variety.n_coords, degree)
    points = variety.sample(2 * exponents.shape[0], seed)
    _, singular, right = np.linalg.svd(evaluate_basis(points, exponents, "monomial"))
    null = right[np.sum(singular > singular[0] * rtol):]
    symbols = sp.symbols(list(names) if names else [f"z{i}" for i in range(variety.n_coords)])
    monomials = [sp.Mul(*[s**int(e) for s, e in zip(symbols, row)]) for row in exponents]
    columns = np.argsort(-exponents.sum(axis=1), kind="stable")  # pivot on the highest degree first
    reduced, _ = sp.Matrix(np.round(null[:, columns], 12)).rref(iszerofunc=lambda x: abs(x) < 1e-9)
    polys = []
    for row in np.array(reduced.tolist(), dtype=float):
        if np.max(np.abs(row)) < 1e-9:
            continue
        polys.append(sp.nsimplify(sum(sp.Float(round(c, 6)) * monomials[i] for c, i in zip(row, columns)
                                      if abs(c) > 1e-6), rational=True))
    return polys


def gram_bound(values, samples, exponents, solver="CLARABEL"):
    """Smallest β with β − g = bᵀQb, Q ⪰ 0, at the given samples (a sampled Gram SDP).

    Parameters
    ----------
    values : ndarray, shape (M,)
        g at the samples.
    samples : ndarray, shape (M, q)
    exponents : ndarray of int, shape (G, q)
        Monomial basis b.
    solver : str
        A cvxpy solver name.

    Returns
    -------
    beta : float
        NaN when the solver does not return an optimum (infeasible, or no finite β).
    status : str
        The solver status.
    """
    sdp = GramSDP(evaluate_basis(samples, exponents, "monomial"), "upper", solver)
    with warnings.catch_warnings():
        # cvxpy warns on inaccurate solves; the returned status says it.
        warnings.simplefilter("ignore", UserWarning)
        solution = sdp.solve(values)
    return solution.beta, solution.status


def drag_cart_problem(n_knots=41, horizon=4.0, drag=0.5, wind=0.4, initial_deviation=(0.1, 0.1)):
    """A cart with drag quadratic in the airspeed: a stage function that is not affine in w.

    State (q, v) (m, m/s), control u (m/s²), wind w (m/s) with |w| ≤ ``wind``:

    .. math:: \\dot q = v, \\qquad \\dot v = u - c\\,(v - w)^2 .

    The reference is the open-loop rollout of u*(t) = c·0.3² + 0.2 cos(π t / T) from
    (0, 0.3); TVLQR with Q = I, R = 1, Q_f = I. The drag is the polynomial (v − w)², a toy
    valid while the airspeed v − w is positive. Since ∂f/∂w = 2c (v − w) e_2, the critical
    disturbances of Appendix B are w = v = v*_k + v̄ for every x̄ with (P_k x̄)_2 ≠ 0.

    Parameters
    ----------
    n_knots : int
    horizon : float
        T (s).
    drag : float
        c (1/m).
    wind : float
        Bound on |w| (m/s).
    initial_deviation : tuple of 2 floats
        Semi-axes of the initial ellipsoid (m, m/s).

    Returns
    -------
    FunnelProblem
    """
    q, v, u, w = sp.symbols("q v u w")
    system = System.from_sympy([q, v], [u], [v, u - drag * (v - w) ** 2], disturbance=[w], name="cart with drag")
    t = np.linspace(0.0, horizon, int(n_knots))
    u_ref = (drag * 0.3**2 + 0.2 * np.cos(np.pi * t / horizon))[:, None]
    reference = rollout(system, np.array([0.0, 0.3]), t, u_ref)
    P, K = tvlqr(system, reference, np.eye(2), np.eye(1), np.eye(2))
    semi_axes = np.asarray(initial_deviation, dtype=float)
    return FunnelProblem(system, reference, P, K, Ellipsoid(np.diag(2.0 / semi_axes**2)),
                         Ellipsoid(np.array([[2.0 / wind**2]])))


def finite_difference_gradient(function, points, columns, h=1e-6):
    """Central differences of a vectorised function along some coordinates.

    Parameters
    ----------
    function : callable
        Maps points (M, D) to values (M,).
    points : ndarray, shape (M, D)
    columns : sequence of int
        Coordinates to differentiate along.
    h : float

    Returns
    -------
    ndarray, shape (M, len(columns))
    """
    points = np.asarray(points, dtype=float)
    out = np.empty((points.shape[0], len(columns)))
    for j, column in enumerate(columns):
        step = np.zeros(points.shape[1])
        step[column] = h
        out[:, j] = (function(points + step) - function(points - step)) / (2 * h)
    return out


def linear_step_contraction(problem):
    """β_k of the linearised paper stage: λ_max(P_{k+1} + Δt(A_clᵀP_k + P_kA_cl), P_k).

    For the linearised closed loop A_cl = A − B K_k at (x*_k, u*_k), the largest value of
    the stage function on B_k is ρ_k times this generalised eigenvalue; its eigenvector is
    the direction of the slice boundary that decays slowest.

    Parameters
    ----------
    problem : FunnelProblem

    Returns
    -------
    beta : ndarray, shape (N − 1,)
    directions : ndarray, shape (N − 1, n)
        The maximising x̄ directions (normalised so that ½ x̄ᵀ P_k x̄ = 1).
    """
    ref = problem.reference
    A, B, _ = problem.system.jacobians(ref.x, ref.u)
    betas, directions = [], []
    for k in range(problem.n_knots - 1):
        A_cl = A[k] - B[k] @ problem.K[k]
        P_k = problem.P[k]
        dt = ref.t[k + 1] - ref.t[k]
        values, vectors = eigh(problem.P[k + 1] + dt * (A_cl.T @ P_k + P_k @ A_cl), P_k)
        betas.append(values[-1])
        x = vectors[:, -1]
        directions.append(x / math.sqrt(0.5 * x @ P_k @ x))
    return np.array(betas), np.array(directions)
