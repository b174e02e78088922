"""Sampled quotient-ring certificates of one funnel step: sample sets, the certifier, and the rigorous check.

A step certificate says that a polynomial ĝ (the stage function in whitened coordinates)
stays below β on a variety V, a product of unit spheres (:mod:`.varieties`), through the
identity

.. math:: \\beta - \\hat g(y) = b(y)^T Q\\, b(y), \\qquad Q = \\mathrm{diag}(Q_b) \\succeq 0,

imposed at samples y_i of V (paper eq. stage_constraint_final). Three objects do the work:

* :class:`SampleSet` draws the samples, counts how many are needed (the Hilbert function
  HF_V(2t), the rank of the evaluation matrix on a pool of points), and chooses the Gram
  basis: Hermite (or monomial) products of degree ≤ t, reduced to their restrictions to V
  (coordinate-ring reduction) and split into blocks by the parity of every slack
  coordinate (ĝ does not depend on a slack s, so averaging any certificate over s → −s
  gives one that is block diagonal in the parity of s);
* :class:`StepCertifier` solves the sampled SDP for one ĝ (:class:`~.ipm.RankOneSDP` on an
  independent subset of the rows, or the generic cvxpy formulation :class:`~.sdp.GramSDP`);
* :func:`residual_bound` turns the identity's residual on fresh points of V into a rigorous
  bound: the residual e = β − ĝ − bᵀQ₊b (Q₊ the PSD part of the computed Q) is a
  polynomial of degree ≤ 2t; its coefficients c on monomials independent on V are fitted
  on the fresh points, and since V lies in a product of unit balls, |e| is at most the sum
  of the Bombieri norms of its parts (:func:`~edlfunnel.taylor_models.bombieri_bound`,
  never above ‖c‖₁ and often far below it). The certified bound is β plus that (plus the
  fit's own error).

The same :func:`residual_bound` serves the solver's check (on its own fresh samples) and
:func:`~.verify.verify` (on samples it draws itself, from the stored Gram matrices).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from scipy.linalg import solve_triangular

from .._checks import frozen_array
from ..polynomials import evaluate_basis, monomial_exponents

from ..taylor_models import ball_groups, bombieri_bound
from .ipm import RankOneSDP
from .sdp import GramSDP
from .varieties import independent_columns

__all__ = ["GramBasis", "SampleSet", "fresh_sample_check", "SampledVariety", "StepCertifier", "StepOutcome", "ResidualFit", "residual_bound", "fit_monomials",
           "spanning_sample", "SpanningError", "gram_form", "psd_part", "CHECK_POINTS_FACTOR"]

#: Fresh points of the check, per monomial independent on V: twice as many points as
#: unknown coefficients make the least-squares fit of the residual overdetermined, so a
#: residual that is not a polynomial of the assumed degree on V shows as a fit error.
CHECK_POINTS_FACTOR = 2

#: Above this many independent rows a failed structured-IPM step is not retried with
#: Clarabel on the generic formulation (which then costs seconds to minutes per step).
FALLBACK_MAX_ROWS = 300


def _digest(points):
    return hashlib.sha1(np.ascontiguousarray(points, dtype=float).tobytes()).hexdigest()[:16]


def fit_monomials(variety_points, degree):
    """Exponents of monomials of degree ≤ ``degree`` independent on the variety (as restrictions).

    Parameters
    ----------
    variety_points : ndarray, shape (M, n_coords)
        Generic points of V, at least as many as monomials of that degree.
    degree : int

    Returns
    -------
    ndarray of int, shape (HF_V(degree), n_coords)
    """
    exponents = monomial_exponents(variety_points.shape[1], degree)
    values = evaluate_basis(variety_points, exponents, "monomial")
    return exponents[independent_columns(values)]


class ResidualFit:
    """The expansion of residual polynomials on monomials independent on V, at fixed points of V.

    Factoring the evaluation matrix once (QR) makes every later fit a triangular solve:
    a funnel bounds the residual of every step on the same check samples.

    Parameters
    ----------
    points : ndarray, shape (M, n_coords)
        Points of V; M ≥ the number of monomials.
    monomials : ndarray of int, shape (T, n_coords)
        Monomials independent on V that span the restrictions (:func:`fit_monomials`).
    dims : tuple of int
        Sizes of the groups of coordinates that lie in (or on) unit balls on V.
    """

    def __init__(self, points, monomials, dims):
        self.monomials, self.dims = np.asarray(monomials, dtype=int), tuple(dims)
        self.values = evaluate_basis(points, self.monomials, "monomial")
        self._q, self._r = np.linalg.qr(self.values)
        self._groups = ball_groups(self.monomials, self.dims)

    def bound(self, residual):
        """Rigorous bound of a polynomial's absolute value on V from its values at the points.

        Parameters
        ----------
        residual : ndarray, shape (M,)
            Values at the points of a polynomial of degree ≤ the monomials' degree.

        Returns
        -------
        bound : float
            The Bombieri bound of the fitted polynomial plus the fit error.
        fit_error : float
            Largest misfit at the points (round-off for a true polynomial of that degree).
        """
        coefficients = solve_triangular(self._r, self._q.T @ residual)
        fit_error = float(np.max(np.abs(self.values @ coefficients - residual)))
        return bombieri_bound(coefficients, self.monomials, self.dims, self._groups) + fit_error, fit_error


class SpanningError(ValueError):
    """No draw of a variety's points spans the monomials a residual is fitted in."""


def spanning_sample(variety, count, monomials, rng, tries=20):
    """``count`` points of the variety on which the monomials are independent (re-drawn if not).

    Generic points always are; a variety with few points (S⁰ = {±1}) can be drawn short of
    them by chance.

    Raises
    ------
    SpanningError
        If ``tries`` draws all fall short (the monomials are not independent on V; for a
        sampled variety such as the paper's union of Newton roots, the draws need not
        even share one set of independent monomials).
    """
    for _ in range(tries):
        points = variety.sample(count, rng)
        if independent_columns(evaluate_basis(points, monomials, "monomial")).size == monomials.shape[0]:
            return points
    raise SpanningError(f"{monomials.shape[0]} monomials are not independent on the variety's samples")


def residual_bound(residual, points, monomials, dims):
    """:meth:`ResidualFit.bound` for one residual at its own points (see :class:`ResidualFit`)."""
    return ResidualFit(points, monomials, dims).bound(residual)


def psd_part(gram):
    """The PSD part of a symmetric matrix (negative eigenvalues set to zero)."""
    eigval, eigvec = np.linalg.eigh(0.5 * (gram + gram.T))
    return (eigvec * np.clip(eigval, 0.0, None)) @ eigvec.T


def gram_form(basis_blocks, gram_blocks):
    """Σ_b b_bᵀ Q_b b_b at points, from basis blocks (M, G_b) and Gram blocks (G_b, G_b); shape (M,)."""
    return sum(np.sum((values @ gram) * values, axis=1) for values, gram in zip(basis_blocks, gram_blocks))


def fresh_sample_check(sample_set, check_blocks, target, gram, tol, beta=1.0):
    """Check a sampled SOS identity target(y) = Σ_b b(y)ᵀ G_b b(y) on the sample set's fresh samples.

    Parameters
    ----------
    sample_set : SampleSet
    check_blocks : tuple of ndarray
        The Gram basis evaluated at ``sample_set.check_samples``.
    target : ndarray, shape (M,)
        The left-hand side at the check samples.
    gram : tuple of ndarray
        PSD Gram blocks (:func:`psd_part` of the solver's).
    tol : float
        Largest residual accepted, relative to max(1, |β|).
    beta : float
        The certified level, for the relative tolerance (1 for a level-1 identity).

    Returns
    -------
    ok : bool
    residual_max : float
        Largest |residual| on the check samples.
    bound : float
        Rigorous bound of |residual| on the variety (:meth:`ResidualFit.bound`).
    """
    residual = target - gram_form(check_blocks, gram)
    residual_max = float(np.max(np.abs(residual)))
    bound, _ = sample_set.check_fit.bound(residual)
    return residual_max <= tol * max(1.0, abs(beta)), residual_max, bound


@dataclass(frozen=True, eq=False)
class GramBasis:
    """The Gram basis of a sampled SOS certificate, block by block.

    Attributes
    ----------
    family : {"hermite", "monomial"}
        Products of probabilists' Hermite polynomials or monomials.
    exponents : ndarray of int, shape (G, n_coords)
        Exponents of the full basis of degree ≤ t in the variety's coordinates.
    blocks : tuple of (ndarray of int, ndarray)
        For every diagonal block of the Gram matrix: the rows of ``exponents`` it draws
        from, and a matrix (G_b, G_b') whose columns combine them into a basis of their
        restrictions to the variety, orthonormal on a pool of its points
        (coordinate-ring reduction: directions that vanish on the variety, such as
        zᵀz − 1, are dropped).
    """

    family: str
    exponents: np.ndarray
    blocks: tuple

    def __post_init__(self):
        object.__setattr__(self, "exponents", frozen_array(self.exponents, int))
        object.__setattr__(self, "blocks", tuple((frozen_array(rows, int), frozen_array(reduction))
                                                 for rows, reduction in self.blocks))

    @property
    def sizes(self):
        """Side of every Gram block."""
        return tuple(int(reduction.shape[1]) for _, reduction in self.blocks)

    def evaluate(self, points):
        """The basis blocks at points (M, n_coords): a list of arrays (M, G_b').

        Parameters
        ----------
        points : ndarray, shape (M, n_coords)
            Points in the variety's (dimensionless) coordinates.

        Returns
        -------
        list of ndarray, each shape (M, G_b')
            One array per Gram block, in the order of ``blocks``.
        """
        from ..polynomials import evaluate_basis

        values = evaluate_basis(points, self.exponents, self.family)
        return [values[:, rows] @ reduction for rows, reduction in self.blocks]


@dataclass(frozen=True, eq=False)
class SampleSet:
    """Samples of a variety V, the Gram basis restricted to it, and fresh points for the check.

    Attributes
    ----------
    dims : tuple of int
        Ambient dimensions of V's sphere factors.
    samples : ndarray, shape (M, n_coords)
        Points where the identity is imposed.
    check_samples : ndarray, shape (M_check, n_coords)
        Fresh points for the a-posteriori check.
    hilbert : int
        HF_V(2t), the minimum number of samples.
    basis : GramBasis
    fit_exponents : ndarray of int
        Monomials of degree ≤ 2t independent on V (to bound residuals).
    degree : int
        t.
    """

    dims: tuple
    samples: np.ndarray
    check_samples: np.ndarray
    hilbert: int
    basis: GramBasis
    fit_exponents: np.ndarray
    degree: int

    @classmethod
    def draw(cls, variety, degree, family, n_samples, rng, slack_indices=(), hilbert=None):
        """Sample a variety and prepare the basis.

        Parameters
        ----------
        variety : object
            With ``dims``, ``n_coords`` and ``sample(count, rng)`` (count or more points of
            the variety): a :class:`~.varieties.SphereProduct`, or a :class:`SampledVariety`.
        degree : int
            Gram basis degree t (the identity has degree 2t).
        family : {"hermite", "monomial"}
        n_samples : int or float
            An absolute count (int), or a multiple of HF (float).
        rng : numpy.random.Generator
        slack_indices : sequence of int
            Coordinates that are slacks of lifted balls: the Gram matrix is split into
            blocks by the parity of the basis elements in each of them.
        hilbert : int, optional
            HF_V(2t) if already known (it does not depend on the samples).

        Returns
        -------
        SampleSet
        """
        n_coords = variety.n_coords
        identity = monomial_exponents(n_coords, 2 * degree)
        pool = variety.sample(2 * identity.shape[0], rng)
        fit_exponents = fit_monomials(pool, 2 * degree)
        hilbert = fit_exponents.shape[0] if hilbert is None else int(hilbert)
        exponents = monomial_exponents(n_coords, degree)
        parity = np.zeros(exponents.shape[0], dtype=int)
        for bit, index in enumerate(slack_indices):
            parity += (exponents[:, index] % 2) << bit
        values = evaluate_basis(pool, exponents, family)
        blocks = []
        for code in np.unique(parity):
            rows = np.flatnonzero(parity == code)
            # An orthonormal basis of the block's restrictions to V (on the pool): better
            # conditioned for the SDP than a subset of the original elements.
            rank = independent_columns(values[:, rows]).size
            _, _, right = np.linalg.svd(values[:, rows], full_matrices=False)
            blocks.append((rows, right[:rank].T))
        count = math.ceil(n_samples * hilbert) if isinstance(n_samples, float) else int(n_samples)
        if count < 1:
            raise ValueError(f"n_samples must give at least one sample, got {n_samples}")
        samples = variety.sample(count, rng)
        check = spanning_sample(variety, CHECK_POINTS_FACTOR * fit_exponents.shape[0], fit_exponents, rng)
        return cls(tuple(variety.dims), samples, check, hilbert, GramBasis(family, exponents, tuple(blocks)),
                   fit_exponents, int(degree))

    @property
    def digest(self):
        """Digest of the samples (identifies the set in a stored certificate)."""
        return _digest(self.samples)

    @functools.cached_property
    def check_fit(self):
        """The :class:`ResidualFit` of the check samples (factored once)."""
        return ResidualFit(self.check_samples, self.fit_exponents, self.dims)


@dataclass(frozen=True)
class SampledVariety:
    """A variety known only through a sampler (the paper's union of ∂W and Newton roots).

    Attributes
    ----------
    dims : tuple of int
        A label of the coordinates (state and disturbance dimensions).
    n_coords : int
    sampler : callable
        ``sampler(count, rng)`` returns at least ``count`` points of the variety.
    """

    dims: tuple
    n_coords: int
    sampler: object

    def sample(self, count, rng):
        return self.sampler(count, rng)


@dataclass(frozen=True)
class StepOutcome:
    """One certified (or failed) bound of ĝ on a sample set's variety."""

    beta: float
    raw_beta: float
    residual_max: float
    residual_bound: float
    gram: tuple
    status: str
    solve_time: float
    ok: bool
    samples: int
    rows: int
    gram_size: int
    solution: Any = None  # the solver's GramSolution, which the next step's solve may start from


class StepCertifier:
    """A sample set with its Gram SDP: certifies β ≥ ĝ on the variety for a given ĝ.

    Parameters
    ----------
    sample_set : SampleSet
    solver : str
        ``"ipm"`` for :class:`~.ipm.RankOneSDP` on an independent subset of the sample rows
        and the block structure of the basis; any other value is a cvxpy solver name for
        :class:`~.sdp.GramSDP` (the generic formulation, one full Gram matrix).
    solver_options : mapping, optional
    """

    def __init__(self, sample_set, solver="ipm", solver_options=None):
        self.sample_set = sample_set
        self._blocks = sample_set.basis.evaluate(sample_set.samples)
        self._check_blocks = sample_set.basis.evaluate(sample_set.check_samples)
        self._generic = None
        if solver == "ipm":
            self.sdp = RankOneSDP(self._blocks, **dict(solver_options or {}))
        else:
            self.sdp = self._generic = GramSDP(self._blocks, "upper", solver, solver_options)

    @property
    def hilbert(self):
        return self.sample_set.hilbert

    def certify(self, evaluate, tol, start=None):
        """Bound ĝ on the variety.

        Parameters
        ----------
        evaluate : callable
            ĝ at points (M, n_coords) of the variety, shape (M,).
        tol : float
            Largest accepted fresh-sample residual, relative to max(1, β).
        start : StepOutcome, optional
            An outcome of this certifier for a nearby ĝ: the structured solver starts from
            its solution (:meth:`~.ipm.RankOneSDP.solve`).

        Returns
        -------
        StepOutcome
            ``beta`` is the certified bound (β rounded up by the residual bound).

        Raises
        ------
        FloatingPointError
            If ĝ is not finite at the samples.
        """
        warm = getattr(start, "solution", None)
        outcome = self._certify(self.sdp, evaluate, tol, warm)
        if warm is not None and not outcome.ok:
            # A start near the last optimum can stall the method on a step unlike the last:
            # the cold start decides.
            cold = self._certify(self.sdp, evaluate, tol)
            outcome = dataclasses.replace(cold, solve_time=outcome.solve_time + cold.solve_time)
        if not outcome.ok and self._generic is None and self.sdp.rank <= FALLBACK_MAX_ROWS:
            # The structured IPM stalls on rare, badly conditioned steps; the generic
            # formulation with Clarabel is slower but robust, and the same check applies.
            self._generic = GramSDP(self._blocks, "upper", "CLARABEL")
            fallback = self._certify(self._generic, evaluate, tol)
            if fallback.ok or not np.isfinite(outcome.raw_beta):
                outcome = dataclasses.replace(fallback, status=f"{fallback.status} (Clarabel fallback)",
                                              solve_time=outcome.solve_time + fallback.solve_time)
        return outcome

    def _certify(self, sdp, evaluate, tol, start=None):
        sample_set = self.sample_set
        values = evaluate(sample_set.samples)
        if not np.all(np.isfinite(values)):
            raise FloatingPointError("the stage function is not finite on the samples")
        solution = sdp.solve(values, start) if isinstance(sdp, RankOneSDP) else sdp.solve(values)
        sizes = dict(samples=sample_set.samples.shape[0], rows=sdp.rank, gram_size=sdp.gram_size)
        if not np.isfinite(solution.beta):
            return StepOutcome(np.nan, np.nan, np.inf, np.inf, (), solution.status, solution.solve_time, False,
                               **sizes)
        gram = tuple(psd_part(g) for g in solution.gram)
        ok, residual_max, bound = fresh_sample_check(sample_set, self._check_blocks,
                                                     solution.beta - evaluate(sample_set.check_samples), gram, tol,
                                                     solution.beta)
        return StepOutcome(solution.beta + bound, solution.beta, residual_max, bound, gram, solution.status,
                           solution.solve_time, ok, **sizes, solution=solution)
