"""Linear ellipsoidal funnel: the initial ellipsoid pushed through the closed-loop linearisation.

In the spirit of DIRTREL (Manchester & Kuindersma 2017), the deviation obeys
x̄_{k+1} ≈ Φ_k x̄_k + Γ_k w with

.. math:: \\begin{bmatrix}\\Phi_k & \\Gamma_k\\\\ 0 & I\\end{bmatrix}
    = \\exp\\left(\\Delta t_k \\begin{bmatrix}A_k - B_k K_k & E_k\\\\ 0 & 0\\end{bmatrix}\\right),

the Jacobians taken at (x*_k, u*_k, 0) and w held over the step. An ellipsoid
{x̄ : ½ x̄ᵀ X⁻¹ x̄ ≤ 1} maps to X' = Φ X Φᵀ; the Minkowski sum with the disturbance
ellipsoid Γ W is bounded from outside by the trace-minimal ellipsoid
(1 + 1/c) ΦXΦᵀ + (1 + c) Γ U⁻¹ Γᵀ, c = √(tr ΦXΦᵀ / tr ΓU⁻¹Γᵀ). The level in the funnel
metric is ρ_k = max ½ x̄ᵀ P_k x̄ over the ellipsoid = λ_max(X_k P_k).

This is exact for linear systems without disturbances and a first-order estimate otherwise;
it is neither an inner nor an outer bound of the nonlinear funnel.
"""

from __future__ import annotations

import time

import numpy as np
import pandas as pd
from scipy.linalg import expm

from .result import Funnel

__all__ = ["linear_ellipsoid"]


def linear_ellipsoid(problem):
    """Propagate the initial ellipsoid through the closed-loop linearisation.

    Parameters
    ----------
    problem : FunnelProblem

    Returns
    -------
    Funnel
        ``method="linear_ellipsoid"``, ``certified=False``.
    """
    start = time.perf_counter()
    system, reference = problem.system, problem.reference
    n, p, N = system.n, system.p, problem.n_knots
    A, B, E = system.jacobians(reference.x, reference.u)
    X = np.linalg.inv(problem.initial_set.shape)
    disturbance_shape = np.linalg.inv(problem.disturbance_set.shape) if p else None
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
                c = np.sqrt(np.trace(X) / np.trace(noise))
                X = (1 + 1 / c) * X + (1 + c) * noise
        X = 0.5 * (X + X.T)
        rho[k + 1] = np.max(np.linalg.eigvals(X @ problem.P[k + 1]).real)
    return Funnel(
        t=problem.t, rho=rho, P=problem.P, reference=reference, method="linear_ellipsoid",
        certified=False, diagnostics=pd.DataFrame(index=range(N)),
        timing=dict(total=time.perf_counter() - start),
    )
