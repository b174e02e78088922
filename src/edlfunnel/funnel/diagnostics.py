"""How close each rigorous bound of a funnel step is to what it bounds: bounds beside values found on points.

A certified level is only as good as the bounds inside it. For every step of a funnel of
the discrete stage (exact-step certificate), the level of the next slice is built from

* the SOS bound of the certified form (degree ≤ 2r of V_{k+1} after the Taylor model of
  the step, :class:`~.stage.StepModel`);
* the **tail**: the part of degree > 2r of V_{k+1}(Φ̂) for the degree-R polynomial Φ̂ of
  the step (:func:`~.stage.tail_bound`);
* the **interval part**: the bound of the exact RK4 step minus Φ̂ in the next slice's
  whitened frame (:func:`~edlfunnel.taylor_models.linear_image_bound` of the remainder's
  zonotope).

:func:`remainder_table` puts each bound beside the largest value found on points of the
slice × W: random points (half on the boundaries), the best of which are then refined by
a local search (SLSQP on the product of balls), so that "found" is a good lower bound of
the true maximum and the ratio bound / found an upper bound of the over-count. With
``compare=True`` it also evaluates the bounds of the previous arithmetic: one interval per
state component mapped into the frame (‖ |M| ε ‖) and products of the parts' norms for the
tail, which over-count in thin slices (the remainder section of the entry chapter).

Two measurements of what the certificates do not cover sit here too: :func:`rk4_gap`,
how far the certified RK4 closed loop is from the continuous flow, and
:func:`stage_derivative`, the paper's V̇_k on the exact dynamics (its zero level set is the
paper's Figure 4).

:func:`along_reference` measures the geometry that makes a slice hard to certify: how
thin it is, whether its longest axis is the reference's own direction of motion, and how
many seconds of the reference's motion it spans. Trajectories that differ mainly in their
timing (an entry vehicle in a denser atmosphere decelerates earlier) fill, at a fixed
time, a thin set stretched along a stretch of the reference; where the reference bends
over that stretch, the set bends too, and what an order-r certificate leaves beyond
degree 2r is real content of the step (the entry chapter measures it).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from .._checks import as_generator
from ..ellipsoids import Ellipsoid, sample_unit_sphere
from ..polynomials import evaluate_basis
from ..taylor_models import linear_image_bound
from ..trajectory import check_substeps, closed_loop_step
from .shapes import young_weights
from .stage import REMAINDER_EXTRA_DEGREES, StepModel, step_taylor_models, tail_bound

__all__ = ["remainder_table", "rk4_gap", "stage_derivative", "along_reference", "ALONG_REFERENCE_COLUMNS",
           "REMAINDER_COLUMNS", "ROUNDOFF_MARGIN"]

#: Columns of :func:`remainder_table`. Levels are those of the step's own frame: for fixed
#: shapes the tail is in units of ρ (½‖·‖² in P_{k+1}) and the interval part in units of
#: √(2ρ) (the P_{k+1} norm); for shape-optimised steps both are relative to the model's
#: level 1 (the next slice before its rounding).
REMAINDER_COLUMNS = ["knot", "anchor", "condition", "model_level", "tail_bound", "tail_found", "tail_ratio",
                     "interval_bound", "leftover_found", "roundoff", "interval_ratio", "interval_box_bound",
                     "tail_product_bound"]

#: The simulated leftover is the difference of two floating-point states of size |x|; below
#: this many times its round-off floor (:func:`remainder_table`'s ``roundoff``) it measures
#: the rounding of the simulation, not the Taylor remainder, and no ratio is reported.
ROUNDOFF_MARGIN = 100.0


#: Columns of :func:`along_reference`.
ALONG_REFERENCE_COLUMNS = ["knot", "t", "aspect", "alignment", "time_span", "steps_spanned"]


def _ball_points(count, dim, rng):
    """Points of the unit ball of R^dim: half on its sphere, half uniformly inside, shape (count, dim)."""
    if dim == 0:
        return np.zeros((count, 0))
    z = sample_unit_sphere(count, dim, rng)
    radius = np.ones(count)
    radius[count // 2 :] = rng.random(count - count // 2) ** (1.0 / dim)
    return z * radius[:, None]


def _largest(values, points, n, refine):
    """max of ``values`` (a function of points (M, n + p)) over the product of unit balls, from the best points."""
    # Imported here: funnel imports this module, and scipy.optimize would add ~0.3 s to its first use.
    from scipy.optimize import minimize

    found = values(points)
    best = float(np.nanmax(found))
    if refine <= 0:
        return best
    p = points.shape[1] - n

    def project(y):
        y = np.array(y)
        for part in (slice(0, n), slice(n, n + p)):
            norm = np.linalg.norm(y[part])
            if norm > 1.0:
                y[part] /= norm
        return y

    constraints = [{"type": "ineq", "fun": lambda y: 1.0 - y[:n] @ y[:n]}]
    if p:
        constraints.append({"type": "ineq", "fun": lambda y: 1.0 - y[n:] @ y[n:]})
    for start in points[np.argsort(-np.nan_to_num(found, nan=-np.inf))[:refine]]:
        with np.errstate(all="ignore"):
            run = minimize(lambda y: -float(values(project(y)[None])[0]), start, method="SLSQP",
                           constraints=constraints, options=dict(maxiter=100, ftol=1e-15))
        value = float(values(project(run.x)[None])[0])
        if np.isfinite(value):
            best = max(best, value)
    return best


def _tail_values(model, young=()):
    """The tail at points y = (z, v), as a function: Σ_{i+j > 2r} ⟨P_i, P_j⟩ (halved for i = j).

    With Young pairs ((i, j), ε) the cross term ⟨P_i, P_j⟩ is in the certified form and
    ‖P_j‖²/(2ε) in the tail instead (:func:`~.stage.tail_bound`).
    """
    n = model.n

    def values(y):
        parts = model.parts(y[:, :n], y[:, n:])
        total = np.zeros(y.shape[0])
        for i, a in enumerate(parts):
            for j in range(i, len(parts)):
                if i + j > 2 * model.order:
                    total += (0.5 if i == j else 1.0) * np.einsum("mi,mi->m", a, parts[j])
        for (i, j), epsilon in young:
            total += np.einsum("mi,mi->m", parts[j], parts[j]) / (2.0 * epsilon) - np.einsum("mi,mi->m", parts[i],
                                                                                            parts[j])
        return total

    return values


def _step_rows(funnel, k, n_points, refine, compare, rng):
    """One row of :func:`remainder_table` for step k → k + 1."""
    problem, options = funnel.problem, funnel.options
    system, ref = problem.system, problem.reference
    n, p = system.n, system.p
    order, substeps = options.order, options.substeps
    degree = order + REMAINDER_EXTRA_DEGREES
    certificate = funnel.certificates[k]
    optimized = getattr(certificate, "shape", None) is not None
    if optimized:
        anchor = certificate.anchor
        start = Ellipsoid(funnel.P[anchor] / funnel.rho[anchor]).whitening
        chol = np.linalg.cholesky(certificate.shape)
    else:
        anchor = k
        start = math.sqrt(funnel.rho[k]) * Ellipsoid(funnel.P[k]).whitening  # √(2ρ_k) C_k⁻ᵀ
        chol = np.linalg.cholesky(funnel.P[k + 1])
    transform = np.zeros((1, n + p, n + p))
    transform[0, :n, :n] = start
    if p:
        transform[0, n:, n:] = problem.disturbance_set.whitening
    steps = k - anchor + 1

    def models(symbolic):
        coefficients, generators, intervals, exponents = step_taylor_models(
            problem, [anchor], transform, degree, True, steps, substeps, symbolic=symbolic)
        if steps > 1:
            coefficients, generators, intervals = coefficients[-1], generators[-1], intervals[-1]
        return coefficients[0], generators[0], intervals[0], exponents

    coefficients, generators, intervals, exponents = models(True)
    young = ()
    if optimized:
        A = coefficients[:, 1 : 1 + n]
        frame = chol.T @ np.linalg.inv(A)
        young = young_weights(StepModel(np.linalg.solve(A, coefficients), exponents, n, order, math.nan))
    else:
        frame = chol.T
    whitened = frame @ coefficients
    model = StepModel(whitened, exponents, n, order, math.nan)
    interval = linear_image_bound(frame, generators, intervals)
    tail = tail_bound(whitened, exponents, n, order, young)
    disturbance = problem.disturbance_set.whitening if p else np.zeros((0, 0))

    def leftover(y):
        x = ref.x[anchor] + y[:, :n] @ start.T
        w = y[:, n:] @ disturbance.T if p else None
        for j in range(anchor, k + 1):
            x = closed_loop_step(system, ref, problem.K, j, x, w, substeps=substeps)
        polynomial = evaluate_basis(y, exponents) @ coefficients.T
        with np.errstate(all="ignore"):
            return np.linalg.norm((x - ref.x[k + 1] - polynomial) @ frame.T, axis=1)

    points = np.concatenate([_ball_points(n_points, n, rng), _ball_points(n_points, p, rng)], axis=1)
    tail_found = _largest(_tail_values(model, young), points, n, refine)
    leftover_found = _largest(leftover, points, n, refine)
    # The simulated state x_{k+1} carries a rounding of about eps |x| per component (more
    # for long windows); in the frame that is the floor below which "found" is noise.
    roundoff = float(np.finfo(float).eps * (steps * substeps) * np.linalg.norm(np.abs(frame) @ np.abs(ref.x[k + 1])))
    measurable = leftover_found > ROUNDOFF_MARGIN * roundoff
    row = dict(knot=k, anchor=anchor, condition=float(np.linalg.cond(funnel.P[k + 1])),
               model_level=float((certificate.level_to if certificate.shape is None else certificate.image_level)
                                 - certificate.remainder),
               tail_bound=tail, tail_found=tail_found, tail_ratio=tail / tail_found if tail_found > 0 else math.nan,
               interval_bound=interval, leftover_found=leftover_found, roundoff=roundoff,
               interval_ratio=interval / leftover_found if measurable else math.nan,
               interval_box_bound=math.nan, tail_product_bound=math.nan)
    if compare:
        _, box_generators, box_intervals, _ = models(False)
        row["interval_box_bound"] = float(np.linalg.norm(np.abs(frame) @ (np.abs(box_generators).sum(axis=1)
                                                                            + box_intervals)))
        row["tail_product_bound"] = tail_bound(whitened, exponents, n, order, scalar_degrees=0)
    return row


def remainder_table(funnel, knots=None, n_points=3000, seed=0, refine=4, compare=False):
    """The tail and interval bounds of every step beside the largest values found on the slice × W.

    Parameters
    ----------
    funnel : Funnel
        A ``sampling_sos`` funnel of the discrete stage with bounded remainder (fixed or
        optimised shapes), with its ``problem``.
    knots : sequence of int, optional
        Steps k → k + 1 (default every step of the funnel).
    n_points : int
        Random points of the slice × W per step (half on the boundaries).
    seed : int or numpy.random.Generator
    refine : int
        The best points refined by a local search (0: random points only).
    compare : bool
        Also evaluate the previous bounds (``interval_box_bound``: one interval per state
        component; ``tail_product_bound``: products of the parts' norms).

    Returns
    -------
    pandas.DataFrame
        One row per step, :data:`REMAINDER_COLUMNS`: ``condition`` is cond(P_{k+1});
        ``tail_ratio`` and ``interval_ratio`` bound / found. ``roundoff`` is the
        floating-point floor of the simulated leftover in the frame (eps |x_{k+1}| per
        component and step); where the leftover found is within :data:`ROUNDOFF_MARGIN`
        of it, it measures the simulation's rounding (which the bounds, rigorous in exact
        arithmetic, do not track) and ``interval_ratio`` is NaN. The bounds are those of
        the step's Taylor model evaluated afresh at the funnel's level (the solver may
        have used the same model computed at a slightly higher level).

    Raises
    ------
    ValueError
        If the funnel has no exact-step certificates to examine.

    Examples
    --------
    >>> import edlfunnel as ef
    >>> funnel = ef.sampling_sos(ef.scenarios.dubins(n_knots=11), order=3)
    >>> table = remainder_table(funnel, knots=[5], n_points=400, refine=1)
    >>> bool(table.tail_ratio[0] >= 1 - 1e-9 and table.interval_ratio[0] >= 1 - 1e-9)
    True
    """
    options = getattr(funnel, "options", None)
    if (funnel.method != "sampling_sos" or funnel.problem is None or getattr(options, "stage", None) != "discrete"
            or not options.bounds_remainder):
        raise ValueError("remainder_table needs a sampling_sos funnel of the discrete stage with its remainder "
                         f"bounded (guarantee 'exact step'); got method={funnel.method!r}, "
                         f"guarantee={funnel.guarantee!r}")
    steps = range(len(funnel.certificates)) if knots is None else [int(k) for k in np.atleast_1d(knots)]
    for k in steps:
        if not 0 <= k < len(funnel.certificates):
            raise ValueError(f"knots must lie in 0 … {len(funnel.certificates) - 1}, got {k}")
    if int(n_points) != n_points or n_points < 2:
        raise ValueError(f"n_points must be an integer >= 2, got {n_points}")
    rng = as_generator(seed)
    rows = [_step_rows(funnel, k, int(n_points), int(refine), compare, rng) for k in steps]
    return pd.DataFrame(rows, columns=REMAINDER_COLUMNS)


def stage_derivative(problem, k, xbar):
    """The paper's V̇_k at deviations x̄ (nominal w = 0), shape (M,), with the exact dynamics.

    V̇_k(x̄) = ½ x̄ᵀ (P_{k+1} − P_k) x̄ / Δt + x̄ᵀ P_k [f_k(x*_k + x̄) − f_k(x*_k)], the time
    derivative of V along the closed loop with the finite-difference Ṗ of Appendix A (the
    paper's Figure 4 draws its zero level set).

    Parameters
    ----------
    problem : FunnelProblem
    k : int
    xbar : ndarray, shape (M, n)
        Deviations from x*_k.
    """
    system, ref = problem.system, problem.reference
    dt = ref.t[k + 1] - ref.t[k]
    u = ref.u[k] - xbar @ problem.K[k].T
    growth = system.f(ref.x[k] + xbar, u) - system.f(ref.x[k], ref.u[k])
    change = 0.5 * np.sum((xbar @ (problem.P[k + 1] - problem.P[k])) * xbar, axis=1) / dt
    return change + np.einsum("mi,mi->m", growth, xbar @ problem.P[k])


def rk4_gap(problem, funnel, knots=None, n_points=200, seed=0, rtol=1e-10, substeps=None):
    """How far the certified RK4 closed loop is from the continuous flow, slice by slice.

    For each step k, points of the slice F_k and of W are drawn (half on the boundaries)
    and integrated over [t_k, t_{k+1}] with the tracking law twice: by RK4 with the
    funnel's ``substeps`` (the loop its certificate covers) and by
    :func:`scipy.integrate.solve_ivp` (DOP853, ``rtol``, all points in one stacked
    integration). The gap of step k is the largest difference Δx in the next slice's
    metric, √(½ Δxᵀ M Δx) for F_{k+1} = {½ x̄ᵀ M x̄ ≤ 1} (with fixed shapes, M = P_{k+1}/ρ_{k+1}:
    the P_{k+1} norm relative to the radius √(2ρ_{k+1})). It is measured on samples, not
    bounded: a gap g can let the continuous flow leave slice k + 1 by up to about g of its
    radius (2g of its level) where the certificate is tight.

    Parameters
    ----------
    problem : FunnelProblem
    funnel : Funnel
        Of ``problem``; its levels give the slices.
    knots : int or sequence of int, optional
        Steps k → k + 1 to measure (default: every step).
    n_points : int
        Points per slice.
    seed : int or numpy.random.Generator
    rtol : float
        Relative tolerance of the reference integration (absolute: ``rtol`` · 1e-3).
    substeps : int, optional
        RK4 steps per interval (default: the funnel's ``options.substeps``, else 1).

    Returns
    -------
    float or ndarray
        The gap of step ``knots`` when it is an int, else one per step, shape (K,).

    Examples
    --------
    >>> import edlfunnel as ef
    >>> problem = ef.scenarios.dubins()  # 61 knots, steps of 0.1 s
    >>> funnel = ef.sampling_sos(problem)
    >>> gaps = rk4_gap(problem, funnel, n_points=20)
    >>> gaps.shape, bool(0 < gaps.max() < 1e-4)
    ((60,), True)
    """
    from scipy.integrate import solve_ivp


    system, ref = problem.system, problem.reference
    n, p = system.n, system.p
    if int(n_points) != n_points or n_points < 2:
        raise ValueError(f"n_points must be an integer >= 2, got {n_points}")
    n_points = int(n_points)
    if substeps is None:
        substeps = getattr(getattr(funnel, "options", None), "substeps", 1)
    substeps = check_substeps(substeps)
    single = np.ndim(knots) == 0 and knots is not None
    steps = np.arange(problem.n_knots - 1) if knots is None else np.atleast_1d(np.asarray(knots, dtype=int))
    if steps.size and (steps.min() < 0 or steps.max() > problem.n_knots - 2):
        raise ValueError(f"knots must lie in 0 … {problem.n_knots - 2}, got {knots}")
    rng = as_generator(seed)
    # Every slice's points are drawn, in order, so that a step's gap is the same whichever
    # steps are asked for.
    draws = []
    for k in range(problem.n_knots - 1):
        slice_k = funnel.slice(k)
        x0 = slice_k.sample_interior(n_points, rng)
        x0[: n_points // 2] = slice_k.sample_boundary(n_points // 2, rng)
        draws.append((x0, problem.disturbance_set.sample_interior(n_points, rng) if p else None))
    gaps = np.empty(steps.size)
    for index, k in enumerate(steps):
        x0, w = draws[k]
        stepped = closed_loop_step(system, ref, problem.K, k, x0, w, substeps=substeps)
        gain, u_ref = problem.K[k], ref.u[k]

        def rhs(_, state):
            x, x_ref = state[: n * n_points].reshape(n_points, n), state[n * n_points :]
            u = u_ref - (x - x_ref) @ gain.T
            return np.concatenate([system.f(x, u, w).ravel(), system.f(x_ref, u_ref)])

        run = solve_ivp(rhs, (ref.t[k], ref.t[k + 1]), np.concatenate([x0.ravel(), ref.x[k]]), method="DOP853",
                        rtol=rtol, atol=rtol * 1e-3)
        if not run.success:
            raise RuntimeError(f"rk4_gap: the reference integration of step {k} failed: {run.message}")
        flow = run.y[: n * n_points, -1].reshape(n_points, n)
        # In the next slice's own metric (its shape may not be P_{k+1}): √(½ ΔxᵀMΔx).
        next_slice = funnel.slice(k + 1)
        gaps[index] = math.sqrt(next_slice.value(next_slice.center + stepped - flow).max())
    return float(gaps[0]) if single else gaps


def along_reference(funnel, knots=None):
    """How much of each slice lies along the reference's own motion: aspect, alignment and time span.

    For the slice F_k = {x : ½ (x − x*_k)ᵀ M_k (x − x*_k) ≤ 1}, M_k = P_k / ρ_k, and the
    reference's velocity ẋ*_k = f(x*_k, u*_k, 0):

    * ``aspect``: its longest semi-axis over its shortest (√ of the condition number of M_k);
    * ``alignment``: |cos| of the angle between its longest semi-axis and ẋ*_k (1: the slice
      is longest along the reference's motion);
    * ``time_span``: the slice's half-width along ẋ*_k (its support √(2 dᵀ M_k⁻¹ d) in the
      direction d = ẋ*_k / ‖ẋ*_k‖) over the reference's speed ‖ẋ*_k‖: how long the reference
      takes to cross half the slice in its own direction of motion. Where ``alignment`` is
      near 1, the states of the slice are, to first order, the reference's states of times
      t_k ± ``time_span`` plus a thin spread across;
    * ``steps_spanned``: ``time_span`` over the knot spacing t_{k+1} − t_k (over
      t_k − t_{k−1} at the last knot).

    All three are measured in the system's coordinates (they change with its units).

    Parameters
    ----------
    funnel : Funnel
        Any funnel with its ``problem`` (certified, estimate or Monte Carlo).
    knots : sequence of int, optional
        Knots to measure (default every knot).

    Returns
    -------
    pandas.DataFrame
        One row per knot, :data:`ALONG_REFERENCE_COLUMNS`; ``t`` and ``time_span`` in the
        time units of the system. Where ẋ*_k = 0 (an equilibrium) ``alignment`` is NaN and
        ``time_span`` infinite.

    Raises
    ------
    ValueError
        If the funnel has no ``problem`` or a knot is out of range.

    Examples
    --------
    The Dubins car drives at 1 m/s; its slices are a few centimetres long along the track.

    >>> import edlfunnel as ef
    >>> funnel = ef.sampling_sos(ef.scenarios.dubins(n_knots=11), order=3)
    >>> table = along_reference(funnel)
    >>> list(table.columns) == ALONG_REFERENCE_COLUMNS, bool((table.time_span > 0).all())
    (True, True)
    """
    problem = getattr(funnel, "problem", None)
    if problem is None:
        raise ValueError("along_reference needs a funnel with its problem (for the reference's velocity)")
    N = funnel.n_knots
    steps = range(N) if knots is None else [int(k) for k in np.atleast_1d(knots)]
    for k in steps:
        if not 0 <= k < N:
            raise ValueError(f"knots must lie in 0 … {N - 1}, got {k}")
    system, ref = problem.system, problem.reference
    rows = []
    for k in steps:
        metric = funnel.P[k] / funnel.rho[k]
        eigenvalues, axes = np.linalg.eigh(metric)  # ascending: the longest semi-axis first
        velocity = system.f(ref.x[k][None], ref.u[k][None])[0]
        speed = float(np.linalg.norm(velocity))
        spacing = float(ref.t[k + 1] - ref.t[k]) if k + 1 < N else float(ref.t[k] - ref.t[k - 1])
        direction = velocity / speed if speed > 0 else velocity
        span = (math.sqrt(2.0 * float(direction @ np.linalg.solve(metric, direction))) / speed if speed > 0
                else math.inf)
        rows.append(dict(knot=k, t=float(ref.t[k]), aspect=math.sqrt(eigenvalues[-1] / eigenvalues[0]),
                         alignment=abs(float(axes[:, 0] @ velocity)) / speed if speed > 0 else math.nan,
                         time_span=span, steps_spanned=span / spacing))
    return pd.DataFrame(rows, columns=ALONG_REFERENCE_COLUMNS)
