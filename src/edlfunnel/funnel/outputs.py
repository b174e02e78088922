"""Certified bounds of an output (heat rate, g-load, …) over every slice of a funnel.

A funnel bounds the states; an engineer reads outputs y = h(x, w). For each knot k this
module bounds max h over F_k × W (or min) as rigorously as a funnel step:

1. In whitened coordinates, x = x*_k + √2 C_k⁻ᵀ z (C_k C_kᵀ = P_k / ρ_k) and w = W v, the
   output is evaluated in Taylor-model arithmetic on the balls ‖z‖ ≤ 1, ‖v‖ ≤ 1
   (:mod:`~edlfunnel.taylor_models`): h = c₀ + p(z, v) + e with p a polynomial of degree R
   without constant term and |e| ≤ ε rigorously.
2. β ≥ p / s on the lifted balls (the slice's interior, where an output may peak, and
   W) is certified by the sampled identity β − p/s = bᵀQb (Q ⪰ 0) with a fresh-sample
   check and a rigorous rounding, exactly as a fixed-shape step
   (:class:`~.certificate.StepCertifier`); s is the largest coefficient of p, which keeps
   the SDP's numbers near 1 whatever the output's units.
3. The bound is c₀ + s β + ε.

The bound holds for every state of the slice; it says something about the vehicle when the
funnel is ``certified`` (every trajectory stays in the slices), and the result records
which guarantee it inherits.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import pandas as pd
import sympy as sp

from .._checks import random_start
from ..polynomials import evaluate_basis
from ..progress import progress_bar
from ..systems import check_expressions
from ..taylor_models import TaylorModel, compile_expressions, model_space
from ..sampled.certificate import SampleSet, StepCertifier
from ..sampled.varieties import FunnelVariety
from .workers import ModelWorker, default_workers

__all__ = ["OutputBounds", "certified_output_bounds", "OUTPUT_COLUMNS"]

OUTPUT_COLUMNS = ["knot", "t", "output", "sense", "nominal", "bound", "polynomial_bound", "remainder",
                  "residual_bound", "checked", "status", "solve_time"]
"""Columns of :attr:`OutputBounds.frame`, one row per knot and output."""

#: Default Taylor degree R of the output models. At degree 2 the certificate is the
#: S-procedure for a quadratic on the balls (nearly exact) and costs milliseconds; the
#: rigorous remainder of the rest is small for slices that are small against the scale of
#: the output's nonlinearity. Measured on the book's entry funnel (linear ellipsoid slices,
#: knots 0, 40, 90, 110): the order-2 heat-rate, g-load and dynamic-pressure bounds are
#: within 5·10⁻⁵ (relative) of the order-4 ones, in 1.5 s for twelve bounds against 31 s.
DEFAULT_OUTPUT_ORDER = 2

#: Interior-point tolerance of the output SDPs: their fresh-sample check accepts residuals
#: of 10⁻⁶ relative, which the default 10⁻⁷ duality gap does not always leave room for.
OUTPUT_SDP_TOL = 1e-9


@dataclass(frozen=True)
class OutputBounds:
    """Certified per-knot bounds of outputs over a funnel's slices.

    Attributes
    ----------
    frame : pandas.DataFrame
        :data:`OUTPUT_COLUMNS`: the knot and its time (the funnel's units), the output's
        name, ``sense`` ("upper": max over the slice, "lower": min), the value at the
        reference (``nominal``), the certified ``bound`` (output units), its polynomial
        part c₀ + sβ, the Taylor ``remainder`` ε, the residual bound of the sampled
        identity, whether the fresh-sample check passed, the solver status and time (s).
    guarantee : str
        What the bounds cover: the funnel's own guarantee when the funnel is certified and
        every check passed, else ``"none"`` (bounds over slices that are themselves only
        estimates or unproved bound nothing about the vehicle).
    timing : dict
        Wall time in seconds (``"total"``, ``"solver"``).
    """

    frame: pd.DataFrame
    guarantee: str
    timing: dict

    @property
    def success(self):
        """Every bound passed its fresh-sample check (the per-row fact is the ``checked`` column)."""
        return bool(self.frame["checked"].all())

    def table(self):
        """The bounds as a knot × output table (the ``bound`` column)."""
        return self.frame.pivot_table(index=["knot", "t"], columns="output", values="bound").reset_index()

    def first_exceedance(self, limits):
        """The first knot at which each output's certified bound passes its limit.

        Parameters
        ----------
        limits : mapping
            Output name → limit (output units; an upper limit for ``sense="upper"``, a
            lower one for ``"lower"``).

        Returns
        -------
        dict
            Output name → the earliest such knot index, or None when the bound respects the
            limit at every knot (a bound that failed its check, or is not finite, counts as
            passing the limit).
        """
        result = {}
        for name, limit in limits.items():
            rows = self.frame[self.frame["output"] == name]
            if rows.empty:
                raise KeyError(f"no bounds for output {name!r}; have {sorted(set(self.frame['output']))}")
            upper = rows["sense"] == "upper"
            bound = rows["bound"].to_numpy(float)
            beyond = (np.where(upper, bound > limit, bound < limit) | ~rows["checked"].to_numpy(bool)
                      | ~np.isfinite(bound))
            result[name] = int(rows["knot"].to_numpy()[beyond].min()) if beyond.any() else None
        return result

    def summary(self, limits, units=None, scale=None):
        """A sentence: every output within its limit everywhere in the funnel, or the first knot where it is not.

        Parameters
        ----------
        limits : mapping
            Output name → limit, in output units.
        units : mapping, optional
            Output name → unit label for the sentence.
        scale : mapping, optional
            Output name → factor from output units to the printed ones (e.g. 1e-4 for
            W/m² → W/cm²).
        """
        units, scale = dict(units or {}), dict(scale or {})
        first = self.first_exceedance(limits)
        parts = []
        for name, limit in limits.items():
            rows = self.frame[self.frame["output"] == name]
            upper = (rows["sense"] == "upper").all()
            side, extreme = ("below", "peak") if upper else ("above", "minimum")
            peak = rows["bound"].max() if upper else rows["bound"].min()
            factor, unit = scale.get(name, 1.0), units.get(name, "")
            if first[name] is None:
                parts.append(f"{name} {side} {limit * factor:g} {unit} everywhere (certified {extreme} "
                             f"{peak * factor:.4g} {unit})")
            else:
                parts.append(f"{name} not certified {side} {limit * factor:g} {unit} from knot {first[name]}")
        qualifier = "" if self.guarantee == "exact step" else f" [guarantee: {self.guarantee}]"
        return "; ".join(parts) + qualifier


def certified_output_bounds(funnel, variables, outputs, *, knots=None, sense="upper", order=DEFAULT_OUTPUT_ORDER,
                            sample_factor=1.5, tol=1e-6, seed=0, progress=None, workers=None):
    """Certified bound of each output over F_k × W at the given knots (module docstring).

    Parameters
    ----------
    funnel : Funnel
        With its problem (any method; ``funnel.problem`` gives W).
    variables : sequence of sympy.Symbol
        The n state symbols then the p disturbance symbols the outputs are written in
        (the system's own coordinates, e.g. the entry's scaled state).
    outputs : mapping
        Name → sympy expression in ``variables`` (any units; the bounds come back in them).
        Built from the functions Taylor models support (:data:`~edlfunnel.taylor_models.FUNCTIONS`).
    knots : sequence of int, optional
        Knots to bound (default all).
    sense : {"upper", "lower"}
        Bound max h (upper) or min h (lower) over the slice.
    order : int
        Taylor degree R of the output models (≥ 1; the identity has degree 2⌈R/2⌉).
    sample_factor : float
        Samples per Hilbert-function value (≥ 1).
    tol : float
        Accepted fresh-sample residual, relative to max(1, β) (β near 1 by the scaling).
    seed : int, numpy.random.Generator, dict or None
    progress : bool, optional
        Show a progress bar over the SDPs (default: only interactively).
    workers : int, optional
        With 2 (the default where a second core and ``fork`` exist,
        :func:`~edlfunnel.funnel.workers.default_workers`), half of the SDPs run in a forked
        process; the bounds are the same either way.

    Returns
    -------
    OutputBounds

    Raises
    ------
    ValueError
        On bad arguments (an output that is not smooth, complex, or depends on a symbol
        that is not among ``variables``, named), or when a slice leaves the domain of an
        output's Taylor model (naming the knot).
    TypeError
        If ``variables`` holds something other than sympy Symbols, or an output is not an
        expression.
    """
    problem = funnel.problem
    if problem is None:
        raise ValueError("funnel has no problem attached (needed for the disturbance set W)")
    n, p = problem.system.n, problem.system.p
    variables = tuple(variables)
    if len(variables) != n + p:
        raise ValueError(f"variables must be the {n} state and {p} disturbance symbols, got {len(variables)}")
    if not outputs or not hasattr(outputs, "items"):
        raise ValueError("outputs must be a mapping of at least one name to a sympy expression")
    for symbol in variables:
        if not isinstance(symbol, sp.Symbol):
            raise TypeError(f"variables must be sympy Symbols, got {symbol!r}")
    if len(set(variables)) != len(variables):
        raise ValueError("variables must be distinct symbols")
    expressions = {}
    for name, expression in outputs.items():
        try:
            expressions[name] = sp.sympify(expression)
        except (sp.SympifyError, TypeError) as error:
            raise TypeError(f"outputs[{name!r}] must be a sympy expression, got {expression!r}") from error
    check_expressions(list(expressions.values()), [f"outputs[{name!r}]" for name in expressions], "the output")
    for name, expression in expressions.items():
        unknown = sorted(str(s) for s in expression.free_symbols - set(variables))
        if unknown:
            raise ValueError(f"outputs[{name!r}] depends on {', '.join(unknown)}, which {'is' if len(unknown) == 1 else 'are'} "
                             f"not among variables (the {n} state and {p} disturbance symbols "
                             f"{', '.join(str(v) for v in variables)}): substitute a value (expression.subs) or "
                             "write the output in those variables")
    outputs = expressions
    if sense not in ("upper", "lower"):
        raise ValueError(f"sense must be 'upper' or 'lower', got {sense!r}")
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 1:
        raise ValueError(f"order must be an integer >= 1, got {order!r}")
    if not sample_factor >= 1:
        raise ValueError(f"sample_factor must be >= 1, got {sample_factor!r}")
    if not (isinstance(tol, (int, float)) and np.isfinite(tol) and tol > 0):
        raise ValueError(f"tol must be positive and finite, got {tol!r}")
    given = np.arange(funnel.n_knots) if knots is None else np.asarray(knots)
    if given.ndim != 1 or given.size == 0 or not np.all(np.isfinite(given.astype(float))) \
            or np.any(given != np.round(given)):
        raise ValueError(f"knots must be a non-empty sequence of integer indices, got {knots!r}")
    knots = given.astype(int)
    if knots.min() < 0 or knots.max() >= funnel.n_knots:
        raise ValueError(f"knots must be indices in [0, {funnel.n_knots}), got {knots}")
    start = time.perf_counter()
    rng, _ = random_start(seed)
    names = list(outputs)
    evaluate = compile_expressions(variables, tuple(outputs[name] for name in names))

    space = model_space(n + p, int(order), remainders=True, balls=(n, p) if p else (n,))
    transform = np.zeros((knots.size, n + p, n + p))
    for b, k in enumerate(knots):
        transform[b, :n, :n] = funnel.slice(k).whitening
    if p:
        transform[:, n:, n:] = problem.disturbance_set.whitening
    models = evaluate(*space.affine(np.concatenate([funnel.reference.x[knots], np.zeros((knots.size, p))], axis=1),
                                    transform))

    variety = FunnelVariety(n, p, interior=True)
    sample_set = SampleSet.draw(variety.sphere_product, math.ceil(order / 2), "hermite", float(sample_factor), rng,
                                variety.slack_indices)
    certifier = StepCertifier(sample_set, solver_options=dict(tol=OUTPUT_SDP_TOL))
    exponents = space.exponents[1:]  # the constant term stays outside the SDP
    sign = 1.0 if sense == "upper" else -1.0

    def monomials(points):
        z, v = variety.split(points)
        return evaluate_basis(np.concatenate([z, v], axis=1), exponents, "monomial")

    rows, jobs = [], []
    for name, model in zip(names, models):
        if isinstance(model, TaylorModel):
            coefficients, remainder = model.coefficients, model.remainder_bound()
        else:  # an output that depends on none of the variables comes back as a number
            coefficients, remainder = np.zeros((space.size, knots.size)), np.zeros(knots.size)
            coefficients[0] = float(model)
        for b, k in enumerate(knots):
            if not np.isfinite(remainder[b]):
                raise ValueError(f"knot {k}: the slice leaves the domain of output {name!r} (no Taylor remainder "
                                 "bound exists there)")
            nominal, part = float(coefficients[0, b]), sign * coefficients[1:, b]
            scale = float(np.max(np.abs(part)))
            row = dict(knot=int(k), t=float(funnel.t[k]), output=name, sense=sense, nominal=nominal,
                       remainder=float(remainder[b]))
            if scale == 0.0:  # the output does not vary over the slice
                row.update(bound=nominal + sign * remainder[b], polynomial_bound=nominal, residual_bound=0.0,
                           checked=True, status="constant", solve_time=0.0)
            else:
                jobs.append((len(rows), part / scale, scale))
            rows.append(row)

    def solve(index):
        """One output SDP: (β, residual bound, checked, status, time) of jobs[index]."""
        outcome = certifier.certify(lambda y: monomials(y) @ jobs[index][1], tol)
        return outcome.beta, outcome.residual_bound, bool(outcome.ok), outcome.status, outcome.solve_time

    # The SDPs are independent: half of them in a forked worker (the same results either way).
    bar = progress_bar(total=len(jobs), description="certified output bounds", progress=progress)
    with ModelWorker(solve, parallel=(default_workers() if workers is None else workers) > 1) as worker:
        half = len(jobs) // 2 if worker.parallel else 0
        handles = {index: worker.submit(index) for index in range(half, len(jobs))}
        solver_time = 0.0
        for index in range(len(jobs)):
            beta, residual, checked, status, seconds = solve(index) if index < half else worker.result(handles[index])
            position, _, scale = jobs[index]
            row = rows[position]
            polynomial = row["nominal"] + sign * scale * beta
            row.update(bound=polynomial + sign * row["remainder"], polynomial_bound=polynomial,
                       residual_bound=scale * residual, checked=checked, status=status, solve_time=seconds)
            solver_time += seconds
            bar.update()
    bar.close()
    frame = pd.DataFrame(rows, columns=OUTPUT_COLUMNS)
    guarantee = funnel.guarantee if funnel.certified and bool(frame["checked"].all()) else "none"
    return OutputBounds(frame, guarantee, dict(total=time.perf_counter() - start, solver=solver_time))
