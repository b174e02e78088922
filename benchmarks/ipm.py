"""The ``ipm`` section: the structured interior-point method against its own LAPACK kernels."""

from __future__ import annotations

import math
import time

import numpy as np
import pandas as pd
from edlfunnel.funnel import sampling_sos

from .common import scenario

__all__ = ["IPM_COLUMNS", "ipm_table"]

IPM_COLUMNS = ["problem", "sdps", "rows", "gram_blocks", "iterations_per_sdp", "ms_per_iteration",
               "lapack_ms_per_iteration", "ratio"]
"""Columns of the ipm table: ms_per_iteration is the structured IPM's wall time per iteration over the
steps' SDPs; lapack_ms_per_iteration the same iteration's dense kernels alone, timed on their own (the
Cholesky factor of the m × m Schur complement, the syrk products B Z⁻¹ Bᵀ and B X Bᵀ of every block, the
Gram matrices Bᵀ diag(y) B and the triangular solves); ratio their quotient."""


def ipm_table(name="entry", n_knots=31, seed=0, repeats=3):
    """Per-iteration time of the fixed-shape SDPs of a funnel against the time of their LAPACK kernels alone.

    The funnel's SDPs (one fixed sample set, a new right-hand side per step) are captured
    while it is solved, then solved again ``repeats`` times, each from the previous one's
    solution as in the funnel; the kernels of one iteration (the same syrk, Cholesky and
    triangular-solve calls) are timed on matrices of the same sizes.

    Parameters
    ----------
    name : str
        A key of :data:`~benchmarks.common.SCENARIOS` (fixed shapes).
    n_knots : int
        Knots of the problem solved.
    seed : int
    repeats : int
        Solves of the captured SDPs (the fastest counts).

    Returns
    -------
    pandas.DataFrame
        Columns :data:`IPM_COLUMNS`, one row.
    """
    from edlfunnel._threads import single_blas_thread
    from edlfunnel.sampled.ipm import RankOneSDP, _outer
    from scipy.linalg import cho_factor, cho_solve, solve_triangular

    captured = []
    original = RankOneSDP.solve

    def capture(self, g_values, start=None):
        captured.append((self, np.array(g_values)))
        return original(self, g_values, start)

    RankOneSDP.solve = capture
    try:
        sampling_sos(scenario(name, n_knots), seed=seed, progress=False, workers=1)
    finally:
        RankOneSDP.solve = original
    sdp = captured[0][0]
    rights = [g for owner, g in captured if owner is sdp]
    best = math.inf
    for _ in range(repeats):
        iterations, previous, tic = 0, None, time.perf_counter()
        for g in rights:  # each from the last one's solution, as in the funnel
            previous = sdp.solve(g, previous)
            iterations += sdp.iterations
        best = min(best, (time.perf_counter() - tic) / iterations)
    m, blocks = sdp.rank, sdp.blocks
    y = np.random.default_rng(seed).uniform(0.5, 1.5, m)
    kernel = math.inf
    with single_blas_thread():
        for _ in range(5):
            tic = time.perf_counter()
            for _ in range(20):
                H = np.zeros((m, m))
                for B in blocks:  # the products of one iteration, with the same syrk calls
                    Z = B.T @ (y[:, None] * B)
                    L = np.linalg.cholesky(Z)
                    H += _outer(solve_triangular(L, B.T, lower=True).T) * _outer(B @ L)
                factor = cho_factor(H + m * np.eye(m), lower=True, check_finite=False)
                for _ in range(3):
                    cho_solve(factor, y, check_finite=False)
            kernel = min(kernel, (time.perf_counter() - tic) / 20)
    return pd.DataFrame([dict(problem=name, sdps=len(rights), rows=m, gram_blocks=str(sdp.sizes),
                              iterations_per_sdp=iterations / len(rights), ms_per_iteration=1e3 * best,
                              lapack_ms_per_iteration=1e3 * kernel, ratio=best / kernel)], columns=IPM_COLUMNS)
