"""Stage conditions: what a funnel step must keep below ρ_{k+1}, in whitened coordinates.

For the step k → k+1 with level ρ_k, the slice F_k and the disturbance set W are written

.. math:: \\bar x = \\sqrt{2\\rho_k}\\, C_k^{-T} z, \\quad P_k = C_k C_k^T, \\qquad
    w = \\sqrt2\\, C_U^{-T} v, \\quad U = C_U C_U^T,

so that the slice is the unit ball (its boundary B_k the unit sphere) in z, and W the unit
ball in v. Two stage conditions are offered, both divided by ρ_k (the certificate bounds
the ratio β_k = ρ_{k+1}/ρ_k):

``"discrete"`` (:class:`DiscreteStage`, the default of the solvers)
    ĝ = ½ Φ̂_k(z, v)ᵀ P_{k+1} Φ̂_k(z, v) / ρ_k, with Φ_k the deviation x_{k+1} − x*_{k+1}
    after the knot interval of the tracking closed loop integrated by RK4 with ``substeps``
    steps (the controller :func:`~edlfunnel.trajectory.simulate_closed_loop` runs by
    default) and Φ̂_k its Taylor polynomial of order r in (z, v); degree 2r. A reference that is not exactly an RK4
    trajectory is handled: its defect is the constant term of Φ_k.
``"paper"`` (:class:`PaperStage`, Appendix A, eq. stage_constraint_2)
    ĝ = [½ x̄ᵀ P_{k+1} x̄ + Δt (f_k(x*_k + x̄, w) − f_k(x*_k, 0))ᵀ P_k x̄] / ρ_k with f_k
    the Taylor polynomial of order r of the closed loop; degree r + 1. It is first order
    in Δt: not a bound on any step (its error per step is of order Δt²), kept to reproduce
    the paper. It assumes the reference is an RK4 trajectory of the system and refuses
    one that is not.

What the discrete stage adds for a certificate of the exact step
-------------------------------------------------------------------
:meth:`DiscreteStage.model` computes Φ_k in Taylor-model arithmetic
(:mod:`edlfunnel.taylor_models`) on the ball × ball of (z, v), to degree R = r +
:data:`REMAINDER_EXTRA_DEGREES`. Its polynomial part up to degree r is Φ̂_k; the rest is the
exact polynomial terms of degree r + 1 … R plus the Taylor remainder e of the arithmetic.
In the next slice's whitened coordinates (P = C_{k+1}ᵀ Φ, so that V_{k+1} = ½ ‖P‖²):

* the SOS certifies the part of degree ≤ 2r of ½ ‖P_0 + … + P_R‖² (P_i homogeneous of
  degree i);
* the **tail**, the part of degree > 2r, is multiplied out as one scalar polynomial and
  bounded by the Bombieri norms of its bidegrees (:func:`tail_bound`): for a part h of
  degree a in z and b in v, |h(z, v)| ≤ ‖h̃‖₂ with h̃_{αβ} = h_{αβ} √(α! β!/(a! b!)), by
  Cauchy–Schwarz against the weighted monomials √(a!/α!) z^α √(b!/β!) v^β, whose norm is
  ‖z‖^a ‖v‖^b by the multinomial theorem;
* the **interval part** bounds ‖C_{k+1}ᵀ e‖. The arithmetic keeps e as a zonotope G u + δ
  in error symbols (every dropped term, every Lagrange remainder its own symbol,
  propagated linearly from there), so that the map into the thin frame is exact:
  ‖C_{k+1}ᵀ e‖ ≤ Σ_s ‖C_{k+1}ᵀ g_s‖ + ‖ |C_{k+1}ᵀ| δ ‖, or the box of C_{k+1}ᵀ G u
  (:func:`~edlfunnel.taylor_models.linear_image_bound`), never above the interval form
  ‖ |C_{k+1}ᵀ| ε ‖ of one interval per component.

If the certificate gives a bound ρ̂ of the certified form, the triangle inequality gives
½‖P‖² ≤ ½ (√(2 (ρ̂ + tail)) + interval)², the level reported (:class:`StepModel`).
:mod:`~edlfunnel.funnel.diagnostics` puts each bound beside the largest value found on
points of the slice.

:meth:`DiscreteStage.model` also decides whether the model's step map is injective on the
slice, for every v: with A = ∂_z Φ̃(0, 0) (Φ̃ = C_{k+1}ᵀ Φ̂), if
sup ‖∂_z Φ̃(z, v) − A‖₂ < σ_min(A) over the ball, then Φ̃(z₁) − Φ̃(z₂) = (A + Δ)(z₁ − z₂)
with ‖Δ‖ < σ_min(A), so Φ̃ is injective (the supremum is bounded with the same weighted
norms). An injective continuous map sends the interior of the ball onto an open set
(invariance of domain), so the boundary of the image lies in the image of the sphere, and
the maximum of the convex V_{k+1} over the image is attained there: certifying the
boundary B_k then covers the whole slice. Where the proof fails the solvers certify the
ball itself, lifted by a slack (zᵀz + s² = 1).

What is not covered: the state between knots, and the continuous flow itself. Every
guarantee is about the closed loop sampled at the knots and integrated by RK4 with
``substeps`` steps per interval (the discrete-time system the simulations run with the
same ``substeps``). :func:`rk4_gap` measures how far that is from a tight adaptive
integration: far below the slices' size where they are round, but not negligible for the
thin slices of shape-optimised funnels, for which ``substeps`` > 1 makes the certified
loop closer to the flow (the gap shrinks as substeps⁻⁴).
"""

from __future__ import annotations

import collections
import functools
import hashlib

import math

import numpy as np

from ..polynomials import evaluate_basis, monomial_index
from ..taylor_models import (ErrorSymbols, ModelVector, TaylorModel, ball_groups, compact_symbols,
                             linear_image_bound, model_space)
from ..trajectory import rk4_step, tracking_rk4_step

__all__ = ["PaperStage", "DiscreteStage", "StepModel", "StepModelCache", "build_stages", "evaluate_step_models", "step_model_batch",
           "batch_step_models", "install_step_models", "iterate_step_models", "linear_step_maps",
           "step_taylor_models", "reference_defects", "reference_defect", "weighted_norm_bound",
           "REFERENCE_DEFECT_RTOL"]

#: Largest relative RK4 defect ‖RK4(x*_k) − x*_{k+1}‖ / (‖x*_{k+1} − x*_k‖ + 1e-9 (1 + ‖x*_{k+1}‖))
#: the paper's stage accepts: that stage is written for a reference that is an RK4 trajectory
#: (the rollouts and the optimiser produce those to round-off, about 1e-15).
REFERENCE_DEFECT_RTOL = 1e-6


def _whitening(problem, k):
    chol = np.linalg.cholesky(problem.P[k])
    return chol, np.linalg.inv(chol).T


def reference_defects(problem):
    """Relative RK4 defect of the reference at every step, shape (N − 1,) (see :data:`REFERENCE_DEFECT_RTOL`).

    Parameters
    ----------
    problem : FunnelProblem
    """
    return np.array([reference_defect(problem, k) for k in range(problem.n_knots - 1)])


def reference_defect(problem, k):
    """Relative RK4 defect of the reference at step k (see :data:`REFERENCE_DEFECT_RTOL`).

    Parameters
    ----------
    problem : FunnelProblem
    k : int
        The step k → k+1.
    """
    ref = problem.reference
    predicted = rk4_step(lambda x: problem.system.f(x, ref.u[k]), ref.x[k], ref.t[k + 1] - ref.t[k])
    scale = np.linalg.norm(ref.x[k + 1] - ref.x[k]) + 1e-9 * (1 + np.linalg.norm(ref.x[k + 1]))
    return float(np.linalg.norm(predicted - ref.x[k + 1]) / scale)


class _WhitenedStage:
    """Common whitening of one step; subclasses define ``values`` and ``degree``."""

    def __init__(self, problem, k):
        self.problem, self.k = problem, k
        self.n, self.p = problem.system.n, problem.system.p
        self.chol, self.chol_inv_t = _whitening(problem, k)
        self.P_next = problem.P[k + 1]
        self.dt = problem.t[k + 1] - problem.t[k]
        self.disturbance_whitening = problem.disturbance_set.whitening if self.p else np.zeros((0, 0))

    def physical(self, z, v, rho):
        """(x̄, w) for whitened points z (M, n) and v (M, p), at level ρ_k = rho.

        Parameters
        ----------
        z : ndarray, shape (M, n)
            Whitened states, on or in the unit sphere (x̄ = √(2ρ_k) C_k⁻ᵀ z).
        v : ndarray, shape (M, p)
            Whitened disturbances, in the unit ball (w = L_W v).
        rho : float
            ρ_k, the level of the slice.

        Returns
        -------
        xbar : ndarray, shape (M, n)
            Deviations from x*_k, in the state's units.
        w : ndarray, shape (M, p)
            Disturbances, in their units.
        """
        return math.sqrt(2.0 * rho) * z @ self.chol_inv_t.T, v @ self.disturbance_whitening.T


class PaperStage(_WhitenedStage):
    """The paper's first-order stage function for one step (see the module docstring).

    Parameters
    ----------
    problem : FunnelProblem
    k : int
        Step k → k+1.
    order : int
        Taylor order r of the closed loop.

    Raises
    ------
    ValueError
        If the reference is not an RK4 trajectory at this step (:data:`REFERENCE_DEFECT_RTOL`).
    """

    def __init__(self, problem, k, order):
        super().__init__(problem, k)
        defect = reference_defect(problem, k)
        if defect > REFERENCE_DEFECT_RTOL:
            raise ValueError(f"step {k} -> {k + 1}: the reference is not an RK4 trajectory of the system "
                             f"(relative defect {defect:.3g} > {REFERENCE_DEFECT_RTOL:g}); the paper's stage "
                             "ignores the reference's drift: use stage='discrete', or re-simulate the reference "
                             "with edlfunnel.rollout")
        system, ref = problem.system, problem.reference
        self.dynamics = system.closed_loop_taylor(ref.x[k], ref.u[k], problem.K[k], order).without_constant()
        self.P_k = problem.P[k]
        self.degree = order + 1

    def values(self, z, v, rho):
        """ĝ at whitened points z (M, n), v (M, p); shape (M,).

        Parameters
        ----------
        z : ndarray, shape (M, n)
            Whitened states, on or in the unit sphere (x̄ = √(2ρ_k) C_k⁻ᵀ z).
        v : ndarray, shape (M, p)
            Whitened disturbances, in the unit ball (w = L_W v).
        rho : float
            ρ_k, the level of the slice.
        """
        xbar, w = self.physical(z, v, rho)
        growth = np.einsum("mi,mi->m", self.dynamics(np.concatenate([xbar, w], axis=1)), xbar @ self.P_k)
        return (0.5 * np.sum((xbar @ self.P_next) * xbar, axis=1) + self.dt * growth) / rho

    def disturbance_gradient(self, z, v, rho):
        """∂ĝ/∂v and ∂²ĝ/∂v² at whitened points (Appendix B), shapes (M, p) and (M, p, p).

        Parameters
        ----------
        z : ndarray, shape (M, n)
            Whitened states, on or in the unit sphere (x̄ = √(2ρ_k) C_k⁻ᵀ z).
        v : ndarray, shape (M, p)
            Whitened disturbances, in the unit ball (w = L_W v).
        rho : float
            ρ_k, the level of the slice.
        """
        xbar, w = self.physical(z, v, rho)
        arguments = np.concatenate([xbar, w], axis=1)
        costate = xbar @ self.P_k  # P_k x̄
        L = self.disturbance_whitening
        jac = self.dynamics.jacobian(arguments)[:, :, self.n :] @ L
        hess = np.einsum("ab,mibc,cd->miad", L.T, self.dynamics.hessian(arguments)[:, :, self.n :, self.n :], L)
        scale = self.dt / rho
        return scale * np.einsum("mip,mi->mp", jac, costate), scale * np.einsum("mipq,mi->mpq", hess, costate)


class StepModel:
    """The Taylor model of one step at one level: what the SOS certifies, and what bounds the rest.

    With P = C_{k+1}ᵀ (Φ_k's Taylor polynomial of degree R), split into homogeneous parts
    P_0 … P_R, and the remainder zonotope of the Taylor model (module docstring):

    * the SOS certifies ĝ = ½ Σ_{i+j ≤ 2r} ⟨P_i, P_j⟩, the part of degree ≤ 2r of
      V_{k+1}(P) (for R = r, exactly ½ ‖P‖²);
    * the rest of V_{k+1}(P), Σ_{i+j > 2r} ⟨P_i, P_j⟩ (halved for i = j), is at most
      ``tail`` (:func:`tail_bound`);
    * the exact step is within ``interval`` of P in the P_{k+1} norm.

    So ½ ‖C_{k+1}ᵀ Φ_k‖² ≤ ½ (√(2 (max ĝ + tail)) + interval)² on the slice and W
    (:meth:`DiscreteStage.level`). Keeping the cross terms of low degree (the linear part
    times the cubic, above all) inside the SOS is what keeps this tight: the triangle
    inequality on the whole truncation error would pay their worst case in every direction.

    Parameters
    ----------
    whitened : ndarray, shape (n, T)
        P on ``exponents`` (constant term included).
    exponents : ndarray of int, shape (T, n + p)
        Graded monomials of degree ≤ R in (z, v).
    n : int
        State dimension (the first n coordinates of ``exponents`` are z).
    order : int
        r (the SOS model has degree 2r).
    interval : float
        The bound of the exact step minus P in the P_{k+1} norm (NaN without remainder).

    Attributes
    ----------
    tail, interval : float
        As above (0 and NaN for a model without remainder, R = r).
    injective : bool
        Whether P(·, v) was proved injective on the ball (then the boundary covers the slice).
    lipschitz_gap : float
        σ_min(A) − sup ‖∂_z P − A‖₂ (positive when injective).
    """

    def __init__(self, whitened, exponents, n, order, interval):
        self.whitened, self.exponents, self.n, self.order = whitened, exponents, n, int(order)
        self.interval = float(interval)
        degrees = exponents.sum(axis=1)
        self._degrees = degrees
        if not np.all(np.isfinite(whitened)):
            # The Taylor arithmetic overflowed on a slice far too large: no model, no bound.
            self.tail, self.lipschitz_gap, self.injective = math.inf, -math.inf, False
            return
        self.tail = tail_bound(whitened, exponents, n, self.order)
        self.lipschitz_gap = _injectivity_gap(whitened, exponents, n)
        self.injective = bool(self.lipschitz_gap > 0)

    def parts(self, z, v, top=None):
        """P_0 … P_top at whitened points (default top = R), a list of arrays (M, n).

        The monomials are graded, so the parts are consecutive columns: only the table of
        the monomials up to ``top`` is evaluated (the certified form needs degree 2r, not R).

        Parameters
        ----------
        z : ndarray, shape (M, n)
            Whitened states, on or in the unit sphere (x̄ = √(2ρ_k) C_k⁻ᵀ z).
        v : ndarray, shape (M, p)
            Whitened disturbances, in the unit ball (w = L_W v).
        top : int, optional
            The highest degree returned (default R).
        """
        top = int(self._degrees.max()) if top is None else min(int(top), int(self._degrees.max()))
        starts = np.searchsorted(self._degrees, np.arange(top + 2))
        values = _monomials(np.concatenate([z, v], axis=1), self.exponents[: starts[-1]])
        return [values[:, starts[i] : starts[i + 1]] @ self.whitened[:, starts[i] : starts[i + 1]].T
                for i in range(top + 1)]

    def certified_form(self, z, v):
        """ĝ · ρ_k = ½ Σ_{i+j ≤ 2r} ⟨P_i, P_j⟩ at whitened points, shape (M,).

        Parameters
        ----------
        z : ndarray, shape (M, n)
            Whitened states, on or in the unit sphere (x̄ = √(2ρ_k) C_k⁻ᵀ z).
        v : ndarray, shape (M, p)
            Whitened disturbances, in the unit ball (w = L_W v).
        """
        parts = self.parts(z, v, 2 * self.order)
        total = 0.0
        for i, a in enumerate(parts):
            for j in range(i, len(parts)):
                if i + j <= 2 * self.order:
                    total = total + (0.5 if i == j else 1.0) * np.einsum("mi,mi->m", a, parts[j])
        return total

    def __call__(self, z, v):
        """P at whitened points, shape (M, n)."""
        return sum(self.parts(z, v))


#: Monomial tables kept by :func:`_monomials`: the sample and check points of the two
#: lifted varieties (boundary, ball) for one model degree, with room to spare.
MONOMIAL_CACHE_SIZE = 8
_monomial_tables = collections.OrderedDict()


def _monomials(points, exponents):
    """evaluate_basis(points, exponents), remembered for the last few point sets.

    Every step of a funnel evaluates its model at the same sample points (one sample set
    per variety), and the table is a third of a fixed-shape entry step's stage time; the
    key is a digest of the values, so a hit is the same table whatever the array object.
    """
    key = (hashlib.blake2b(points.tobytes(), digest_size=16).digest(), points.shape,
           hashlib.blake2b(exponents.tobytes(), digest_size=16).digest(), exponents.shape)
    table = _monomial_tables.get(key)
    if table is None:
        table = evaluate_basis(points, exponents)
        table.setflags(write=False)
        _monomial_tables[key] = table
        if len(_monomial_tables) > MONOMIAL_CACHE_SIZE:
            _monomial_tables.popitem(last=False)
    else:
        _monomial_tables.move_to_end(key)
    return table


def _bidegree_blocks(exponents, n):
    """Columns of every part of z-degree a and v-degree b, and the weights √(α! β! / (a! b!)).

    A coefficient c of z^α v^β is c √(α! β!/(a! b!)) times the weighted monomial of the
    module docstring, so the weighted coefficients C̃ = C · weights bound the part.
    Remembered per exponent table: every step asks for the same few.
    """
    exponents = np.ascontiguousarray(exponents)
    return _bidegree_blocks_of(exponents.tobytes(), exponents.shape, str(exponents.dtype), int(n))


@functools.lru_cache(maxsize=32)
def _bidegree_blocks_of(raw, shape, dtype, n):
    exponents = np.frombuffer(raw, dtype=dtype).reshape(shape)
    balls = (n, shape[1] - n) if shape[1] > n else (n,)
    order, group_starts, _, weights = ball_groups(exponents, balls)
    blocks = {}
    for columns in np.split(order, group_starts[1:]):
        key = (int(exponents[columns[0], :n].sum()), int(exponents[columns[0], n:].sum()))
        blocks[key] = np.sort(columns)
    for array in (weights, *blocks.values()):
        array.setflags(write=False)  # shared by every caller of the cache
    return blocks, weights


def weighted_norm_bound(coefficients, exponents, n, degrees):
    """Σ over bidegrees (a, b), a + b in ``degrees``, of ‖C̃_ab‖₂: a bound of ‖h(z, v)‖ for ‖z‖, ‖v‖ ≤ 1.

    Parameters
    ----------
    coefficients : ndarray, shape (k, T)
        A vector polynomial on ``exponents`` in variables (z, v), z of length n.
    exponents : ndarray of int, shape (T, n + p)
    n : int
    degrees : iterable of int
        Total degrees to include.

    Returns
    -------
    float
    """
    blocks, weights = _bidegree_blocks(exponents, n)
    degrees = set(degrees)
    total = 0.0
    for (a, b), columns in blocks.items():
        if a + b in degrees:
            total += float(np.linalg.norm(coefficients[:, columns] * weights[columns], 2))
    return total


#: The degrees 2r + 1 … 2r + this of the tail are multiplied out and bounded as one scalar
#: polynomial (:func:`tail_bound`); the higher ones, far smaller, by products of norms.
#: Multiplying out all of them costs the Gram entries of every pair of monomials (830 000
#: for R = 5 on the entry, 38 ms a step, against 3 ms for these two degrees).
SCALAR_TAIL_DEGREES = 2


def tail_bound(whitened, exponents, n, order, young=(), scalar_degrees=SCALAR_TAIL_DEGREES):
    """Bound of the part of degree > 2r of ½ ‖P(z, v)‖² for ‖z‖, ‖v‖ ≤ 1: the tail of a :class:`StepModel`.

    The tail t = ½ Σ_{deg α + deg β > 2r} ⟨P_α, P_β⟩ z^α… is multiplied out as one scalar
    polynomial (its coefficients are sums of the Gram matrix PᵀP of the coefficients) and
    bounded by the sum over its bidegrees (a in z, b in v) of their Bombieri norms
    (:func:`~edlfunnel.taylor_models.bombieri_bound`). The bound by products of the parts'
    weighted norms, Σ c_ij N_i N_j, pays Cauchy–Schwarz in every pair ⟨P_i, P_j⟩ (the parts
    are far from parallel, and their maxima lie at different points): measured on the
    entry's shape-optimised steps it is 3–12× the sampled tail, where the scalar bound is
    within 3×. The smaller of the two is returned.

    Parameters
    ----------
    whitened : ndarray, shape (n, T)
        P on ``exponents`` (graded, constant term included).
    exponents : ndarray of int, shape (T, n + p)
    n : int
        Length of z (the first n variables).
    order : int
        r.
    young : sequence of ((int, int), float)
        Pairs of degrees (i, j), i ≤ r < j, whose cross term ⟨P_i, P_j⟩ the certified form
        carries by Young's inequality, ⟨P_i, P_j⟩ ≤ (ε/2) ‖P_i‖² + ‖P_j‖²/(2ε): the tail then
        holds ‖P_j‖²/(2ε) in its place (and the form (ε/2) ‖P_i‖², see :func:`~.shapes.image_forms`).
    scalar_degrees : int
        Degrees 2r + 1 … 2r + ``scalar_degrees`` multiplied out (0: products of norms only,
        the bound of earlier versions).

    Returns
    -------
    float
        ``inf`` for non-finite coefficients.
    """
    if not np.all(np.isfinite(whitened)):
        return math.inf
    degrees = exponents.sum(axis=1)
    top = int(degrees.max())
    if 2 * top <= 2 * order:
        return 0.0
    norms = [weighted_norm_bound(whitened[:, degrees == i], exponents[degrees == i], n, [i]) for i in range(top + 1)]
    factors = np.ones((top + 1, top + 1))
    for (i, j), epsilon in young:
        factors[i, j] = factors[j, i] = 0.0
        factors[j, j] += 1.0 / epsilon
    def products(low, high):
        return sum((0.5 if i == j else 1.0) * factors[i, j] * norms[i] * norms[j]
                   for i in range(top + 1) for j in range(i, top + 1) if low < i + j <= high)
    limit = 2 * order + int(scalar_degrees)
    if limit == 2 * order:
        return products(2 * order, 2 * top)
    exponents = np.ascontiguousarray(exponents)
    left, right, multiplicity, target, weights, group_starts = _tail_pairs(
        exponents.tobytes(), exponents.shape, str(exponents.dtype), int(n), int(order), limit)
    if young:
        multiplicity = multiplicity * factors[degrees[left], degrees[right]]
    gram = np.einsum("ia,ia->a", whitened[:, left], whitened[:, right]) * multiplicity
    coefficients = np.bincount(target, weights=gram, minlength=weights.size) * weights
    scalar = float(np.sum(np.sqrt(np.add.reduceat(coefficients * coefficients, group_starts))))
    return min(products(2 * order, limit), scalar) + products(limit, 2 * top)


@functools.lru_cache(maxsize=16)
def _tail_pairs(raw, shape, dtype, n, order, limit):
    """The monomial pairs of the tail of :func:`tail_bound`, remembered per exponent table.

    Returns the pairs (α, β), α ≤ β, of degree sum in 2r + 1 … ``limit`` with their multiplicity in
    ½ Σ over ordered pairs (½ on the diagonal, 1 off it), the tail monomial α + β each
    lands on (numbered by bidegree group), the Bombieri weights of those monomials and the
    start of every group.
    """
    exponents = np.frombuffer(raw, dtype=dtype).reshape(shape)
    degrees = exponents.sum(axis=1)
    sums = degrees[:, None] + degrees[None, :]
    left, right = np.nonzero(np.triu((sums > 2 * order) & (sums <= limit)))
    products = exponents[left] + exponents[right]
    base = int(products.max()) + 1
    keys = products.astype(np.int64) @ (base ** np.arange(products.shape[1], dtype=np.int64))
    unique, target = np.unique(keys, return_inverse=True)
    first = np.zeros(unique.size, dtype=int)
    first[target] = np.arange(target.size)
    balls = (n, shape[1] - n) if shape[1] > n else (n,)
    grouped, group_starts, _, weights = ball_groups(products[first], balls)
    rank = np.empty_like(grouped)
    rank[grouped] = np.arange(grouped.size)
    multiplicity = np.where(left == right, 0.5, 1.0)
    arrays = (left, right, multiplicity, rank[target.ravel()], weights[grouped], group_starts)
    for array in arrays:
        array.setflags(write=False)  # shared by every caller of the cache
    return arrays


def _injectivity_gap(whitened, exponents, n):
    """σ_min(A) − bound of sup ‖∂_z Φ̃(z, v) − A‖ over the unit balls (module docstring)."""
    degrees = exponents.sum(axis=1)
    order = int(degrees.max())
    A = whitened[:, 1 : 1 + n]  # graded: the linear z monomials follow the constant
    smallest = float(np.linalg.svd(A, compute_uv=False)[-1])
    if order <= 1:
        return smallest
    # ∂_z of every monomial, as coefficients of an (n·n)-vector polynomial of degree ≤ r − 1.
    derivative_exponents = exponents[degrees <= order - 1]
    derivative = np.zeros((whitened.shape[0], n, derivative_exponents.shape[0]))
    for l in range(n):
        rows = np.flatnonzero((exponents[:, l] > 0) & (degrees >= 2))
        lowered = exponents[rows].copy()
        lowered[:, l] -= 1
        targets = monomial_index(derivative_exponents, lowered)
        derivative[:, l, targets] += exponents[rows, l] * whitened[:, rows]
    flat = derivative.reshape(-1, derivative_exponents.shape[0])
    return smallest - weighted_norm_bound(flat, derivative_exponents, n, range(1, order))


#: A forward funnel evaluates every step's Taylor model in one batch, at levels predicted
#: this far above the linearised funnel's; a model computed at ρ_g serves every ρ ≤ ρ_g
#: exactly for its polynomial (z rescaled by √(ρ/ρ_g)) and conservatively for its
#: interval remainder, so a model is reused only up to this factor above the level.
PREDICTION_MARGIN = 1.2
REUSE_FACTOR = 1.5

#: The batch covers the next this-many steps only: predictions drift over longer spans (each
#: miss re-evaluates a batch), and a batch of B knots costs about 0.15 s + 0.015 s · B on
#: the entry (R = 4, eight variables; measured 0.16 s for 1, 0.30 s for 10, 5.1 s for 120,
#: where memory traffic makes it superlinear).
PREDICTION_WINDOW = 12

#: The step's Taylor model for the remainder bound is computed to degree R = r + this: the
#: terms of degree r + 1 … R are exact polynomials (in the tail, bounded as one scalar
#: polynomial), and only the rest is left to the remainder arithmetic, whose bound of it
#: stays about 9 times the norm of the next degree whatever R (measured on the MSL-size
#: entry at knot 40: 0.25, 0.065, 0.018, 0.0049 for R = 4 … 7, against norms 0.029,
#: 0.0075, 0.002, 0.00065 of the degrees 5 … 8). Each degree divides the interval part by
#: about four and costs about 1.5–3 times the Taylor-model time; three, against two,
#: moved the MSL-size wall from step 39 to 43 and took the book's entry funnel from
#: 11 s to 16 s in one process (the second process of :mod:`.workers` now hides most of it).
REMAINDER_EXTRA_DEGREES = 3


class StepModelCache:
    """The Taylor model of one discrete step: its last evaluation, and the models rescaled from it per level.

    A model evaluated at level ρ_g serves every level ρ with ρ ≤ ρ_g ≤ :data:`REUSE_FACTOR` ρ
    by rescaling (:class:`DiscreteStage`); a new evaluation (here, in a batch, or in the
    worker process) replaces the last one and the models made from it.

    Attributes
    ----------
    raw : tuple or None
        (ρ_g, coefficients (n, T), generators (n, S), intervals (n,), exponents (T, n + p))
        of the last evaluation.
    evaluations : int
        Evaluations installed so far.
    """

    def __init__(self):
        self.raw, self.evaluations, self._models = None, 0, {}

    def covers(self, rho):
        """Whether the last evaluation can be rescaled to level ``rho``.

        Parameters
        ----------
        rho : float
            ρ_k.
        """
        return self.raw is not None and rho <= self.raw[0] <= REUSE_FACTOR * rho

    def install(self, rho, coefficients, generators, intervals, exponents):
        """Keep an evaluation at level ``rho``, dropping the models made from the previous one.

        Parameters
        ----------
        rho : float
            The level ρ_g it was evaluated at.
        coefficients : ndarray, shape (n, T)
        generators : ndarray, shape (n, S)
        intervals : ndarray, shape (n,)
        exponents : ndarray of int, shape (T, n + p)
            One step's part of :func:`batch_step_models`.
        """
        self.raw = (float(rho), coefficients, generators, intervals, exponents)
        self._models = {}
        self.evaluations += 1

    def model(self, rho):
        """The model kept for level ``rho``, or None.

        Parameters
        ----------
        rho : float
        """
        return self._models.get(rho)

    def keep(self, rho, model):
        """Keep ``model`` for level ``rho`` and return it.

        Parameters
        ----------
        rho : float
        model : StepModel
        """
        self._models[rho] = model
        return model


class DiscreteStage(_WhitenedStage):
    """V_{k+1} after one Taylor-expanded RK4 step of the tracking closed loop (module docstring).

    Parameters
    ----------
    problem : FunnelProblem
    k : int
    order : int
        Truncation order r of the step map Φ_k in (z, v).
    remainder : bool
        Bound the Taylor remainder rigorously (:meth:`model`).
    substeps : int
        RK4 steps per knot interval of the closed loop.
    """

    def __init__(self, problem, k, order, remainder=True, substeps=1):
        super().__init__(problem, k)
        self.order, self.bounds_remainder, self.substeps = int(order), bool(remainder), int(substeps)
        self.degree = 2 * self.order
        self.next_chol = np.linalg.cholesky(self.P_next)
        self.cache = StepModelCache()

    @property
    def evaluations(self):
        """Taylor models of this step computed so far."""
        return self.cache.evaluations

    def model(self, rho):
        """The :class:`StepModel` at level ρ_k = rho (cached per level).

        Parameters
        ----------
        rho : float
            ρ_k.
        """
        rho = float(rho)
        model = self.cache.model(rho)
        if model is None:
            if not self.cache.covers(rho):
                evaluate_step_models([self], [rho])
            model = self.cache.keep(rho, self._rescaled(rho, self.cache.raw))
        return model

    def _rescaled(self, rho, raw):
        rho_g, coefficients, generators, intervals, exponents = raw
        s = math.sqrt(rho / rho_g)
        whitened = (self.next_chol.T @ coefficients) * s ** exponents[:, : self.n].sum(axis=1)  # z = s z_g
        interval = math.nan
        if self.bounds_remainder:
            # Every remainder the Taylor-model arithmetic produces carries at least R + 1
            # powers of the inputs' scale (dropped terms, Lagrange terms, and products of
            # remainders with bounded parts, by induction), so on the smaller ball it is
            # at most s^(R+1) times the one computed; with disturbances, whose inputs are
            # not scaled, only the computed one is known to hold.
            top = int(exponents.sum(axis=1).max())
            factor = s ** (top + 1) if self.p == 0 else 1.0
            with np.errstate(over="ignore", invalid="ignore"):
                interval = factor * linear_image_bound(self.next_chol.T, generators, intervals)
            interval = interval if np.isfinite(interval) else math.inf
        return StepModel(whitened, exponents, self.n, self.order, interval)

    def values(self, z, v, rho):
        """ĝ at whitened points z (M, n), v (M, p), shape (M,): the certified form over ρ_k.

        Parameters
        ----------
        z : ndarray, shape (M, n)
            Whitened states, on or in the unit sphere (x̄ = √(2ρ_k) C_k⁻ᵀ z).
        v : ndarray, shape (M, p)
            Whitened disturbances, in the unit ball (w = L_W v).
        rho : float
            ρ_k, the level of the slice.
        """
        return self.model(rho).certified_form(z, v) / rho

    def level(self, model_bound, rho):
        """The certified ρ_{k+1} of the exact step from the certified bound of ĝ, ``model_bound`` (a ratio).

        Returns ½ (√(2 (ρ̂ + tail)) + interval)² with ρ̂ = model_bound · ρ_k (see
        :class:`StepModel`), or ρ̂ when the remainder is not bounded.
        
        Parameters
        ----------
        model_bound : float
            The certified bound of ĝ on the slice and W (a ratio to ρ_k).
        rho : float
            ρ_k.
        """
        model = self.model(rho)
        if not self.bounds_remainder or (model.tail == 0.0 and model.interval == 0.0):
            return model_bound * rho
        return 0.5 * (math.sqrt(2.0 * (model_bound * rho + model.tail)) + model.interval) ** 2


def evaluate_step_models(stages, rhos):
    """Evaluate the Taylor models of several steps of one problem at once (one batch of Taylor-model arithmetic).

    Each stage keeps its result and reuses it for levels up to ``rhos``
    (:meth:`DiscreteStage.model`).

    Parameters
    ----------
    stages : sequence of DiscreteStage
        Of the same problem, order and remainder setting.
    rhos : sequence of float
        Level ρ_k at which each is evaluated.
    """
    if stages:
        install_step_models(stages, rhos, batch_step_models(stages[0].problem, *step_model_batch(stages, rhos)))


def step_model_batch(stages, rhos):
    """What :func:`batch_step_models` needs to evaluate these stages' models at these levels.

    Parameters
    ----------
    stages : sequence of DiscreteStage
        Of the same problem, order, remainder setting and substeps.
    rhos : sequence of float

    Returns
    -------
    tuple
        (knots, transform (B, n + p, n + p), order R, remainders, substeps).
    """
    first = stages[0]
    n, p = first.n, first.p
    rhos = np.asarray(rhos, dtype=float)
    transform = np.zeros((len(stages), n + p, n + p))
    transform[:, :n, :n] = np.sqrt(2.0 * rhos)[:, None, None] * np.stack([stage.chol_inv_t for stage in stages])
    transform[:, n:, n:] = first.disturbance_whitening
    order = first.order + REMAINDER_EXTRA_DEGREES if first.bounds_remainder else first.order
    return np.array([s.k for s in stages]), transform, order, first.bounds_remainder, first.substeps


def batch_step_models(problem, knots, transform, order, remainders, substeps):
    """:func:`step_taylor_models` of one step from each knot: the work of one batch (here or in a worker).

    Parameters
    ----------
    problem : FunnelProblem
    knots, transform, order, remainders, substeps
        As :func:`step_taylor_models` takes them (what :func:`step_model_batch` returns).

    Returns
    -------
    tuple
        (coefficients, generators, intervals, exponents) of :func:`step_taylor_models`.
    """
    # Far too large a slice overflows the arithmetic to inf; the step's model then refuses
    # it (StepModel), so the overflow is an answer here, not a warning.
    with np.errstate(over="ignore", invalid="ignore"):
        return step_taylor_models(problem, knots, transform, order, remainders, substeps=substeps)


def install_step_models(stages, rhos, result):
    """Give every stage its part of a batch's result (:func:`batch_step_models`), computed at ``rhos``.

    Parameters
    ----------
    stages : sequence of DiscreteStage
        The stages of the batch, in its order.
    rhos : sequence of float
        The level ρ_k at which each was evaluated.
    result : tuple
        (coefficients, generators, intervals, exponents) of :func:`batch_step_models`.
    """
    coefficients, generators, intervals, exponents = result
    for b, stage in enumerate(stages):
        stage.cache.install(rhos[b], coefficients[b], generators[b], intervals[b], exponents)


def linear_step_maps(problem, whiten_disturbance=False):
    """The linearised closed-loop RK4 step at every knot: ∂Φ_k/∂(x̄, w), shape (N − 1, n, n + p).

    Parameters
    ----------
    problem : FunnelProblem
    whiten_disturbance : bool
        Differentiate with respect to the whitened disturbance v (w = L v) instead of w.
    """
    n, p = problem.system.n, problem.system.p
    transform = np.tile(np.eye(n + p), (problem.n_knots - 1, 1, 1))
    if whiten_disturbance and p:
        transform[:, n:, n:] = problem.disturbance_set.whitening
    coefficients, _, _, _ = step_taylor_models(problem, range(problem.n_knots - 1), transform, 1, remainders=False)
    return coefficients[:, :, 1 : 1 + n + p]


#: Error symbols kept from one RK4 step to the next (:func:`~edlfunnel.taylor_models.compact_symbols`):
#: the remainder of a composed map is a zonotope of at most this many generators plus one
#: per state component when the next step starts.
SYMBOLS_KEPT = 64


def step_taylor_models(problem, knots, transform, order, remainders, steps=1, substeps=1, symbolic=True):
    """Φ − x* after ``steps`` RK4 steps from several knots, in Taylor-model arithmetic, with (x̄, w) = transform_k @ y.

    The RK4 step of the tracking closed loop (u = u*_k − K_k (x − x_ref) with the
    reference integrated in the same stages) is evaluated on models of y in the domain
    (the unit ball of z times that of v), all knots in one batch; with ``steps`` > 1 the
    steps are composed (the disturbance held), which gives the maps from each knot to the
    following ones.

    Parameters
    ----------
    problem : FunnelProblem
    knots : sequence of int
        Starting knots k (with k + steps ≤ N − 1).
    transform : ndarray, shape (B, n + p, n + p)
        Per start, the map from y to (x̄, w).
    order : int
        Degree R of the models.
    remainders : bool
        Bound the remainders.
    steps : int
        Number of composed steps.
    substeps : int
        RK4 steps per knot interval.
    symbolic : bool
        Keep the remainders as affine forms in error symbols
        (:class:`~edlfunnel.taylor_models.ErrorSymbols`, default), so that the remainder
        of the step is a zonotope G u + δ; else one interval per component (G empty).
        Between composed steps (and substeps) the zonotope is reduced to
        :data:`SYMBOLS_KEPT` generators plus one per component.

    Returns
    -------
    coefficients : ndarray, shape (B, n, T), or (steps, B, n, T) when ``steps`` > 1
        Of x_{k+i} − x*_{k+i} after i steps.
    generators : ndarray, shape (B, n, S), or (steps, B, n, S)
        G of the remainders' zonotopes (S = 0 without symbols; zero-padded across steps).
    intervals : ndarray, shape (B, n), or (steps, B, n)
        δ, the interval parts of the remainders (NaN without remainders).
    exponents : ndarray of int, shape (T, n + p)
    """
    composed = iterate_step_models(problem, knots, transform, order, remainders, substeps, symbolic)
    coefficients, generators, intervals = [], [], []
    for _ in range(steps):
        c, g, e, exponents = next(composed)
        coefficients.append(c)
        generators.append(g)
        intervals.append(e)
    if steps == 1:
        return coefficients[0], generators[0], intervals[0], exponents
    width = max(g.shape[2] for g in generators)
    generators = [np.concatenate([g, np.zeros(g.shape[:2] + (width - g.shape[2],))], axis=2) for g in generators]
    return np.stack(coefficients), np.stack(generators), np.stack(intervals), exponents


def iterate_step_models(problem, knots, transform, order, remainders, substeps=1, symbolic=True):
    """The models of :func:`step_taylor_models` one composed step at a time, as a generator.

    Yields, after i = 1, 2, … steps (at most N − 1 − max(knots)), the coefficients
    (B, n, T), generators (B, n, S) and intervals (B, n) of x_{k+i} − x*_{k+i}, and the
    exponents (T, n + p): what a caller that certifies the steps of a window one by one
    needs, without computing the rest of the window first. The same arguments as
    :func:`step_taylor_models` (``steps`` aside), and the same bits step by step.

    Parameters
    ----------
    problem : FunnelProblem
    knots : sequence of int
        Starting knots.
    transform : ndarray, shape (B, n + p, n + p)
        Per start, the map from y to (x̄, w).
    order : int
        Degree R of the models.
    remainders : bool
        Bound the remainders.
    substeps : int
        RK4 steps per knot interval.
    symbolic : bool
        Keep the remainders as affine forms in error symbols.
    """
    system, ref = problem.system, problem.reference
    n, p = system.n, system.p
    knots = np.asarray(knots, dtype=int)
    space = model_space(n + p, order, remainders=remainders, balls=(n, p) if p else (n,))
    symbols = ErrorSymbols() if remainders and symbolic else None
    x = space.affine(ref.x[knots], transform[:, :n, :], symbols)
    w = space.affine(np.zeros((knots.size, p)), transform[:, n:, :]) if p else []
    for i in range(problem.n_knots - 1 - int(knots.max())):
        if i:
            x = compact_symbols(x, SYMBOLS_KEPT)
        x = _rk4_step_models(system, ref, problem.K, knots + i, x, w, substeps)
        deviation = [m - ref.x[knots + i + 1, j] for j, m in enumerate(x)]
        models = [m if isinstance(m, TaylorModel) else space.constant(m, knots.size) for m in deviation]
        yield (np.stack([m.coefficients.T for m in models], axis=1), _stacked_generators(models, knots.size),
               np.stack([m.remainder for m in models], axis=1), space.exponents)


def _stacked_generators(models, batch):
    """The generators of n models as one array (B, n, S), zero-padded to the longest."""
    width = max(m.generators.shape[0] for m in models)
    stacked = np.zeros((batch, len(models), width))
    for j, m in enumerate(models):
        stacked[:, j, : m.generators.shape[0]] = m.generators.T
    return stacked


def _rk4_step_models(system, ref, gains, knots, x0, w, substeps=1):
    """``substeps`` RK4 steps over each knot interval of the tracking closed loop, from the state models x0.

    The same step as :func:`~edlfunnel.trajectory.closed_loop_step`
    (:func:`~edlfunnel.trajectory.tracking_rk4_step`), in Taylor-model arithmetic.
    """
    n = system.n
    u_ref, gain = ref.u[knots], gains[knots]
    h = ((ref.t[knots + 1] - ref.t[knots]) / substeps)[:, None]  # (B, 1)
    reference = np.array(ref.x[knots])  # (B, n)

    def closed_loop(x, x_ref):
        u = [u_ref[:, i] - sum(gain[:, i, j] * (x[j] - x_ref[:, j]) for j in range(n)) for i in range(system.m)]
        return ModelVector(system.taylor_models(x, u, w))

    x = ModelVector(x0)
    for substep in range(substeps):
        if substep:
            x = ModelVector(compact_symbols(list(x), SYMBOLS_KEPT))
        x, reference = tracking_rk4_step(closed_loop, lambda xr: system.f(xr, u_ref), x, reference, h)
    return list(x)


def build_stages(problem, stage, order, remainder=True, substeps=1):
    """One stage object per step k = 0 … N − 2.

    Parameters
    ----------
    problem : FunnelProblem
    stage : {"discrete", "paper"}
    order : int
    remainder : bool
        Discrete stage only: bound the Taylor remainder.
    substeps : int
        Discrete stage only: RK4 steps per knot interval.
    """
    if stage not in ("discrete", "paper"):
        raise ValueError(f"stage must be 'discrete' or 'paper', got {stage!r}")
    if int(order) != order or order < 1:
        raise ValueError(f"order must be an integer >= 1, got {order}")
    if stage == "paper":
        return [PaperStage(problem, k, int(order)) for k in range(problem.n_knots - 1)]
    return [DiscreteStage(problem, k, int(order), remainder, substeps) for k in range(problem.n_knots - 1)]
