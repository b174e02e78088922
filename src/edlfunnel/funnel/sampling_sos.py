"""The sampling sum-of-squares funnel (paper Algorithm 1), forward and backward, with checked certificates.

For every step k → k+1 the stage condition of :mod:`edlfunnel.funnel.stage` (the paper's
Appendix A, or its discrete-time counterpart) must hold on the slice boundary B_k and for
every disturbance in W. Divided by ρ_k and in whitened coordinates (B_k = S^{n−1} in z,
W = unit ball in v) the certificate is the quotient-ring identity

.. math:: \\beta_k - \\hat g_k(z, v) = b(z, v, s)^T Q_k\\, b(z, v, s), \\qquad Q_k \\succeq 0,

imposed on samples of a variety V (eq. stage_constraint_final), with ρ_{k+1} = β_k ρ_k
going forward. The paper's multiplier (x̄ᵀx̄)^d becomes (zᵀz)^d ≡ 1 on the whitened
samples; ``d`` therefore only raises the basis degree.

**Disturbance varieties.** ``disturbance_sampling="lifted"`` (default) certifies on
V = S^{n−1} × S^p in (z, v, s), the ball lifted by a slack s with vᵀv + s² = 1: its
projection on v is the whole ball, and the basis b contains s, so the certificate holds
for every w in W without root finding (without s it would claim ĝ ≤ β for all v in R^p).
The same samples then serve every knot. ``"paper"`` certifies on (S^{n−1} × ∂W) ∪
{(z, v) : v ∈ O(z)}, sampled by rescaling and by Newton's method
(:mod:`edlfunnel.funnel.disturbances`), knot by knot, as in the paper.

**How many samples.** The identity has degree 2t; it holds on V as soon as it holds at
HF_V(2t) generic points (the Hilbert function, computed as the rank of the evaluation
matrix on a pool of points of V). The default sample count is ⌈1.5 · HF⌉; the rows are
compressed to an independent set before the solve (:class:`~edlfunnel.funnel.sdp.GramSDP`),
and the basis is reduced to its restriction to V (coordinate-ring reduction).

**Solving.** By default each knot's SDP goes to :class:`~edlfunnel.funnel.ipm.RankOneSDP`,
an interior-point method that works on an independent subset of the sampled rows and
exploits their rank-one structure and the block-diagonal Gram matrix that the slack's
s → −s symmetry allows; ``solver="CLARABEL"`` (or any cvxpy solver) solves the generic
formulation instead, the reference the fast one is checked against.

**Checking and rounding.** After each solve the identity is evaluated on fresh samples
never used in the solve. The residual e = β − ĝ − bᵀQ₊b (Q₊ the PSD part of Q) is a
polynomial of degree ≤ 2t; its coefficients c on a set of monomials independent on V are
fitted on the fresh samples, and since every coordinate is at most 1 in absolute value
on V, |e| ≤ ‖c‖₁ there. The reported level is β + ‖c‖₁. If the fresh-sample residual
exceeds ``tol``, the step is re-solved with twice the samples; a step that still fails
raises :class:`CertificateError` (or is flagged with ``on_failure="flag"``), never
silently returned as certified.

**Backward funnels.** Given a goal slice at the last knot, the largest ρ_k whose slice is
certified to reach ρ_{k+1} is found by bisection on ρ_k (ĝ's terms of degree j scale like
ρ_k^{j/2}), each trial one SDP with the same fixed matrix.

Limits of the guarantee: the certificate is for the Taylor polynomial of the dynamics, and
with ``stage="paper"`` for a condition that is first order in Δt. :func:`monte_carlo` and
:func:`~edlfunnel.funnel.falsifier.falsify` measure what that leaves out.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.linalg import eigh, qr

from .._checks import as_generator
from ..ellipsoids import Ellipsoid
from ..polynomials import BASIS_FAMILIES, evaluate_basis, monomial_exponents
from .disturbances import paper_disturbance_samples
from .ipm import RankOneSDP, independent_rows
from .result import CertificateError, Funnel
from .sdp import GramSDP
from .stage import build_stages
from .varieties import SphereProduct

__all__ = ["sampling_sos", "SampleSet"]

DIRECTIONS = ("forward", "backward")
_FALLBACK_MAX_ROWS = 300
DISTURBANCE_SAMPLING = ("lifted", "paper")
FAILURE_MODES = ("raise", "flag")


@dataclass(frozen=True)
class SampleSet:
    """Samples of a variety V and the Gram basis restricted to it.

    Attributes
    ----------
    samples : ndarray, shape (M, n_coords)
        Points where the identity is imposed.
    check_samples : ndarray, shape (M_check, n_coords)
        Fresh points for the a-posteriori check.
    hilbert : int
        HF_V(2t), the minimum number of samples.
    exponents : ndarray, shape (G, n_coords)
        Full basis of degree ≤ t.
    blocks : tuple of (ndarray of int, ndarray)
        For every diagonal block of the Gram matrix: the rows of ``exponents`` it uses and
        the reduction matrix (G_b, G_b reduced) onto its restriction to V.
    family : str
    fit_values, fit_pinv : ndarray
        Monomials of degree ≤ 2t independent on V, at the check samples, and the
        pseudo-inverse used to fit residual polynomials.
    """

    samples: np.ndarray
    check_samples: np.ndarray
    hilbert: int
    exponents: np.ndarray
    blocks: tuple
    family: str
    fit_values: np.ndarray
    fit_pinv: np.ndarray

    def basis_blocks(self, points):
        """The reduced basis blocks at points, a list of arrays (M, G_b)."""
        values = evaluate_basis(points, self.exponents, self.family)
        return [values[:, rows] @ reduction for rows, reduction in self.blocks]

    def basis(self, points):
        """The reduced Gram basis at points, blocks side by side, shape (M, G_reduced)."""
        return np.concatenate(self.basis_blocks(points), axis=1)

    @classmethod
    def draw(cls, sampler, n_coords, degree, family, n_samples, rng, hilbert=None, slack_index=None):
        """Sample V with ``sampler(count, rng)`` (``count`` or more points of V) and prepare the basis.

        ``n_samples`` is an absolute count when it is an int, and a multiple of HF when it
        is a float. With ``slack_index``, the coordinate s of a lifted ball: the stage
        function does not depend on s, so the certificate is invariant under s → −s and the
        Gram matrix can be taken block diagonal, with the basis elements even in s in one
        block and the odd ones in the other (averaging any certificate over the symmetry
        gives one of this form).
        """
        identity_monomials = monomial_exponents(n_coords, 2 * degree)
        pool = sampler(2 * identity_monomials.shape[0], rng)
        monomials = evaluate_basis(pool, identity_monomials, "monomial")
        # Rank of the identity-degree evaluation matrix = HF; the pivots give monomials
        # independent on V, used to fit (and bound) residual polynomials.
        _, r_factor, pivots = qr(monomials, mode="economic", pivoting=True)
        diagonal = np.abs(np.diag(r_factor))
        rank = int(np.sum(diagonal > diagonal[0] * 1e-9))
        hilbert = rank if hilbert is None else hilbert
        exponents = monomial_exponents(n_coords, degree)
        if slack_index is None:
            groups = [np.arange(exponents.shape[0])]
        else:
            parity = exponents[:, slack_index] % 2
            groups = [np.flatnonzero(parity == 0), np.flatnonzero(parity == 1)]
        values = evaluate_basis(pool, exponents, family)
        blocks = []
        for rows in groups:
            _, singular, right = np.linalg.svd(values[:, rows], full_matrices=False)
            blocks.append((rows, right[singular > singular[0] * 1e-9].T))
        count = math.ceil(n_samples * hilbert) if isinstance(n_samples, float) else int(n_samples)
        if count < 1:
            raise ValueError(f"n_samples must be positive, got {n_samples}")
        samples = sampler(count, rng)
        check = sampler(max(2 * rank, 50), rng)
        fit_values = evaluate_basis(check, identity_monomials[pivots[:rank]], "monomial")
        return cls(samples, check, hilbert, exponents, tuple(blocks), family, fit_values, np.linalg.pinv(fit_values))


@dataclass(frozen=True)
class _StepOutcome:
    beta: float
    raw_beta: float
    residual_max: float
    residual_bound: float
    status: str
    solve_time: float
    ok: bool
    samples: int
    rows: int
    gram_size: int


class _Certifier:
    """A sample set with its Gram SDP: certifies β ≥ ĝ on the variety for a given ĝ.

    ``solver="ipm"`` uses :class:`~edlfunnel.funnel.ipm.RankOneSDP` on an independent subset
    of the sample rows and the block structure of the basis; any other value is a cvxpy
    solver name for :class:`~edlfunnel.funnel.sdp.GramSDP` (the generic formulation, with a
    full Gram matrix).
    """

    def __init__(self, sample_set, solver, solver_options):
        self.sample_set = sample_set
        self._blocks = sample_set.basis_blocks(sample_set.samples)
        self._generic = None
        if solver == "ipm":
            self.rows = independent_rows(self._blocks)
            self.sdp = RankOneSDP([b[self.rows] for b in self._blocks], **dict(solver_options or {}))
        else:
            self.rows = slice(None)
            self.sdp = self._generic = GramSDP(np.concatenate(self._blocks, axis=1), "upper", solver, solver_options)

    def certify(self, evaluate, tol):
        outcome = self._certify(self.sdp, self.rows, evaluate, tol)
        if not outcome.ok and self._generic is None and self.sdp.rank <= _FALLBACK_MAX_ROWS:
            # The structured IPM stalls on rare, badly conditioned steps; the generic
            # formulation with Clarabel is slower but robust, and the same check applies.
            # (Above a few hundred rows the generic solve costs seconds to minutes: there
            # a failed step is reported, not retried.)
            self._generic = GramSDP(np.concatenate(self._blocks, axis=1), "upper", "CLARABEL")
            fallback = self._certify(self._generic, slice(None), evaluate, tol)
            if fallback.ok or not np.isfinite(outcome.raw_beta):
                outcome = dataclasses.replace(fallback, status=f"{fallback.status} (Clarabel fallback)",
                                              solve_time=outcome.solve_time + fallback.solve_time)
        return outcome

    def _certify(self, sdp, rows, evaluate, tol):
        sample_set = self.sample_set
        values = evaluate(sample_set.samples[rows])
        if not np.all(np.isfinite(values)):
            raise FloatingPointError("the stage function is not finite on the samples")
        solution = sdp.solve(values)
        sizes = dict(samples=sample_set.samples.shape[0], rows=sdp.rank, gram_size=sdp.gram_size)
        if not np.isfinite(solution.beta):
            return _StepOutcome(np.nan, np.nan, np.inf, np.inf, solution.status, solution.solve_time, False, **sizes)
        eigval, eigvec = np.linalg.eigh(solution.gram)
        gram_psd = (eigvec * np.clip(eigval, 0.0, None)) @ eigvec.T
        basis = sample_set.basis(sample_set.check_samples)
        residual = solution.beta - evaluate(sample_set.check_samples) - np.einsum("mi,ij,mj->m", basis, gram_psd, basis)
        coefficients = sample_set.fit_pinv @ residual
        fit_error = float(np.max(np.abs(sample_set.fit_values @ coefficients - residual)))
        residual_max = float(np.max(np.abs(residual)))
        bound = float(np.sum(np.abs(coefficients))) + fit_error
        ok = residual_max <= tol * max(1.0, abs(solution.beta))
        return _StepOutcome(solution.beta + bound, solution.beta, residual_max, bound, solution.status,
                            solution.solve_time, ok, **sizes)


def _goal_level(problem, goal):
    if isinstance(goal, Ellipsoid):
        if goal.dim != problem.system.n or np.any(goal.center != 0):
            raise ValueError(f"goal must be an Ellipsoid of deviations of dimension {problem.system.n}, centred at 0")
        # F_N inside the goal: max over F_N of the goal's form is rho * lambda_max(G, P_N) <= 1.
        return 1.0 / float(eigh(goal.shape, problem.P[-1], eigvals_only=True)[-1])
    if goal is None or not np.isfinite(goal) or goal <= 0:
        raise ValueError("direction='backward' needs goal: an Ellipsoid of final deviations or a positive level")
    return float(goal)


def sampling_sos(
    problem,
    *,
    direction="forward",
    goal=None,
    initial_level=None,
    stage="paper",
    disturbance_sampling="lifted",
    order=3,
    d=0,
    basis="hermite",
    n_samples=None,
    sample_factor=1.5,
    seed=0,
    solver="ipm",
    solver_options=None,
    tol=1e-6,
    max_rounds=2,
    on_failure="raise",
    backward_rtol=1e-4,
):
    """Sampling-SOS funnel (paper Algorithm 1), forward or backward.

    Parameters
    ----------
    problem : FunnelProblem
    direction : {"forward", "backward"}
        ``"forward"``: ρ_1 from the initial set (eq. initial_constraint), then the smallest
        certified ρ_{k+1} at every step. ``"backward"``: ρ_N from ``goal``, then the largest
        certified ρ_k whose slice reaches ρ_{k+1}.
    goal : Ellipsoid or float, optional
        Backward only: the goal set of final deviations (ρ_N is the largest level with
        F_N inside it), or ρ_N itself.
    initial_level : float, optional
        Forward only: ρ_1 itself, instead of the smallest level containing the initial set.
    stage : {"paper", "discrete"}
        The stage condition (:mod:`edlfunnel.funnel.stage`).
    disturbance_sampling : {"lifted", "paper"}
        How W enters the certificate (module docstring). ``"paper"`` needs ``stage="paper"``.
    order : int
        Taylor order r of the dynamics (of the closed loop for ``"paper"``, of the RK4 step
        map for ``"discrete"``).
    d : int
        Exponent of the paper's multiplier (x̄ᵀx̄)^d; raises the Gram basis degree by d.
    basis : {"hermite", "monomial"}
        Family of the Gram basis ñ (same span, different conditioning).
    n_samples : int, optional
        Samples per step; default ⌈sample_factor · HF⌉.
    sample_factor : float
        Safety factor on the Hilbert function value HF.
    seed : int or numpy.random.Generator
        Seed of every random choice.
    solver : str
        ``"ipm"`` (default): the structured interior-point method of
        :mod:`edlfunnel.funnel.ipm`; or a cvxpy solver name (``"CLARABEL"``, ``"SCS"``) for
        the generic formulation, the reference the fast one is checked against.
    solver_options : dict, optional
        Passed to :class:`~edlfunnel.funnel.ipm.RankOneSDP` or to the cvxpy solver.
    tol : float
        Largest accepted fresh-sample residual, relative to max(1, β).
    max_rounds : int
        Re-solves with twice the samples when a check fails.
    on_failure : {"raise", "flag"}
        A step that never passes its check raises :class:`CertificateError`, or (``"flag"``)
        keeps its best-effort level and the funnel is returned with ``certified=False``.
    backward_rtol : float
        Relative bracket width at which the backward bisection stops (it returns the
        certified lower end).

    Returns
    -------
    Funnel
        ``method="sampling_sos"``; ``diagnostics`` has one row per knot: samples,
        independent_rows, gram_size, beta (raw SDP value), residual_max, residual_bound,
        status, solve_time, sdp_solves, rounds, certified, and the Newton report for
        ``disturbance_sampling="paper"``.

    Raises
    ------
    CertificateError
        If a step's SDP fails or its certificate does not check out (``on_failure="raise"``).
    ValueError
        On invalid options.
    """
    for name, value, allowed in (("direction", direction, DIRECTIONS), ("basis", basis, BASIS_FAMILIES),
                                 ("disturbance_sampling", disturbance_sampling, DISTURBANCE_SAMPLING),
                                 ("on_failure", on_failure, FAILURE_MODES)):
        if value not in allowed:
            raise ValueError(f"{name} must be one of {allowed}, got {value!r}")
    if int(d) != d or d < 0:
        raise ValueError(f"d must be a non-negative integer, got {d}")
    system = problem.system
    paper_disturbances = disturbance_sampling == "paper" and system.p > 0
    if paper_disturbances and stage != "paper":
        raise ValueError("disturbance_sampling='paper' needs stage='paper' (Appendix B differentiates that stage)")
    start = time.perf_counter()
    rng = as_generator(seed)
    stages = build_stages(problem, stage, order)
    stage_time = time.perf_counter() - start
    degree = math.ceil(stages[0].degree / 2) + int(d)
    requested = float(sample_factor) if n_samples is None else int(n_samples)

    def certifier_for(sampler, n_coords, count, hilbert=None):
        slack = n_coords - 1 if system.p and not paper_disturbances else None
        sample_set = SampleSet.draw(sampler, n_coords, degree, basis, count, rng, hilbert, slack)
        return _Certifier(sample_set, solver, solver_options)

    if paper_disturbances:
        shared = None
    else:
        variety = SphereProduct((system.n,) + ((system.p + 1,) if system.p else ()))
        shared = certifier_for(variety.sample, variety.n_coords, requested)

    newton_rows = []
    solver_time = 0.0
    solves = 0

    def bound(k, rho_k):
        """Certified upper bound of ĝ_k on its variety at level rho_k, with re-sampling rounds."""
        nonlocal shared, solver_time, solves
        evaluate = lambda y: stages[k].values(y, rho_k)  # noqa: E731
        if paper_disturbances:
            reports = []

            def sampler(count, generator):
                points, report = paper_disturbance_samples(stages[k], rho_k, count, generator)
                reports.append(report)
                return points

            certifier = certifier_for(sampler, system.n + system.p, requested)
        else:
            certifier = shared
        rounds = 0
        while True:
            outcome = certifier.certify(evaluate, tol)
            solver_time += outcome.solve_time
            solves += 1
            if outcome.ok or rounds >= max_rounds:
                break
            rounds += 1
            doubled = 2 * certifier.sample_set.samples.shape[0]
            if paper_disturbances:
                certifier = certifier_for(sampler, system.n + system.p, doubled)
            else:
                certifier = shared = certifier_for(variety.sample, variety.n_coords, doubled,
                                                   certifier.sample_set.hilbert)
        if paper_disturbances:
            newton_rows.append(dict(knot=k, affine_in_w=int(all(r.affine for r in reports)),
                                    newton_starts=sum(r.starts for r in reports),
                                    roots_inside=sum(r.inside for r in reports),
                                    newton_failed=sum(r.failed for r in reports)))
        return outcome, rounds

    def accept(k, outcome):
        if outcome.ok:
            return
        message = (f"step {k} -> {k + 1}: certificate not verified (status {outcome.status}, fresh-sample "
                   f"residual {outcome.residual_max:.3g} > tol {tol:g}, {outcome.samples} samples)")
        if on_failure == "raise" or not np.isfinite(outcome.raw_beta):
            raise CertificateError(message, knot=k)

    N = problem.n_knots
    rho = np.empty(N)
    rows = [None] * N
    if direction == "forward":
        rho[0] = problem.initial_rho() if initial_level is None else float(initial_level)
        if not rho[0] > 0 or not np.isfinite(rho[0]):
            raise ValueError(f"initial_level must be positive and finite, got {initial_level}")
        for k in range(N - 1):
            solves_before = solves
            try:
                outcome, rounds = bound(k, rho[k])
            except FloatingPointError as err:
                raise CertificateError(f"step {k} -> {k + 1}: {err} (rho_k = {rho[k]:.3g})", knot=k) from None
            accept(k, outcome)
            beta = outcome.beta if outcome.ok else outcome.raw_beta
            if not beta > 0:
                raise CertificateError(f"step {k} -> {k + 1}: non-positive level beta = {beta:.3g}", knot=k)
            rho[k + 1] = beta * rho[k]
            rows[k + 1] = _row(outcome, rounds, solves - solves_before)
        rows[0] = _initial_row("initial set")
    else:
        rho[-1] = _goal_level(problem, goal)
        for k in range(N - 2, -1, -1):
            solves_before = solves
            try:
                rho[k], outcome, rounds = _largest_level(lambda r, k=k: bound(k, r), rho[k + 1], backward_rtol)
            except CertificateError as err:
                raise CertificateError(f"step {k} -> {k + 1}: {err}", knot=k) from None
            accept(k, outcome)
            rows[k] = _row(outcome, rounds, solves - solves_before)
        rows[-1] = _initial_row("goal")
    diagnostics = pd.DataFrame(rows)
    if newton_rows:
        newton = pd.DataFrame(newton_rows).groupby("knot").agg(
            dict(affine_in_w="max", newton_starts="sum", roots_inside="sum", newton_failed="sum"))
        step_knot = np.arange(N) - 1 if direction == "forward" else np.arange(N)
        diagnostics = pd.concat([diagnostics, newton.reindex(step_knot).reset_index(drop=True).fillna(0).astype(int)],
                                axis=1)
    options = dict(direction=direction, stage=stage, disturbance_sampling=disturbance_sampling if system.p else None,
                   order=order, d=d, basis=basis, gram_degree=degree, n_samples=n_samples,
                   sample_factor=sample_factor, hilbert=None if shared is None else shared.sample_set.hilbert,
                   seed=seed if not isinstance(seed, np.random.Generator) else "generator", solver=solver, tol=tol,
                   max_rounds=max_rounds)
    if direction == "backward":
        options["initial_set_inside"] = bool(problem.initial_rho() <= rho[0])
    return Funnel(
        t=problem.t, rho=rho, P=problem.P, reference=problem.reference, method="sampling_sos",
        certified=bool(diagnostics["certified"].all()), diagnostics=diagnostics, options=options,
        timing=dict(total=time.perf_counter() - start, stages=stage_time, solver=solver_time, sdp_solves=solves),
    )


def _row(outcome, rounds, solves):
    return dict(samples=outcome.samples, independent_rows=outcome.rows, gram_size=outcome.gram_size,
                beta=outcome.raw_beta, residual_max=outcome.residual_max, residual_bound=outcome.residual_bound,
                status=outcome.status, solve_time=outcome.solve_time, sdp_solves=solves, rounds=rounds,
                certified=bool(outcome.ok))


def _initial_row(status):
    return dict(samples=0, independent_rows=0, gram_size=0, beta=np.nan, residual_max=0.0, residual_bound=0.0,
                status=status, solve_time=0.0, sdp_solves=0, rounds=0, certified=True)


def _largest_level(bound, rho_next, rtol, max_expansions=40):
    """Largest ρ with certified ρ · β(ρ) ≤ ρ_next, by bracketing and bisection in log ρ.

    Returns the certified lower end of the final bracket and its outcome.
    """
    def feasible(r):
        try:
            outcome, rounds = bound(r)
        except FloatingPointError:  # a level so large that the stage model overflows
            return False, None, 0
        return outcome.ok and r * outcome.beta <= rho_next, outcome, rounds

    ok, guess, _ = feasible(rho_next)
    rho_try = rho_next / guess.beta if guess is not None and np.isfinite(guess.beta) and guess.beta > 0 else rho_next
    ok, outcome, rounds = feasible(rho_try)
    lo = hi = None
    if ok:
        lo, best = rho_try, (outcome, rounds)
        for _ in range(max_expansions):
            trial = lo * 2.0
            ok, outcome, rounds = feasible(trial)
            if not ok:
                hi = trial
                break
            lo, best = trial, (outcome, rounds)
        else:
            raise CertificateError("backward step: the level grows without bound (the slice is never limiting)")
    else:
        hi = rho_try
        for _ in range(max_expansions):
            trial = hi / 2.0
            ok, outcome, rounds = feasible(trial)
            if ok:
                lo, best = trial, (outcome, rounds)
                break
            hi = trial
        else:
            raise CertificateError(f"backward step: no level certified to reach rho_next = {rho_next:.3g}")
    while hi / lo - 1.0 > rtol:
        middle = math.sqrt(lo * hi)
        ok, outcome, rounds = feasible(middle)
        if ok:
            lo, best = middle, (outcome, rounds)
        else:
            hi = middle
    return lo, best[0], best[1]
