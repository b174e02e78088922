"""The falsifier: search every slice, inside and on its boundary, for points where a funnel step fails.

A certificate says max over F_k × W of a stage function is at most ρ_{k+1} (for a
shape-optimised funnel wrapped over several knots, max over F_a × W after the steps from
its anchor knot a; the falsifier then follows the flow from there). The falsifier
looks for a counterexample by local optimisation from many starts: it maximises the
function over the whole slice and the whole of W, written in whitened coordinates as
spheres lifted by slacks ((z, s_z) on S^n covers the ball ‖z‖ ≤ 1, (v, s) on S^p the ball
W; half the random pool lies on the boundaries themselves), by projected gradient ascent
with finite-difference gradients, from the best points of a large random pool. Its result
is a lower bound on the true maximum, so

* a certified level must never be below it (``margin <= 0``): anything else means the
  certificate is wrong;
* with ``condition="exact step"`` it tests the funnel against the exact closed loop (V_{k+1}
  after the exact RK4 step, ``substeps`` steps per interval, of the nonlinear dynamics):
  a positive margin there measures what a Taylor truncation or the paper's first-order
  condition leaves out.

Conditions
----------
Named as the :data:`~.result.GUARANTEES` they test, so ``condition=funnel.guarantee``
checks a funnel against its own promise:

``"first-order condition"``
    The paper's stage function g_k (Appendix A), with the Taylor polynomial
    (``dynamics="taylor"``) or the exact dynamics (``dynamics="exact"``).
``"Taylor model"``
    V_{k+1} of the Taylor-expanded RK4 step map (the model ``stage="discrete"`` certifies
    before its remainder is added).
``"exact step"``
    V_{k+1} of the exact closed-loop step (what ``certified=True`` promises).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .._checks import random_start
from ..trajectory import CONTROLLERS, closed_loop_step
from .stage import DiscreteStage, PaperStage
from ..sampled.varieties import FunnelVariety

__all__ = ["falsify", "Falsification", "CONDITIONS", "finite_difference_gradient"]

#: What :func:`falsify` can test, strongest first: the :data:`~.result.GUARANTEES` other than
#: ``"none"`` (module docstring).
CONDITIONS = ("exact step", "Taylor model", "first-order condition")

#: The names :func:`falsify` used before its conditions were named as the guarantees, and
#: the new name of each (refused with a ValueError that names it).
_RENAMED_CONDITIONS = {"stage": "first-order condition", "discrete": "Taylor model", "flow": "exact step"}


@dataclass(frozen=True)
class Falsification:
    """Worst points found, one row per step k → k+1.

    Attributes
    ----------
    frame : pandas.DataFrame
        Columns knot (k), rho_next (ρ_{k+1} of the funnel), worst (largest value found),
        margin (worst / ρ_{k+1} − 1; positive means a violation), radius (‖z‖ of the worst
        point: 1 on the slice boundary, below 1 inside), and the worst point in whitened
        coordinates (z_0…, v_0…).
    condition, dynamics : str
    timing : mapping
        Wall time in seconds (``"total"``).
    """

    frame: pd.DataFrame
    condition: str
    dynamics: str
    timing: dict

    @property
    def max_margin(self):
        """Largest relative margin over all steps (≤ 0: no violation found)."""
        return float(self.frame["margin"].max())

    @property
    def success(self):
        """No step was shown to fail: no positive margin was found (a lower bound, not a proof)."""
        return not self.max_margin > 0.0


def finite_difference_gradient(function, points, columns=None, h=1e-6):
    """Central differences of a vectorised function, all points at once.

    Parameters
    ----------
    function : callable
        Maps points (M, D) to values (M,).
    points : ndarray, shape (M, D)
    columns : sequence of int, optional
        Coordinates to differentiate along (default all).
    h : float
        Step.

    Returns
    -------
    ndarray, shape (M, len(columns))

    Examples
    --------
    >>> finite_difference_gradient(lambda y: y[:, 0] ** 2 + 3 * y[:, 1], np.array([[1.0, 0.0]])).round(6)
    array([[2., 3.]])
    """
    points = np.asarray(points, dtype=float)
    columns = list(range(points.shape[1])) if columns is None else list(columns)
    M, D = points.shape
    steps = np.zeros((len(columns), D))
    steps[np.arange(len(columns)), columns] = h
    probes = np.concatenate([points[:, None, :] + steps[None], points[:, None, :] - steps[None]], axis=1)
    values = function(probes.reshape(-1, D)).reshape(M, 2 * len(columns))
    return (values[:, : len(columns)] - values[:, len(columns) :]) / (2 * h)


def _objective(problem, funnel, k, anchor, condition, dynamics, order, controller, substeps):
    """The function to maximise at whitened (z, v): the unnormalised stage value.

    For ``condition="exact step"`` the start is the funnel's own slice at ``anchor`` (k, or an
    earlier knot for a multi-step certificate) and the exact closed loop runs over the
    knots up to k + 1. The polynomial conditions use the problem's stage at knot k.
    """
    system, ref = problem.system, problem.reference
    rho_k = funnel.rho[k]
    if condition == "exact step":
        start = funnel.slice(anchor)
        whitening = np.linalg.inv(np.linalg.cholesky(start.matrix)).T * np.sqrt(2.0)  # x = c + L z

        def exact_step(z, v):
            x = start.center + z @ whitening.T
            w = v @ problem.disturbance_set.whitening.T if system.p else None
            for j in range(anchor, k + 1):
                x = closed_loop_step(system, ref, problem.K, j, x, w, controller, substeps)
            after = x - ref.x[k + 1]
            return 0.5 * np.einsum("mi,ij,mj->m", after, funnel.P[k + 1], after)

        return exact_step
    if condition == "Taylor model":
        stage = DiscreteStage(problem, k, order, remainder=False)
        return lambda z, v: rho_k * stage.values(z, v, rho_k)
    stage = PaperStage(problem, k, order)
    if dynamics == "taylor":
        return lambda z, v: rho_k * stage.values(z, v, rho_k)
    x_ref, u_ref, gain, P_k, P_next = ref.x[k], ref.u[k], problem.K[k], problem.P[k], problem.P[k + 1]
    nominal = system.f(x_ref, u_ref)

    def exact_stage(z, v):
        xbar, w = stage.physical(z, v, rho_k)
        growth = system.f(x_ref + xbar, u_ref - xbar @ gain.T, w if system.p else None) - nominal
        return 0.5 * np.einsum("mi,ij,mj->m", xbar, P_next, xbar) + ref.dt[k] * np.einsum("mi,mi->m", growth,
                                                                                          xbar @ P_k)

    return exact_stage


def _project(y, dims):
    """Normalise every sphere factor of the points y."""
    out, start = np.empty_like(y), 0
    for d in dims:
        block = y[:, start : start + d]
        out[:, start : start + d] = block / np.linalg.norm(block, axis=1, keepdims=True)
        start += d
    return out


def _ascend(objective, starts, dims, iterations, step=0.2):
    """Projected gradient ascent on a product of spheres, all starts at once."""
    y = _project(starts, dims)
    value = objective(y)
    rate = np.full(y.shape[0], step)
    for _ in range(iterations):
        gradient = finite_difference_gradient(objective, y)
        # Remove the radial component on every factor (Riemannian gradient).
        start = 0
        for d in dims:
            block, g = y[:, start : start + d], gradient[:, start : start + d]
            gradient[:, start : start + d] = g - np.sum(g * block, axis=1, keepdims=True) * block
            start += d
        norm = np.linalg.norm(gradient, axis=1, keepdims=True)
        trial = _project(y + rate[:, None] * gradient / np.maximum(norm, 1e-300), dims)
        trial_value = objective(trial)
        better = trial_value > value
        y[better], value[better] = trial[better], trial_value[better]
        rate = np.where(better, rate * 1.5, rate * 0.5)
    return y, value


def falsify(problem, funnel, *, condition="first-order condition", dynamics="exact", order=3, n_starts=32, pool=2000,
            iterations=60, seed=0, controller="tracking", substeps=None):
    """Search for violations of every step of a funnel, inside the slices and on their boundaries.

    Parameters
    ----------
    problem : FunnelProblem
    funnel : Funnel
        Levels ρ_k to test (forward or backward).
    condition : {"first-order condition", "Taylor model", "exact step"}
        What must stay below ρ_{k+1}, named as the guarantee it tests (module docstring).
    dynamics : {"exact", "taylor"}
        For ``condition="first-order condition"``: the real f or its Taylor polynomial of ``order``.
    order : int
        Taylor order for the polynomial conditions (≥ 1).
    n_starts : int
        Local searches per step, started from the best points of a random pool (≥ 1).
    pool : int
        Size of the random pool per step (≥ n_starts).
    iterations : int
        Ascent iterations per search (≥ 0).
    seed : int, numpy.random.Generator, dict or None
    controller : {"tracking", "zoh"}
        Closed loop of ``condition="exact step"``.
    substeps : int, optional
        RK4 steps per interval for ``condition="exact step"`` (≥ 1); default the funnel's own
        (``funnel.options.substeps``), else 1.

    Returns
    -------
    Falsification

    Raises
    ------
    ValueError
        On invalid options, naming them (an old condition name, ``"stage"``, ``"discrete"``
        or ``"flow"``, with its new one).
    """
    if condition in _RENAMED_CONDITIONS:
        raise ValueError(f"condition {condition!r} is now called {_RENAMED_CONDITIONS[condition]!r} "
                         f"(the conditions are named as the guarantees they test: {CONDITIONS})")
    if condition not in CONDITIONS:
        raise ValueError(f"condition must be one of {CONDITIONS}, got {condition!r}")
    if dynamics not in ("exact", "taylor"):
        raise ValueError(f"dynamics must be 'exact' or 'taylor', got {dynamics!r}")
    if controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {CONTROLLERS}, got {controller!r}")
    if substeps is None:
        substeps = getattr(funnel.options, "substeps", 1)
    for name, value, minimum in (("order", order, 1), ("n_starts", n_starts, 1), ("pool", pool, 1),
                                 ("iterations", iterations, 0), ("substeps", substeps, 1)):
        if isinstance(value, bool) or int(value) != value or value < minimum:
            raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if pool < n_starts:
        raise ValueError(f"pool ({pool}) must be at least n_starts ({n_starts})")
    if funnel.n_knots != problem.n_knots:
        raise ValueError(f"funnel has {funnel.n_knots} knots, problem has {problem.n_knots}")
    start = time.perf_counter()
    rng, _ = random_start(seed)
    n, p = problem.system.n, problem.system.p
    variety = FunnelVariety(n, p, interior=True)
    dims = variety.dims
    anchors = {c.knot: c.anchor for c in funnel.certificates if getattr(c, "anchor", None) is not None}
    if condition != "exact step" and (anchors or not np.allclose(funnel.P, problem.P)):
        raise ValueError("this funnel's slices do not have the problem's shapes P_k (shapes='optimized'); "
                         "only condition='exact step' tests it")
    rows = []
    for k in range(problem.n_knots - 1):
        stage_objective = _objective(problem, funnel, k, anchors.get(k, k), condition, dynamics, order, controller,
                                     substeps)
        objective = lambda y: stage_objective(*variety.split(y))  # noqa: E731
        candidates = variety.sample(pool, rng)
        candidates[: pool // 2, n] = 0.0  # half the pool on the slice boundary (slack s_z = 0)
        candidates = _project(candidates, dims)
        best = np.argsort(objective(candidates))[-n_starts:]
        y, value = _ascend(objective, candidates[best], dims, iterations)
        i = int(np.argmax(value))
        row = dict(knot=k, rho_next=funnel.rho[k + 1], worst=float(value[i]),
                   margin=float(value[i] / funnel.rho[k + 1] - 1.0), radius=float(np.linalg.norm(y[i, :n])))
        z, v = variety.split(y[i : i + 1])
        row.update({f"z_{j}": z[0, j] for j in range(n)})
        row.update({f"v_{j}": v[0, j] for j in range(p)})
        rows.append(row)
    return Falsification(pd.DataFrame(rows), condition, dynamics, dict(total=time.perf_counter() - start))
