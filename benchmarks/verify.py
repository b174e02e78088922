"""The ``verify`` section: :func:`~edlfunnel.verify` timed against the solve, and what every funnel claims."""

from __future__ import annotations

import time

import numpy as np
import pandas as pd
from edlfunnel.funnel import verify

from .common import scenario, timed_solve

__all__ = ["VERIFY_TABLE_COLUMNS", "VERIFY_CASES", "DEFAULT_FUNNEL_CASES", "verify_table"]

VERIFY_TABLE_COLUMNS = ["case", "problem", "knots", "certified", "slice_meaning", "disturbance_model", "solve_s",
                        "verify_s", "ratio", "success", "failed_knot", "rho_final"]
"""Columns of the verify table: solve_s the solver's timing["total"] after a warm-up, verify_s the wall
time of :func:`~edlfunnel.verify` (new seed), ratio = verify_s / solve_s,
success its verdict (:attr:`~edlfunnel.funnel.verify.Verification.success`)."""

#: The verify section's cases: label → (scenario, solver options). The first three are the
#: default funnels (:data:`DEFAULT_FUNNEL_CASES`, which the verify goal covers); the last is
#: the restartable mode of optimised shapes, for what it costs.
VERIFY_CASES = {
    "fixed shapes": ("dubins", {}),
    "optimised shapes": ("dubins", {"shapes": "optimized"}),
    "entry, fixed shapes": ("entry", {"order": 2}),
    "optimised shapes, wrap_steps=1": ("dubins", {"shapes": "optimized", "wrap_steps": 1}),
}

#: The cases of :data:`VERIFY_CASES` that are default funnels.
DEFAULT_FUNNEL_CASES = tuple(VERIFY_CASES)[:3]


def verify_table(cases=None, seed=0, n_knots=None):
    """:func:`~edlfunnel.verify` timed against the solve, and what every funnel claims.

    Parameters
    ----------
    cases : mapping, optional
        Label → (scenario name of :data:`~benchmarks.common.SCENARIOS`, options of
        :func:`~edlfunnel.sampling_sos`); default :data:`VERIFY_CASES`.
    seed : int
        Seed of the solves; verify draws from ``seed + 1``.
    n_knots : int, optional
        Restrict every scenario to its first knots (for a quick run).

    Returns
    -------
    pandas.DataFrame
        Columns :data:`VERIFY_TABLE_COLUMNS`, one row per case (a solve that failed has
        its failing knot and no verify time).
    """
    rows = []
    for label, (name, options) in (VERIFY_CASES if cases is None else cases).items():
        problem = scenario(name, n_knots)
        with np.errstate(over="ignore", invalid="ignore"):
            run = timed_solve("sampling_sos", problem, seed=seed, progress=False, **options)
        row = dict(case=label, problem=name, knots=run.knots, certified=False, slice_meaning=pd.NA,
                   disturbance_model=pd.NA, solve_s=run.wall_s, verify_s=np.nan, ratio=np.nan, success=pd.NA,
                   failed_knot=run.failed_knot, rho_final=np.nan)
        if run.funnel is not None:
            start = time.perf_counter()
            report = verify(run.funnel, seed=seed + 1)
            elapsed = time.perf_counter() - start
            row.update(certified=run.funnel.certified, slice_meaning=run.funnel.slice_meaning,
                       disturbance_model=run.funnel.disturbance_model, verify_s=elapsed, ratio=elapsed / run.wall_s,
                       success=report.success, rho_final=float(run.funnel.rho[-1]))
        rows.append(row)
    return pd.DataFrame(rows, columns=VERIFY_TABLE_COLUMNS)
