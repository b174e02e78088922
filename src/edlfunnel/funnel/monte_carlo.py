"""Monte Carlo funnel: the envelope of simulated closed-loop trajectories.

Initial deviations are drawn from the initial ellipsoid (half on its boundary, half
uniformly inside), disturbances from W (half on its boundary, half inside, held constant
along each trajectory), and every trajectory is simulated with the full nonlinear
dynamics under the controller of :func:`~edlfunnel.trajectory.simulate_closed_loop`
(default ``"tracking"``: u = u*_k − K_k (x − x*(t)) with the reference integrated inside
the step). ρ_k is the largest V_k seen at knot k. The result is an estimate from inside,
never a certificate: it is what the SOS funnel must contain.
"""

from __future__ import annotations

import time

import numpy as np
import pandas as pd

from .._checks import as_generator
from ..trajectory import simulate_closed_loop
from .result import Funnel

__all__ = ["monte_carlo"]


def _draw(ellipsoid, count, rng):
    boundary = count // 2
    return np.concatenate([ellipsoid.sample_boundary(boundary, rng), ellipsoid.sample_interior(count - boundary, rng)])


def monte_carlo(problem, n_samples=10_000, seed=0, controller="tracking", substeps=1, keep_trajectories=True):
    """Monte Carlo envelope of the closed loop in the funnel's metric.

    Parameters
    ----------
    problem : FunnelProblem
    n_samples : int
        Number of simulated trajectories.
    seed : int or numpy.random.Generator
    controller : {"tracking", "zoh"}
        The feedback law simulated (see :mod:`edlfunnel.trajectory`).
    substeps : int
        RK4 steps per knot interval.
    keep_trajectories : bool
        Keep the sample trajectories, shape (N, S, n), in ``Funnel.trajectories``.

    Returns
    -------
    Funnel
        ``method="monte_carlo"``, ``certified=False``; ``diagnostics`` holds, per knot, the
        number of samples and the index of the sample that attains ρ_k.
    """
    if int(n_samples) != n_samples or n_samples < 2:
        raise ValueError(f"n_samples must be an integer >= 2, got {n_samples}")
    start = time.perf_counter()
    rng = as_generator(seed)
    reference = problem.reference
    x0 = reference.x[0] + _draw(problem.initial_set, int(n_samples), rng)
    w = _draw(problem.disturbance_set, int(n_samples), rng) if problem.system.p else None
    states = simulate_closed_loop(problem.system, reference, problem.K, x0, w, controller, substeps)
    if not np.all(np.isfinite(states)):
        bad = int(np.argmax(~np.all(np.isfinite(states), axis=(1, 2))))
        raise FloatingPointError(f"a Monte Carlo trajectory became non-finite at knot {bad}")
    deviation = states - reference.x[:, None, :]
    values = 0.5 * np.einsum("ksi,kij,ksj->ks", deviation, problem.P, deviation)
    rho = values.max(axis=1)
    # rho_1 of the samples can be below the exact lambda_max; never report a zero level.
    rho = np.maximum(rho, np.finfo(float).tiny)
    diagnostics = pd.DataFrame({"samples": int(n_samples), "argmax_sample": values.argmax(axis=1)})
    return Funnel(
        t=problem.t, rho=rho, P=problem.P, reference=reference, method="monte_carlo", certified=False,
        diagnostics=diagnostics,
        options=dict(n_samples=int(n_samples), seed=seed if not isinstance(seed, np.random.Generator) else "generator",
                     controller=controller, substeps=substeps),
        timing=dict(total=time.perf_counter() - start),
        trajectories=states if keep_trajectories else None,
    )
