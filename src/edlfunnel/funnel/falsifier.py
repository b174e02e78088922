"""The falsifier: search every slice boundary for points where a funnel step fails.

A certificate says max over B_k × W of a stage function is at most ρ_{k+1}. The falsifier
looks for a counterexample by local optimisation from many starts: it maximises the
function over S^{n−1} × S^p in whitened coordinates (z for B_k, (v, s) with vᵀv + s² = 1
for the ball W) by projected gradient ascent with finite-difference gradients, from the
best points of a large random pool. Its result is a lower bound on the true maximum, so

* a certified level must never be below it (``margin <= 0``): anything else means the
  certificate is wrong;
* with ``condition="flow"`` it tests the funnel against the real closed loop
  (V_{k+1} after one exact RK4 step of the nonlinear dynamics, from every boundary point):
  a positive margin there measures what the Taylor truncation and the first-order stage
  condition leave out.

Conditions
----------
``"stage"``
    The paper's stage function g_k (Appendix A), with the Taylor polynomial the certificate
    used (``dynamics="taylor"``) or the exact dynamics (``dynamics="exact"``).
``"discrete"``
    V_{k+1} of the Taylor-expanded RK4 step map (what ``stage="discrete"`` certifies).
``"flow"``
    V_{k+1} of the exact closed-loop step, ``substeps`` RK4 steps per interval.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .._checks import as_generator
from ..trajectory import CONTROLLERS, closed_loop_step
from .stage import DiscreteStage, PaperStage
from .varieties import SphereProduct

__all__ = ["falsify", "Falsification", "CONDITIONS"]

CONDITIONS = ("stage", "discrete", "flow")


@dataclass(frozen=True)
class Falsification:
    """Worst points found, one row per step k → k+1.

    Attributes
    ----------
    frame : pandas.DataFrame
        Columns knot (k), rho_next (ρ_{k+1} of the funnel), worst (largest value found),
        margin (worst / ρ_{k+1} − 1; positive means a violation), and the worst point in
        whitened coordinates (z_0…, v_0…).
    condition, dynamics : str
    timing : float
        Wall time (s).
    """

    frame: pd.DataFrame
    condition: str
    dynamics: str
    timing: float

    @property
    def max_margin(self):
        """Largest relative margin over all steps (≤ 0: no violation found)."""
        return float(self.frame["margin"].max())

    @property
    def violated(self):
        """Whether some step was shown to fail (a positive margin)."""
        return self.max_margin > 0.0


def _objective(problem, k, rho_k, condition, dynamics, order, controller, substeps):
    """The function to maximise at whitened points y (M, D): the unnormalised stage value."""
    system, ref = problem.system, problem.reference
    if condition == "discrete":
        stage = DiscreteStage(problem, k, order)
        return lambda y: rho_k * stage.values(y, rho_k)
    stage = PaperStage(problem, k, order)
    if condition == "stage" and dynamics == "taylor":
        return lambda y: rho_k * stage.values(y, rho_k)
    x_ref, u_ref, gain, P_k, P_next = ref.x[k], ref.u[k], problem.K[k], problem.P[k], problem.P[k + 1]
    dt = ref.t[k + 1] - ref.t[k]
    nominal = system.f(x_ref, u_ref)
    w_none = None if system.p == 0 else np.zeros(system.p)

    def exact_stage(y):
        xbar, w = stage.physical(y, rho_k)
        w = w if system.p else None
        growth = system.f(x_ref + xbar, u_ref - xbar @ gain.T, w) - nominal
        return 0.5 * np.einsum("mi,ij,mj->m", xbar, P_next, xbar) + dt * np.einsum("mi,mi->m", growth, xbar @ P_k)

    def flow(y):
        xbar, w = stage.physical(y, rho_k)
        after = closed_loop_step(system, ref, problem.K, k, x_ref + xbar, w if system.p else w_none,
                                 controller, substeps) - ref.x[k + 1]
        return 0.5 * np.einsum("mi,ij,mj->m", after, P_next, after)

    return exact_stage if condition == "stage" else flow


def _project(y, dims):
    """Normalise every sphere factor of the points y."""
    out, start = np.empty_like(y), 0
    for d in dims:
        block = y[:, start : start + d]
        out[:, start : start + d] = block / np.linalg.norm(block, axis=1, keepdims=True)
        start += d
    return out


def _ascend(objective, starts, dims, iterations, step=0.2, h=1e-6):
    """Projected gradient ascent on a product of spheres, all starts at once."""
    y = _project(starts, dims)
    value = objective(y)
    rate = np.full(y.shape[0], step)
    D = y.shape[1]
    for _ in range(iterations):
        probes = np.concatenate([y[:, None, :] + h * np.eye(D)[None], y[:, None, :] - h * np.eye(D)[None]], axis=1)
        values = objective(probes.reshape(-1, D)).reshape(y.shape[0], 2 * D)
        gradient = (values[:, :D] - values[:, D:]) / (2 * h)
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


def falsify(problem, funnel, *, condition="stage", dynamics="exact", order=3, n_starts=32, pool=2000,
            iterations=60, seed=0, controller="tracking", substeps=1):
    """Search for violations of every step of a funnel.

    Parameters
    ----------
    problem : FunnelProblem
    funnel : Funnel
        Levels ρ_k to test (forward or backward).
    condition : {"stage", "discrete", "flow"}
        What must stay below ρ_{k+1} (module docstring).
    dynamics : {"exact", "taylor"}
        For ``condition="stage"``: the real f or its Taylor polynomial of ``order``.
    order : int
        Taylor order for the polynomial conditions.
    n_starts : int
        Local searches per step, started from the best points of a random pool.
    pool : int
        Size of the random pool per step.
    iterations : int
        Ascent iterations per search.
    seed : int or numpy.random.Generator
    controller : {"tracking", "zoh"}
        Closed loop of ``condition="flow"``.
    substeps : int
        RK4 steps per interval for ``condition="flow"``.

    Returns
    -------
    Falsification
    """
    if condition not in CONDITIONS:
        raise ValueError(f"condition must be one of {CONDITIONS}, got {condition!r}")
    if dynamics not in ("exact", "taylor"):
        raise ValueError(f"dynamics must be 'exact' or 'taylor', got {dynamics!r}")
    if controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {CONTROLLERS}, got {controller!r}")
    if funnel.n_knots != problem.n_knots:
        raise ValueError(f"funnel has {funnel.n_knots} knots, problem has {problem.n_knots}")
    start = time.perf_counter()
    rng = as_generator(seed)
    n, p = problem.system.n, problem.system.p
    dims = (n,) + ((p + 1,) if p else ())
    variety = SphereProduct(dims)
    rows = []
    for k in range(problem.n_knots - 1):
        objective = _objective(problem, k, funnel.rho[k], condition, dynamics, order, controller, substeps)
        candidates = variety.sample(pool, rng)
        best = np.argsort(objective(candidates))[-n_starts:]
        y, value = _ascend(objective, candidates[best], dims, iterations)
        i = int(np.argmax(value))
        row = dict(knot=k, rho_next=funnel.rho[k + 1], worst=float(value[i]),
                   margin=float(value[i] / funnel.rho[k + 1] - 1.0))
        row.update({f"z_{j}": y[i, j] for j in range(n)})
        row.update({f"v_{j}": y[i, n + j] for j in range(p)})
        rows.append(row)
    return Falsification(pd.DataFrame(rows), condition, dynamics, time.perf_counter() - start)
