"""A primal–dual interior-point method for sampled Gram SDPs with rank-one constraints.

The sampled certificate of one knot is

.. math::
    \\min_{\\beta,\\, X \\succeq 0}\\ \\beta \\quad\\text{s.t.}\\quad
    \\beta - b_i^T X b_i = g_i, \\qquad i = 1, \\dots, m,

whose constraint matrices b_i b_iᵀ have rank one, with the dual

.. math::
    \\max_y\\ g^T y \\quad\\text{s.t.}\\quad \\mathbf 1^T y = 1, \\quad
    Z(y) = \\textstyle\\sum_i y_i\\, b_i b_i^T \\succeq 0 .

A generic conic solver sees m dense rows of length G² and factors a KKT system of that
size at every iteration (seconds per knot for G = 55, m = 606). Here the Newton system of
the HKM direction collapses to an m × m system with the Schur matrix

.. math:: H = \\sum_b (B_b X_b B_b^T) \\circ (B_b Z_b^{-1} B_b^T),

(∘ the entrywise product, B_b the m × G_b matrix of block b of the basis at the samples,
X = diag(X_b) block diagonal, as a symmetry of the problem allows), bordered by the free
variable β, so an iteration costs O(m² Σ G_b + m³/3) flops. The dual stays exactly feasible
(Z = Bᵀ diag(y) B, 1ᵀy = 1, from the uniform y); X, β converge to primal feasibility.
Mehrotra's predictor–corrector chooses the centring; both solves reuse one Cholesky
factor of H. The rows must be independent (select them with :func:`~.sdp.independent_rows`).
"""

from __future__ import annotations

import time

import numpy as np
from dataclasses import dataclass

from scipy.linalg import cho_factor, cho_solve, solve_triangular
from scipy.linalg.blas import dsyrk as _syrk

from .._threads import single_blas_thread
from .sdp import GramSolution, independent_rows

__all__ = ["RankOneSDP", "MaxDetSDP", "ShapeSolution"]

#: A solve that stops short of ``tol`` (stalled, iteration limit, lost definiteness) still
#: hands back its best iterate when that iterate's error is within this factor of ``tol``;
#: the certificate's a-posteriori check on fresh samples then decides. The factor only
#: screens out iterates nowhere near the optimum: measured with tol = 1e-7, the Dubins,
#: drag-cart, chain, random-linear and entry funnels never stop short, and the
#: badly conditioned union of boundary samples and Newton roots (the oscillator of
#: tests/test_funnel_robust.py, stage="paper", disturbance_sampling="paper") stops 1.1 to
#: 12 times ``tol`` away, far inside 1e3 · tol.
STALLED_ACCEPT_FACTOR = 1e3


def _factors(M):
    """(L, L⁻¹) for M = L Lᵀ ≻ 0, or None when M has lost definiteness to round-off."""
    try:
        factor = np.linalg.cholesky(M)
    except np.linalg.LinAlgError:
        return None
    # LAPACK hands back NaN factors for NaN input instead of failing.
    return (factor, np.linalg.inv(factor)) if np.all(np.isfinite(factor)) else None


def _outer(W):
    """The lower triangle of W Wᵀ (the upper one zero), by one symmetric rank-k update (BLAS syrk).

    The Schur complements are only ever factored by Cholesky, which reads one triangle:
    half the flops of a general product, and none of numpy's copy of the other half.
    """
    return _syrk(1.0, W, lower=1, trans=0)


def _max_step(factors, dM):
    """Largest α ≤ 1 with M + α dM ⪰ 0, given :func:`_factors` of M (0 when M is not definite)."""
    if factors is None:
        return 0.0
    inverse = factors[1]
    try:
        smallest = np.linalg.eigvalsh(inverse @ dM @ inverse.T)[0]
    except np.linalg.LinAlgError:  # a non-finite direction
        return 0.0
    if not np.isfinite(smallest):
        return 0.0
    return 1.0 if smallest >= 0 else min(1.0, -1.0 / smallest)


def _sym(M):
    return 0.5 * (M + M.T)


class _SampledGramProgram:
    """The basis blocks of a sampled Gram SDP at its imposed samples, and the solver's tolerances.

    What :class:`RankOneSDP` and :class:`MaxDetSDP` both set up: the arguments checked,
    the rows chosen and every block restricted to them.

    Parameters
    ----------
    blocks : ndarray or sequence of ndarray, shape (M, G_b)
        The basis blocks at M samples (one array is one block).
    rows : ndarray of int or None
        The samples to impose; None for :func:`~.sdp.independent_rows` of the blocks.
    tol : float
        Positive and finite.
    max_iter : int
        At least 1.

    Attributes
    ----------
    rows : ndarray of int, shape (m,)
    blocks : list of ndarray, shape (m, G_b)
        The blocks at the imposed rows.
    rank : int
        m.
    n_samples : int
        M.
    sizes : list of int
        G_b.
    gram_size : int
        Σ_b G_b.
    tol : float
    max_iter : int
    """

    def __init__(self, blocks, rows, tol, max_iter):
        if isinstance(blocks, np.ndarray):
            blocks = [blocks]
        if not (np.isfinite(tol) and tol > 0):
            raise ValueError(f"tol must be positive and finite, got {tol}")
        if int(max_iter) != max_iter or max_iter < 1:
            raise ValueError(f"max_iter must be an integer >= 1, got {max_iter}")
        blocks = [np.asarray(b, dtype=float) for b in blocks]
        self.rows = independent_rows(blocks) if rows is None else np.asarray(rows, dtype=int)
        self.blocks = [b[self.rows] for b in blocks]
        self.rank = self.rows.size
        self.n_samples = blocks[0].shape[0]
        self.sizes = [b.shape[1] for b in self.blocks]
        self.gram_size = sum(self.sizes)
        self.tol, self.max_iter = float(tol), int(max_iter)


class RankOneSDP(_SampledGramProgram):
    """Solve the sampled Gram SDP above for many right-hand sides g.

    Parameters
    ----------
    blocks : sequence of ndarray, shape (M, G_b)
        The basis blocks at M samples; the Gram matrix is block diagonal with one block
        per entry.
    rows : ndarray of int, optional
        The samples whose rows are used, independent ones (default
        :func:`independent_rows` of the blocks).
    tol : float
        Stop when the primal residual and the relative duality gap are below it. The
        certified level is rounded up afterwards, so this sets speed, not soundness.
    max_iter : int
        At least 1.

    Notes
    -----
    Every solve runs with the BLAS thread pool capped at one thread (threadpoolctl): the
    products and Cholesky factors here are a few hundred wide, where extra BLAS threads
    only contend (measured on a 2-core machine: the entry funnel 21x slower with
    OpenBLAS's default threads than with one).
    """

    def __init__(self, blocks, rows=None, tol=1e-7, max_iter=60):
        super().__init__(blocks, rows, tol, max_iter)
        self.iterations = 0

    def solve(self, g_values, start=None):
        """Minimise β for ĝ at all M samples, shape (M,).

        Parameters
        ----------
        g_values : ndarray, shape (M,)
        start : GramSolution, optional
            A solution of this program for a nearby ĝ (the previous knot's): its final
            iterate, moved :data:`WARM_START_BLEND` of the way towards the centre, starts
            this solve (the method starts from infeasible points anyway). Ignored when
            it does not fit.

        Returns
        -------
        GramSolution
            With the Gram blocks and the final iterate; NaN β and an empty tuple when the
            method failed.
        """
        with single_blas_thread():
            return self._solve(np.asarray(g_values, dtype=float)[self.rows], start)

    def _solve(self, g, start_from=None):
        start = time.perf_counter()
        blocks, m = self.blocks, self.rank
        scale = max(1.0, np.max(np.abs(g)))
        g = g / scale
        y = np.full(m, 1.0 / m)
        X = [np.eye(size) for size in self.sizes]
        beta = float(np.max(g)) + 1.0
        point = getattr(start_from, "point", None)
        if point is not None and point[1].shape == (m,) and [Xb.shape[0] for Xb in point[0]] == self.sizes:
            theta = WARM_START_BLEND
            X = [(1 - theta) * Xb + theta * np.trace(Xb) / Xb.shape[0] * np.eye(Xb.shape[0]) for Xb in point[0]]
            y = (1 - theta) * point[1] + theta * point[1].sum() / m
            beta = max(point[2], float(np.max(g)) - 1.0)
        ones = np.ones(m)
        total_size = self.gram_size
        status, best = "max_iterations", None
        for iteration in range(self.max_iter):
            Z = [B.T @ (y[:, None] * B) for B in blocks]
            # One Cholesky factor of every block per iteration serves Z⁻¹, the Schur
            # complement and both step lengths.
            Z_factors = [_factors(Zb) for Zb in Z]
            if any(f is None for f in Z_factors):
                status = "numerical_error"
                break
            Z_inv = [inverse.T @ inverse for _, inverse in Z_factors]
            X_factors = [_factors(Xb) for Xb in X]
            BX = [B @ Xb for B, Xb in zip(blocks, X)]
            x_diag = sum(np.einsum("ij,ij->i", BXb, B) for BXb, B in zip(BX, blocks))
            primal = beta - x_diag - g  # residual of the equalities
            gap = sum(np.sum(Xb * Zb) for Xb, Zb in zip(X, Z))
            mu = gap / total_size
            error = max(np.linalg.norm(primal, np.inf), gap / (1.0 + abs(beta)))
            if not np.isfinite(error) or not np.isfinite(gap):  # max() would drop a NaN gap
                status = "numerical_error"
                break
            if best is None or error < best[0]:
                best = (error, beta, [Xb.copy() for Xb in X])
            if error <= self.tol:
                status = "optimal"
                break
            # B Z⁻¹ Bᵀ = (B L_Z⁻ᵀ)(B L_Z⁻ᵀ)ᵀ and B X Bᵀ = (B L_X)(B L_X)ᵀ.
            # Lower triangles only (see _outer): H is factored from its lower triangle.
            S = [_outer(B @ inverse.T) for B, (_, inverse) in zip(blocks, Z_factors)]
            H = sum((np.tril(BXb @ B.T) if f is None else _outer(B @ f[0])) * Sb
                    for BXb, B, f, Sb in zip(BX, blocks, X_factors, S))
            try:
                H_chol = cho_factor(H, lower=True, check_finite=False)
            except np.linalg.LinAlgError:
                # H loses definiteness only near the optimum, where X and Z become singular;
                # a tiny diagonal shift keeps the direction (and the check after the solve
                # decides whether the result is good enough).
                try:
                    H_chol = cho_factor(H + 1e-12 * np.trace(H) / m * np.eye(m), lower=True, check_finite=False)
                except np.linalg.LinAlgError:
                    status = "numerical_error"
                    break
            H_inv_ones = cho_solve(H_chol, ones, check_finite=False)
            s_diag = sum(np.diag(Sb) for Sb in S)

            def direction(target_mu, correction):
                # Rows b_i' dX b_i of the HKM direction with centring target_mu, bordered by beta.
                H_inv_h = cho_solve(H_chol, -primal + target_mu * s_diag - x_diag - correction, check_finite=False)
                d_beta = (ones @ H_inv_h) / (ones @ H_inv_ones)
                d_y = H_inv_h - d_beta * H_inv_ones
                d_Z = [B.T @ (d_y[:, None] * B) for B in blocks]
                d_X = [target_mu * Zi - Xb - _sym(Xb @ dZb @ Zi) for Xb, dZb, Zi in zip(X, d_Z, Z_inv)]
                return d_beta, d_y, d_Z, d_X

            def steps(d_X, d_Z):
                return (min(_max_step(f, dXb) for f, dXb in zip(X_factors, d_X)),
                        min(_max_step(f, dZb) for f, dZb in zip(Z_factors, d_Z)))

            # Predictor (affine scaling), then Mehrotra's centring and second-order correction.
            _, _, dZ_a, dX_a = direction(0.0, 0.0)
            a_p, a_d = steps(dX_a, dZ_a)
            mu_affine = sum(np.sum((Xb + a_p * dXb) * (Zb + a_d * dZb))
                            for Xb, dXb, Zb, dZb in zip(X, dX_a, Z, dZ_a)) / total_size
            sigma = min(1.0, (mu_affine / mu) ** 3)
            second = [_sym(dXb @ dZb @ Zi) for dXb, dZb, Zi in zip(dX_a, dZ_a, Z_inv)]
            correction = sum(np.sum((B @ sb) * B, axis=1) for B, sb in zip(blocks, second))
            d_beta, d_y, d_Z, d_X = direction(sigma * mu, correction)
            d_X = [dXb - sb for dXb, sb in zip(d_X, second)]
            a_p, a_d = steps(d_X, d_Z)
            if a_p == 0.0 and a_d == 0.0:
                status = "stalled"
                break
            a_p, a_d = min(1.0, 0.95 * a_p), min(1.0, 0.95 * a_d)
            X = [_sym(Xb + a_p * dXb) for Xb, dXb in zip(X, d_X)]
            beta = beta + a_p * d_beta
            y = y + a_d * d_y
        self.iterations = iteration + 1
        elapsed = time.perf_counter() - start
        if status != "optimal" and best is not None and best[0] <= STALLED_ACCEPT_FACTOR * self.tol:
            # Stalled close to the optimum: hand back the best iterate; the a-posteriori
            # check of the certificate decides whether it is good enough.
            status, (_, beta, X) = "optimal_inaccurate", best
        if status not in ("optimal", "optimal_inaccurate"):
            return GramSolution(np.nan, (), status, elapsed)
        return GramSolution(float(beta * scale), tuple(Xb * scale for Xb in X), status, elapsed,
                            ([Xb.copy() for Xb in X], y.copy(), beta))


#: A warm-started fixed-shape solve starts from the previous knot's final iterate moved this
#: far towards the centre (X towards a multiple of I, y towards its mean). Measured on the
#: book's entry funnel (first 40 knots): 9.5–10.4 iterations per SDP for blends 0.05–0.5
#: against 12.5 from the cold start, levels within the solver's tolerance (1e-7).
WARM_START_BLEND = 0.1

#: A warm-started max-det solve restarts from the previous dual point, blended this much
#: with the uniform one and re-centred at this barrier parameter. Measured on the Dubins
#: funnel (order 4, 60 steps): 30 Newton steps per step against 48 from a cold start.
WARM_MU = 1e-3
WARM_BLEND = 0.1

#: How much the barrier parameter drops at every centre. With the tangent predictor and
#: the looser intermediate centring below, measured on the first 30 max-det steps of the
#: MSL-size entry funnel (±5 % density): 27 Newton steps per warm-started solve against
#: 35 with a factor 20, no predictor and a 1e-2 centring, and the same levels to 1e-12.
MU_FACTOR = 50.0

#: Newton decrement below which an intermediate centre counts as reached (the final centre
#: is reached at 1e-6).
CENTRING_DECREMENT = 0.1

#: Sufficient-decrease fraction of the backtracking line search (Boyd & Vandenberghe §9.2).
ARMIJO = 0.01


@dataclass(frozen=True)
class ShapeSolution:
    """One max-det solve: the shape, the Gram blocks, status, time (s), Newton steps, and the dual point.

    ``dual`` and ``mu`` warm-start the next solve (:meth:`MaxDetSDP.solve`).
    """

    shape: np.ndarray
    gram: tuple
    status: str
    solve_time: float
    iterations: int
    dual: np.ndarray = None
    mu: float = None


class MaxDetSDP(_SampledGramProgram):
    r"""Solve the shape-optimised Gram SDP: the largest log det of a shape whose level-1 set holds the samples.

    .. math::
        \max_{X \succ 0,\ Q_b \succeq 0}\ \log\det X \quad\text{s.t.}\quad
        \langle G_i, X\rangle + \textstyle\sum_b b_{b,i}^T Q_b\, b_{b,i} = 1, \quad i = 1, \dots, m,

    with symmetric G_i (n × n) that change from step to step and the rank-one Gram rows of
    a fixed sample set. It is the step of a shape-optimised funnel (Magnani, Lall & Boyd
    2005 bound the image of a set by minimum-volume ellipsoids in the same way): the next
    slice's shape X, and Q certifying 1 − ⟨G(y), X⟩ ≥ 0 on the variety.

    Method: the dual is the smooth convex problem in y ∈ R^m

    .. math::
        \min_y\ \mathbf 1^T y - \log\det \textstyle\sum_i y_i G_i - n
        \quad\text{s.t.}\quad Z_b(y) = \textstyle\sum_i y_i\, b_{b,i} b_{b,i}^T \succeq 0,

    whose log det term is the shape block's own barrier. Its barrier problem (adding
    −μ Σ_b log det Z_b) is unconstrained, and 1/μ times it is self-concordant: damped Newton
    steps (Nesterov & Nemirovski; Boyd & Vandenberghe 2004, §9.6), with μ divided by :data:`MU_FACTOR`
    at every centre until μ Σ_b G_b, the duality gap, is below ``tol``. The primal
    point is the one of the last Newton step d, X = G⁻¹ − G⁻¹ (Σ d_i G_i) G⁻¹ and
    Q_b = μ (Z_b⁻¹ − Z_b⁻¹ Z_b(d) Z_b⁻¹) with G = Σ y_i G_i: the Newton equations are
    exactly its equalities, so it is feasible to round-off even where y is not quite
    centred (at a centre it is G⁻¹, μ Z_b⁻¹). The Newton matrix is the m × m

    .. math:: \big[\operatorname{tr}(G^{-1} G_i G^{-1} G_j)\big]_{ij}
        + \mu \textstyle\sum_b (B_b Z_b^{-1} B_b^T) \circ (B_b Z_b^{-1} B_b^T),

    as cheap as the fixed-shape method's (:class:`RankOneSDP`), n ≤ 10 in the first term.
    Because the dual has no equality constraints, the previous step's y (consecutive steps
    are nearly alike) is a good start at the final μ: a funnel needs a few Newton steps
    per knot instead of a full barrier path.

    Parameters
    ----------
    blocks : sequence of ndarray, shape (M, G_b)
        The basis blocks at M samples.
    rows : ndarray of int, optional
        The independent samples to impose (default :func:`~.sdp.independent_rows`: the
        identity has degree ≤ 2t on both sides, so these make it hold on the variety).
    tol : float
        Target duality gap, i.e. of log det X (the certificate is checked and rounded
        afterwards, so this sets the optimality, not soundness: 1e-5 is a volume within
        1e-5 of the smallest).
    max_iter : int
        Newton steps in all.
    """

    def __init__(self, blocks, rows=None, tol=1e-5, max_iter=200):
        super().__init__(blocks, rows, tol, max_iter)

    def solve(self, forms, start=None):
        """Maximise log det X for the forms G_i at all M samples, shape (M, n, n).

        Parameters
        ----------
        forms : ndarray, shape (M, n, n)
            Symmetric matrices with ⟨G_i, X⟩ the (truncated) form ½ u(y_i)ᵀ X u(y_i).
        start : ShapeSolution, optional
            A previous solution of the same sample set, whose dual point warm-starts this
            one (used when it lies in this problem's domain).

        Returns
        -------
        ShapeSolution
            ``status`` "optimal" (or "optimal_inaccurate" near it), else the shape is NaN.
        """
        with single_blas_thread():
            return self._solve(np.asarray(forms, dtype=float)[self.rows], start)

    def _barrier(self, G, y, mu):
        """Objective, and the factors needed for derivatives, at y (None outside the domain)."""
        try:
            shape_chol = np.linalg.cholesky(np.tensordot(y, G, axes=1))
            gram_chols = [np.linalg.cholesky(B.T @ (y[:, None] * B)) for B in self.blocks]
        except np.linalg.LinAlgError:
            return None
        logdet = 2.0 * np.sum(np.log(np.diag(shape_chol)))
        barrier = sum(2.0 * np.sum(np.log(np.diag(L))) for L in gram_chols)
        return float(np.sum(y) - logdet - mu * barrier), shape_chol, gram_chols

    def _solve(self, G, start):
        begin = time.perf_counter()
        m, n = self.rank, G.shape[1]
        G = 0.5 * (G + G.transpose(0, 2, 1))
        flat = G.reshape(m, n * n)
        final_mu = self.tol / self.gram_size
        y, mu = np.full(m, 1.0 / m), 1.0
        if start is not None and start.dual is not None and start.dual.shape == (m,):
            # The previous dual point, moved a little towards the uniform start (the domain
            # is convex) and re-centred from a moderate mu: the previous point lies near the
            # boundary, where Newton steps for another problem are cut short.
            warm = (1.0 - WARM_BLEND) * start.dual + WARM_BLEND * y
            if self._barrier(G, warm, WARM_MU) is not None:
                y, mu = warm, WARM_MU
        state = self._barrier(G, y, mu)
        if state is None:
            return ShapeSolution(np.full((n, n), np.nan), (), "infeasible_start", time.perf_counter() - begin, 0)
        status, iteration = "max_iterations", 0
        while iteration < self.max_iter:
            iteration += 1
            _, shape_chol, gram_chols = state
            shape_inv = cho_solve((shape_chol, True), np.eye(n))
            chol_inv = solve_triangular(shape_chol, np.eye(n), lower=True)
            W = (chol_inv @ G @ chol_inv.T).reshape(m, n * n)  # L⁻¹ G_i L⁻ᵀ
            halves = [solve_triangular(L, B.T, lower=True) for B, L in zip(self.blocks, gram_chols)]  # L⁻¹Bᵀ
            gram_parts = [half.T @ half for half in halves]  # B Z⁻¹ Bᵀ
            barrier_gradient = sum(np.diag(part) for part in gram_parts)
            gradient = 1.0 - flat @ shape_inv.ravel() - mu * barrier_gradient
            hessian = W @ W.T + mu * sum(part * part for part in gram_parts)
            try:
                factor = cho_factor(hessian)
                step = -cho_solve(factor, gradient)
            except np.linalg.LinAlgError:
                status = "numerical_error"
                break
            # The decrement of the self-concordant (1ᵀy − log det G)/μ − Σ log det Z_b, of
            # which the barrier objective is μ times (μ log det is not self-concordant for
            # μ < 1, so its own decrement would misjudge the full-step region).
            decrement = float(-gradient @ step) / mu
            last = (shape_inv, halves, gram_chols, step, mu)
            final = mu <= final_mu * (1 + 1e-12)
            if decrement < (1e-6 if final else CENTRING_DECREMENT):  # centred enough for this mu
                if final:
                    status = "optimal"
                    break
                # Predictor: follow the central path's tangent to the next mu. Differentiating
                # the centre's condition 1 − ∇log det G(y) − μ ∇Σ log det Z_b(y) = 0 gives
                # dy/dμ = H⁻¹ ∇Σ log det Z_b, with H the Hessian just factored; the corrector
                # (the Newton steps below) then needs a step or two instead of a handful.
                new_mu = max(mu / MU_FACTOR, final_mu)
                tangent = cho_solve(factor, barrier_gradient) * (new_mu - mu)
                mu = new_mu
                predicted, t = None, 1.0
                while predicted is None and t > 1e-3:
                    predicted = self._barrier(G, y + t * tangent, mu)
                    if predicted is None:
                        t *= 0.5
                if predicted is not None:
                    y, state = y + t * tangent, predicted
                else:
                    state = self._barrier(G, y, mu)
                continue
            # Backtracking (Armijo) from the full Newton step, which keeps the domain and
            # converges quadratically near the centre.
            value, t = state[0], 1.0
            trial = self._barrier(G, y + step, mu)
            while (trial is None or trial[0] > value - ARMIJO * t * mu * decrement) and t > 1e-12:
                t *= 0.5
                trial = self._barrier(G, y + t * step, mu)
            if trial is None or t <= 1e-12:
                status = "stalled"
                break
            y, state = y + t * step, trial
        elapsed = time.perf_counter() - begin
        if status != "optimal" and mu <= 1e3 * final_mu and iteration > 1:
            status = "optimal_inaccurate"  # close to optimal; the certificate's check decides
        if status not in ("optimal", "optimal_inaccurate"):
            return ShapeSolution(np.full((n, n), np.nan), (), status, elapsed, iteration)
        shape_inv, halves, gram_chols, step, mu = last
        shape = shape_inv - shape_inv @ np.tensordot(step, G, axes=1) @ shape_inv
        gram = []
        for B, L, half in zip(self.blocks, gram_chols, halves):
            Z_inv = cho_solve((L, True), np.eye(L.shape[0]))
            gram.append(mu * (Z_inv - Z_inv @ (B.T @ (step[:, None] * B)) @ Z_inv))
        return ShapeSolution(_sym(shape), tuple(_sym(q) for q in gram), status, elapsed, iteration, y, mu)
