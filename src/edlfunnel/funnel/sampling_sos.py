"""The sampling sum-of-squares funnel (paper Algorithm 1), with checked certificates.

For every step k → k+1 the stage constraint of the paper's Appendix A,

.. math::
    \\rho_{k+1} \\ge g_k(\\bar x, w) = \\tfrac12 \\bar x^T P_{k+1} \\bar x
        + \\Delta t\\, [f_k(x_k^* + \\bar x, w) - f_k(x_k^*, 0)]^T P_k \\bar x
    \\quad \\forall \\bar x \\in B_k,\\ w \\in W,

(eq. stage_constraint_2) is certified by a quotient-ring SOS identity imposed on samples
(eq. stage_constraint_final), with f_k the closed loop under K_k replaced by its Taylor
polynomial of order r about (x*_k, 0).

Everything is done in whitened coordinates: P_k = C_k C_kᵀ and x̄ = √(2ρ_k) C_k⁻ᵀ z send
B_k to the unit sphere, and w = √2 C_U⁻ᵀ v sends W to the unit ball, lifted to the
sphere vᵀv + s² = 1. Dividing by ρ_k, the certificate is

.. math:: \\beta_k - \\hat g_k(z, v) = b(z, v, s)^T Q_k\\, b(z, v, s) \\ \\text{on}\\ S^{n-1}\\times S^p,
    \\qquad \\rho_{k+1} = \\beta_k \\rho_k,

so the same samples, the same basis b and the same constraint matrix serve every knot
(:class:`~edlfunnel.funnel.sdp.GramSDP`). The paper's multiplier (x̄ᵀx̄)^d becomes
(zᵀz)^d ≡ 1 on the samples; ``d`` therefore only raises the basis degree.

After each solve the identity is checked on fresh samples never used in the solve. The
residual e = β − ĝ − bᵀQ₊b (Q₊ the PSD part of Q) is a polynomial of degree ≤ 2t on the
variety; its coefficients c in the standard-monomial basis (each bounded by 1 there) are
fitted on the fresh samples, so |e| ≤ ‖c‖₁ on the whole variety, and the reported level
is β + ‖c‖₁. If the fresh-sample residual exceeds the tolerance, the step is re-solved
with more samples; a step that still fails raises :class:`CertificateError` (or is
flagged, with ``on_failure="flag"``), never silently returned as certified.

Limits of the guarantee: the certificate is for the Taylor polynomial of f_k and for the
first-order-in-Δt stage condition of the paper, not for the exact flow. The Monte Carlo
solver and the falsifier measure what that leaves out.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .._checks import as_generator
from ..polynomials import BASIS_FAMILIES, evaluate_basis, monomial_exponents
from .result import CertificateError, Funnel
from .sdp import GramSDP
from .varieties import SphereProduct

__all__ = ["sampling_sos", "SamplingSetup"]

STAGES = ("paper",)
FAILURE_MODES = ("raise", "flag")


@dataclass(frozen=True)
class SamplingSetup:
    """The knot-independent part of the sampled certificate.

    Attributes
    ----------
    variety : SphereProduct
        S^{n−1} (× S^p with disturbances), coordinates (z, v, s).
    degree : int
        Gram basis degree t; the identity has degree 2t.
    hilbert : int
        HF of the variety at degree 2t (numerical rank), the minimum number of samples.
    samples : ndarray, shape (M, n_coords)
        Points where the identity is imposed.
    check_samples : ndarray, shape (M_check, n_coords)
        Fresh points for the a-posteriori check.
    exponents : ndarray, shape (G, n_coords)
        Exponents of the full basis of degree ≤ t.
    reduction : ndarray, shape (G, G_reduced)
        Coordinate-ring reduction: b = basis(y) @ reduction drops directions that vanish on V.
    family : str
        ``"monomial"`` or ``"hermite"``.
    standard_values, standard_pinv : ndarray
        Standard monomials of degree ≤ 2t at the check samples, and their pseudo-inverse,
        to fit and bound residual polynomials.
    """

    variety: SphereProduct
    degree: int
    hilbert: int
    samples: np.ndarray
    check_samples: np.ndarray
    exponents: np.ndarray
    reduction: np.ndarray
    family: str
    standard_values: np.ndarray
    standard_pinv: np.ndarray

    def basis(self, points):
        """Reduced Gram basis at points, shape (M, G_reduced)."""
        return evaluate_basis(points, self.exponents, self.family) @ self.reduction

    @classmethod
    def build(cls, n, p, degree, family, n_samples, rng, hilbert=None):
        """Sample the variety and reduce the basis (see :func:`sampling_sos` for the options).

        ``n_samples`` is an absolute count when it is an int, and a multiple of the Hilbert
        function value HF when it is a float.
        """
        variety = SphereProduct((n,) + ((p + 1,) if p else ()))
        if hilbert is None:
            hilbert = variety.hilbert_function(2 * degree, seed=rng)
        if isinstance(n_samples, float):
            n_samples = math.ceil(n_samples * hilbert)
        if n_samples < 1:
            raise ValueError(f"n_samples must be positive, got {n_samples}")
        exponents = monomial_exponents(variety.n_coords, degree)
        # Basis directions that vanish on V (e.g. z'z - 1) are found on generic points.
        generic = evaluate_basis(variety.sample(3 * exponents.shape[0], rng), exponents, family)
        _, singular, right = np.linalg.svd(generic, full_matrices=False)
        reduction = right[singular > singular[0] * 1e-9].T
        samples = variety.sample(n_samples, rng)
        check = variety.sample(max(2 * hilbert, 50), rng)
        standard = evaluate_basis(check, variety.standard_exponents(2 * degree), "monomial")
        return cls(variety, degree, hilbert, samples, check, exponents, reduction, family,
                   standard, np.linalg.pinv(standard))


def _whitening(P):
    """Lower Cholesky factor C with P = C Cᵀ."""
    return np.linalg.cholesky(P)


class _Stage:
    """ĝ_k = g_k / ρ_k in whitened coordinates, evaluated on many samples at once."""

    def __init__(self, problem, k, rho_k, closed_loop, disturbance_whitening):
        n, p = problem.system.n, problem.system.p
        chol = _whitening(problem.P[k])
        chol_inv = np.linalg.inv(chol)
        self.quadratic = chol_inv @ problem.P[k + 1] @ chol_inv.T
        self.chol = chol
        transform = np.zeros((n + p, n + p))
        transform[:n, :n] = math.sqrt(2.0 * rho_k) * chol_inv.T
        if p:
            transform[n:, n:] = disturbance_whitening
        self.dynamics = closed_loop.without_constant().substitute(transform)
        self.scale = (problem.t[k + 1] - problem.t[k]) * math.sqrt(2.0 / rho_k)
        self.n, self.p = n, p

    def __call__(self, y):
        z = y[:, : self.n]
        arguments = y[:, : self.n + self.p]  # (z, v); the slack s does not enter g
        quadratic = np.einsum("mi,ij,mj->m", z, self.quadratic, z)
        return quadratic + self.scale * np.einsum("mi,mi->m", self.dynamics(arguments), z @ self.chol.T)


def _residual_bound(setup, beta, gram, stage):
    """Max fresh-sample residual and the rigorous bound ‖c‖₁ of the residual on the variety."""
    eigval, eigvec = np.linalg.eigh(gram)
    gram_psd = (eigvec * np.clip(eigval, 0.0, None)) @ eigvec.T
    basis = setup.basis(setup.check_samples)
    residual = beta - stage(setup.check_samples) - np.einsum("mi,ij,mj->m", basis, gram_psd, basis)
    coefficients = setup.standard_pinv @ residual
    fit_error = np.max(np.abs(setup.standard_values @ coefficients - residual))
    return float(np.max(np.abs(residual))), float(np.sum(np.abs(coefficients)) + fit_error)


def sampling_sos(
    problem,
    *,
    order=3,
    d=0,
    basis="hermite",
    n_samples=None,
    sample_factor=1.5,
    seed=0,
    stage="paper",
    solver="CLARABEL",
    solver_options=None,
    tol=1e-6,
    max_rounds=2,
    on_failure="raise",
):
    """Forward sampling-SOS funnel (paper Algorithm 1).

    Parameters
    ----------
    problem : FunnelProblem
    order : int
        Taylor order r of the closed-loop dynamics; g_k has degree r + 1.
    d : int
        Exponent of the paper's multiplier (x̄ᵀx̄)^d; raises the Gram basis degree to
        ⌈(r + 1)/2⌉ + d (the multiplier itself is ≡ 1 on the whitened samples).
    basis : {"hermite", "monomial"}
        Polynomial family of the Gram basis ñ (same span, different conditioning).
    n_samples : int, optional
        Samples of the variety per step; default ⌈sample_factor · HF⌉ with HF the Hilbert
        function value (the minimum for an equivalent certificate).
    sample_factor : float
        Safety factor on HF for the default sample count.
    seed : int or numpy.random.Generator
        Seed of every random choice (samples, check points).
    stage : {"paper"}
        The stage constraint; ``"paper"`` is Appendix A (first order in Δt).
    solver : str
        cvxpy solver (default Clarabel).
    solver_options : dict, optional
    tol : float
        Largest accepted fresh-sample residual, relative to max(1, β).
    max_rounds : int
        Re-solves with twice the samples when the check fails.
    on_failure : {"raise", "flag"}
        What a step that never passes its check does: raise :class:`CertificateError`,
        or continue with the (uncertified, best-effort) level and return a funnel with
        ``certified=False`` and the failing knots marked in ``diagnostics``.

    Returns
    -------
    Funnel
        ``method="sampling_sos"``; ``diagnostics`` has one row per knot with columns
        samples, independent_rows, gram_size, beta, residual_max, residual_bound,
        status, solve_time, rounds, certified.

    Raises
    ------
    CertificateError
        If a step's SDP fails or its certificate does not check out (``on_failure="raise"``).
    ValueError
        On invalid options.
    """
    if basis not in BASIS_FAMILIES:
        raise ValueError(f"basis must be one of {BASIS_FAMILIES}, got {basis!r}")
    if stage not in STAGES:
        raise ValueError(f"stage must be one of {STAGES}, got {stage!r}")
    if on_failure not in FAILURE_MODES:
        raise ValueError(f"on_failure must be one of {FAILURE_MODES}, got {on_failure!r}")
    if int(order) != order or order < 1:
        raise ValueError(f"order must be an integer >= 1, got {order}")
    if int(d) != d or d < 0:
        raise ValueError(f"d must be a non-negative integer, got {d}")
    start = time.perf_counter()
    rng = as_generator(seed)
    system, N = problem.system, problem.n_knots
    degree = math.ceil((order + 1) / 2) + int(d)

    requested = float(sample_factor) if n_samples is None else int(n_samples)
    setup = SamplingSetup.build(system.n, system.p, degree, basis, requested, rng)
    count = setup.samples.shape[0]
    sdp = GramSDP(setup.basis(setup.samples), "upper", solver, solver_options)
    setup_time = time.perf_counter() - start

    taylor_start = time.perf_counter()
    closed_loops = [
        system.closed_loop_taylor(problem.reference.x[k], problem.reference.u[k], problem.K[k], order)
        for k in range(N - 1)
    ]
    taylor_time = time.perf_counter() - taylor_start
    disturbance_whitening = problem.disturbance_set.whitening if system.p else None

    rho = np.empty(N)
    rho[0] = problem.initial_rho()
    rows = [dict(samples=0, independent_rows=0, gram_size=0, beta=np.nan, residual_max=0.0,
                 residual_bound=0.0, status="initial", solve_time=0.0, rounds=0, certified=True)]
    solver_time = 0.0
    for k in range(N - 1):
        stage_k = _Stage(problem, k, rho[k], closed_loops[k], disturbance_whitening)
        step_setup, step_sdp, rounds = setup, sdp, 0
        while True:
            solution = step_sdp.solve(stage_k(step_setup.samples))
            solver_time += solution.solve_time
            if np.isfinite(solution.beta):
                residual_max, bound = _residual_bound(step_setup, solution.beta, solution.gram, stage_k)
                ok = residual_max <= tol * max(1.0, abs(solution.beta))
            else:
                residual_max, bound, ok = np.inf, np.inf, False
            if ok or rounds >= max_rounds:
                break
            rounds += 1
            step_setup = SamplingSetup.build(
                system.n, system.p, degree, basis, 2 * step_setup.samples.shape[0], rng, setup.hilbert
            )
            step_sdp = GramSDP(step_setup.basis(step_setup.samples), "upper", solver, solver_options)
        if not ok:
            message = (
                f"step {k} -> {k + 1}: certificate not verified (status {solution.status}, "
                f"fresh-sample residual {residual_max:.3g} > tol {tol:g}, "
                f"{step_setup.samples.shape[0]} samples, HF = {setup.hilbert})"
            )
            if on_failure == "raise" or not np.isfinite(solution.beta):
                raise CertificateError(message, knot=k)
        beta = solution.beta + (bound if ok else 0.0)
        if not beta > 0:
            raise CertificateError(f"step {k} -> {k + 1}: non-positive level beta = {beta:.3g}", knot=k)
        rho[k + 1] = beta * rho[k]
        rows.append(dict(samples=step_setup.samples.shape[0], independent_rows=step_sdp.rank,
                         gram_size=step_sdp.gram_size, beta=solution.beta, residual_max=residual_max,
                         residual_bound=bound, status=solution.status, solve_time=solution.solve_time,
                         rounds=rounds, certified=bool(ok)))
    diagnostics = pd.DataFrame(rows)
    total = time.perf_counter() - start
    options = dict(order=order, d=d, basis=basis, n_samples=count, hilbert=setup.hilbert,
                   gram_degree=degree, seed=seed if not isinstance(seed, np.random.Generator) else "generator",
                   stage=stage, solver=solver, tol=tol, max_rounds=max_rounds, direction="forward",
                   disturbance_sampling="lifted" if system.p else None)
    return Funnel(
        t=problem.t, rho=rho, P=problem.P, reference=problem.reference, method="sampling_sos",
        certified=bool(diagnostics["certified"].all()), diagnostics=diagnostics, options=options,
        timing=dict(total=total, setup=setup_time, taylor=taylor_time, solver=solver_time),
    )
