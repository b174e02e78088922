"""The ``monte_carlo`` section: Monte Carlo in-process and on a Dask ``LocalCluster``."""

from __future__ import annotations

import time

import numpy as np
import pandas as pd
from edlfunnel.funnel import monte_carlo
from edlfunnel.funnel.monte_carlo import BLOCK_SIZE

from .common import WARM_UP_KNOTS, scenario, timed_solve

__all__ = ["MONTE_CARLO_COLUMNS", "monte_carlo_table"]

MONTE_CARLO_COLUMNS = ["problem", "knots", "n_trajectories", "where", "wall_s", "startup_s", "ratio", "identical"]
"""Columns of the Monte Carlo scale-out table: ratio = wall_s / in-process wall_s; identical: the same
levels and the same attaining samples as in-process; startup_s the cluster's start (not in wall_s)."""


def _same_envelope(a, b):
    """Whether two Monte Carlo funnels have bit-identical levels and the same attaining samples."""
    argmax_a = a.diagnostics["argmax_trajectory"].to_numpy()
    argmax_b = b.diagnostics["argmax_trajectory"].to_numpy()
    return bool(np.array_equal(a.rho, b.rho) and np.array_equal(argmax_a, argmax_b))


def monte_carlo_table(name="entry", n_trajectories=1_000_000, n_workers=2, seed=0, n_knots=None):
    """Monte Carlo in-process against a Dask ``LocalCluster`` of ``n_workers`` single-threaded workers.

    Both runs are warmed up first (the cluster on a short slice, so that its workers have
    imported and compiled everything); the cluster's start-up is reported apart and not
    counted in its wall time. The cluster is closed before returning.

    Parameters
    ----------
    name : str
        A key of :data:`~benchmarks.common.SCENARIOS`.
    n_trajectories : int
        Trajectories.
    n_workers : int
        Worker processes of the cluster.
    seed : int
    n_knots : int, optional
        First knots of the problem (default all).

    Returns
    -------
    table : pandas.DataFrame
        Columns :data:`MONTE_CARLO_COLUMNS`, the in-process row then the cluster row.
    funnels : dict
        ``"in-process"`` and ``"cluster"``: the two Monte Carlo funnels.
    """
    import logging

    import dask
    from distributed import Client, LocalCluster
    from edlfunnel.funnel.monte_carlo import worker_config

    problem = scenario(name, n_knots)
    kwargs = dict(n_trajectories=int(n_trajectories), seed=seed, keep_trajectories=False, progress=False)
    local = timed_solve("monte_carlo", problem, **kwargs)
    start = time.perf_counter()
    with dask.config.set(worker_config()), \
            LocalCluster(n_workers=int(n_workers), threads_per_worker=1, processes=True, dashboard_address=None,
                         silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
        startup = time.perf_counter() - start
        # Two tasks per worker, so that every worker has unpickled and compiled the system.
        monte_carlo(problem.segment(0, min(WARM_UP_KNOTS, problem.n_knots)), n_trajectories=2 * n_workers * BLOCK_SIZE,
                    seed=seed, client=client, keep_trajectories=False, progress=False)
        remote = timed_solve("monte_carlo", problem, client=client, **kwargs)
    rows = [dict(problem=name, knots=problem.n_knots, n_trajectories=int(n_trajectories), where="in-process",
                 wall_s=local.wall_s, startup_s=np.nan, ratio=1.0, identical=True),
            dict(problem=name, knots=problem.n_knots, n_trajectories=int(n_trajectories),
                 where=f"LocalCluster, {int(n_workers)} workers", wall_s=remote.wall_s, startup_s=startup,
                 ratio=remote.wall_s / local.wall_s, identical=_same_envelope(local.funnel, remote.funnel))]
    return pd.DataFrame(rows, columns=MONTE_CARLO_COLUMNS), {"in-process": local.funnel, "cluster": remote.funnel}
