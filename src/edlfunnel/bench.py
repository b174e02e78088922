"""Benchmark suite: the funnel solvers timed side by side, how tight their funnels are, and the issue's targets.

Run it from the repository root::

    OPENBLAS_NUM_THREADS=1 python -m edlfunnel.bench [--quick] [--out DIR] [--only SECTIONS]

Every section is printed as a table and written as ``DIR/<section>.csv``
(default ``benchmarks/results``); ``--only shapes,threads`` runs a subset.

``methods`` (:func:`method_table`)
    The Dubins car (with and without wind) and the reduced entry problem
    (:func:`~edlfunnel.scenarios.msl_entry_funnel`), solved by sampling SOS with the
    structured interior-point method, sampling SOS in the generic cvxpy/Clarabel
    formulation, multiplier SOS, Monte Carlo and the linear ellipsoid: wall time, per-knot
    time, solver share, SDP size, final level, ρ / ρ_MC at the last knot, ``certified``
    and ``guarantee`` of the :class:`~edlfunnel.funnel.Funnel` contract. The SDP size of
    every step goes to ``per_step.csv`` (:func:`per_step_table`).
``shapes`` (:func:`shapes_table`)
    Fixed against optimised shapes on the Dubins car, the reduced entry and the MSL-size
    entry (:func:`~edlfunnel.scenarios.msl_entry`), measured against kept Monte Carlo
    trajectories: contact and radius ratio (:mod:`edlfunnel.funnel.tightness`),
    log-volume, condition number of the shapes.
``threads`` (:func:`threads_table`)
    The fixed-shape entry funnel timed in fresh processes, with and without
    ``OPENBLAS_NUM_THREADS=1``, and serially (``workers=1``): the same levels each time,
    and its Taylor-model evaluations per knot.
``per_knot`` (:func:`per_knot_table`)
    The fixed Dubins funnel's time per knot, split into SDP solves and the rest, beside
    the figure of an independent pydrake multiplier-SOS funnel on the same problem.
``monte_carlo`` (:func:`monte_carlo_table`)
    10⁶ entry trajectories in-process and on a two-worker Dask ``LocalCluster``.
``scaling`` (:func:`scaling_table`)
    The three SOS variants on :func:`~edlfunnel.scenarios.chain` as the state dimension grows.
``verify`` (:func:`verify_table`)
    :func:`~edlfunnel.verify` timed against the solve on the default funnels (the Dubins
    car with fixed and optimised shapes, the book's entry funnel), and what each funnel
    claims (slice meaning, disturbance model); beside them the restartable mode of
    optimised shapes, ``wrap_steps=1``.
``ipm`` (:func:`ipm_table`)
    The structured interior-point method's time per iteration on the entry's SDPs
    against its dense kernels alone, and its iterations per SDP.
``waits`` (:func:`waits_table`)
    What a user waits for besides a funnel: the entry's certified bounds, and a sweep
    point that does not certify against one that does.
``targets`` (:func:`targets_table`)
    The issues' targets beside the measurements: MET, NOT MET, or NOT MEASURED when the
    section behind a target was not run.

How the times are taken
-----------------------
Every solve is preceded by a warm-up on a :data:`WARM_UP_KNOTS`-knot slice of the same
problem (:meth:`~edlfunnel.FunnelProblem.segment`), so that the one-off compilation of the Taylor
expansions (sympy → numpy, cached on the :class:`~edlfunnel.systems.System`) is not
counted. The wall time of a solve that returned is the solver's own ``timing["total"]``
(s), so every figure of a row can be recomputed from the funnel it came from; a solve
that raised :class:`~edlfunnel.funnel.CertificateError` is timed by the wall clock up to
the failure and recorded with the failing knot (``CertificateError.knot``). Timings
depend on the machine and on the BLAS threads: the environment is printed first
(:func:`environment`).

Examples
--------
>>> from edlfunnel.scenarios import dubins
>>> rows, funnels = benchmark_problem("dubins", dubins(n_knots=11), n_monte_carlo=20,
...                                   methods=("sampling_sos", "linear_ellipsoid"))
>>> list(rows["method"])
['sampling SOS (ipm)', 'linear ellipsoid']
>>> bool(rows["rho_final"].iloc[0] == funnels["sampling_sos"].rho[-1])
True
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Optional

import numpy as np
import pandas as pd

from .funnel import (
    CertificateError,
    Funnel,
    MultiplierSOSOptions,
    SamplingSOSOptions,
    contact,
    linear_ellipsoid,
    monte_carlo,
    multiplier_sos,
    radius_ratio,
    sampling_sos,
)
from .funnel.monte_carlo import BLOCK_SIZE
from .funnel.workers import default_workers
from .scenarios import MSL_CERTIFIED_DENSITY, chain, dubins, msl_entry, msl_entry_funnel
from .trajectory import Trajectory

__all__ = [
    "SECTIONS",
    "SCENARIOS",
    "METHODS",
    "METHOD_COLUMNS",
    "PER_STEP_COLUMNS",
    "SHAPES_COLUMNS",
    "THREADS_COLUMNS",
    "PER_KNOT_COLUMNS",
    "MONTE_CARLO_COLUMNS",
    "SCALING_COLUMNS",
    "VERIFY_TABLE_COLUMNS",
    "VERIFY_CASES",
    "TARGET_COLUMNS",
    "TARGETS",
    "PYDRAKE_DUBINS_MS",
    "PYDRAKE_SOURCE",
    "Run",
    "scenario",
    "timed_solve",
    "radius_every",
    "centred",
    "benchmark_problem",
    "method_table",
    "per_step_table",
    "shapes_rows",
    "shapes_table",
    "threads_table",
    "per_knot_table",
    "monte_carlo_table",
    "scaling_table",
    "verify_table",
    "targets_table",
    "environment",
    "main",
]

SECTIONS = ("methods", "shapes", "threads", "per_knot", "monte_carlo", "scaling", "verify", "ipm", "waits",
            "targets")
"""The sections of a bench run, in the order they run (``--only`` takes a subset)."""

#: Wind bound (m/s) of the Dubins problem with wind. At 0.05 m/s and above no SOS method
#: certifies the 61 knots (measured: the exact-step funnel stops at step 25 at 0.05 and at
#: step 16 at 0.1, where the slices have grown past the region its Taylor model describes;
#: Monte Carlo shows deviations of metres by the end at 0.2).
WIND = 0.02

SCENARIOS = {
    "dubins": (dubins, {}),
    "dubins_wind": (dubins, {"wind": WIND}),
    "entry": (msl_entry_funnel, {}),
    "msl_entry": (msl_entry, {}),
    "msl_family": (msl_entry, {"disturbance_bounds": (MSL_CERTIFIED_DENSITY, 0.2)}),
}
"""The bench's problems by the name used in the tables: (scenario function, its arguments)."""

METHODS = ("sampling_sos", "sampling_sos_clarabel", "multiplier_sos", "monte_carlo", "linear_ellipsoid")
"""Method keys of :func:`benchmark_problem`."""

LABELS = {
    "sampling_sos": "sampling SOS (ipm)",
    "sampling_sos_clarabel": "sampling SOS (Clarabel, generic)",
    "multiplier_sos": "multiplier SOS (Clarabel)",
    "monte_carlo": "Monte Carlo",
    "linear_ellipsoid": "linear ellipsoid",
}
"""Method key → the label in the tables."""

#: Solver and fixed keyword options of every method key (the bench adds seed and the rest).
_SOLVERS = {
    "sampling_sos": (sampling_sos, {"progress": False}),
    "sampling_sos_clarabel": (sampling_sos, {"solver": "CLARABEL", "progress": False}),
    "multiplier_sos": (multiplier_sos, {}),
    "monte_carlo": (monte_carlo, {"keep_trajectories": False, "progress": False}),
    "linear_ellipsoid": (linear_ellipsoid, {}),
}

METHOD_COLUMNS = ["problem", "method", "knots", "wall_s", "per_knot_ms", "solver_s", "solver_share", "gram_size",
                  "rows", "rho_final", "rho_over_mc", "certified", "guarantee", "failed_knot", "note"]
"""Columns of the method table: wall_s (s), per_knot_ms = 1000 wall_s / (knots − 1), solver_share =
solver_s / wall_s, gram_size and rows the largest over the steps, rho_over_mc = ρ / ρ_MC at the last knot."""

PER_STEP_COLUMNS = ["problem", "method", "knot", "gram_size", "rows", "solve_ms"]
"""Columns of the per-step table: the step certifying ``knot`` (diagnostics row), its SDP size and time (ms)."""

SHAPES_COLUMNS = ["problem", "shapes", "knots", "order", "certified", "failed_knot", "wall_s", "solver_ms_per_step",
                  "contact_min", "contact_last", "radius_ratio_max", "radius_ratio_max_constant_w", "radius_knots",
                  "disturbance_model", "log_volume_last", "condition_max", "n_monte_carlo", "note"]
"""Columns of the shapes table: solver_ms_per_step = 1000 timing["solver"] / (knots − 1); contact and
radius ratio against ``n_monte_carlo`` kept trajectories of the funnel's own ``disturbance_model``
(knot 0, the initial set itself, left out), the ratio at the knots ``radius_knots`` (start:stop:step),
and radius_ratio_max_constant_w against w held over the flight; log_volume_last =
``Funnel.log_volume()[-1]``; condition_max the largest diagnostics ``condition``; note says why a
radius ratio is missing."""

THREADS_COLUMNS = ["problem", "knots", "OPENBLAS_NUM_THREADS", "workers", "blas_threads", "wall_s", "solver_s",
                   "process_s", "certified", "failed_knot", "taylor_models_per_knot", "rho_final", "levels_identical",
                   "rho_max_rel_diff"]
"""Columns of the threads table, one row per child: ``OPENBLAS_NUM_THREADS=1``, unset, and unset with
``workers=1`` (the serial run); blas_threads what threadpoolctl reported in the child before the solve,
workers the processes that shared the solve, wall_s and solver_s the funnel's timing, process_s the
whole child (import, warm-up, solve), taylor_models_per_knot the mean diagnostics ``taylor_models``;
levels_identical and rho_max_rel_diff against the serial run."""

PER_KNOT_COLUMNS = ["implementation", "knots", "per_knot_ms", "sdp_ms", "rest_ms", "sdp_share", "sdp_median_ms",
                    "source"]
"""Columns of the per-knot table (ms per knot): sdp_ms from timing["solver"], rest_ms from timing["stages"]
(Taylor models, sampling, checks), sdp_median_ms the median diagnostics solve_time."""

MONTE_CARLO_COLUMNS = ["problem", "knots", "n_samples", "where", "wall_s", "startup_s", "ratio", "identical"]
"""Columns of the Monte Carlo scale-out table: ratio = wall_s / in-process wall_s; identical: the same
levels and the same attaining samples as in-process; startup_s the cluster's start (not in wall_s)."""

SCALING_COLUMNS = ["n", "method", "knots", "per_knot_ms", "solve_ms", "gram_size", "rows", "rho_final",
                   "rho_rel_diff", "certified", "guarantee", "failed_knot", "note"]
"""Columns of the scaling table: solve_ms the median per-step SDP time, rho_rel_diff relative to a
tight interior-point solve (tol 1e-9)."""

VERIFY_TABLE_COLUMNS = ["case", "problem", "knots", "certified", "slice_meaning", "disturbance_model", "solve_s",
                        "verify_s", "ratio", "passed", "failed_knot", "rho_final"]
"""Columns of the verify table: solve_s the solver's timing["total"] after a warm-up, verify_s the wall
time of :func:`~edlfunnel.verify` (new seed), ratio = verify_s / solve_s, passed its verdict."""

#: The verify section's cases: label → (scenario, solver options). The first three are the
#: default funnels (the ratio target covers them); the last is the restartable mode of
#: optimised shapes, for what it costs.
VERIFY_CASES = {
    "fixed shapes": ("dubins", {}),
    "optimised shapes": ("dubins", {"shapes": "optimized"}),
    "entry, fixed shapes": ("entry", {"order": 2}),
    "optimised shapes, wrap_steps=1": ("dubins", {"shapes": "optimized", "wrap_steps": 1}),
}

TARGET_COLUMNS = ["target", "threshold", "measured", "verdict", "source"]
"""Columns of the targets table; verdict is MET, NOT MET or NOT MEASURED."""

TARGETS = {
    "entry_fixed_s": 10.0,
    "cluster_ratio": 0.6,
    "contact_min": 0.5,
    "radius_ratio_max": 2.0,
    "msl_optimized_s": 60.0,
    "entry_fixed_today_s": 20.0,  # 19–20 s measured before the tighter remainders (issue 17)
    "taylor_models_per_knot": 1.1,
    "ipm_overhead": 1.3,
    "entry_bounds_s": 10.0,
    "failing_point_ratio": 3.0,
    "verify_ratio": 2.0,
}
"""The issues' targets: entry fixed funnel (s, with and without OPENBLAS_NUM_THREADS, and against its
time before the tighter remainders), Monte Carlo cluster / in-process wall ratio, contact and radius
ratio of shape-optimised funnels against their own disturbance model, the shape-optimised MSL-family
entry (s), verify / solve wall on the default funnels."""

#: Per-knot time (ms) of an independent pydrake multiplier-SOS funnel on the same Dubins problem
#: (the same stage polynomials, Clarabel, level = β), measured on the 2-core machine on
#: 2026-12-16 by ``benchmarks/pydrake_reference.py`` with drake 1.51.1 in a separate venv:
#: 9.8 ms (13.4 ms with a rounding check like the library's). drake is not a dependency,
#: so the bench quotes this figure; the script reruns both side by side. (The 3 ms quoted
#: when the target was set was not reproduced here: the Clarabel solve alone takes 4.1 ms.)
PYDRAKE_DUBINS_MS = 9.8
PYDRAKE_SOURCE = "benchmarks/pydrake_reference.py, drake 1.51.1, 2026-12-16 (quoted)"

#: Knots of the warm-up slice that precedes every timed solve.
WARM_UP_KNOTS = 3
#: The radius ratio is evaluated at knots 0, e, 2e, …, N − 1 with at most this many strides
#: (:func:`radius_every`): its minimum-volume-ellipsoid fit takes 15–45 s per knot for 10⁴
#: samples on a 2-core machine, against milliseconds for the contact at every knot.
RADIUS_KNOTS = 3
#: Order of the entry funnels (the book's fixed-shape entry funnel, and the default the
#: options resolve to for the entry in any case).
ENTRY_ORDER = 2


# ----------------------------------------------------------------------------------------
# Problems and timed solves
# ----------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Run:
    """One timed solve: the funnel it returned, or the knot where it failed.

    Attributes
    ----------
    funnel : Funnel or None
        None when the solve raised :class:`~edlfunnel.funnel.CertificateError`.
    wall_s : float
        ``funnel.timing["total"]`` (s); for a failed solve the wall clock to the failure.
    knots : int
        Knots of the problem solved.
    failed_knot : int or None
        ``CertificateError.knot`` of a failed solve.
    """

    funnel: Optional[Funnel]
    wall_s: float
    knots: int
    failed_knot: Optional[int] = None

    @property
    def steps(self):
        """Steps k → k + 1 of the problem (knots − 1)."""
        return self.knots - 1


def scenario(name, n_knots=None):
    """A problem of :data:`SCENARIOS`, optionally restricted to its first knots.

    Parameters
    ----------
    name : str
        A key of :data:`SCENARIOS`.
    n_knots : int, optional
        Keep the first that many knots (:meth:`~edlfunnel.FunnelProblem.segment`); default all.

    Returns
    -------
    FunnelProblem

    Examples
    --------
    >>> scenario("dubins", 4).n_knots
    4
    """
    if name not in SCENARIOS:
        raise ValueError(f"name must be one of {tuple(SCENARIOS)}, got {name!r}")
    make, arguments = SCENARIOS[name]
    problem = make(**arguments)
    return problem if n_knots is None else problem.segment(0, n_knots)


def timed_solve(solve, problem, **options):
    """Warm up on a short slice, then solve the whole problem and time it.

    Parameters
    ----------
    solve : callable
        A solver, ``solve(problem, **options) -> Funnel`` (:func:`~edlfunnel.sampling_sos`, ...).
    problem : FunnelProblem
    **options
        Keyword options of the solver. The warm-up uses them too, with at most 10
        Monte Carlo samples.

    Returns
    -------
    Run
    """
    warm = dict(options)  # the warm-up: a slice of WARM_UP_KNOTS knots, or N − 1 if fewer
    if "n_samples" in warm:
        warm["n_samples"] = min(int(warm["n_samples"]), 10)
    # At most N − 1 knots, so that a short problem is not solved twice in full.
    warm_knots = min(WARM_UP_KNOTS, max(2, problem.n_knots - 1))
    if warm.get("wrap_steps") is not None:
        warm["wrap_steps"] = min(int(warm["wrap_steps"]), warm_knots - 1)  # no window beyond the slice
    try:
        solve(problem.segment(0, warm_knots), **warm)
    except CertificateError:
        pass  # the warm-up only compiles; the timed solve records the failure
    start = time.perf_counter()
    try:
        funnel = solve(problem, **options)
    except CertificateError as err:
        return Run(None, time.perf_counter() - start, problem.n_knots, err.knot)
    return Run(funnel, float(funnel.timing["total"]), problem.n_knots)


def radius_every(n_knots, max_knots=RADIUS_KNOTS):
    """The knot stride of the radius ratio: the smallest divisor of N − 1 giving at most ``max_knots`` strides.

    Dividing N − 1 makes the last knot one of those evaluated (0, e, 2e, …, N − 1).

    Parameters
    ----------
    n_knots : int
        N, the funnel's number of knots.
    max_knots : int, optional
        Largest number of strides (default :data:`RADIUS_KNOTS`).

    Returns
    -------
    int
        The stride e (1 for a single knot).

    Examples
    --------
    >>> radius_every(61), radius_every(121), radius_every(4)
    (20, 40, 1)
    """
    steps = int(n_knots) - 1
    return next(e for e in range(1, steps + 1) if steps % e == 0 and steps // e <= max_knots) if steps else 1


def _column_max(funnel, column):
    """Largest finite value of a diagnostics column, or None when the method has none."""
    values = funnel.diagnostics[column].to_numpy(float)
    values = values[np.isfinite(values)]
    return float(values.max()) if values.size else None


def _as_int(value):
    return None if value is None else int(value)


#: Integer columns that may be missing (a failed solve, a method without an SDP): nullable Int64.
_NULLABLE_INT = ("failed_knot", "gram_size", "rows", "blas_threads")


def _frame(rows, columns):
    """A table with the given columns, its optional integer columns as nullable Int64 (printed without ".0")."""
    frame = pd.DataFrame(rows, columns=columns)
    for column in _NULLABLE_INT:
        if column in frame:
            frame[column] = frame[column].astype("Int64")
    return frame


# ----------------------------------------------------------------------------------------
# The method table
# ----------------------------------------------------------------------------------------

def _method_row(problem_name, key, run, mc=None, note=""):
    """One row of the method table, every figure from the Run and its funnel."""
    row = dict(problem=problem_name, method=LABELS[key], knots=run.knots, wall_s=run.wall_s,
               per_knot_ms=1e3 * run.wall_s / run.steps, solver_s=np.nan, solver_share=np.nan, gram_size=None,
               rows=None, rho_final=np.nan, rho_over_mc=np.nan, certified=False, guarantee=None,
               failed_knot=run.failed_knot, note=note)
    funnel = run.funnel
    if funnel is None:
        return row
    if "solver" in funnel.timing:
        row.update(solver_s=funnel.timing["solver"], solver_share=funnel.timing["solver"] / funnel.timing["total"])
    row.update(gram_size=_as_int(_column_max(funnel, "gram_size")), rows=_as_int(_column_max(funnel, "rows")),
               rho_final=float(funnel.rho[-1]), certified=funnel.certified, guarantee=funnel.guarantee)
    if mc is not None:
        row["rho_over_mc"] = float(funnel.rho[-1] / mc.rho[funnel.n_knots - 1])
    return row


def _method_options(key, n_monte_carlo, seed, options):
    kwargs = dict(_SOLVERS[key][1])
    if key == "monte_carlo":
        kwargs.update(n_samples=n_monte_carlo, seed=seed)
    elif key.startswith("sampling_sos"):
        kwargs["seed"] = seed
    kwargs.update(options.get(key, {}))
    return kwargs


def _method_note(key, problem, kwargs, problem_knots):
    """What a row's method ran with: the Taylor order in effect, the sample count, a partial horizon."""
    parts = []
    if key == "monte_carlo":
        parts.append(f"{kwargs['n_samples']} trajectories")
    elif key == "linear_ellipsoid":
        parts.append("an estimate, not a bound")
    elif key == "multiplier_sos":
        parts.append(f"order {MultiplierSOSOptions(**kwargs).order}")
    else:
        parts.append(f"order {SamplingSOSOptions(**kwargs).resolved(problem).order}")
    if problem.n_knots < problem_knots:
        parts.append(f"first {problem.n_knots} of {problem_knots} knots")
    return ", ".join(parts)


def benchmark_problem(name, problem, *, methods=METHODS, n_monte_carlo=10_000, seed=0, options=None, knots=None):
    """Time every method on one funnel problem.

    Parameters
    ----------
    name : str
        Problem label in the table.
    problem : FunnelProblem
    methods : sequence of str
        Keys of :data:`METHODS`.
    n_monte_carlo : int
        Monte Carlo trajectories (the envelope ρ_MC every level is divided by).
    seed : int
        Seed of sampling SOS and Monte Carlo.
    options : mapping, optional
        ``{method key: {option: value}}``: keyword options of a method (``order``,
        ``max_level``, ...), on top of the bench's (``progress=False``, the seed, and
        ``keep_trajectories=False`` for Monte Carlo).
    knots : mapping, optional
        ``{method key: n}``: run that method on the first n knots only (the generic
        Clarabel formulation on the entry).

    Returns
    -------
    rows : pandas.DataFrame
        Columns :data:`METHOD_COLUMNS`, one row per method, in the order of ``methods``; a
        method that raised :class:`~edlfunnel.funnel.CertificateError` has its
        ``failed_knot`` and no level.
    funnels : dict
        The funnels by method key (a failed method is absent).
    """
    unknown = set(methods) - set(METHODS)
    if unknown:
        raise ValueError(f"methods must be among {METHODS}, got {sorted(unknown)}")
    options, knots = dict(options or {}), dict(knots or {})
    runs, notes = {}, {}
    # Monte Carlo first: every level is compared with its envelope.
    for key in sorted(methods, key=lambda k: k != "monte_carlo"):
        part = problem.segment(0, min(int(knots.get(key, problem.n_knots)), problem.n_knots))
        kwargs = _method_options(key, n_monte_carlo, seed, options)
        runs[key] = timed_solve(_SOLVERS[key][0], part, **kwargs)
        notes[key] = _method_note(key, part, kwargs, problem.n_knots)
    mc = runs["monte_carlo"].funnel if "monte_carlo" in runs else None
    rows = [_method_row(name, key, runs[key], mc, notes[key]) for key in methods]
    funnels = {key: run.funnel for key, run in runs.items() if run.funnel is not None}
    return _frame(rows, METHOD_COLUMNS), funnels


def _method_cases(quick):
    """(name, benchmark_problem keywords) of the method table."""
    entry = dict(options={key: {"order": ENTRY_ORDER} for key in ("sampling_sos", "sampling_sos_clarabel",
                                                                  "multiplier_sos")},
                 # The generic formulation takes about 20 s per entry step: two steps only.
                 knots={"sampling_sos_clarabel": 3})
    if quick:
        entry["methods"] = tuple(m for m in METHODS if m != "sampling_sos_clarabel")
        entry["knots"]["multiplier_sos"] = 11  # about 3 min for the whole entry
    return [("dubins", {}), ("dubins_wind", {}), ("entry", entry)]


def method_table(quick=False, seed=0, n_monte_carlo=None):
    """The method table on the Dubins car (with and without wind) and the reduced entry problem.

    Parameters
    ----------
    quick : bool
        Monte Carlo 10³, no generic Clarabel formulation on the entry, and multiplier SOS
        on its first 11 knots only.
    seed : int
    n_monte_carlo : int, optional
        Default 10⁴ (10³ when quick).

    Returns
    -------
    table : pandas.DataFrame
        Columns :data:`METHOD_COLUMNS`.
    funnels : dict
        ``{problem name: {method key: Funnel}}``.
    """
    if n_monte_carlo is None:
        n_monte_carlo = 1_000 if quick else 10_000
    tables, funnels = [], {}
    for name, keywords in _method_cases(quick):
        table, funnels[name] = benchmark_problem(name, scenario(name), n_monte_carlo=n_monte_carlo, seed=seed,
                                                 **keywords)
        tables.append(table)
    return pd.concat(tables, ignore_index=True), funnels


def per_step_table(funnels):
    """Per-step SDP size and solve time of every SOS funnel.

    Parameters
    ----------
    funnels : dict
        ``{problem name: {method key: Funnel}}`` as returned by :func:`method_table`.

    Returns
    -------
    pandas.DataFrame
        Columns :data:`PER_STEP_COLUMNS`, one row per step (the diagnostics rows with a
        Gram matrix).
    """
    frames = []
    for problem_name, runs in funnels.items():
        for key, funnel in runs.items():
            d = funnel.diagnostics
            d = d[np.isfinite(d["gram_size"].to_numpy(float))]
            if d.empty:
                continue
            frames.append(pd.DataFrame(dict(problem=problem_name, method=LABELS[key], knot=d["knot"].to_numpy(int),
                                            gram_size=d["gram_size"].to_numpy(int), rows=d["rows"].to_numpy(int),
                                            solve_ms=1e3 * d["solve_time"].to_numpy(float))))
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=PER_STEP_COLUMNS)


# ----------------------------------------------------------------------------------------
# Fixed against optimised shapes
# ----------------------------------------------------------------------------------------

def centred(funnel, trajectories):
    """The funnel and its sample states translated so that the reference sits at the origin.

    A translation changes neither the contact nor the radius ratio, but the
    minimum-volume-ellipsoid fit behind the ratio loses the spread of states that sit far
    from the origin (the scaled entry radius is 1 ± 10⁻⁴: its moment matrix is singular).

    Parameters
    ----------
    funnel : Funnel
    trajectories : ndarray, shape (N, S, n)
        Absolute states at the knots.

    Returns
    -------
    funnel : Funnel
        The same slices around a reference x*_k = 0 (guarantee "none": a moved reference is a variant).
    trajectories : ndarray, shape (N, S, n)
        The deviations x − x*_k.
    """
    reference = funnel.reference
    at_origin = Trajectory(reference.t, np.zeros_like(reference.x), reference.u)
    # A moved reference is a variant its certificates do not back: it claims nothing.
    return (dataclasses.replace(funnel, reference=at_origin, certified=False, guarantee="none"),
            trajectories - reference.x[:, None, :])


def _shape_row(problem_name, shapes, run, order, trajectories, constant):
    """One row of the shapes table, from the Run and kept Monte Carlo trajectories (N, S, n).

    ``trajectories`` sample the funnel's own disturbance model, ``constant`` hold w over the
    flight (the same array for a funnel whose model that is).
    """
    every = radius_every(run.knots)
    row = dict(problem=problem_name, shapes=shapes, knots=run.knots, order=order, certified=False,
               failed_knot=run.failed_knot, wall_s=run.wall_s, solver_ms_per_step=np.nan, contact_min=np.nan,
               contact_last=np.nan, radius_ratio_max=np.nan, radius_ratio_max_constant_w=np.nan,
               radius_knots=f"0:{run.knots - 1}:{every}", disturbance_model="", log_volume_last=np.nan,
               condition_max=np.nan, n_monte_carlo=trajectories.shape[1], note="")
    funnel = run.funnel
    if funnel is None:
        return row
    touching = contact(funnel, trajectories)[1:]  # knot 0 is the initial set itself
    row.update(certified=funnel.certified, solver_ms_per_step=1e3 * funnel.timing["solver"] / run.steps,
               contact_min=float(touching.min()), contact_last=float(touching[-1]),
               disturbance_model=funnel.disturbance_model,
               log_volume_last=float(funnel.log_volume()[-1]), condition_max=_column_max(funnel, "condition"))
    try:
        row["radius_ratio_max"] = float(np.nanmax(radius_ratio(*centred(funnel, trajectories), every=every)[1:]))
        row["radius_ratio_max_constant_w"] = (row["radius_ratio_max"] if constant is trajectories else
                                              float(np.nanmax(radius_ratio(*centred(funnel, constant),
                                                                           every=every)[1:])))
    except np.linalg.LinAlgError:
        row["note"] = "radius ratio: the ellipsoid fit raised LinAlgError"
    return row


def own_disturbance_window(funnel):
    """The ``disturbance_window`` of a Monte Carlo run of a funnel's own disturbance model (None: held over the flight).

    Parameters
    ----------
    funnel : Funnel

    Returns
    -------
    int or None

    Examples
    --------
    >>> from edlfunnel.scenarios import dubins
    >>> own_disturbance_window(sampling_sos(dubins(n_knots=11, wind=0.02), order=3))
    1
    """
    model = funnel.disturbance_model
    if model == "per step":
        return 1
    if model.startswith("held over windows of "):
        return int(model.split()[4])
    return None


def shapes_rows(name, problem, *, n_monte_carlo=10_000, seed=0, options=None):
    """Fixed and optimised shapes on one problem, measured against kept Monte Carlo trajectories.

    Each funnel is measured against a Monte Carlo of its own disturbance model
    (:func:`own_disturbance_window`: a new w every knot interval for fixed shapes, every
    window for optimised ones), and its radius ratio also against w held over the flight.

    Parameters
    ----------
    name : str
        Problem label in the table.
    problem : FunnelProblem
    n_monte_carlo : int
        Trajectories kept for contact and radius ratio.
    seed : int
        Seed of sampling SOS and Monte Carlo.
    options : mapping, optional
        Keyword options of :func:`~edlfunnel.sampling_sos` for both shapes (``order``,
        ``max_level``, ...).

    Returns
    -------
    rows : pandas.DataFrame
        Columns :data:`SHAPES_COLUMNS`, a row for ``"fixed"`` and one for ``"optimized"``;
        a failed solve has its ``failed_knot`` and no tightness figures.
    funnels : dict
        ``"fixed"``, ``"optimized"`` (those that returned) and ``"monte_carlo"`` (w held
        over the flight, with its trajectories).
    """
    options = dict(options or {})
    mc = monte_carlo(problem, n_samples=n_monte_carlo, seed=seed, keep_trajectories=True, progress=False)
    rows, funnels = [], {"monte_carlo": mc}
    for shapes in ("fixed", "optimized"):
        kwargs = dict(options, shapes=shapes, seed=seed, progress=False)
        run = timed_solve(sampling_sos, problem, **kwargs)
        order = SamplingSOSOptions(**kwargs).resolved(problem).order
        own = mc
        window = own_disturbance_window(run.funnel) if run.funnel is not None and problem.system.p else None
        if window is not None:
            own = monte_carlo(problem, n_samples=n_monte_carlo, seed=seed, keep_trajectories=True, progress=False,
                              disturbance_window=window)
        rows.append(_shape_row(name, shapes, run, order, own.trajectories, mc.trajectories))
        if run.funnel is not None:
            funnels[shapes] = run.funnel
    return _frame(rows, SHAPES_COLUMNS), funnels


def shapes_table(quick=False, seed=0, n_monte_carlo=None):
    """Fixed against optimised shapes on the Dubins car, the reduced entry and the MSL-size entry.

    Parameters
    ----------
    quick : bool
        300 Monte Carlo trajectories instead of 10⁴.
    seed : int
    n_monte_carlo : int, optional

    Returns
    -------
    table : pandas.DataFrame
        Columns :data:`SHAPES_COLUMNS`.
    funnels : dict
        ``{problem name: funnels of shapes_rows}``.
    """
    if n_monte_carlo is None:
        n_monte_carlo = 300 if quick else 10_000
    tables, funnels = [], {}
    for name in ("dubins", "entry", "msl_entry", "msl_family"):
        table, funnels[name] = shapes_rows(name, scenario(name), n_monte_carlo=n_monte_carlo, seed=seed)
        tables.append(table)
    return pd.concat(tables, ignore_index=True), funnels


# ----------------------------------------------------------------------------------------
# BLAS threads: the same solve in two fresh processes
# ----------------------------------------------------------------------------------------

def _blas_threads():
    """Threads of the BLAS pools loaded in this process (threadpoolctl), the largest."""
    from threadpoolctl import threadpool_info

    return max((pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"), default=None)


def _timing_child(spec):
    """Run in a child process by :func:`threads_table`: time one fixed-shape solve, print one JSON line."""
    spec = json.loads(spec)
    problem = scenario(spec["scenario"], spec["n_knots"])
    threads = _blas_threads()
    run = timed_solve(sampling_sos, problem, progress=False, **spec["options"])
    funnel = run.funnel
    models = None if funnel is None else float(np.nanmean(funnel.diagnostics["taylor_models"].to_numpy(float)))
    print(json.dumps(dict(knots=run.knots, blas_threads=threads, wall_s=run.wall_s, failed_knot=run.failed_knot,
                          solver_s=None if funnel is None else funnel.timing["solver"],
                          certified=False if funnel is None else funnel.certified,
                          workers=default_workers() if spec["options"].get("workers") is None
                          else spec["options"]["workers"], taylor_models=models,
                          rho=None if funnel is None else funnel.rho.tolist())))


def _run_child(spec, variable, timeout):
    """One child process: its parsed JSON result and its wall time (s)."""
    env = dict(os.environ)
    env.pop("OPENBLAS_NUM_THREADS", None)
    if variable is not None:
        env["OPENBLAS_NUM_THREADS"] = variable
    code = "import sys; from edlfunnel.bench import _timing_child; _timing_child(sys.argv[1])"
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", code, json.dumps(spec)], env=env, capture_output=True, text=True,
                          timeout=timeout, check=False)
    elapsed = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"the timing child exited with status {done.returncode}:\n{done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1]), elapsed


def threads_table(name="entry", n_knots=None, order=ENTRY_ORDER, seed=0, timeout=None):
    """The fixed-shape funnel timed in fresh processes: ``OPENBLAS_NUM_THREADS=1``, unset, and unset and serial.

    The three run back to back. The library caps the BLAS threads of its solver itself
    (threadpoolctl), so the first two should agree within noise; all three must give
    identical levels, the last being the serial run (``workers=1``) the others are
    compared with.

    Parameters
    ----------
    name : str
        A key of :data:`SCENARIOS`.
    n_knots : int, optional
        First knots of the problem (default all).
    order : int
        Taylor order of :func:`~edlfunnel.sampling_sos`.
    seed : int
    timeout : float, optional
        Seconds allowed to each child.

    Returns
    -------
    pandas.DataFrame
        Columns :data:`THREADS_COLUMNS`, one row per child (``"1"``, ``"unset"``, and
        ``"unset"`` with one worker).

    Raises
    ------
    RuntimeError
        If a child fails (with its standard error).
    """
    results = []
    for variable, workers in (("1", None), (None, None), (None, 1)):
        spec = dict(scenario=name, n_knots=n_knots, options=dict(order=int(order), seed=int(seed), workers=workers))
        result, elapsed = _run_child(spec, variable, timeout)
        results.append((variable, result, elapsed))
    levels = [r["rho"] for _, r, _ in results]
    serial = levels[-1]
    rows = []
    for variable, r, elapsed in results:
        rho = r["rho"]
        if rho is not None and serial is not None:
            identical = bool(np.array_equal(np.array(rho), np.array(serial)))
            rel_diff = float(np.max(np.abs(np.array(rho) - np.array(serial)) / np.abs(np.array(serial))))
        else:
            identical, rel_diff = r["failed_knot"] == results[-1][1]["failed_knot"], np.nan
        rows.append(dict(problem=name, knots=r["knots"], OPENBLAS_NUM_THREADS="unset" if variable is None else variable,
                         workers=r["workers"], blas_threads=r["blas_threads"], wall_s=r["wall_s"],
                         solver_s=np.nan if r["solver_s"] is None else r["solver_s"], process_s=elapsed,
                         certified=r["certified"], failed_knot=r["failed_knot"],
                         taylor_models_per_knot=np.nan if r["taylor_models"] is None else r["taylor_models"],
                         rho_final=np.nan if rho is None else rho[-1], levels_identical=identical,
                         rho_max_rel_diff=rel_diff))
    return _frame(rows, THREADS_COLUMNS)


# ----------------------------------------------------------------------------------------
# Dubins per knot, beside the pydrake reference
# ----------------------------------------------------------------------------------------

def per_knot_table(run, reference_ms=PYDRAKE_DUBINS_MS):
    """Time per knot of a fixed-shape funnel, split into SDP solves and the rest, beside the pydrake figure.

    Parameters
    ----------
    run : Run
        A timed :func:`~edlfunnel.sampling_sos` solve that returned (the fixed Dubins funnel).
    reference_ms : float
        Per-knot time of the independent pydrake multiplier-SOS funnel (ms), quoted
        (:data:`PYDRAKE_DUBINS_MS`).

    Returns
    -------
    pandas.DataFrame
        Columns :data:`PER_KNOT_COLUMNS`: the measured row, then the quoted one.

    Raises
    ------
    ValueError
        If the run failed (there is no funnel to split).
    """
    funnel = run.funnel
    if funnel is None:
        raise ValueError(f"run failed at knot {run.failed_knot}: nothing to split per knot")
    timing = funnel.timing
    solve_times = funnel.diagnostics["solve_time"].to_numpy(float)
    ours = dict(implementation=LABELS["sampling_sos"], knots=run.knots, per_knot_ms=1e3 * run.wall_s / run.steps,
                sdp_ms=1e3 * timing["solver"] / run.steps, rest_ms=1e3 * timing["stages"] / run.steps,
                sdp_share=timing["solver"] / timing["total"],
                sdp_median_ms=1e3 * float(np.median(solve_times[np.isfinite(solve_times)])), source="measured")
    reference = dict(implementation="pydrake multiplier SOS", knots=run.knots, per_knot_ms=float(reference_ms),
                     sdp_ms=np.nan, rest_ms=np.nan, sdp_share=np.nan, sdp_median_ms=np.nan,
                     source=PYDRAKE_SOURCE)
    return pd.DataFrame([ours, reference], columns=PER_KNOT_COLUMNS)


# ----------------------------------------------------------------------------------------
# The interior-point method against its own LAPACK kernels
# ----------------------------------------------------------------------------------------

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
        A key of :data:`SCENARIOS` (fixed shapes).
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
    from scipy.linalg import cho_factor, cho_solve, solve_triangular

    from .sampled.ipm import RankOneSDP, _outer, single_blas_thread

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


# ----------------------------------------------------------------------------------------
# What a user waits for besides the funnel: output bounds, and sweep points that fail
# ----------------------------------------------------------------------------------------

WAITS_COLUMNS = ["entry_bounds_s", "entry_bounds_knots", "certifying_point_s", "failing_point_s",
                 "failing_point_ratio", "note"]
"""Columns of the waits table: entry_bounds_s the wall time of ``scenarios.entry_bounds`` on the book's
entry funnel (every knot, the three loads above and below); certifying_point_s and failing_point_s the
wall times of a sweep's points (the Dubins car, wind 0.02 m/s and the first that does not certify)."""


def waits_table(seed=0):
    """Wall times of what a user waits for besides a funnel: the entry's bounds, and a failing sweep point.

    Parameters
    ----------
    seed : int

    Returns
    -------
    pandas.DataFrame
        Columns :data:`WAITS_COLUMNS`, one row.
    """
    from .scenarios import entry_bounds
    from .sweep import sweep

    funnel = sampling_sos(scenario("entry"), seed=seed, progress=False)
    tic = time.perf_counter()
    entry_bounds(funnel, seed=seed, progress=False)
    bounds_s = time.perf_counter() - tic
    dubins(n_knots=3)  # warm-up of the sweep's system
    table = sweep(lambda wind: dubins(wind=wind), {"wind": [WIND, 5 * WIND, 20 * WIND]}, seed=seed)
    certifying = table[table["certified"]]
    failing = table[~table["certified"].astype(bool)]
    row = dict(entry_bounds_s=bounds_s, entry_bounds_knots=funnel.n_knots,
               certifying_point_s=float(certifying["wall_time"].max()) if len(certifying) else np.nan,
               failing_point_s=float(failing["wall_time"].max()) if len(failing) else np.nan,
               note=f"entry_bounds over {funnel.n_knots} knots; sweep winds {table['wind'].tolist()}, "
                    f"certified {table['certified'].tolist()}")
    row["failing_point_ratio"] = row["failing_point_s"] / row["certifying_point_s"]
    return pd.DataFrame([row], columns=WAITS_COLUMNS)


# ----------------------------------------------------------------------------------------
# verify against the solve
# ----------------------------------------------------------------------------------------

def verify_table(cases=None, seed=0, n_knots=None):
    """:func:`~edlfunnel.verify` timed against the solve, and what every funnel claims.

    Parameters
    ----------
    cases : mapping, optional
        Label → (scenario name of :data:`SCENARIOS`, solver options); default
        :data:`VERIFY_CASES`.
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
    from .funnel import verify

    rows = []
    for label, (name, options) in (VERIFY_CASES if cases is None else cases).items():
        problem = scenario(name, n_knots)
        with np.errstate(over="ignore", invalid="ignore"):
            run = timed_solve(sampling_sos, problem, seed=seed, progress=False, **options)
        row = dict(case=label, problem=name, knots=run.knots, certified=False, slice_meaning=pd.NA,
                   disturbance_model=pd.NA, solve_s=run.wall_s, verify_s=np.nan, ratio=np.nan, passed=pd.NA,
                   failed_knot=run.failed_knot, rho_final=np.nan)
        if run.funnel is not None:
            start = time.perf_counter()
            report = verify(run.funnel, seed=seed + 1)
            elapsed = time.perf_counter() - start
            row.update(certified=run.funnel.certified, slice_meaning=run.funnel.slice_meaning,
                       disturbance_model=run.funnel.disturbance_model, verify_s=elapsed, ratio=elapsed / run.wall_s,
                       passed=report.passed, rho_final=float(run.funnel.rho[-1]))
        rows.append(row)
    return pd.DataFrame(rows, columns=VERIFY_TABLE_COLUMNS)


def _verify_target(table):
    target, threshold = "verify / solve wall, default funnels", f"<= {TARGETS['verify_ratio']:g}, passed"
    if table is None:
        return [_unmeasured(target, threshold, "verify")]
    defaults = table[table["case"].isin(list(VERIFY_CASES)[:3])] if len(table) else table
    if not len(defaults):
        return [_unmeasured(target, threshold, "verify")]
    worst = float(defaults["ratio"].max())
    ok = bool(np.all(defaults["ratio"] <= TARGETS["verify_ratio"]) and defaults["passed"].eq(True).all())
    return [dict(target=target, threshold=threshold, measured=worst, verdict=_verdict(ok),
                 source=f"verify: {', '.join(defaults['case'])}")]


# ----------------------------------------------------------------------------------------
# Monte Carlo in-process and on a Dask cluster
# ----------------------------------------------------------------------------------------

def _same_envelope(a, b):
    """Whether two Monte Carlo funnels have bit-identical levels and the same attaining samples."""
    argmax_a = a.diagnostics["argmax_sample"].to_numpy()
    argmax_b = b.diagnostics["argmax_sample"].to_numpy()
    return bool(np.array_equal(a.rho, b.rho) and np.array_equal(argmax_a, argmax_b))


def monte_carlo_table(name="entry", n_samples=1_000_000, n_workers=2, seed=0, n_knots=None):
    """Monte Carlo in-process against a Dask ``LocalCluster`` of ``n_workers`` single-threaded workers.

    Both runs are warmed up first (the cluster on a short slice, so that its workers have
    imported and compiled everything); the cluster's start-up is reported apart and not
    counted in its wall time. The cluster is closed before returning.

    Parameters
    ----------
    name : str
        A key of :data:`SCENARIOS`.
    n_samples : int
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

    from .funnel.monte_carlo import worker_config

    problem = scenario(name, n_knots)
    kwargs = dict(n_samples=int(n_samples), seed=seed, keep_trajectories=False, progress=False)
    local = timed_solve(monte_carlo, problem, **kwargs)
    start = time.perf_counter()
    with dask.config.set(worker_config()), \
            LocalCluster(n_workers=int(n_workers), threads_per_worker=1, processes=True, dashboard_address=None,
                         silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
        startup = time.perf_counter() - start
        # Two tasks per worker, so that every worker has unpickled and compiled the system.
        monte_carlo(problem.segment(0, min(WARM_UP_KNOTS, problem.n_knots)), n_samples=2 * n_workers * BLOCK_SIZE,
                    seed=seed, client=client, keep_trajectories=False, progress=False)
        remote = timed_solve(lambda p, **o: monte_carlo(p, client=client, **o), problem, **kwargs)
    rows = [dict(problem=name, knots=problem.n_knots, n_samples=int(n_samples), where="in-process",
                 wall_s=local.wall_s, startup_s=np.nan, ratio=1.0, identical=True),
            dict(problem=name, knots=problem.n_knots, n_samples=int(n_samples),
                 where=f"LocalCluster, {int(n_workers)} workers", wall_s=remote.wall_s, startup_s=startup,
                 ratio=remote.wall_s / local.wall_s, identical=_same_envelope(local.funnel, remote.funnel))]
    return pd.DataFrame(rows, columns=MONTE_CARLO_COLUMNS), {"in-process": local.funnel, "cluster": remote.funnel}


# ----------------------------------------------------------------------------------------
# Scaling with the state dimension
# ----------------------------------------------------------------------------------------

def _scaling_row(n, key, run, reference):
    row = dict(n=n, method=LABELS[key], knots=run.knots, per_knot_ms=1e3 * run.wall_s / run.steps, solve_ms=np.nan,
               gram_size=None, rows=None, rho_final=np.nan, rho_rel_diff=np.nan, certified=False, guarantee=None,
               failed_knot=run.failed_knot, note="")
    funnel = run.funnel
    if funnel is None:
        return row
    solve_times = funnel.diagnostics["solve_time"].to_numpy(float)
    row.update(solve_ms=1e3 * float(np.median(solve_times[np.isfinite(solve_times)])),
               gram_size=_as_int(_column_max(funnel, "gram_size")), rows=_as_int(_column_max(funnel, "rows")),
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
    variants = {
        "sampling_sos": (sampling_sos, dict(order=order, seed=seed, progress=False), "discrete"),
        "sampling_sos_clarabel": (sampling_sos, dict(order=order, seed=seed, solver="CLARABEL", progress=False),
                                  "discrete"),
        "multiplier_sos": (multiplier_sos, dict(order=order, max_gram_size=10_000), "paper"),
    }
    stopped, rows = {}, []
    for n in dims:
        problem = chain(n, n_knots=n_knots)
        references = {stage: sampling_sos(problem, stage=stage, order=order, seed=seed, solver_options={"tol": 1e-9},
                                          on_failure="flag", progress=False)
                      for stage in ("discrete", "paper")}
        for key, (solve, kwargs, stage) in variants.items():
            if key in stopped:
                rows.append(dict(n=n, method=LABELS[key], knots=n_knots,
                                 note=f"not run (> {time_limit:g} s per run at n = {stopped[key]})"))
                continue
            run = timed_solve(solve, problem, **kwargs)
            row = _scaling_row(n, key, run, references[stage])
            row["note"] = f"{stage} stage"
            if run.wall_s > time_limit:
                stopped[key] = n
            rows.append(row)
    return _frame(rows, SCALING_COLUMNS)


# ----------------------------------------------------------------------------------------
# Targets
# ----------------------------------------------------------------------------------------

def _verdict(ok):
    return "MET" if ok else "NOT MET"


def _unmeasured(target, threshold, source):
    return dict(target=target, threshold=threshold, measured=None, verdict="NOT MEASURED", source=source)


def _entry_time_targets(threads):
    rows = []
    sel = threads[threads["OPENBLAS_NUM_THREADS"] == "unset"] if threads is not None else ()
    target, threshold = "entry fixed funnel, no slower than before the exact-remainder change (s)", \
        f"<= {TARGETS['entry_fixed_today_s']:g}, certified"
    if len(sel) == 0:
        rows.append(_unmeasured(target, threshold, "threads"))
    else:
        row = sel.iloc[0]
        rows.append(dict(target=target, threshold=threshold, measured=row["wall_s"],
                         verdict=_verdict(row["wall_s"] <= TARGETS["entry_fixed_today_s"] and bool(row["certified"])),
                         source=f"threads: {row['problem']}, {row['knots']} knots"))
    for variable in ("1", "unset"):
        target = f"entry fixed funnel, OPENBLAS_NUM_THREADS={variable} (s)"
        threshold = f"< {TARGETS['entry_fixed_s']:g}, certified"
        sel = threads[threads["OPENBLAS_NUM_THREADS"] == variable] if threads is not None else ()
        if len(sel) == 0:
            rows.append(_unmeasured(target, threshold, "threads"))
            continue
        row = sel.iloc[0]
        rows.append(dict(target=target, threshold=threshold, measured=row["wall_s"],
                         verdict=_verdict(row["wall_s"] < TARGETS["entry_fixed_s"] and bool(row["certified"])),
                         source=f"threads: {row['problem']}, {row['knots']} knots"
                                + ("" if row["certified"] else f", failed at knot {row['failed_knot']}")))
    parallel = threads[threads["workers"] > 1] if threads is not None and "workers" in threads else ()
    checks = (("entry fixed funnel with a worker: levels bit-identical to the serial run", "True",
               lambda r: bool(r["levels_identical"]), "levels_identical"),
              ("entry fixed funnel: Taylor-model evaluations per knot", f"<= {TARGETS['taylor_models_per_knot']:g}",
               lambda r: r["taylor_models_per_knot"] <= TARGETS["taylor_models_per_knot"], "taylor_models_per_knot"))
    for target, threshold, ok, column in checks:
        if len(parallel) == 0:
            rows.append(_unmeasured(target, threshold, "threads"))
            continue
        row = parallel.iloc[-1]
        rows.append(dict(target=target, threshold=threshold, measured=row[column], verdict=_verdict(ok(row)),
                         source=f"threads: {row['problem']}, workers={row['workers']}"))
    return rows


def _ipm_target(ipm):
    target = "structured IPM: time per iteration / its LAPACK kernels"
    threshold = f"<= {TARGETS['ipm_overhead']:g}"
    if ipm is None or len(ipm) == 0:
        return [_unmeasured(target, threshold, "ipm")]
    row = ipm.iloc[0]
    return [dict(target=target, threshold=threshold, measured=row["ratio"],
                 verdict=_verdict(row["ratio"] <= TARGETS["ipm_overhead"]),
                 source=f"ipm: {row['problem']}, {row['sdps']} SDPs, {row['iterations_per_sdp']:.1f} iterations each")]


def _per_knot_target(per_knot):
    target = "Dubins fixed funnel per knot (ms)"
    measured = per_knot[per_knot["source"] == "measured"] if per_knot is not None else ()
    if len(measured) == 0:
        return [_unmeasured(target, "<= pydrake", "per_knot")]
    ours, reference = measured.iloc[0], per_knot[per_knot["source"] != "measured"].iloc[0]
    return [dict(target=target, threshold=f"<= {reference['per_knot_ms']:g} (pydrake, {reference['source']})",
                 measured=ours["per_knot_ms"], verdict=_verdict(ours["per_knot_ms"] <= reference["per_knot_ms"]),
                 source=f"per_knot: {ours['knots']} knots")]


def _cluster_target(mc):
    target = "Monte Carlo 10^6 entry, cluster / in-process wall"
    threshold = f"<= {TARGETS['cluster_ratio']:g}, identical levels"
    cluster = mc[mc["where"] != "in-process"] if mc is not None else ()
    if len(cluster) == 0:
        return [_unmeasured(target, threshold, "monte_carlo")]
    row = cluster.iloc[0]
    return [dict(target=target, threshold=threshold, measured=row["ratio"],
                 verdict=_verdict(row["ratio"] <= TARGETS["cluster_ratio"] and bool(row["identical"])),
                 source=f"monte_carlo: {row['n_samples']} trajectories, identical={bool(row['identical'])}")]


def _shape_targets(shapes):
    def pick(problem):
        sel = shapes[(shapes["problem"] == problem) & (shapes["shapes"] == "optimized")] if shapes is not None else ()
        return sel.iloc[0] if len(sel) else None

    checks = [
        ("dubins", "shape-optimised Dubins: certified", "certified", lambda r: bool(r["certified"]), "True"),
        ("dubins", "shape-optimised Dubins: min contact over the knots", "contact_min",
         lambda r: r["contact_min"] >= TARGETS["contact_min"], f">= {TARGETS['contact_min']:g}"),
        ("dubins", "shape-optimised Dubins: max radius ratio over the knots", "radius_ratio_max",
         lambda r: r["radius_ratio_max"] <= TARGETS["radius_ratio_max"], f"<= {TARGETS['radius_ratio_max']:g}"),
        ("msl_entry", "shape-optimised MSL-size entry (±20 % density): certified", "certified",
         lambda r: bool(r["certified"]), "True"),
        ("msl_family", f"shape-optimised MSL-size dispersions, ±{100 * MSL_CERTIFIED_DENSITY:g} % density: certified",
         "certified", lambda r: bool(r["certified"]), "True"),
        ("msl_family", f"shape-optimised MSL-size dispersions, ±{100 * MSL_CERTIFIED_DENSITY:g} % density: wall (s)",
         "wall_s", lambda r: r["wall_s"] <= TARGETS["msl_optimized_s"] and bool(r["certified"]),
         f"<= {TARGETS['msl_optimized_s']:g}, certified"),
        ("msl_family", "... its min contact over the knots (own disturbance model)", "contact_min",
         lambda r: r["contact_min"] >= TARGETS["contact_min"], f">= {TARGETS['contact_min']:g}"),
        ("msl_family", "... its max radius ratio (own disturbance model)", "radius_ratio_max",
         lambda r: r["radius_ratio_max"] <= TARGETS["radius_ratio_max"], f"<= {TARGETS['radius_ratio_max']:g}"),
    ]
    rows = []
    for problem, target, column, ok, threshold in checks:
        row = pick(problem)
        if row is None:
            rows.append(_unmeasured(target, threshold, "shapes"))
            continue
        # A NaN figure (the solve failed) fails its comparison: NOT MET.
        failed = "" if row["failed_knot"] is None or pd.isna(row["failed_knot"]) else \
            f", failed at knot {int(row['failed_knot'])}"
        source = f"shapes: {problem}, {row['knots']} knots, {row['n_monte_carlo']} trajectories{failed}"
        measured = bool(row[column]) if column == "certified" else row[column]
        rows.append(dict(target=target, threshold=threshold, measured=measured, verdict=_verdict(ok(row)),
                         source=source))
    return rows


def targets_table(tables):
    """The issue's targets beside the measurements: MET, NOT MET, or NOT MEASURED.

    Parameters
    ----------
    tables : mapping
        Section name → table, as returned by :func:`main` (any subset of ``threads``,
        ``per_knot``, ``monte_carlo``, ``shapes``, ``verify``, ``ipm``, ``waits``).

    Returns
    -------
    pandas.DataFrame
        Columns :data:`TARGET_COLUMNS`.

    Examples
    --------
    >>> per_knot = pd.DataFrame([dict(per_knot_ms=4.0, knots=61, source="measured"),
    ...                          dict(per_knot_ms=3.0, knots=61, source="quoted")])
    >>> table = targets_table({"per_knot": per_knot})
    >>> table.loc[table["target"].str.startswith("Dubins"), "verdict"].item()
    'NOT MET'
    >>> sorted(set(table["verdict"]))
    ['NOT MEASURED', 'NOT MET']
    """
    rows = (_entry_time_targets(tables.get("threads")) + _per_knot_target(tables.get("per_knot"))
            + _cluster_target(tables.get("monte_carlo")) + _shape_targets(tables.get("shapes"))
            + _verify_target(tables.get("verify")) + _ipm_target(tables.get("ipm"))
            + _waits_targets(tables.get("waits")))
    return pd.DataFrame(rows, columns=TARGET_COLUMNS)


def _waits_targets(waits):
    rows = []
    checks = (("entry_bounds on the book's entry funnel (s)", f"<= {TARGETS['entry_bounds_s']:g}",
               lambda w: w["entry_bounds_s"] <= TARGETS["entry_bounds_s"], "entry_bounds_s"),
              ("sweep: a failing point / a certifying one (wall)", f"<= {TARGETS['failing_point_ratio']:g}",
               lambda w: w["failing_point_ratio"] <= TARGETS["failing_point_ratio"], "failing_point_ratio"))
    for target, threshold, ok, column in checks:
        if waits is None or len(waits) == 0:
            rows.append(_unmeasured(target, threshold, "waits"))
            continue
        row = waits.iloc[0]
        rows.append(dict(target=target, threshold=threshold, measured=row[column], verdict=_verdict(ok(row)),
                         source=f"waits: {row['note']}"))
    return rows


# ----------------------------------------------------------------------------------------
# Environment and command line
# ----------------------------------------------------------------------------------------

def environment():
    """What the timings were taken with: machine, cores, load, BLAS threads, package versions.

    Returns
    -------
    dict
        Name → value (strings and numbers).
    """
    from importlib.metadata import PackageNotFoundError, version

    info = dict(machine=platform.processor() or platform.machine(), system=platform.platform(),
                cores=os.cpu_count(), cores_usable=len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                else os.cpu_count(),
                load_average=" ".join(f"{v:.2f}" for v in os.getloadavg()) if hasattr(os, "getloadavg") else "n/a",
                OPENBLAS_NUM_THREADS=os.environ.get("OPENBLAS_NUM_THREADS", "unset"),
                blas_threads=_blas_threads(), python=platform.python_version())
    for package in ("edlfunnel", "numpy", "scipy", "cvxpy", "clarabel", "pandas", "threadpoolctl", "dask",
                    "distributed"):
        try:
            info[package] = version(package)
        except PackageNotFoundError:
            info[package] = "not installed"
    return info


def _print_table(title, table, digits=4):
    print(f"\n== {title} ==")
    print(table.to_string(index=False, float_format=lambda v: f"{v:.{digits}g}"))


def _run_sections(sections, quick, seed, out):
    """Run the chosen sections, printing and writing each table as it is done."""
    tables = {}

    def done(name, table, title):
        tables[name] = table
        _print_table(title, table)
        table.to_csv(out / f"{name}.csv", index=False)

    if "methods" in sections:
        table, funnels = method_table(quick=quick, seed=seed)
        done("methods", table, "methods")
        per_step = per_step_table(funnels)
        per_step.to_csv(out / "per_step.csv", index=False)
        summary = per_step.groupby(["problem", "method"], sort=False).agg(
            steps=("knot", "size"), gram_size=("gram_size", "max"), rows=("rows", "max"),
            median_solve_ms=("solve_ms", "median"), max_solve_ms=("solve_ms", "max")).reset_index()
        _print_table("per-step SDP size and time (per_step.csv has every step)", summary)
    if "shapes" in sections:
        done("shapes", shapes_table(quick=quick, seed=seed)[0], "fixed against optimised shapes")
    if "threads" in sections:
        done("threads", threads_table("entry", seed=seed), "BLAS threads: entry fixed funnel in two processes")
    if "per_knot" in sections:
        run = timed_solve(sampling_sos, scenario("dubins"), seed=seed, progress=False)
        done("per_knot", per_knot_table(run), "Dubins per knot against pydrake")
    if "monte_carlo" in sections:
        table, _ = monte_carlo_table("entry", n_samples=20_000 if quick else 1_000_000, seed=seed)
        done("monte_carlo", table, "Monte Carlo in-process against a LocalCluster")
    if "scaling" in sections:
        table = scaling_table(dims=range(2, 6) if quick else range(2, 8), n_knots=4 if quick else 6, seed=seed)
        done("scaling", table, "scaling with the state dimension (chain)")
    if "verify" in sections:
        done("verify", verify_table(seed=seed, n_knots=21 if quick else None), "verify against the solve")
    if "waits" in sections:
        done("waits", waits_table(seed=seed), "output bounds and sweep points")
    if "ipm" in sections:
        done("ipm", ipm_table(seed=seed, n_knots=11 if quick else 31), "structured IPM against its LAPACK kernels")
    if "targets" in sections:
        done("targets", targets_table(tables), "targets")
    return tables


def main(argv=None):
    """Command-line entry point: print the environment, run the sections, print the tables, write the CSVs.

    Parameters
    ----------
    argv : list of str, optional
        ``[--quick] [--out DIR] [--only SECTIONS] [--seed N]``; SECTIONS is a
        comma-separated subset of :data:`SECTIONS`.

    Returns
    -------
    dict
        Section name → table (pandas.DataFrame), for the sections run.
    """
    parser = argparse.ArgumentParser(prog="python -m edlfunnel.bench", description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help="fewer Monte Carlo samples, no generic Clarabel on the entry, smaller scaling")
    parser.add_argument("--out", default="benchmarks/results", help="directory of the CSV files")
    parser.add_argument("--only", default=",".join(SECTIONS), help=f"comma-separated subset of {','.join(SECTIONS)}")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    sections = [s.strip() for s in args.only.split(",") if s.strip()]
    unknown = sorted(set(sections) - set(SECTIONS))
    if unknown:
        parser.error(f"--only: unknown section(s) {', '.join(unknown)}; choose from {', '.join(SECTIONS)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    pd.set_option("display.width", 250)
    pd.set_option("display.max_columns", 30)
    info = environment()
    print("== environment ==")
    for key, value in info.items():
        print(f"{key:>22}: {value}")
    if info["OPENBLAS_NUM_THREADS"] != "1":
        print("warning: OPENBLAS_NUM_THREADS is not 1; timings may vary with BLAS threading")
    pd.DataFrame([info]).to_csv(out / "environment.csv", index=False)
    start = time.perf_counter()
    tables = _run_sections(sections, args.quick, args.seed, out)
    print(f"\nwrote {len(tables)} table(s) to {out}/ in {time.perf_counter() - start:.1f} s")
    return tables


if __name__ == "__main__":
    main()
