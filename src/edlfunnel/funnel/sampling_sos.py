"""The sampling sum-of-squares funnel (paper Algorithm 1), forward and backward, with checked certificates.

For every step k → k+1 the stage condition of :mod:`edlfunnel.funnel.stage` must hold on
the slice and for every disturbance in W. Divided by ρ_k and in whitened coordinates
(the slice is the unit ball in z, W the unit ball in v) the certificate is the
quotient-ring identity

.. math:: \\beta_k - \\hat g_k(z, v) = b(y)^T Q_k\\, b(y), \\qquad Q_k \\succeq 0,

imposed on samples of a variety (eq. stage_constraint_final), see
:mod:`edlfunnel.sampled.certificate`. The paper's multiplier (x̄ᵀx̄)^d becomes (zᵀz)^d ≡ 1
on the whitened samples; ``d`` therefore only raises the basis degree.

**Varieties.** :class:`~.varieties.FunnelVariety`: the slice boundary S^{n−1}, or the whole
ball lifted by a slack (S^n), times W lifted by a slack (S^p), so that the certificate
covers every w in W without root finding (``disturbance_sampling="lifted"``, default); the
same samples then serve every knot. ``"paper"`` certifies on (S^{n−1} × ∂W) ∪
{(z, v) : v ∈ O(z)}, sampled knot by knot by rescaling and Newton's method
(:mod:`edlfunnel.funnel.disturbances`), as in the paper.

**From the model to the exact step.** With the discrete stage (default) every step's
level is ρ_{k+1} = ½ (√(2 β_k ρ_k) + E_k)², with β_k the certified bound of the Taylor
model and E_k the rigorous bound of the Taylor remainder of the exact RK4 step
(:class:`~.stage.DiscreteStage`). Where the model's step map is proved injective on the
slice, certifying its boundary covers the whole slice; elsewhere the ball itself is
certified (``interior="auto"``). A step whose remainder exceeds its model's level, or whose
level exceeds ``max_level``, is refused: the slice has left the region where the model
means anything. The resulting funnel is ``certified``: no trajectory of the closed loop
sampled at the knots (one RK4 step of the tracking law per interval) leaves a slice, from
any initial state in S₁ and under any w in W.

**How many samples.** HF_V(2t) generic points (the Hilbert function, computed as the rank
of the evaluation matrix on a pool of points); the default count is ⌈1.5 · HF⌉, and the
rows are reduced to an independent subset before the solve.

**Solving, checking, rounding.** :class:`~.certificate.StepCertifier`: the structured
interior-point method (:mod:`edlfunnel.sampled.ipm`) or a cvxpy solver; the identity is
then checked on fresh samples and β rounded up by a rigorous bound on its residual. If
the fresh-sample residual exceeds ``tol``, the step is re-solved with twice the samples; a
step that still fails raises :class:`~.result.CertificateError` (or is flagged with
``on_failure="flag"``), never silently returned as certified.

**Backward funnels.** Given a goal slice at the last knot, the largest ρ_k whose slice is
certified to reach ρ_{k+1} is found by bisection on ρ_k, each trial one SDP with the same
fixed matrix.

Every certificate is stored in the result (:class:`~.result.StepCertificate`) and can be
re-checked on new samples with :func:`~.verify.verify`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time

import numpy as np
from scipy.linalg import eigh

from .._checks import random_start
from ..ellipsoids import Ellipsoid
from ..progress import progress_bar
from ..sampled.certificate import SampledVariety, SpanningError, StepCertifier
from .claims import describe_claim, expected_claim, seal
from .disturbances import paper_disturbance_samples
from .._threads import single_blas_thread
from .linear import linear_stage_ratios
from .options import SamplingSOSOptions, with_overrides
from .programs import Solve, StepPrograms, StepResult
from .result import (CertificateError, Funnel, StepCertificate, check_time_limit, empty_record, funnel_timing,
                     last_record, model_failure)
from .stage import (PREDICTION_MARGIN, PREDICTION_WINDOW, DiscreteStage, batch_step_models, build_stages,
                    evaluate_step_models, install_step_models, linear_step_maps, step_model_batch)
from .workers import ModelWorker, default_workers
from ..sampled.varieties import FunnelVariety

__all__ = ["sampling_sos", "goal_level"]


def _step_programs(options, degree, rng):
    """The fixed-shape programs of one funnel: a :class:`~edlfunnel.sampled.StepCertifier` per variety."""
    return StepPrograms(options, degree, rng,
                        lambda sample_set: StepCertifier(sample_set, options.solver, options.solver_options))


def _solve_step(stage, rho, interior, programs, options):
    """The certified bound of the stage's model at level ρ_k on the slice (boundary or ball), with its rounds.

    Returns
    -------
    Rounds, dict
        The solves, and the Newton counts of the paper's disturbance sampling (else empty).
    """
    variety = FunnelVariety(stage.n, stage.p, interior)
    evaluate = lambda y: stage.values(*variety.split(y), rho)  # noqa: E731

    def attempt(sample_set, certifier, warm):
        outcome = certifier.certify(evaluate, options.tol, warm)
        usable = outcome.solution is not None and np.isfinite(outcome.raw_beta)
        return Solve(outcome.ok, outcome, outcome.solve_time, outcome if usable else None)

    if not (options.disturbance_sampling == "paper" and stage.p > 0):
        return programs.solve(interior, variety, attempt), {}
    reports = []

    def sampler(count, rng):
        points, report = paper_disturbance_samples(stage, rho, count, rng)
        reports.append(report)
        return points

    rounds = programs.solve(interior, SampledVariety((stage.n, stage.p), stage.n + stage.p, sampler), attempt,
                            per_step=True)
    newton = dict(affine_in_w=int(all(r.affine for r in reports)), newton_starts=sum(r.starts for r in reports),
                  roots_inside=sum(r.inside for r in reports), newton_failed=sum(r.failed for r in reports))
    return rounds, newton


def goal_level(problem, goal):
    """ρ_N of a backward funnel: ``goal`` itself, or the largest level with F_N inside an Ellipsoid goal.

    Parameters
    ----------
    problem : FunnelProblem
    goal : Ellipsoid or float
        An Ellipsoid of final deviations (centred at 0), or a positive level.

    Returns
    -------
    float
    """
    if isinstance(goal, Ellipsoid):
        if goal.dim != problem.system.n or np.any(goal.center != 0):
            raise ValueError(f"goal must be an Ellipsoid of deviations of dimension {problem.system.n}, centred at 0")
        # F_N inside the goal: max over F_N of the goal's form is rho * lambda_max(G, P_N) <= 1.
        return 1.0 / float(eigh(goal.matrix, problem.P[-1], eigvals_only=True)[-1])
    return float(goal)


def sampling_sos(problem, options=None, **overrides):
    """Sampling-SOS funnel (paper Algorithm 1), forward or backward.

    Parameters
    ----------
    problem : FunnelProblem
    options : SamplingSOSOptions, optional
        Every option, with its meaning and default (see :class:`~.options.SamplingSOSOptions`).
    **overrides
        Options given by name, e.g. ``sampling_sos(problem, order=2, stage="paper")``.

    Returns
    -------
    Funnel
        ``method="sampling_sos"``; ``guarantee`` is ``"exact step"`` for the discrete stage
        with its remainder bounded (the default), ``"Taylor model"`` without the remainder,
        ``"first-order condition"`` for the paper's stage; ``certified`` only for the
        first, when every step checked out and the initial set lies in the first slice.
        One :class:`~.result.StepCertificate` per step in ``certificates``.

    Raises
    ------
    CertificateError
        If a step's SDP fails, its certificate does not check out, its remainder exceeds its
        model's level, or its level exceeds ``max_level`` (with ``on_failure="raise"``),
        naming the knot; its ``funnel`` holds the steps that did certify.
    ValueError, TypeError
        On invalid options (named), or a reference the paper's stage cannot use.

    Examples
    --------
    >>> from edlfunnel.scenarios import dubins
    >>> funnel = sampling_sos(dubins(n_knots=11), order=3)
    >>> funnel.certified, funnel.guarantee
    (True, 'exact step')
    """
    options = with_overrides(SamplingSOSOptions, options, overrides).resolved(problem)
    # The whole funnel on one BLAS thread, not only its SDPs: the Taylor models and checks
    # are small kernels too, and the levels then do not depend on OPENBLAS_NUM_THREADS.
    with single_blas_thread():
        if options.shapes == "optimized":
            from .shapes import optimized_funnel

            return optimized_funnel(problem, options)
        return _fixed_shape_funnel(problem, options)


class _FixedShapeSteps:
    """What the forward and the backward driver share: one funnel's stages, programs, levels and steps."""

    def __init__(self, problem, options, rng):
        self.problem, self.options = problem, options
        self.stages = build_stages(problem, options.stage, options.order, options.bounds_remainder, options.substeps)
        degree = math.ceil(self.stages[0].degree / 2) + options.d
        self.programs = _step_programs(options, degree, rng)
        N = problem.n_knots
        self.solves, self.solve_times = np.zeros(N - 1, dtype=int), np.zeros(N - 1)
        self.rho, self.steps = np.empty(N), [None] * (N - 1)

    def step(self, k, rho_k):
        """Certify step k at level ρ_k, counting its solves."""
        result = _certify_step(self.stages[k], rho_k, self.programs, self.options)
        if result.rounds is not None:
            self.solves[k] += result.rounds.solves
            self.solve_times[k] += result.rounds.solve_time
        return dataclasses.replace(result, taylor_models=getattr(self.stages[k], "evaluations", math.nan))


def _forward_levels(run, start, bar):
    """ρ_0 from the initial set, then every ρ_{k+1} from ρ_k (the paper's Algorithm 1)."""
    problem, options, stages = run.problem, run.options, run.stages
    run.rho[0] = problem.initial_rho() if options.initial_level is None else options.initial_level
    discrete = isinstance(stages[0], DiscreteStage)
    parallel = discrete and (default_workers() if options.workers is None else options.workers) > 1
    with ModelWorker(functools.partial(batch_step_models, problem), parallel) as worker:
        predictor = _LevelPredictor(problem, stages, run.rho[0], worker) if discrete else None
        for k in range(problem.n_knots - 1):
            check_time_limit(k, options, start)
            if predictor is not None:
                predictor.prepare(k, run.rho[k])
            run.steps[k] = result = run.step(k, run.rho[k])
            _accept(k, result, options)
            run.rho[k + 1] = result.ratio * run.rho[k]
            bar.update()


def _backward_levels(run, start, bar):
    """ρ_N from the goal, then every ρ_k, the largest whose certified image fits in ρ_{k+1}."""
    options = run.options
    run.rho[-1] = goal_level(run.problem, options.goal)
    for k in range(run.problem.n_knots - 2, -1, -1):
        check_time_limit(k, options, start)
        try:
            run.rho[k], run.steps[k] = _largest_level(lambda r, k=k: run.step(k, r), run.rho[k + 1],
                                                      options.backward_rtol, k)
        except CertificateError:
            if options.on_failure == "raise":
                raise
            # No level checks out: the largest whose (unchecked) step reaches ρ_{k+1},
            # flagged as the forward steps are (best effort).
            run.rho[k], run.steps[k] = _largest_level(lambda r, k=k: run.step(k, r), run.rho[k + 1],
                                                      options.backward_rtol, k, checked=False)
        _accept(k, run.steps[k], options)
        bar.update()


def _fixed_shape_funnel(problem, options):
    """The greedy funnel with the problem's shapes (the paper's method), forward or backward."""
    start = time.perf_counter()
    rng, seed = random_start(options.seed)
    run = _FixedShapeSteps(problem, options, rng)
    forward = options.direction == "forward"
    N = problem.n_knots
    bar = progress_bar(total=N - 1, description="sampling SOS", progress=options.progress)
    try:
        (_forward_levels if forward else _backward_levels)(run, start, bar)
    except CertificateError as error:
        # Hand back what did certify: the steps before the failing one (after it, backward).
        k = error.knot
        done = slice(0, k) if forward else slice(k + 1, N - 1)
        if k is not None and done.stop > done.start:
            knots = slice(0, k + 1) if forward else slice(k + 1, N)
            error.funnel = _assemble(problem.segment(knots.start, knots.stop), options, seed, run.rho[knots],
                                     run.steps[done], run.solves[done], run.solve_times[done],
                                     time.perf_counter() - start)
        raise
    finally:
        bar.close()
    return _assemble(problem, options, seed, run.rho, run.steps, run.solves, run.solve_times,
                     time.perf_counter() - start)


def _certify_step(stage, rho_k, programs, options):
    """Certify one step at level ρ_k: the model's bound, the remainder, and the level of the exact step."""
    discrete = isinstance(stage, DiscreteStage)
    injective = None
    boundary = FunnelVariety(stage.n, stage.p)
    try:
        if discrete:
            model = stage.model(rho_k)
            injective = model.injective
            if stage.bounds_remainder and not (np.isfinite(model.interval) and np.isfinite(model.tail)):
                return StepResult(False, "the slice leaves the domain of the dynamics' Taylor model "
                                         f"(level {rho_k:.3g}): no remainder bound exists", math.nan, boundary,
                                  injective)
        interior = discrete and (options.interior == "ball" or not injective)
        rounds, newton = _solve_step(stage, rho_k, interior, programs, options)
    except FloatingPointError as err:  # the stage overflows on the samples: a slice far too large
        return StepResult(False, f"{err} (level {rho_k:.3g})", math.nan, boundary, injective)
    except SpanningError as err:  # the residual cannot be checked on the variety's samples
        return StepResult(False, f"the fresh samples cannot check the residual: {err}", math.nan, boundary,
                          injective)
    outcome = rounds.solve.solution
    result = functools.partial(StepResult, variety=FunnelVariety(stage.n, stage.p, interior), injective=injective,
                               rounds=rounds, newton=newton)
    if not np.isfinite(outcome.raw_beta):
        return result(False, f"the SDP failed (status {outcome.status})", math.nan)
    bound = outcome.beta if outcome.ok else outcome.raw_beta
    ok, failure = outcome.ok, ""
    if not ok:
        failure = (f"certificate not verified (status {outcome.status}, fresh-sample residual "
                   f"{outcome.residual_max:.3g} > tol {options.tol:g}, {outcome.samples} samples)")
    if not bound > 0:
        return result(False, f"non-positive level beta = {bound:.3g}", math.nan)
    remainder = math.nan
    if discrete:
        ratio = stage.level(bound, rho_k) / rho_k
        if stage.bounds_remainder:
            remainder = ratio * rho_k - bound * rho_k
            if remainder > bound * rho_k:
                ok, failure = False, model_failure(remainder, bound * rho_k, stage.order, options)
    else:
        ratio = bound
    if options.max_level is not None and ratio * rho_k > options.max_level:
        ok, failure = False, f"level {ratio * rho_k:.3g} exceeds max_level {options.max_level:g}"
    return result(ok, failure, ratio, remainder=remainder)


def _accept(k, step, options):
    if step.ok:
        return
    if options.on_failure == "raise" or not np.isfinite(step.ratio):
        raise CertificateError(f"step {k} -> {k + 1}: {step.failure}", knot=k)



class _LevelPredictor:
    """Predicts the forward levels so that the steps' Taylor models are evaluated in batches, ahead of time.

    The prediction is the linearised funnel from the current level (the linear step map
    A_k and disturbance map E_k of the model at order 1): ρ_{k+1} ≈ (√(β_k ρ_k) + √d_k)²,
    β_k = λ_max(A_kᵀ P_{k+1} A_k, P_k), d_k = ½ σ_max(C_{k+1}ᵀ E_k L_W)², times
    :data:`~.stage.PREDICTION_MARGIN` and times the growth the actual levels showed beyond
    the prediction so far.

    At an anchor (a knot whose actual level is known) the models of the next
    :data:`~.stage.PREDICTION_WINDOW` steps are evaluated at once, and the following window
    is submitted to the :class:`~.workers.ModelWorker`, predicted from the same anchor.
    When the steps reach that window and its first level lies below its prediction, its
    models are taken (from the second process, which computed them while this one solved
    the SDPs) and the next window is submitted, predicted from there; when an actual level
    exceeds its prediction, the knot becomes a new anchor and what was submitted is
    dropped. The batches and their levels depend on the levels alone, never on where or
    when they were computed, so a run with a worker process and one without give the same
    bits.
    """

    def __init__(self, problem, stages, rho0, worker):
        self.stages, self.worker = stages, worker
        n, p = stages[0].n, stages[0].p
        self.beta, _ = linear_stage_ratios(problem, "discrete")
        self.disturbance = np.zeros(len(stages))
        if p:
            maps = linear_step_maps(problem, whiten_disturbance=True)[:, :, n:]
            self.disturbance = np.array([0.5 * np.linalg.norm(np.linalg.cholesky(problem.P[k + 1]).T @ E, 2) ** 2
                                         for k, E in enumerate(maps)])
        self.guess = np.zeros(len(stages))
        self.excess, self.anchor = 1.0, (0, rho0)
        self.ahead = None  # (start, end, levels, handle) of the window submitted ahead
        self.covered = 0  # the stages before this one have their models (or a window planned)

    def prepare(self, k, rho_k):
        ahead = self.ahead
        if ahead is not None and k == ahead[0] and rho_k <= self.guess[k]:
            start, stop, levels, handle = ahead
            install_step_models(self.stages[start:stop], levels, self.worker.result(handle))
            self.ahead = None
            self._observe(k, rho_k)
            self._submit_ahead(k, rho_k, stop)
            return
        if k < self.covered and rho_k <= self.guess[k] and (ahead is None or k < ahead[0]):
            return
        if ahead is not None:  # a level above its prediction: predict again from here
            self.worker.discard(ahead[3])
            self.ahead = None
        self._observe(k, rho_k)
        stop = min(k + PREDICTION_WINDOW, len(self.stages))
        levels = self._levels(k, rho_k, k, stop)
        if levels.size:
            self.guess[k : k + levels.size] = levels
            evaluate_step_models(self.stages[k : k + levels.size], levels)
        self.covered = k + levels.size
        if levels.size == stop - k:
            self._submit_ahead(k, rho_k, stop)

    def _observe(self, k, rho_k):
        """Make (k, ρ_k) the anchor, learning the growth per step beyond (or below) the linear prediction since the last.

        Both ways: a prediction ahead that is too high by more than the reuse factor costs a
        model as surely as one that is too low.
        """
        if k > self.anchor[0]:
            predicted = self._predict(self.anchor[0], self.anchor[1], k)[-1]
            if np.isfinite(predicted) and predicted > 0:
                self.excess *= (rho_k / predicted) ** (1.0 / (k - self.anchor[0]))
        self.anchor = (k, rho_k)

    def _levels(self, k, rho_k, start, stop):
        """Predicted levels (with the margin) of the steps start … stop − 1 from (k, ρ_k), up to the first overflow.

        A prediction that overflows (a funnel already far outside its models, flagged
        rather than raised) is not evaluated ahead: each step then evaluates its own.
        """
        levels = (self._predict(k, rho_k, stop) * PREDICTION_MARGIN)[start - k : stop - k]
        finite = np.isfinite(levels)
        return levels if finite.all() else levels[: int(np.argmin(finite))]

    def _submit_ahead(self, k, rho_k, start):
        stop = min(start + PREDICTION_WINDOW, len(self.stages))
        levels = self._levels(k, rho_k, start, stop) if start < stop else np.zeros(0)
        if levels.size:
            self.guess[start : start + levels.size] = levels
            stages = self.stages[start : start + levels.size]
            self.ahead = (start, start + levels.size, levels, self.worker.submit(*step_model_batch(stages, levels)))
            self.covered = start + levels.size

    def _predict(self, k0, rho0, k1):
        levels = [rho0]
        with np.errstate(over="ignore"):
            for k in range(k0, k1):
                levels.append((math.sqrt(self.beta[k] * levels[-1]) + math.sqrt(self.disturbance[k])) ** 2
                              * self.excess)
        return np.array(levels)


def _largest_level(bound, rho_next, rtol, knot, max_expansions=40, checked=True):
    """Largest ρ with a certified ρ · ratio(ρ) ≤ ρ_next, by bracketing and bisection in log ρ.

    Returns the certified lower end of the final bracket and its step. With ``checked``
    False a step whose certificate did not check out counts too (``on_failure="flag"``,
    when no level checks out).
    """
    def feasible(r):
        result = bound(r)
        return (result.ok or not checked) and r * result.ratio <= rho_next, result

    ok, guess = feasible(rho_next)
    rho_try = rho_next / guess.ratio if np.isfinite(guess.ratio) and guess.ratio > 0 else rho_next
    ok, result = feasible(rho_try)
    lo = hi = None
    if ok:
        lo, best = rho_try, result
        for _ in range(max_expansions):
            trial = lo * 2.0
            ok, result = feasible(trial)
            if not ok:
                hi = trial
                break
            lo, best = trial, result
        else:
            raise CertificateError(f"step {knot} -> {knot + 1}: the level grows without bound backward "
                                   "(the slice is never limiting)", knot=knot)
    else:
        hi = rho_try
        for _ in range(max_expansions):
            trial = hi / 2.0
            ok, result = feasible(trial)
            if ok:
                lo, best = trial, result
                break
            hi = trial
        else:
            raise CertificateError(f"step {knot} -> {knot + 1}: no level certified to reach rho_next = "
                                   f"{rho_next:.3g} ({result.failure or 'too large'})", knot=knot)
    while hi / lo - 1.0 > rtol:
        middle = math.sqrt(lo * hi)
        ok, result = feasible(middle)
        if ok:
            lo, best = middle, result
        else:
            hi = middle
    return lo, best


def _guarantee(options):
    if options.stage == "paper":
        return "first-order condition"
    return "exact step" if options.bounds_remainder else "Taylor model"


def _assemble(problem, options, seed, rho, steps, solves, solve_times, total_time):
    """The Funnel: levels, per-knot records, certificates, and what they promise."""
    N = problem.n_knots
    forward = options.direction == "forward"
    records, certificates = [None] * N, []
    for k, step in enumerate(steps):
        row = empty_record()
        outcome, sample_set = step.solution, step.sample_set
        row.update(status=outcome.status, checked=bool(step.ok), beta=outcome.raw_beta,
                   residual_max=outcome.residual_max, residual_bound=outcome.residual_bound,
                   remainder=step.remainder, injective=step.injective,
                   variety="ball" if step.variety.interior else "boundary", samples=outcome.samples,
                   rows=outcome.rows, gram_size=outcome.gram_size, solve_time=solve_times[k],
                   sdp_solves=int(solves[k]), rounds=step.rounds.rounds, taylor_models=step.taylor_models, **step.newton)
        if np.isfinite(step.remainder) and step.ratio > 0:
            row["remainder_share"] = 1.0 - (outcome.beta if step.ok else outcome.raw_beta) / step.ratio
        records[k] = row
        certificates.append(StepCertificate(
            knot=k, level_from=float(rho[k]), level_to=float(rho[k + 1]), beta=float(outcome.raw_beta),
            residual_bound=float(outcome.residual_bound), remainder=float(step.remainder), gram=outcome.gram,
            basis=sample_set.basis, variety=sample_set.dims, interior=step.variety.interior,
            injective=step.injective, sample_digest=sample_set.digest, residual_monomials=sample_set.fit_exponents,
            samples=outcome.samples, rows=outcome.rows,
            status=outcome.status, solve_time=outcome.solve_time, rounds=step.rounds.rounds, checked=bool(step.ok)))
    records[-1] = last_record("last knot" if forward else "goal")
    for k in range(N):
        records[k]["condition"] = float(np.linalg.cond(problem.P[k]))
    failed = [k for k, s in enumerate(steps) if not s.ok]
    guarantee = _guarantee(options)
    inside = bool(problem.initial_rho() <= rho[0] * (1 + 1e-12))
    success = not failed
    certified = success and guarantee == "exact step" and inside
    described = {"exact step": "the exact RK4 step", "Taylor model": f"the order-{options.order} Taylor model only",
                 "first-order condition": "the paper's first-order condition only (not a bound on the step)"}
    if failed:
        first = failed[0] if forward else failed[-1]  # the first the solver met
        message = (f"{len(failed)} step(s) failed their check (first {first} -> {first + 1}: "
                   f"{steps[first].failure}); their levels are best effort")
    else:
        shares = [r["remainder_share"] for r in records if np.isfinite(r.get("remainder_share", math.nan))]
        message = f"{N - 1} steps certified for {described[guarantee]}"
        if shares:
            message += f", remainder share of the levels up to {max(shares):.2g}"
        if not inside:
            message += "; the initial set is not inside the first slice, so initial states in F_1 only are covered"
    message += "; " + describe_claim(*expected_claim("sampling_sos", guarantee, options, problem, N))
    timing = funnel_timing(total_time, solve_times.sum())
    return Funnel(
        t=problem.t, rho=rho, P=problem.P, reference=problem.reference, method="sampling_sos",
        certified=certified, guarantee=guarantee, success=success, message=message, records=records,
        certificates=seal(certificates, problem, problem.P, rho, options), options=options, seed=seed,
        timing=timing, problem=problem,
    )
