"""Stage conditions: the function a funnel step must keep below ρ_{k+1}, in whitened coordinates.

For the step k → k+1 with level ρ_k, the points of the slice boundary B_k and of the
disturbance set W are written

.. math:: \\bar x = \\sqrt{2\\rho_k}\\, C_k^{-T} z, \\quad P_k = C_k C_k^T, \\qquad
    w = \\sqrt2\\, C_U^{-T} v, \\quad U = C_U C_U^T,

so that B_k is the unit sphere in z and W the unit ball in v. Two stage conditions are
offered, both divided by ρ_k (the certificate bounds the ratio β_k = ρ_{k+1}/ρ_k):

``"paper"`` (Appendix A, eq. stage_constraint_2)
    ĝ = [½ x̄ᵀ P_{k+1} x̄ + Δt (f_k(x*_k + x̄, w) − f_k(x*_k, 0))ᵀ P_k x̄] / ρ_k, a
    first-order (in Δt) bound on the growth of V along the flow; degree r + 1 for a Taylor
    order r.
``"discrete"``
    ĝ = ½ Φ_k(x̄, w)ᵀ P_{k+1} Φ_k(x̄, w) / ρ_k with Φ_k the deviation after one RK4 step of
    the tracking closed loop (the controller :func:`~edlfunnel.trajectory.simulate_closed_loop`
    runs by default), expanded to order r; degree 2r. It is what a Monte Carlo simulation
    at the knots tests. The boundary suffices when Φ_k(·, w) is a homeomorphism of the slice
    onto its image, true for small steps.
"""

from __future__ import annotations

import math

import numpy as np

from ..polynomials import TruncatedAlgebra

__all__ = ["PaperStage", "DiscreteStage", "build_stages", "STAGES"]

STAGES = ("paper", "discrete")


class _WhitenedStage:
    """Common whitening of one step; subclasses define ``values`` and ``degree``."""

    def __init__(self, problem, k):
        self.n, self.p = problem.system.n, problem.system.p
        self.chol = np.linalg.cholesky(problem.P[k])
        self.chol_inv_t = np.linalg.inv(self.chol).T
        self.P_next = problem.P[k + 1]
        self.dt = problem.t[k + 1] - problem.t[k]
        self.disturbance_whitening = problem.disturbance_set.whitening if self.p else np.zeros((0, 0))

    def physical(self, y, rho):
        """(x̄, w) for whitened points y = (z, v[, s]) of shape (M, ·), at level ρ_k = rho."""
        xbar = math.sqrt(2.0 * rho) * y[:, : self.n] @ self.chol_inv_t.T
        w = y[:, self.n : self.n + self.p] @ self.disturbance_whitening.T
        return xbar, w


class PaperStage(_WhitenedStage):
    """The paper's first-order stage function for one step (see the module docstring).

    Parameters
    ----------
    problem : FunnelProblem
    k : int
        Step k → k+1.
    order : int
        Taylor order r of the closed loop.
    """

    def __init__(self, problem, k, order):
        super().__init__(problem, k)
        system, ref = problem.system, problem.reference
        self.dynamics = system.closed_loop_taylor(ref.x[k], ref.u[k], problem.K[k], order).without_constant()
        self.P_k = problem.P[k]
        self.degree = order + 1

    def values(self, y, rho):
        """ĝ at whitened points y (M, n + p [+ 1]); shape (M,)."""
        xbar, w = self.physical(y, rho)
        growth = np.einsum("mi,mi->m", self.dynamics(np.concatenate([xbar, w], axis=1)), xbar @ self.P_k)
        return (0.5 * np.einsum("mi,ij,mj->m", xbar, self.P_next, xbar) + self.dt * growth) / rho

    def disturbance_gradient(self, y, rho):
        """∂ĝ/∂v and ∂²ĝ/∂v² at whitened points (Appendix B), shapes (M, p) and (M, p, p)."""
        xbar, w = self.physical(y, rho)
        arguments = np.concatenate([xbar, w], axis=1)
        costate = xbar @ self.P_k  # P_k x̄
        L = self.disturbance_whitening
        jac = self.dynamics.jacobian(arguments)[:, :, self.n :] @ L
        hess = np.einsum("ab,mibc,cd->miad", L.T, self.dynamics.hessian(arguments)[:, :, self.n :, self.n :], L)
        scale = self.dt / rho
        return scale * np.einsum("mip,mi->mp", jac, costate), scale * np.einsum("mipq,mi->mpq", hess, costate)


class DiscreteStage(_WhitenedStage):
    """V_{k+1} after one Taylor-expanded RK4 step of the tracking closed loop.

    Parameters
    ----------
    problem : FunnelProblem
    k : int
    order : int
        Truncation order r of the step map Φ_k in (x̄, w).
    """

    def __init__(self, problem, k, order):
        super().__init__(problem, k)
        system, ref = problem.system, problem.reference
        n, p, h = self.n, self.p, self.dt
        u_ref, gain = ref.u[k], problem.K[k]
        jets = TruncatedAlgebra(n + p, order)
        # The reference's own RK4 stages: the tracking law feeds back on them.
        points, slopes = [ref.x[k]], []
        for fraction in (0.5, 0.5, 1.0):
            slopes.append(system.f(points[-1], u_ref))
            points.append(ref.x[k] + fraction * h * slopes[-1])
        slopes.append(system.f(points[-1], u_ref))
        reference_next = ref.x[k] + h / 6 * (slopes[0] + 2 * slopes[1] + 2 * slopes[2] + slopes[3])
        identity = np.stack([jets.variable(i) for i in range(n)])
        disturbance = np.array([jets.variable(n + j) for j in range(p)]).reshape(p, jets.size)
        deviation, increments = identity, []
        for point, fraction in zip(points, (0.5, 0.5, 1.0, None)):
            local = system.closed_loop_taylor(point, u_ref, gain, order).without_constant()
            increments.append(jets.compose(local, np.concatenate([deviation, disturbance])))
            if fraction is not None:
                deviation = identity + fraction * h * increments[-1]
        step = identity + h / 6 * (increments[0] + 2 * increments[1] + 2 * increments[2] + increments[3])
        step[:, 0] += reference_next - ref.x[k + 1]  # a reference not produced by this RK4 step
        self.jets, self.step = jets, step
        self.degree = 2 * order

    def values(self, y, rho):
        """ĝ at whitened points y (M, n + p [+ 1]); shape (M,)."""
        xbar, w = self.physical(y, rho)
        after = self.jets.evaluate(self.step, np.concatenate([xbar, w], axis=1))
        return 0.5 * np.einsum("mi,ij,mj->m", after, self.P_next, after) / rho


def build_stages(problem, stage, order):
    """One stage object per step k = 0 … N − 2."""
    if stage not in STAGES:
        raise ValueError(f"stage must be one of {STAGES}, got {stage!r}")
    if int(order) != order or order < 1:
        raise ValueError(f"order must be an integer >= 1, got {order}")
    kind = PaperStage if stage == "paper" else DiscreteStage
    return [kind(problem, k, int(order)) for k in range(problem.n_knots - 1)]
