"""The ``scaling`` section: the three SOS variants on :func:`~edlfunnel.scenarios.chain` as the state dimension grows."""

from __future__ import annotations

import numpy as np
from edlfunnel.funnel import sampling_sos
from edlfunnel.scenarios import chain

from .common import LABELS, as_int, column_max, frame, method_options, timed_solve

__all__ = ["SCALING_COLUMNS", "scaling_table"]

SCALING_COLUMNS = ["n", "method", "knots", "per_knot_ms", "solve_ms", "gram_size", "rows", "rho_final",
                   "rho_rel_diff", "certified", "guarantee", "failed_knot", "note"]
"""Columns of the scaling table: solve_ms the median per-step SDP time, rho_rel_diff relative to a
tight interior-point solve (tol 1e-9)."""


def _scaling_row(n, key, run, reference):
    row = dict(n=n, method=LABELS[key], knots=run.knots, per_knot_ms=1e3 * run.wall_s / run.steps, solve_ms=np.nan,
               gram_size=None, rows=None, rho_final=np.nan, rho_rel_diff=np.nan, certified=False, guarantee=None,
               failed_knot=run.failed_knot, note="")
    funnel = run.funnel
    if funnel is None:
        return row
    solve_times = funnel.diagnostics["solve_time"].to_numpy(float)
    row.update(solve_ms=1e3 * float(np.median(solve_times[np.isfinite(solve_times)])),
               gram_size=as_int(column_max(funnel, "gram_size")), rows=as_int(column_max(funnel, "rows")),
               rho_final=float(funnel.rho[-1]),
               rho_rel_diff=float(abs(funnel.rho[-1] - reference.rho[-1]) / reference.rho[-1]),
               certified=funnel.certified, guarantee=funnel.guarantee)
    return row


def scaling_table(dims=range(2, 8), n_knots=6, time_limit=20.0, seed=0, order=3):
    """Per-knot cost of the three SOS variants on :func:`~edlfunnel.scenarios.chain` as n grows.

    Parameters
    ----------
    dims : iterable of int
        State dimensions n.
    n_knots : int
        Knots of each chain problem.
    time_limit : float
        A method whose whole run (all steps of one problem) took longer than this (s) is
        not run at larger n (recorded in ``note``). A total rather than a per-step limit:
        the dense solver's time grows about 7x per dimension here, so one more dimension
        after a slow median step can cost tens of minutes.
    seed : int
    order : int
        Taylor order of all three (sampling SOS with its default, discrete stage;
        multiplier SOS with the paper's stage).

    Returns
    -------
    pandas.DataFrame
        Columns :data:`SCALING_COLUMNS`; ``rho_rel_diff`` is relative to the interior-point
        method at tolerance 1e-9 (two decades tighter than its default) on the same stage
        condition: the discrete stage for sampling SOS, the paper's for multiplier SOS.
    """
    variants = {  # method key → (its options on top of the bench's, the stage condition it certifies)
        "sampling_sos": (dict(order=order, seed=seed), "discrete"),
        "sampling_sos_clarabel": (dict(order=order, seed=seed), "discrete"),
        "multiplier_sos": (dict(order=order, max_gram_size=10_000), "paper"),
    }
    stopped, rows = {}, []
    for n in dims:
        problem = chain(n, n_knots=n_knots)
        references = {stage: sampling_sos(problem, stage=stage, order=order, seed=seed, solver_options={"tol": 1e-9},
                                          on_failure="flag", progress=False)
                      for stage in ("discrete", "paper")}
        for key, (options, stage) in variants.items():
            if key in stopped:
                rows.append(dict(n=n, method=LABELS[key], knots=n_knots,
                                 note=f"not run (> {time_limit:g} s per run at n = {stopped[key]})"))
                continue
            method, kwargs, _ = method_options(key, problem, **options)
            run = timed_solve(method, problem, **kwargs)
            row = _scaling_row(n, key, run, references[stage])
            row["note"] = f"{stage} stage"
            if run.wall_s > time_limit:
                stopped[key] = n
            rows.append(row)
    return frame(rows, SCALING_COLUMNS)
