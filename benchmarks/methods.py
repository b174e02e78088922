"""The ``methods`` section: every method on the Dubins car (with and without wind) and the reduced entry."""

from __future__ import annotations

import numpy as np
import pandas as pd

from .common import BENCH_METHODS, LABELS, as_int, column_max, frame, method_options, scenario, timed_solve

__all__ = ["METHOD_COLUMNS", "PER_STEP_COLUMNS", "ENTRY_ORDER", "benchmark_problem", "method_table",
           "per_step_table", "per_step_summary"]

METHOD_COLUMNS = ["problem", "method", "knots", "wall_s", "per_knot_ms", "solver_s", "solver_share", "gram_size",
                  "rows", "rho_final", "rho_over_mc", "certified", "guarantee", "failed_knot", "note"]
"""Columns of the method table: wall_s (s), per_knot_ms = 1000 wall_s / (knots − 1), solver_share =
solver_s / wall_s, gram_size and rows the largest over the steps, rho_over_mc = ρ / ρ_MC at the last knot."""

PER_STEP_COLUMNS = ["problem", "method", "knot", "gram_size", "rows", "solve_ms"]
"""Columns of the per-step table: the step certifying ``knot`` (diagnostics row), its SDP size and time (ms)."""

#: Order of the entry funnels (the book's fixed-shape entry funnel, and the default the
#: options resolve to for the entry in any case).
ENTRY_ORDER = 2


def _method_row(problem_name, key, run, mc=None, note=""):
    """One row of the method table, every figure from the Run and its funnel."""
    row = dict(problem=problem_name, method=LABELS[key], knots=run.knots, wall_s=run.wall_s,
               per_knot_ms=1e3 * run.wall_s / run.steps, solver_s=np.nan, solver_share=np.nan, gram_size=None,
               rows=None, rho_final=np.nan, rho_over_mc=np.nan, certified=False, guarantee=None,
               failed_knot=run.failed_knot, note=note)
    funnel = run.funnel
    if funnel is None:
        return row
    if funnel.method in ("sampling_sos", "multiplier_sos"):  # the others solve no SDP (timing["solver"] 0.0)
        row.update(solver_s=funnel.timing["solver"], solver_share=funnel.timing["solver"] / funnel.timing["total"])
    row.update(gram_size=as_int(column_max(funnel, "gram_size")), rows=as_int(column_max(funnel, "rows")),
               rho_final=float(funnel.rho[-1]), certified=funnel.certified, guarantee=funnel.guarantee)
    if mc is not None:
        row["rho_over_mc"] = float(funnel.rho[-1] / mc.rho[funnel.n_knots - 1])
    return row


def _method_note(key, order, kwargs, solved_knots, problem_knots):
    """What a row's method ran with: the Taylor order in effect, the sample count, a partial horizon."""
    if key == "monte_carlo":
        parts = [f"{kwargs['n_trajectories']} trajectories"]
    elif key == "linear_ellipsoid":
        parts = ["an estimate, not a bound"]
    else:
        parts = [f"order {order}"]
    if solved_knots < problem_knots:
        parts.append(f"first {solved_knots} of {problem_knots} knots")
    return ", ".join(parts)


def benchmark_problem(name, problem, *, methods=tuple(BENCH_METHODS), n_monte_carlo=10_000, seed=0, options=None,
                      knots=None):
    """Time every method on one funnel problem.

    Parameters
    ----------
    name : str
        Problem label in the table.
    problem : FunnelProblem
    methods : sequence of str
        Keys of :data:`~benchmarks.common.BENCH_METHODS`.
    n_monte_carlo : int
        Monte Carlo trajectories (the envelope ρ_MC every level is divided by).
    seed : int
        Seed of sampling SOS and Monte Carlo.
    options : mapping, optional
        ``{method key: {option: value}}``: options of a method (``order``, ``max_level``,
        ...), on top of the bench's (``progress=False``, the seed, and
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

    Raises
    ------
    ValueError
        For a method key not in :data:`~benchmarks.common.BENCH_METHODS`.

    Examples
    --------
    >>> from edlfunnel.scenarios import dubins
    >>> rows, funnels = benchmark_problem("dubins", dubins(n_knots=11), n_monte_carlo=20,
    ...                                   methods=("sampling_sos", "linear_ellipsoid"))
    >>> list(rows["method"]), list(rows["note"])
    (['sampling SOS (ipm)', 'linear ellipsoid'], ['order 3', 'an estimate, not a bound'])
    """
    unknown = set(methods) - set(BENCH_METHODS)
    if unknown:
        raise ValueError(f"methods must be among {tuple(BENCH_METHODS)}, got {sorted(unknown)}")
    options, knots = dict(options or {}), dict(knots or {})
    runs, notes = {}, {}
    # Monte Carlo first: every level is compared with its envelope.
    for key in sorted(methods, key=lambda k: k != "monte_carlo"):
        part = problem.segment(0, min(int(knots.get(key, problem.n_knots)), problem.n_knots))
        bench_options = {"monte_carlo": dict(n_trajectories=n_monte_carlo, seed=seed)}.get(
            key, {"seed": seed} if key.startswith("sampling_sos") else {})
        method, kwargs, order = method_options(key, part, **{**bench_options, **options.get(key, {})})
        runs[key] = timed_solve(method, part, **kwargs)
        notes[key] = _method_note(key, order, kwargs, part.n_knots, problem.n_knots)
    mc = runs["monte_carlo"].funnel if "monte_carlo" in runs else None
    rows = [_method_row(name, key, runs[key], mc, notes[key]) for key in methods]
    funnels = {key: run.funnel for key, run in runs.items() if run.funnel is not None}
    return frame(rows, METHOD_COLUMNS), funnels


def _method_cases(quick):
    """(name, benchmark_problem keywords) of the method table."""
    entry = dict(options={key: {"order": ENTRY_ORDER} for key in ("sampling_sos", "sampling_sos_clarabel",
                                                                  "multiplier_sos")},
                 # The generic formulation takes about 20 s per entry step: two steps only.
                 knots={"sampling_sos_clarabel": 3})
    if quick:
        entry["methods"] = tuple(m for m in BENCH_METHODS if m != "sampling_sos_clarabel")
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


def per_step_summary(per_step):
    """Steps, largest SDP and median and largest solve time (ms) of every (problem, method) of a per-step table.

    Parameters
    ----------
    per_step : pandas.DataFrame
        Columns :data:`PER_STEP_COLUMNS` (:func:`per_step_table`).

    Returns
    -------
    pandas.DataFrame
        Columns problem, method, steps, gram_size, rows, median_solve_ms, max_solve_ms.
    """
    return per_step.groupby(["problem", "method"], sort=False).agg(
        steps=("knot", "size"), gram_size=("gram_size", "max"), rows=("rows", "max"),
        median_solve_ms=("solve_ms", "median"), max_solve_ms=("solve_ms", "max")).reset_index()
