"""Shape-optimised funnels: every next slice is the smallest ellipsoid certified to contain the image of the last.

With fixed shapes (the paper, :func:`~.sampling_sos.sampling_sos` with ``shapes="fixed"``)
each slice keeps the Lyapunov shape P_k and only its level grows: the slice must wrap the
whole image of the previous one in a shape chosen in advance, and the funnel follows its
slowest-decaying direction. Here the shape is a decision variable of every step.

The step
--------
Let F_k = {x̄ : ½ x̄ᵀ S_k x̄ ≤ 1} (level 1: the shape absorbs the level) and, whitened by
S_k = C_k C_kᵀ, x̄ = √2 C_k⁻ᵀ z with z in the unit ball; W is the unit ball in v. The image
of F_k × W under the step map Φ_k (one RK4 step of the tracking closed loop, as a Taylor
model of degree R in (z, v), :mod:`~.stage`) is written in the coordinates of its own
linearisation, u = A_k⁻¹ Φ_k with A_k = ∂Φ_k/∂z (0): for a linear step u = z exactly, so
the unknown shape stays near 2I however thin the set becomes in x̄ — the conditioning the
direct parametrisation lacks. The next shape P̃ solves

.. math::
    \\max \\log\\det \\tilde P \\quad\\text{s.t.}\\quad
    1 - \\langle G(y), \\tilde P\\rangle = b(y)^T Q\\, b(y) \\ \\text{at the samples},
    \\quad Q \\succeq 0,

with ⟨G(y), P̃⟩ the part of degree ≤ 2r of ½ u(y)ᵀ P̃ u(y) (for a model of degree R = r,
all of it). Every equality is linear in (P̃, Q), so the problem is an SDP with a log det
objective (Magnani, Lall & Boyd 2005 bound images of sets by minimum-volume ellipsoids
through SOS in the same way; Tobenkin, Manchester & Tedrake 2011 search over the
Lyapunov function of a funnel): :class:`~.ipm.MaxDetSDP`. Maximising log det P̃
minimises the volume of the next slice, (vol ∝ det P̃^{−1/2}).

The largest cross term of the part above degree 2r, ⟨P_r, P_{r+1}⟩, enters the form by
Young's inequality as (ε/2) ‖P_r‖² (:func:`young_weights`), so that the SDP sees where it
is large. After the solve the identity is checked on fresh samples and rounded up (ε_res),
the rest of ½ uᵀP̃u above degree 2r and the Taylor remainder are bounded in the P̃ norm
(tail, interval: :func:`~.stage.tail_bound`, and the remainder's zonotope mapped into the
frame, :func:`~edlfunnel.taylor_models.linear_image_bound`), and the next slice is
S_{k+1} = A_k⁻ᵀ P̃ A_k⁻¹ / λ with λ = ½ (√(2 (1 + ε_res + tail)) + interval)², which
contains the image of F_k × W under the exact step. Where the model's step map is not
proved injective on the slice, the identity is imposed on the ball (lifted by a slack).

Wrapping several steps
----------------------
The wrapping loss (each slice is an ellipsoid around the image of an ellipsoid, and the
next step wraps that wrapper) compounds when every slice is the image of the last. With
``wrap_steps`` = j, the slices at knots a + 1 … a + j are all bounded from the image of
the anchor slice F_a under 1 … j steps, and only F_{a+j} becomes the next anchor. The
step maps are then compositions, with the disturbance v held over the window (a w ∈ W
that is constant over j knot intervals: the uncertain parameters of the paper's entry);
``wrap_steps=1`` certifies a new w at every knot.

The funnel reports ρ_k = det(S_k)^{−1/n} and P_k = S_k ρ_k (so det P_k = 1 and ρ_k grows
with the slices' size), and stores P̃, Q and the rest in its certificates.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
import time

import numpy as np

from .._checks import random_start
from ..ellipsoids import Ellipsoid
from ..progress import progress_bar
from ..taylor_models import linear_image_bound
from ..sampled.certificate import fresh_sample_check, psd_part
from ..sampled.ipm import MaxDetSDP, ShapeSolution
from .claims import describe_claim, expected_claim, seal
from .result import (CertificateError, Funnel, StepCertificate, check_time_limit, empty_record, funnel_timing,
                     last_record, model_failure, shape_sdp_failure)
from .programs import Solve, StepPrograms, StepResult
from .stage import REMAINDER_EXTRA_DEGREES, StepModel, iterate_step_models, tail_bound, weighted_norm_bound
from ..sampled.varieties import FunnelVariety
from .workers import ModelWorker, default_workers

__all__ = ["optimized_funnel", "image_forms", "normalized_steps", "certified_level", "young_weights"]


def normalized_steps(problem, k, shape, order, remainder, steps=1, substeps=1):
    """The maps from slice {½ x̄ᵀ S x̄ ≤ 1} at knot k over 1 … ``steps`` steps, in their linearisations' coordinates.

    Returns
    -------
    list of (StepModel, ndarray, tuple)
        For i = 1 … steps: u = A⁻¹ (x_{k+i} − x*_{k+i}) as a model in (z, v) (its
        ``interval`` NaN), A = ∂x_{k+i}/∂z at 0 (z whitened by ``shape``), and the
        remainder of x_{k+i} as a zonotope (G, δ): generators (n, S) and interval parts
        (n,), in physical units (NaN without remainder), for
        :func:`~edlfunnel.taylor_models.linear_image_bound`.
    """
    composed = iterate_step_models(problem, [k], _anchor_transform(problem, shape),
                                   order + REMAINDER_EXTRA_DEGREES if remainder else order, remainder, substeps)
    return [_normalized(next(composed), problem.system.n, order) for _ in range(steps)]


def _anchor_transform(problem, shape):
    """The map from (z, v) in the unit balls to (x̄, w) for the slice {½ x̄ᵀ S x̄ ≤ 1} and W, shape (1, n + p, n + p)."""
    n, p = problem.system.n, problem.system.p
    transform = np.zeros((1, n + p, n + p))
    transform[0, :n, :n] = Ellipsoid(shape).whitening
    if p:
        transform[0, n:, n:] = problem.disturbance_set.whitening
    return transform


def _normalized(step, n, order):
    """(u, A, (G, δ)) of one composed step of :func:`~.stage.iterate_step_models` (batch of one)."""
    coefficients, generators, intervals, exponents = step
    A = coefficients[0][:, 1 : 1 + n]  # graded: the linear z monomials follow the constant
    return (StepModel(np.linalg.solve(A, coefficients[0]), exponents, n, order, math.nan), A,
            (generators[0], intervals[0]))


class _WindowSteps:
    """The composed steps of one window after another, for :class:`~.workers.ModelWorker` (here or in a worker).

    ``self(anchor, shape, i)`` returns the raw models of step i (0-based) from the anchor's
    slice; consecutive calls for the same window continue one composition, so each step is
    computed once. A pure function of its arguments in the results it returns.
    """

    def __init__(self, problem, order, remainder, substeps):
        self.problem, self.substeps, self.remainder = problem, substeps, remainder
        self.degree = order + REMAINDER_EXTRA_DEGREES if remainder else order
        self._window, self._composed, self._next = None, None, 0

    def __call__(self, anchor, shape, i):
        window = (int(anchor), shape.tobytes())
        if window != self._window or i < self._next:
            self._window, self._next = window, 0
            self._composed = iterate_step_models(self.problem, [anchor], _anchor_transform(self.problem, shape),
                                                 self.degree, self.remainder, self.substeps)
        while True:
            step = next(self._composed)
            self._next += 1
            if self._next > i:
                return step


def certified_level(u, A, zonotope, shape, model_level, remainder):
    """The level λ of {½ uᵀ P̃ u ≤ λ} that contains the exact step's image (module docstring).

    Parameters
    ----------
    u : StepModel
        The normalised step map (:func:`normalized_steps`).
    A : ndarray, shape (n, n)
    zonotope : tuple of ndarray
        The remainder (G, δ) of the step (:func:`normalized_steps`).
    shape : ndarray, shape (n, n)
        P̃.
    model_level : float
        The certified bound of the truncated form (1 plus the residual bound).
    remainder : bool
        Whether the remainder is bounded (else λ = ``model_level``).
    """
    if not remainder:
        return model_level
    chol = np.linalg.cholesky(shape)
    interval = linear_image_bound(chol.T @ np.linalg.inv(A), *zonotope)
    tail = tail_bound(chol.T @ u.whitened, u.exponents, u.n, u.order, young_weights(u))
    return 0.5 * (math.sqrt(2.0 * (model_level + tail)) + interval) ** 2


def young_weights(model):
    """The Young pair of a normalised step map: ((r, r + 1), ε), or none for r < 2 or a model of degree r.

    The largest cross term of the tail's first degree 2r + 1 is ⟨P_r, P_{r+1}⟩ (measured on
    the entry: three quarters of it). By Young's inequality it is at most
    (ε/2) ‖P_r‖² + ‖P_{r+1}‖²/(2ε): the first half has degree 2r and goes into the certified
    form (:func:`image_forms`), where the SDP sees where it is large, the second stays in
    the tail (:func:`~.stage.tail_bound`). ε = N_{r+1} / N_r, the ratio of the parts'
    weighted norms in the map's own coordinates (where the next shape is near 2I),
    balances the two halves. Measured on the MSL-size entry at ±20 % density it moves the
    wall by one knot; on the Dubins car it changes the levels by 1e-4 relative.
    """
    r = model.order
    degrees = model.exponents.sum(axis=1)
    if r < 2 or degrees.max() <= r:
        return ()
    low, high = (weighted_norm_bound(model.whitened[:, degrees == d], model.exponents[degrees == d], model.n, [d])
                 for d in (r, r + 1))
    if not (np.isfinite(low) and np.isfinite(high) and low > 0 and high > 0):
        return ()
    return (((r, r + 1), high / low),)


def image_forms(model, z, v):
    """G(y) with ⟨G(y), P⟩ the degree-≤2r part of ½ u(y)ᵀ P u(y), shape (M, n, n)."""
    parts = model.parts(z, v, 2 * model.order)
    forms = 0.0
    for i, a in enumerate(parts):
        for j, b in enumerate(parts):
            if i + j <= 2 * model.order:
                forms = forms + 0.5 * np.einsum("mi,mj->mij", a, b)
    for (i, _), epsilon in young_weights(model):
        forms = forms + 0.5 * epsilon * np.einsum("mi,mj->mij", parts[i], parts[i])
    return forms


@dataclass(frozen=True)
class _CheckedShape:
    """A max-det solve and its fresh-sample check: the residual's largest value and its rigorous bound."""

    solution: ShapeSolution
    residual_max: float
    bound: float


def _shape_programs(options, degree, rng):
    """The shape-optimised programs of one funnel: a :class:`~edlfunnel.sampled.ipm.MaxDetSDP` per variety."""
    return StepPrograms(options, degree, rng, lambda sample_set: MaxDetSDP(
        sample_set.basis.evaluate(sample_set.samples), **dict(options.solver_options)))


def optimized_funnel(problem, options):
    """Forward funnel with shape-optimised slices (module docstring); called by ``sampling_sos(shapes="optimized")``.

    Parameters
    ----------
    problem : FunnelProblem
    options : SamplingSOSOptions
        Resolved, with ``shapes="optimized"`` (forward, discrete stage).

    Returns
    -------
    Funnel
        ``rho`` and ``P`` as in the module docstring; ``certified`` as for fixed shapes.

    Raises
    ------
    CertificateError
        Naming the knot, when a step's SDP fails, its check does not pass, or its remainder
        exceeds the slice (with ``on_failure="raise"``); its ``funnel`` holds the steps that
        did certify.
    """
    if options.solver != "ipm":
        raise ValueError("shapes='optimized' is solved by the structured method (solver='ipm'); "
                         f"got solver={options.solver!r}")
    start = time.perf_counter()
    rng, seed = random_start(options.seed)
    n, N = problem.system.n, problem.n_knots
    order, remainder = options.order, options.bounds_remainder
    degree = order + options.d  # the identity has degree 2r: t = r (+ d)
    programs = _shape_programs(options, degree, rng)
    shapes = np.empty((N, n, n))
    shapes[0] = problem.initial_set.matrix  # F_1 is the initial set itself
    records, certificates, failed = [None] * N, [], []
    solver_time = 0.0
    bar = progress_bar(total=N - 1, description="shape-optimised SOS", progress=options.progress)
    parallel = (default_workers() if options.workers is None else options.workers) > 1
    k = 0
    try:
        # The window's steps are composed one after another in the worker while this process
        # certifies the ones already composed (the same bits without it, :mod:`.workers`).
        with ModelWorker(_WindowSteps(problem, order, remainder, options.substeps), parallel) as worker:
            for anchor in range(0, N - 1, options.wrap_steps):
                steps = min(options.wrap_steps, N - 1 - anchor)
                handles = [worker.submit(anchor, shapes[anchor], i) for i in range(steps)]
                for i, handle in enumerate(handles):
                    k = anchor + i
                    check_time_limit(k, options, start)
                    try:
                        u, A, zonotope = _normalized(worker.result(handle), n, order)
                    except np.linalg.LinAlgError:
                        raise CertificateError(f"step {k} -> {k + 1}: the linearised step map is singular",
                                               knot=k) from None
                    step = _certify_shape_step(problem, u, A, zonotope, order, remainder, programs, options)
                    solver_time += 0.0 if step.rounds is None else step.rounds.solve_time
                    if not step.ok:
                        message = f"step {k} -> {k + 1}: {step.failure}"
                        if options.on_failure == "raise" or step.next_shape is None:
                            raise CertificateError(message, knot=k)
                        failed.append(message)
                    shapes[k + 1] = step.next_shape
                    records[k], certificate = _shape_outputs(k, anchor, step)
                    certificates.append(certificate)
                    bar.update()
    except CertificateError as error:
        if k > 0:  # hand back the steps that did certify
            error.funnel = _shape_funnel(problem.segment(0, k + 1), options, seed, shapes[: k + 1],
                                         records[:k], certificates[:k], failed,
                                         dict(total=time.perf_counter() - start, solver=solver_time))
        raise
    finally:
        bar.close()
    return _shape_funnel(problem, options, seed, shapes, records, certificates, failed,
                         dict(total=time.perf_counter() - start, solver=solver_time))


def _shape_funnel(problem, options, seed, shapes, records, certificates, failed, timing):
    """The Funnel of shape-optimised slices S_k (level 1): ρ_k = det(S_k)^(−1/n), P_k = ρ_k S_k."""
    n, N = problem.system.n, problem.n_knots
    remainder = options.bounds_remainder
    records = list(records[: N - 1]) + [last_record("last knot")]
    for k in range(N):
        records[k]["condition"] = float(np.linalg.cond(shapes[k]))
    rho = np.linalg.det(shapes) ** (-1.0 / n)
    P = shapes * rho[:, None, None]
    guarantee = "exact step" if remainder else "Taylor model"
    success = not failed
    shares = [r["remainder_share"] for r in records[:-1] if np.isfinite(r["remainder_share"])]
    message = (f"{N - 1} shape-optimised steps certified for "
               f"{'the exact RK4 step' if remainder else f'the order-{options.order} Taylor model only'}"
               + (f", remainder share up to {max(shares):.2g}" if shares else "")
               if success else f"{len(failed)} step(s) failed their check (first: {failed[0]})")
    message += "; " + describe_claim(*expected_claim("sampling_sos", guarantee, options, problem, N))
    timing = funnel_timing(timing["total"], timing["solver"])
    return Funnel(
        t=problem.t, rho=rho, P=P, reference=problem.reference, method="sampling_sos",
        certified=success and remainder, guarantee=guarantee, success=success, message=message, records=records,
        certificates=seal([dataclasses.replace(c, level_from=float(rho[c.anchor]), level_to=float(rho[c.knot + 1]),
                                               checked=bool(records[c.knot]["checked"])) for c in certificates],
                          problem, P, rho, options), options=options, seed=seed, timing=timing,
        problem=problem,
    )


def _certify_shape_step(problem, u, A, zonotope, order, remainder, programs, options):
    """The slice at knot k + 1 from the image of the anchor's slice: the level-1 shape and its level."""
    if remainder and not all(np.all(np.isfinite(part)) for part in zonotope):
        return StepResult(False, "the slice leaves the domain of the dynamics' Taylor model: no remainder bound exists",
                          math.nan, FunnelVariety(problem.system.n, problem.system.p))
    interior = options.interior == "ball" or not u.injective
    variety = FunnelVariety(problem.system.n, problem.system.p, interior)

    def attempt(sample_set, sdp, warm):
        z, v = variety.split(sample_set.samples)
        solution = sdp.solve(image_forms(u, z, v), start=warm)
        ok, residual_max, bound = False, math.inf, math.inf
        if np.all(np.isfinite(solution.shape)):
            gram = tuple(psd_part(g) for g in solution.gram)
            zc, vc = variety.split(sample_set.check_samples)
            # A level-1 identity: the certifier's relative tolerance is absolute here.
            ok, residual_max, bound = fresh_sample_check(
                sample_set, sample_set.basis.evaluate(sample_set.check_samples),
                1.0 - np.einsum("mij,ij->m", image_forms(u, zc, vc), solution.shape), gram, options.tol)
        return Solve(ok, _CheckedShape(solution, residual_max, bound), solution.solve_time, solution)

    rounds = programs.solve(interior, variety, attempt)
    checked = rounds.solve.solution
    solution, ok = checked.solution, rounds.solve.ok
    result = functools.partial(StepResult, variety=variety, injective=u.injective, rounds=rounds)
    if not np.all(np.isfinite(solution.shape)):
        return result(False, shape_sdp_failure(solution.status, order), math.nan)
    if np.linalg.eigvalsh(solution.shape)[0] <= 0:  # possible on the "optimal_inaccurate" path
        return result(False, "the max-det SDP returned a shape that is not positive definite "
                             f"(status {solution.status})", math.nan)
    failure = ""
    if not ok:
        failure = (f"certificate not verified (status {solution.status}, fresh-sample residual "
                   f"{checked.residual_max:.3g} > tol {options.tol:g}, {rounds.sample_set.samples.shape[0]} samples)")
    model_level = 1.0 + (checked.bound if ok else 0.0)
    level = certified_level(u, A, zonotope, solution.shape, model_level, remainder)
    if remainder and level - model_level > model_level:
        ok, failure = False, model_failure(level - model_level, model_level, order, options)
    A_inv = np.linalg.inv(A)
    next_shape = A_inv.T @ solution.shape @ A_inv / level
    next_shape = 0.5 * (next_shape + next_shape.T)
    if not np.all(np.isfinite(next_shape)) or np.linalg.eigvalsh(next_shape)[0] <= 0:
        return result(False, "the next shape is not positive definite", level, remainder=level - model_level)
    return result(ok, failure, level, remainder=level - model_level, next_shape=next_shape)


def _shape_outputs(k, anchor, step):
    """The diagnostics row and the certificate of a shape-optimised step that found its next shape."""
    checked, rounds = step.solution, step.rounds
    solution, sample_set, sdp = checked.solution, rounds.sample_set, rounds.program
    model_level = step.ratio - step.remainder
    record = empty_record()
    record.update(status=solution.status, checked=bool(step.ok), beta=1.0, residual_max=checked.residual_max,
                  residual_bound=checked.bound, remainder=step.remainder,
                  remainder_share=1.0 - model_level / step.ratio, injective=step.injective,
                  variety="ball" if step.variety.interior else "boundary", samples=sample_set.samples.shape[0],
                  rows=sdp.rank, gram_size=sdp.gram_size, solve_time=rounds.solve_time, sdp_solves=rounds.solves,
                  rounds=rounds.rounds)
    certificate = StepCertificate(
        knot=k, level_from=math.nan, level_to=math.nan, beta=1.0, residual_bound=checked.bound,
        remainder=step.remainder, gram=solution.gram, basis=sample_set.basis, variety=sample_set.dims,
        interior=step.variety.interior, injective=step.injective, sample_digest=sample_set.digest,
        residual_monomials=sample_set.fit_exponents, samples=sample_set.samples.shape[0], rows=sdp.rank,
        status=solution.status, solve_time=rounds.solve_time, rounds=rounds.rounds, shape=solution.shape,
        anchor=anchor, image_level=step.ratio)
    return record, certificate
