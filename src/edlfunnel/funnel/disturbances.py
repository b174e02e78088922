"""Samples of the disturbance varieties: the paper's ∂W ∪ O(x̄), and the lifted ball.

The worst disturbance for a given x̄ maximises the stage function over the ball W. By
Fermat's theorem it lies on the sphere ∂W or at a critical point, in
O(x̄) = {w : ∂ĝ/∂w (x̄, w) = 0} (paper section Disturbances, Appendix B). The paper samples
both sets: ∂W by rescaling (eq. sampling_w_1) and O(x̄) by Newton's method
(eq. sampling_w_2). When ĝ is affine in w, O(x̄) is empty for almost every x̄ and only ∂W
matters; Newton then reports failures, which is the right answer.

The lifted alternative (:class:`~edlfunnel.sampled.varieties.SphereProduct` with a factor
S^p in (v, s)) needs no root finding; it lives in :mod:`edlfunnel.funnel.sampling_sos`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..ellipsoids import sample_unit_sphere

__all__ = ["NewtonReport", "newton_critical_points", "paper_disturbance_samples"]

#: ĝ counts as affine in v when its v-Hessian at every start is below this fraction of the
#: largest gradient entry (or of 1): a round-off level (≈ 500 ε). Measured on 300 whitened
#: points: the ratio is exactly 0 for the Dubins car with wind and for the MSL entry (both
#: affine in w), and 0.04 to 0.46 for the drag cart and the oscillator of
#: tests/test_funnel_robust.py (quadratic and exponential in w), so any threshold between
#: round-off and 1e-3 separates them.
AFFINE_HESSIAN_RTOL = 1e-13

#: Newton roots are de-duplicated on copies rounded to this many decimals. A root found to
#: a gradient norm ``tol`` lies within about ``tol`` / |smallest Hessian eigenvalue| of the
#: true one; with tol = 1e-10 this is below the 1e-8 grid only for eigenvalues above
#: 1e-2. Measured on the oscillator (200 points, 3 starts each), eigenvalues go down to
#: 1e-3 and starts converging to the same root differ by up to 6e-8, so a few duplicates
#: per step (2 to 12 rows of 130-210) survive the rounding; on the drag cart none do.
#: Surviving near-duplicates are extra sample rows, not wrong ones: they do not change the
#: certificate, only the conditioning of its sample matrix.
ROOT_DECIMALS = 8

#: Backtracking reductions (each by ``damping``) of a Newton step before it is taken
#: anyway: 2^-10 ≈ 1e-3 of the full step at the default damping 0.5. The cap bounds the
#: gradient evaluations spent on runs that cannot converge. Measured (7 knots of the
#: oscillator of tests/test_funnel_robust.py, 14 of the drag cart, 600 runs each, at the
#: initial level): at the knots whose runs converge, every vectorised iteration but one
#: takes the full step (that one needed 2 reductions); at the two knots whose runs stall
#: with a gradient norm above ``tol``, every iteration exhausts all 10, and those runs
#: fail whatever the cap.
MAX_BACKTRACKS = 10


@dataclass(frozen=True)
class NewtonReport:
    """What the root finder did.

    Attributes
    ----------
    affine : bool
        ĝ is affine in v (zero Hessian at every start): O(x̄) is empty for almost every x̄,
        and no Newton run is needed.
    starts : int
        Newton runs started.
    converged : int
        Runs that reached ‖∂ĝ/∂v‖ ≤ tol.
    inside : int
        Converged roots inside the ball (the only ones that matter), after de-duplication.
    failed : int
        Runs that hit the iteration limit or a singular Hessian.
    """

    affine: bool
    starts: int
    converged: int
    inside: int
    failed: int


def newton_critical_points(gradient, z, starts, max_iter=50, tol=1e-10, damping=0.5):
    """Damped Newton on ∂ĝ/∂v (z, v) = 0, vectorised over all (z, start) pairs.

    Parameters
    ----------
    gradient : callable
        ``gradient(y)`` with y = (z, v) of shape (M, n + p) returns (∂ĝ/∂v (M, p),
        ∂²ĝ/∂v² (M, p, p)).
    z : ndarray, shape (M, n)
        Fixed state samples.
    starts : ndarray, shape (M, p)
        Initial v.
    max_iter : int
    tol : float
        Convergence threshold on the gradient norm.
    damping : float
        Backtracking factor: a step is halved (times ``damping``) until the gradient norm
        decreases, at most :data:`MAX_BACKTRACKS` (10) times.

    Returns
    -------
    v : ndarray, shape (M, p)
    converged : ndarray of bool, shape (M,)
    """
    v = np.array(starts, dtype=float)
    norm = np.full(v.shape[0], np.inf)
    active = np.ones(v.shape[0], dtype=bool)
    for _ in range(max_iter):
        grad, hess = gradient(np.concatenate([z, v], axis=1))
        norm = np.linalg.norm(grad, axis=1)
        active = norm > tol
        if not active.any():
            break
        # Pseudo-inverse: a singular Hessian (a degenerate critical set) still gives a step.
        step = np.einsum("mij,mj->mi", np.linalg.pinv(hess[active]), grad[active])
        scale = np.ones(step.shape[0])
        idx = np.flatnonzero(active)
        for _ in range(MAX_BACKTRACKS):
            trial = v[idx] - scale[:, None] * step
            trial_norm = np.linalg.norm(gradient(np.concatenate([z[idx], trial], axis=1))[0], axis=1)
            worse = trial_norm >= norm[idx]
            if not worse.any():
                break
            scale[worse] *= damping
        v[idx] = v[idx] - scale[:, None] * step
    grad, _ = gradient(np.concatenate([z, v], axis=1))
    converged = np.all(np.isfinite(v), axis=1) & (np.linalg.norm(grad, axis=1) <= tol)
    return v, converged


def paper_disturbance_samples(stage, rho, count, rng, starts_per_point=3, max_iter=50, tol=1e-10):
    """Samples (z, v) of (B_k × ∂W) ∪ {(z, v) : v ∈ O(z), ‖v‖ ≤ 1}, as in the paper.

    Every state sample z on the sphere gets one v on ∂W (rescaled Gaussian) and the
    distinct critical points inside the ball that Newton finds from ``starts_per_point``
    random starts.

    Parameters
    ----------
    stage : PaperStage
        Provides ``disturbance_gradient``.
    rho : float
        ρ_k.
    count : int
        Number of state samples z (the result has at least ``count`` rows).
    rng : numpy.random.Generator
    starts_per_point : int
        Newton starts in the disturbance ball per state sample.
    max_iter : int
        Newton iterations per start.
    tol : float
        Convergence tolerance of Newton on ‖∂ĝ/∂v‖ (whitened units).

    Returns
    -------
    points : ndarray, shape (M, n + p)
        Coordinates (z, v), in the layout of :class:`~.varieties.FunnelVariety` without slack.
    report : NewtonReport
    """
    n, p = stage.n, stage.p
    z = sample_unit_sphere(count, n, rng)
    boundary = np.concatenate([z, sample_unit_sphere(count, p, rng)], axis=1)
    z_rep = np.repeat(z, starts_per_point, axis=0)
    directions = sample_unit_sphere(z_rep.shape[0], p, rng)
    starts = directions * rng.random((z_rep.shape[0], 1)) ** (1.0 / p)
    gradient = lambda y: stage.disturbance_gradient(y[:, :n], y[:, n:], rho)  # noqa: E731
    grad, hess = gradient(np.concatenate([z_rep, starts], axis=1))
    # A Hessian at round-off level relative to the gradient: ĝ is affine in v.
    if np.max(np.abs(hess)) <= AFFINE_HESSIAN_RTOL * max(1.0, np.max(np.abs(grad))):
        report = NewtonReport(affine=True, starts=0, converged=0, inside=0, failed=0)
        return boundary, report
    v, converged = newton_critical_points(gradient, z_rep, starts, max_iter, tol)
    keep = converged & (np.linalg.norm(np.where(np.isfinite(v), v, np.inf), axis=1) <= 1.0)
    roots = np.concatenate([z_rep[keep], v[keep]], axis=1)
    if roots.size:
        # Several starts may find the same root of the same z; the rounded copy only
        # identifies them (the kept points stay exactly on the variety). See ROOT_DECIMALS
        # for what this misses.
        _, first = np.unique(np.round(roots, ROOT_DECIMALS), axis=0, return_index=True)
        roots = roots[np.sort(first)]
    report = NewtonReport(affine=False, starts=int(z_rep.shape[0]), converged=int(converged.sum()),
                          inside=int(roots.shape[0]), failed=int((~converged).sum()))
    return np.concatenate([boundary, roots], axis=0), report
