"""Linear ellipsoidal funnel: the initial ellipsoid pushed through the closed-loop linearisation.

In the spirit of DIRTREL (Manchester & Kuindersma 2017), the deviation obeys
x̄_{k+1} ≈ Φ_k x̄_k + Γ_k w with

.. math:: \\begin{bmatrix}\\Phi_k & \\Gamma_k\\\\ 0 & I\\end{bmatrix}
    = \\exp\\left(\\Delta t_k \\begin{bmatrix}A_k - B_k K_k & E_k\\\\ 0 & 0\\end{bmatrix}\\right),

the Jacobians taken at (x*_k, u*_k, 0) and w held over the step. An ellipsoid
{x̄ : ½ x̄ᵀ X⁻¹ x̄ ≤ 1} maps to X' = Φ X Φᵀ; the Minkowski sum with the disturbance
ellipsoid Γ W is bounded from outside by (1 + 1/c) ΦXΦᵀ + (1 + c) Γ U⁻¹ Γᵀ, with c > 0
chosen as √(tr ΦXΦᵀP_{k+1} / tr ΓU⁻¹ΓᵀP_{k+1}): the outer ellipsoid whose squared semi-axes
in the metric of P_{k+1}, the one the levels are read in, have the least sum. (The
Euclidean trace weight over-counts the disturbance in the thin directions of P_{k+1}: on the
book's entry funnel it put the estimate above the certified level at 53 of 120 knots.) The
level in the funnel metric is ρ_k = max ½ x̄ᵀ P_k x̄ over the ellipsoid = λ_max(X_k P_k).

This is exact for linear systems without disturbances and a first-order estimate otherwise;
it is neither an inner nor an outer bound of the nonlinear funnel.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.linalg import eigh, expm

from .options import LinearEllipsoidOptions
from .result import Funnel, empty_record, funnel_timing

__all__ = ["linear_ellipsoid", "linear_stage_ratios", "linear_stage_levels"]


def linear_ellipsoid(problem, options=None):
    """Propagate the initial ellipsoid through the closed-loop linearisation.

    Parameters
    ----------
    problem : FunnelProblem
    options : LinearEllipsoidOptions, optional
        The method has no options; accepted for the common interface.

    Returns
    -------
    Funnel
        ``method="linear_ellipsoid"``, ``certified=False``.
    """
    if options is not None and not isinstance(options, LinearEllipsoidOptions):
        raise TypeError(f"options must be a LinearEllipsoidOptions, got {type(options).__name__}")
    start = time.perf_counter()
    system, reference = problem.system, problem.reference
    n, p, N = system.n, system.p, problem.n_knots
    A, B, E = system.jacobians(reference.x, reference.u)
    X = np.linalg.inv(problem.initial_set.matrix)
    disturbance_shape = np.linalg.inv(problem.disturbance_set.matrix) if p else None
    rho = np.empty(N)
    rho[0] = problem.initial_rho()
    for k in range(N - 1):
        generator = np.zeros((n + p, n + p))
        generator[:n, :n] = A[k] - B[k] @ problem.K[k]
        generator[:n, n:] = E[k]
        transition = expm((reference.t[k + 1] - reference.t[k]) * generator)
        phi, gamma = transition[:n, :n], transition[:n, n:]
        X = phi @ X @ phi.T
        if p:
            noise = gamma @ disturbance_shape @ gamma.T
            if np.trace(noise) > 0:
                metric = problem.P[k + 1]
                c = np.sqrt(np.sum(X * metric) / np.sum(noise * metric))
                X = (1 + 1 / c) * X + (1 + c) * noise
        X = 0.5 * (X + X.T)
        rho[k + 1] = np.max(np.linalg.eigvals(X @ problem.P[k + 1]).real)
    records = [dict(empty_record(), status="initial set" if k == 0 else "linearised") for k in range(N)]
    return Funnel(
        t=problem.t, rho=rho, P=problem.P, reference=reference, method="linear_ellipsoid", certified=False,
        guarantee="none", success=True, message="the initial ellipsoid through the closed-loop linearisation "
        "(an estimate, neither an inner nor an outer bound)", records=records,
        options=options or LinearEllipsoidOptions(), timing=funnel_timing(time.perf_counter() - start), problem=problem,
    )


def linear_stage_ratios(problem, stage="discrete"):
    """Per-step level ratios β_k of a stage condition for the linearised closed loop, and the worst directions.

    For the closed loop linearised at the reference, both stage functions are quadratic
    forms on the slice boundary, so their largest value on {½ x̄ᵀ P_k x̄ = ρ_k} is ρ_k times a
    largest generalised eigenvalue:

    * ``"discrete"``: β_k = λ_max(Φ_kᵀ P_{k+1} Φ_k, P_k), Φ_k the linearised RK4 step;
    * ``"paper"``: β_k = λ_max(P_{k+1} + Δt (A_clᵀ P_k + P_k A_cl), P_k), A_cl = A_k − B_k K_k
      (the paper's Appendix A for ẋ = A_cl x̄).

    For a linear system without disturbances these are the exact levels every sampling or
    multiplier SOS solver must reproduce (:func:`linear_stage_levels`).

    Parameters
    ----------
    problem : FunnelProblem
    stage : {"discrete", "paper"}

    Returns
    -------
    beta : ndarray, shape (N − 1,)
    directions : ndarray, shape (N − 1, n)
        The maximising x̄ on the boundary at ρ_k = 1 (½ x̄ᵀ P_k x̄ = 1): the direction of the
        slice that decays slowest.
    """
    from .stage import linear_step_maps

    if stage not in ("discrete", "paper"):
        raise ValueError(f"stage must be 'discrete' or 'paper', got {stage!r}")
    system, ref = problem.system, problem.reference
    n = system.n
    if stage == "discrete":
        maps = linear_step_maps(problem)[:, :, :n]
        forms = [Phi.T @ problem.P[k + 1] @ Phi for k, Phi in enumerate(maps)]
    else:
        A, B, _ = system.jacobians(ref.x, ref.u)
        forms = []
        for k in range(problem.n_knots - 1):
            closed = A[k] - B[k] @ problem.K[k]
            forms.append(problem.P[k + 1] + ref.dt[k] * (closed.T @ problem.P[k] + problem.P[k] @ closed))
    beta, directions = np.empty(len(forms)), np.empty((len(forms), n))
    for k, form in enumerate(forms):
        values, vectors = eigh(form, problem.P[k])
        beta[k] = values[-1]
        x = vectors[:, -1]
        directions[k] = x / np.sqrt(0.5 * x @ problem.P[k] @ x)
    return beta, directions


def linear_stage_levels(problem, stage="discrete"):
    """The levels of the linearised stage condition from the initial set: ρ_1 = λ_max(P_1, M_1), ρ_{k+1} = β_k ρ_k.

    Exact for a linear system without disturbances (:func:`linear_stage_ratios`).

    Parameters
    ----------
    problem : FunnelProblem
    stage : {"discrete", "paper"}, optional
        The stage condition, as in :func:`linear_stage_ratios` (default ``"discrete"``).

    Returns
    -------
    ndarray, shape (N,)
        The (dimensionless) levels ρ_k, starting from ``problem.initial_rho()``.
    """
    beta, _ = linear_stage_ratios(problem, stage)
    return problem.initial_rho() * np.concatenate([[1.0], np.cumprod(beta)])
