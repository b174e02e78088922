"""Re-check a funnel's claim from its own arrays, on new samples, independently of the solver that made it.

A funnel's claim is as strong as its weakest unchecked link, so :func:`verify` checks all of
them, and reports every one that fails with the knot and what changed:

1. **The data.** One certificate per step, each step exactly once, in knot order, of the
   kind and window the options say; every certificate's levels (fixed shapes) equal to the
   funnel's ρ_k, ρ_{k+1}; the funnel's reference and (fixed shapes) P_k the problem's; and
   the fingerprints the solver stamped on every certificate (:mod:`~.claims`: dynamics,
   W, reference, gains, shapes, slices, initial set or goal, options) equal to those of the
   funnel and problem now.
2. **The ends.** S₁ ⊆ F₁ (forward: λ_max(P_1/ρ_1, M_1) ≤ 1), or F_N inside the goal
   (backward).
3. **Every step, re-derived.** Not from the certificate's copy of anything: the stage is
   rebuilt from the problem's dynamics, gains and W with the *funnel's own* reference,
   shapes and levels, and the stored identity is evaluated on points drawn here, never
   seen by the solver.

   * Sampling SOS, fixed shapes: the residual β − ĝ − b(y)ᵀ Q₊ b(y) (Q₊ the PSD part of the
     stored Gram blocks) is expanded on the certificate's residual monomials, after
     checking that they are a basis of the residual's restrictions to the variety
     (independent on the new points, as many as the Hilbert function at the residual's
     degree), and bounded rigorously (:func:`~.certificate.residual_bound`); the step's
     level is recomputed from it (model bound, then for the discrete stage the remainder
     bound of the exact step, and the injectivity proof that lets a boundary certificate
     cover the slice) and must not exceed the funnel's ρ_{k+1}.
   * Sampling SOS, optimised shapes: the same for the image of the window's first slice
     (taken from the funnel), whose multi-step maps are computed once per window; the
     funnel's slice k + 1 must contain the certified image.
   * Multiplier SOS: the coefficient identity is recomputed exactly from the stored Q, λ
     and M and the stage's coefficients (which are first compared with the stage
     evaluated directly at new points), and the level rebuilt from its rigorous margin.

A funnel passes when nothing fails. A variant made with :func:`dataclasses.replace` (other
levels, shapes, reference, problem, options, or certificates) fails with a message naming
the knot and what changed.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.linalg import eigh

from .._checks import random_start
from ..polynomials import evaluate_basis
from ..sampled.certificate import (CHECK_POINTS_FACTOR, ResidualFit, SampledVariety, SpanningError, gram_form, psd_part,
                          spanning_sample)
from .claims import claim_problems, containment_problem
from .disturbances import paper_disturbance_samples
from .multiplier_sos import _IdentityMaps, _stage_coefficients
from .options import MultiplierSOSOptions, SamplingSOSOptions
from .problem import FunnelProblem
from .result import Funnel
from .stage import PREDICTION_WINDOW, DiscreteStage, build_stages, evaluate_step_models
from ..sampled.varieties import FunnelVariety, SphereProduct

__all__ = ["verify", "Verification", "VERIFY_COLUMNS"]

#: Relative slack on the comparison of a recomputed level with the stored one: the
#: recomputation evaluates the same polynomials in a different order (round-off).
LEVEL_RTOL = 1e-9

#: Largest relative difference between the multiplier method's stage coefficients and the
#: stage evaluated directly, at new points (round-off of a polynomial of degree r + 1).
COEFFICIENT_RTOL = 1e-8

#: Columns of :attr:`Verification.frame`, one row per step of the funnel.
VERIFY_COLUMNS = {
    "knot": "k of the step k -> k+1",
    "level": "the funnel's ρ_{k+1}",
    "rechecked": "the smallest ρ_{k+1} the stored certificate supports, recomputed here (optimised shapes: the level "
                 "of P_{k+1} that holds the certified image)",
    "margin": "rechecked / level − 1 (≤ 0 when the step holds)",
    "residual_max": "largest residual of the identity at the new points",
    "residual_bound": "rigorous bound of the residual on the variety",
    "remainder": "what the remainder bound of the exact step adds to the level",
    "injective": "the step map was proved injective on the slice",
    "holds": "the step holds",
    "reason": "why it does not (empty when it holds)",
}


@dataclass(frozen=True)
class Verification:
    """The outcome of :func:`verify`.

    Attributes
    ----------
    frame : pandas.DataFrame
        One row per step of the funnel, :data:`VERIFY_COLUMNS`.
    failures : tuple of str
        Every reason the funnel's claim does not hold, each naming the knot (or the whole
        funnel) and what changed or failed: the data checks first, then the steps.
    timing : mapping
        Seconds (``"total"``).
    """

    frame: pd.DataFrame
    failures: tuple
    timing: dict

    @property
    def success(self):
        """Every check held: the data, the ends, and every step re-derived on the new samples."""
        return bool(not self.failures and len(self.frame) and self.frame["holds"].all())

    @property
    def max_margin(self):
        """Largest relative margin of the steps (≤ 0 when every step holds; NaN where one could not be computed)."""
        return float(self.frame["margin"].max())

    @property
    def message(self):
        """One sentence: what was checked, or the first reasons it failed."""
        if self.success:
            return (f"verified: {len(self.frame)} steps re-derived from the funnel's own arrays on new samples, "
                    "the certificates are those of this funnel and problem, and the end sets are contained")
        shown = "; ".join(self.failures[:3])
        more = f" (and {len(self.failures) - 3} more)" if len(self.failures) > 3 else ""
        return f"not verified: {shown}{more}"

    def __repr__(self):
        return f"Verification(success={self.success}, steps={len(self.frame)}, failures={len(self.failures)})"


def verify(funnel, seed=1, check_factor=CHECK_POINTS_FACTOR):
    """Re-check a sampling- or multiplier-SOS funnel's claim from its own arrays (module docstring).

    Parameters
    ----------
    funnel : Funnel
        From :func:`~.sampling_sos.sampling_sos` or :func:`~.multiplier_sos.multiplier_sos`
        (with its problem and certificates), or a variant of one.
    seed : int, numpy.random.Generator, dict or None
        Seed of the new samples (use one the solver did not).
    check_factor : int
        New points per monomial independent on the variety (≥ 2: an overdetermined fit).

    Returns
    -------
    Verification
        ``success`` when every check holds; ``failures`` says what did not, knot by knot.

    Raises
    ------
    TypeError
        If ``funnel`` is not a Funnel.
    ValueError
        If the funnel's method carries no certificates (Monte Carlo, linear propagation),
        or on a bad ``check_factor``.

    Examples
    --------
    >>> import dataclasses
    >>> from edlfunnel.scenarios import dubins
    >>> from edlfunnel.funnel import sampling_sos
    >>> funnel = sampling_sos(dubins(n_knots=11), order=3)
    >>> verify(funnel).success
    True
    >>> lowered = dataclasses.replace(funnel, rho=funnel.rho * np.r_[1.0, np.full(10, 0.99)], certified=False,
    ...                               guarantee="none")
    >>> report = verify(lowered)
    >>> report.success, report.failures[0][:45]
    (False, 'step 0 -> 1: the certificate was computed for')
    """
    if not isinstance(funnel, Funnel):
        raise TypeError(f"funnel must be an edlfunnel Funnel, got {type(funnel).__name__}")
    if funnel.method not in ("sampling_sos", "multiplier_sos"):
        raise ValueError(f"verify re-checks the certificates of SOS funnels; a {funnel.method!r} funnel carries none "
                         "(its guarantee is 'none': compare it with edlfunnel.falsify or a Monte Carlo instead)")
    if isinstance(check_factor, bool) or int(check_factor) != check_factor or check_factor < 2:
        raise ValueError(f"check_factor must be an integer >= 2, got {check_factor!r}")
    start = time.perf_counter()
    rng, _ = random_start(seed)
    N = funnel.n_knots
    failures = []
    if not isinstance(funnel.problem, FunnelProblem):
        failures.append("the funnel has no problem attached: there is nothing its certificates can be checked "
                        "against")
        frame = pd.DataFrame([_failed_row(k, "no problem to check against") for k in range(N - 1)],
                             columns=list(VERIFY_COLUMNS))
        return Verification(frame, tuple(failures), dict(total=time.perf_counter() - start))
    contained = _safe(lambda: containment_problem(funnel))
    if contained is not None:
        failures.append(contained[1] if isinstance(contained, tuple) else contained)
    problems = claim_problems(funnel, check_guarantee=funnel.guarantee != "none")
    failures.extend(message for _, message in problems)
    rows = _recheck_steps(funnel, rng, int(check_factor))
    failures.extend(f"step {row['knot']} -> {row['knot'] + 1}: {row['reason']}" for row in rows if not row["holds"])
    frame = pd.DataFrame(rows, columns=list(VERIFY_COLUMNS))
    return Verification(frame, tuple(failures), dict(total=time.perf_counter() - start))


def _safe(check):
    """A check's result, or its error as a message (a variant can hold arrays no check can use)."""
    try:
        return check()
    except (ValueError, TypeError, AttributeError, np.linalg.LinAlgError, FloatingPointError) as error:
        return f"the funnel's arrays cannot be checked: {error}"


def _failed_row(k, reason):
    return dict(knot=k, level=math.nan, rechecked=math.nan, margin=math.nan, residual_max=math.nan,
                residual_bound=math.nan, remainder=math.nan, injective=None, holds=False, reason=reason)


def _own_problem(funnel):
    """The problem with the funnel's own reference and shapes (what the slices claim), or why there is none."""
    problem = funnel.problem
    try:
        return dataclasses.replace(problem, reference=funnel.reference, P=funnel.P), None
    except (ValueError, TypeError) as error:
        return None, f"the funnel's reference or shapes do not make a problem with its dynamics and gains ({error})"


def _certificates_by_knot(funnel):
    by_knot = {}
    for certificate in funnel.certificates:
        by_knot.setdefault(getattr(certificate, "knot", None), []).append(certificate)
    return by_knot


def _recheck_steps(funnel, rng, check_factor):
    """One row per step k = 0 … N − 2: its certificate re-derived from the funnel's arrays."""
    N = funnel.n_knots
    own, why = _own_problem(funnel)
    if own is None:
        return [_failed_row(k, why) for k in range(N - 1)]
    by_knot = _certificates_by_knot(funnel)
    certificates, rows = {}, {}
    for k in range(N - 1):
        found = by_knot.get(k, [])
        if len(found) == 1:
            certificates[k] = found[0]
        else:
            rows[k] = _failed_row(k, "no certificate" if not found else f"{len(found)} certificates")
    options = funnel.options
    kind = MultiplierSOSOptions if funnel.method == "multiplier_sos" else SamplingSOSOptions
    if not isinstance(options, kind):
        return [_failed_row(k, f"the funnel's options are not the {kind.__name__} of a {funnel.method!r} funnel")
                for k in range(N - 1)]
    try:
        if funnel.method == "multiplier_sos":
            rows.update(_recheck_multiplier(funnel, own, certificates, rng))
        elif options.shapes == "optimized":
            rows.update(_recheck_shapes(funnel, own, certificates, rng, check_factor))
        else:
            rows.update(_recheck_fixed(funnel, own, certificates, rng, check_factor))
    except (ValueError, np.linalg.LinAlgError, FloatingPointError) as error:
        # The problem itself cannot be evaluated at the funnel's arrays (a reference the
        # paper's stage refuses, shapes that are not positive definite, …).
        for k in certificates:
            rows.setdefault(k, _failed_row(k, f"the step cannot be rebuilt from the funnel's arrays: {error}"))
    return [rows[k] for k in range(N - 1)]


class _Points:
    """New points of the certificates' varieties, drawn once per variety and monomial set, with their residual fit."""

    def __init__(self, rng, check_factor):
        self.rng, self.check_factor = rng, check_factor
        self._fits, self._bases = {}, {}

    def fit(self, dims, monomials):
        """(points, ResidualFit) on SphereProduct(dims) spanning ``monomials``; raises SpanningError."""
        key = (tuple(dims), monomials.tobytes(), monomials.shape)
        if key not in self._fits:
            points = spanning_sample(SphereProduct(dims), self.check_factor * monomials.shape[0], monomials, self.rng)
            self._fits[key] = (points, ResidualFit(points, monomials, dims))
        return self._fits[key]

    def basis(self, basis, points):
        """The Gram basis blocks at the points (remembered per basis and point set)."""
        key = (id(basis), id(points))
        if key not in self._bases:
            self._bases[key] = (basis, points, basis.evaluate(points))
        return self._bases[key][2]


def _spanning_reason(certificate, stage_degree):
    """Why the certificate's residual monomials are not a basis of the residual's restrictions to its variety, or None."""
    monomials = certificate.residual_monomials
    variety = SphereProduct(certificate.variety)
    if monomials.ndim != 2 or monomials.shape[1] != variety.n_coords or monomials.shape[0] == 0:
        return "its residual monomials do not belong to its variety"
    if certificate.basis.exponents.ndim != 2 or certificate.basis.exponents.shape[1] != variety.n_coords:
        return "its Gram basis does not belong to its variety"
    if np.unique(monomials, axis=0).shape[0] != monomials.shape[0] or np.any(monomials < 0):
        return "its residual monomials repeat or have negative exponents"
    top = int(monomials.sum(axis=1).max())
    needed = max(int(stage_degree), 2 * int(certificate.basis.exponents.sum(axis=1).max()))
    if top < needed:
        return (f"its residual monomials have degree {top}, below the residual's degree {needed}: the residual "
                "bound would not cover the identity")
    hilbert = variety.standard_exponents(top).shape[0]
    if monomials.shape[0] != hilbert:
        return (f"its {monomials.shape[0]} residual monomials are not a basis of the polynomials of degree "
                f"<= {top} on its variety (HF = {hilbert})")
    return None


def _recheck_fixed(funnel, own, certificates, rng, check_factor):
    """Fixed-shape steps: the stage rebuilt at the funnel's levels, the stored identity on new points."""
    options, rho = funnel.options, funnel.rho
    stages = build_stages(own, options.stage, options.order, options.bounds_remainder, options.substeps)
    n, p = own.system.n, own.system.p
    discrete = isinstance(stages[0], DiscreteStage)
    knots = sorted(certificates)
    if discrete:
        # The Taylor models of the steps in batches (one Taylor-model evaluation per batch,
        # as the solver does), each at the funnel's own level ρ_k.
        for i in range(0, len(knots), PREDICTION_WINDOW):
            batch = knots[i : i + PREDICTION_WINDOW]
            with np.errstate(over="ignore", invalid="ignore"):
                evaluate_step_models([stages[k] for k in batch], [rho[k] for k in batch])
    paper_disturbances = options.disturbance_sampling == "paper" and p > 0
    points_of = _Points(rng, check_factor)
    rows = {}
    for k in knots:
        rows[k] = _guarded(k, lambda k=k: _recheck_fixed_step(k, certificates[k], stages[k], rho, n, p, discrete,
                                                             paper_disturbances, points_of, rng, check_factor))
    return rows


def _guarded(k, check):
    """A step's row, or a failed row when its certificate cannot even be evaluated (wrong sizes, non-finite data)."""
    try:
        return check()
    except (ValueError, IndexError, TypeError, AttributeError, np.linalg.LinAlgError, FloatingPointError) as error:
        return _failed_row(k, f"the certificate cannot be evaluated on its variety ({type(error).__name__}: {error})")


def _recheck_fixed_step(k, certificate, stage, rho, n, p, discrete, paper_disturbances, points_of, rng,
                        check_factor):
    """One fixed-shape step (see :func:`_recheck_fixed`)."""
    rho_k, level_next = float(rho[k]), float(rho[k + 1])
    row = _failed_row(k, "")
    row["level"] = level_next
    variety = FunnelVariety(n, p, bool(certificate.interior))
    try:
        if paper_disturbances:
            variety = FunnelVariety(n, p)
            sampled = SampledVariety(certificate.variety, n + p,
                                     lambda count, g: paper_disturbance_samples(stage, rho_k, count, g)[0])
            monomials = certificate.residual_monomials
            points = spanning_sample(sampled, check_factor * monomials.shape[0], monomials, rng)
            fit = ResidualFit(points, monomials, certificate.variety)
            blocks = certificate.basis.evaluate(points)
        else:
            if variety.dims != tuple(certificate.variety):
                row["reason"] = (f"the certificate's variety {tuple(certificate.variety)} is not this step's "
                                 f"{variety.dims}")
                return row
            reason = _spanning_reason(certificate, stage.degree)
            if reason is not None:
                row["reason"] = reason
                return row
            points, fit = points_of.fit(certificate.variety, certificate.residual_monomials)
            blocks = points_of.basis(certificate.basis, points)
    except SpanningError:
        row["reason"] = "the certificate's residual monomials are not independent on its variety"
        return row
    z, v = variety.split(points)
    with np.errstate(over="ignore", invalid="ignore"):
        residual = (certificate.beta - stage.values(z, v, rho_k)
                    - gram_form(blocks, [psd_part(g) for g in certificate.gram]))
    if not np.all(np.isfinite(residual)):
        row["reason"] = "the stage is not finite on the slice at the funnel's level"
        return row
    bound, _ = fit.bound(residual)
    model_bound = certificate.beta + bound
    injective, remainder = None, math.nan
    if discrete:
        model = stage.model(rho_k)
        injective = model.injective
        rechecked = stage.level(model_bound, rho_k)
        remainder = rechecked - model_bound * rho_k
    else:
        rechecked = model_bound * rho_k
    covered = bool(certificate.interior) or not discrete or bool(injective)
    margin = rechecked / level_next - 1.0
    holds = bool(margin <= LEVEL_RTOL)
    reasons = []
    if not holds:
        reasons.append(f"the certificate supports rho[{k + 1}] >= {rechecked:.6g}, the funnel has "
                       f"{level_next:.6g} (margin {margin:+.3g})")
    if not covered:
        reasons.append("the certificate covers the slice boundary only and the step map is not proved injective "
                       "on the slice")
    row.update(rechecked=rechecked, margin=margin, residual_max=float(np.max(np.abs(residual))),
               residual_bound=bound, remainder=remainder, injective=injective, holds=holds and covered,
               reason="; ".join(reasons))
    return row


def _recheck_shapes(funnel, own, certificates, rng, check_factor):
    """Shape-optimised steps: each window's maps from the funnel's first slice of the window, computed once."""
    from .shapes import certified_level, image_forms, normalized_steps

    options, N = funnel.options, funnel.n_knots
    wrap = options.wrap_steps or 1
    n, p = own.system.n, own.system.p
    points_of = _Points(rng, check_factor)
    rows = {}
    for anchor in range(0, N - 1, wrap):
        window = range(anchor, min(anchor + wrap, N - 1))
        present = [k for k in window if k in certificates]
        if not present:
            continue
        for k in present:
            stored = certificates[k].anchor
            if (k if stored is None else stored) != anchor:
                rows[k] = _failed_row(k, f"the certificate bounds the image of slice {stored}, not of slice {anchor}, "
                                         "the first of its window")
        wanted = [k for k in present if k not in rows]
        if not wanted:
            continue
        try:
            with np.errstate(over="ignore", invalid="ignore"):
                maps = normalized_steps(own, anchor, funnel.P[anchor] / funnel.rho[anchor], options.order,
                                        options.bounds_remainder, wanted[-1] + 1 - anchor, options.substeps)
        except (ValueError, np.linalg.LinAlgError, FloatingPointError) as error:
            for k in wanted:
                rows[k] = _failed_row(k, f"the maps from slice {anchor} cannot be computed: {error}")
            continue
        for k in wanted:
            u, A, remainder = maps[k - anchor]
            rows[k] = _guarded(k, lambda k=k, u=u, A=A, remainder=remainder: _recheck_shape_step(
                funnel, certificates[k], k, u, A, remainder, points_of, n, p, certified_level, image_forms,
                options))
    return rows


def _recheck_shape_step(funnel, certificate, k, u, A, remainder, points_of, n, p, certified_level, image_forms,
                        options):
    row = _failed_row(k, "")
    row["level"] = float(funnel.rho[k + 1])
    variety = FunnelVariety(n, p, bool(certificate.interior))
    if variety.dims != tuple(certificate.variety):
        row["reason"] = f"the certificate's variety {tuple(certificate.variety)} is not this step's {variety.dims}"
        return row
    shape = certificate.shape
    if shape is None or shape.shape != (n, n) or not np.all(np.isfinite(shape)):
        row["reason"] = "the certificate holds no valid shape"
        return row
    reason = _spanning_reason(certificate, 2 * u.order)
    if reason is not None:
        row["reason"] = reason
        return row
    try:
        points, fit = points_of.fit(certificate.variety, certificate.residual_monomials)
    except SpanningError:
        row["reason"] = "the certificate's residual monomials are not independent on its variety"
        return row
    z, v = variety.split(points)
    with np.errstate(over="ignore", invalid="ignore"):
        residual = (1.0 - np.einsum("mij,ij->m", image_forms(u, z, v), shape)
                    - gram_form(points_of.basis(certificate.basis, points), [psd_part(g) for g in certificate.gram]))
    if not np.all(np.isfinite(residual)):
        row["reason"] = "the image of the slice is not finite"
        return row
    bound, _ = fit.bound(residual)
    try:
        with np.errstate(over="ignore", invalid="ignore"):
            level = certified_level(u, A, remainder, shape, 1.0 + bound, options.bounds_remainder)
            A_inv = np.linalg.inv(A)
            certified = A_inv.T @ shape @ A_inv / level
            # The funnel's slice contains the certified set when its shape is below the certified one.
            margin = float(eigh(funnel.P[k + 1] / funnel.rho[k + 1], certified, eigvals_only=True)[-1]) - 1.0
    except (ValueError, np.linalg.LinAlgError, FloatingPointError) as error:
        row["reason"] = f"the certified image cannot be formed ({error})"
        return row
    covered = bool(certificate.interior) or bool(u.injective)
    holds = bool(margin <= LEVEL_RTOL)
    reasons = []
    if not holds:
        anchor = k if certificate.anchor is None else certificate.anchor
        reasons.append(f"slice {k + 1} of the funnel does not contain the certified image of slice {anchor} "
                       f"(largest ratio {margin + 1:.6g} > 1)")
    if not covered:
        reasons.append("the certificate covers the slice boundary only and the step map is not proved injective "
                       "on the slice")
    # The certified set at level λ in the certificate's frame is slice k + 1 at level ρ_{k+1} (1 + margin);
    # what the remainder adds to λ, (λ − 1 − bound), is that share of it.
    rechecked = float(funnel.rho[k + 1]) * (1.0 + margin)
    row.update(rechecked=rechecked, margin=margin, residual_max=float(np.max(np.abs(residual))), residual_bound=bound,
               remainder=rechecked * (level - 1.0 - bound) / level, injective=u.injective, holds=holds and covered,
               reason="; ".join(reasons))
    return row


def _recheck_multiplier(funnel, own, certificates, rng):
    """Multiplier steps: the coefficient identity recomputed from the stored Q, λ, M at the funnel's levels."""
    options, rho = funnel.options, funnel.rho
    n, p = own.system.n, own.system.p
    stages = build_stages(own, "paper", options.order)
    degree = options.multiplier_degree_used // 2 + 1
    maps = _IdentityMaps(n, p, degree)
    variety = FunnelVariety(n, p)
    rows = {}
    for k in sorted(certificates):
        rows[k] = _guarded(k, lambda k=k: _recheck_multiplier_step(k, certificates[k], stages[k], rho, maps, degree,
                                                                  variety, rng, p))
    return rows


def _recheck_multiplier_step(k, certificate, stage, rho, maps, degree, variety, rng, p):
    """One multiplier step (see :func:`_recheck_multiplier`)."""
    rho_k, level_next = float(rho[k]), float(rho[k + 1])
    row = _failed_row(k, "")
    row["level"] = level_next
    shapes = {"gram": (maps.gram_size, maps.gram_size), "multiplier": (maps.multiplier_length,),
              "sos_multiplier": (maps.multiplier_size, maps.multiplier_size) if p else None}
    wrong = [name for name, expected in shapes.items()
             if (getattr(certificate, name) is None) != (expected is None)
             or (expected is not None and getattr(certificate, name).shape != expected)]
    if certificate.degree != degree or wrong:
        row["reason"] = (f"the certificate's {', '.join(wrong) or 'degree'} does not fit the identity of degree "
                         f"{2 * degree} of these options")
        return row
    g = _stage_coefficients(stage, rho_k, maps.exponents)
    # The coefficients against the stage evaluated directly, at new points of B_k × W (the
    # lifted W's points project into the ball).
    z, v = variety.split(variety.sample(4 * maps.n_coefficients, rng))
    direct = stage.values(z, v, rho_k)
    expanded = evaluate_basis(np.concatenate([z, v], axis=1), maps.exponents, "monomial") @ g
    scale = max(1.0, float(np.max(np.abs(direct))))
    mismatch = float(np.max(np.abs(direct - expanded))) / scale
    residual, margin_added = maps.bound(g, certificate.beta, np.array(certificate.gram),
                                        np.array(certificate.multiplier),
                                        None if certificate.sos_multiplier is None
                                        else np.array(certificate.sos_multiplier))
    rechecked = rho_k * (certificate.beta + margin_added)
    margin = rechecked / level_next - 1.0
    holds = bool(margin <= LEVEL_RTOL) and mismatch <= COEFFICIENT_RTOL
    reasons = []
    if not margin <= LEVEL_RTOL:
        reasons.append(f"the certificate supports rho[{k + 1}] >= {rechecked:.6g}, the funnel has "
                       f"{level_next:.6g} (margin {margin:+.3g})")
    if mismatch > COEFFICIENT_RTOL:
        reasons.append(f"the stage's coefficients differ from the stage itself by {mismatch:.3g} (relative)")
    row.update(rechecked=rechecked, margin=margin, residual_max=residual, residual_bound=margin_added,
               holds=holds, reason="; ".join(reasons))
    return row
