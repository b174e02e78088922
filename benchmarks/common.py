"""What every section shares: the named problems, the timed solve, the table labels and frames.

Every problem is a call to :mod:`edlfunnel.scenarios` and every solve goes through
:func:`edlfunnel.funnel.compute_funnel` with a method of :data:`edlfunnel.funnel.METHODS`;
this module only names them for the tables.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import platform
import time
from typing import Optional

import numpy as np
import pandas as pd
from edlfunnel.funnel import METHODS, CertificateError, Funnel, compute_funnel
from edlfunnel.scenarios import MSL_CERTIFIED_DENSITY, dubins, msl_entry, msl_entry_funnel

__all__ = ["WIND", "SCENARIOS", "BENCH_METHODS", "LABELS", "WARM_UP_KNOTS", "Run", "scenario", "timed_solve",
           "method_options", "environment", "machine", "blas_threads"]

#: Wind bound (m/s) of the Dubins problem with wind. At 0.05 m/s and above no SOS method
#: certifies the 61 knots (measured: the exact-step funnel stops at step 25 at 0.05 and at
#: step 16 at 0.1, where the slices have grown past the region its Taylor model describes;
#: Monte Carlo shows deviations of metres by the end at 0.2).
WIND = 0.02

SCENARIOS = {
    "dubins": dubins,
    "dubins_wind": functools.partial(dubins, wind=WIND),
    "entry": msl_entry_funnel,
    "msl_entry": msl_entry,
    "msl_family": functools.partial(msl_entry, disturbance_bounds=(MSL_CERTIFIED_DENSITY, 0.2)),
}
"""The bench's problems by the name used in the tables: a function of :mod:`edlfunnel.scenarios`
with the bench's arguments bound."""

BENCH_METHODS = {
    "sampling_sos": ("sampling_sos", {"progress": False}),
    "sampling_sos_clarabel": ("sampling_sos", {"solver": "CLARABEL", "progress": False}),
    "multiplier_sos": ("multiplier_sos", {}),
    "monte_carlo": ("monte_carlo", {"keep_trajectories": False, "progress": False}),
    "linear_ellipsoid": ("linear_ellipsoid", {}),
}
"""Method key of the tables → (method of :data:`edlfunnel.funnel.METHODS`, its fixed options):
the library's methods, sampling SOS twice (the structured interior-point method and the
generic cvxpy/Clarabel formulation)."""

LABELS = {
    "sampling_sos": "sampling SOS (ipm)",
    "sampling_sos_clarabel": "sampling SOS (Clarabel, generic)",
    "multiplier_sos": "multiplier SOS (Clarabel)",
    "monte_carlo": "Monte Carlo",
    "linear_ellipsoid": "linear ellipsoid",
}
"""Method key → the label in the tables."""

#: Knots of the warm-up slice that precedes every timed solve.
WARM_UP_KNOTS = 3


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

    Raises
    ------
    ValueError
        For a name not in :data:`SCENARIOS`.

    Examples
    --------
    >>> scenario("dubins", 4).n_knots
    4
    """
    if name not in SCENARIOS:
        raise ValueError(f"name must be one of {tuple(SCENARIOS)}, got {name!r}")
    problem = SCENARIOS[name]()
    return problem if n_knots is None else problem.segment(0, n_knots)


def timed_solve(method, problem, **options):
    """Warm up on a short slice, then solve the whole problem with :func:`~edlfunnel.funnel.compute_funnel` and time it.

    Parameters
    ----------
    method : str
        A method of :data:`edlfunnel.funnel.METHODS`.
    problem : FunnelProblem
    **options
        Options of the method by name (``client=`` too, for Monte Carlo). The warm-up uses
        them too, with at most 10 Monte Carlo samples.

    Returns
    -------
    Run

    Examples
    --------
    >>> run = timed_solve("linear_ellipsoid", scenario("dubins", 4))
    >>> run.knots, run.failed_knot, run.wall_s > 0
    (4, None, True)
    """
    warm = dict(options)  # the warm-up: a slice of WARM_UP_KNOTS knots, or N − 1 if fewer
    for count in ("n_samples", "n_trajectories"):  # SOS samples, Monte Carlo trajectories
        if count in warm:
            warm[count] = min(int(warm[count]), 10)
    # At most N − 1 knots, so that a short problem is not solved twice in full.
    warm_knots = min(WARM_UP_KNOTS, max(2, problem.n_knots - 1))
    if warm.get("wrap_steps") is not None:
        warm["wrap_steps"] = min(int(warm["wrap_steps"]), warm_knots - 1)  # no window beyond the slice
    try:
        compute_funnel(problem.segment(0, warm_knots), method, **warm)
    except CertificateError:
        pass  # the warm-up only compiles; the timed solve records the failure
    start = time.perf_counter()
    try:
        funnel = compute_funnel(problem, method, **options)
    except CertificateError as err:
        return Run(None, time.perf_counter() - start, problem.n_knots, err.knot)
    return Run(funnel, float(funnel.timing["total"]), problem.n_knots)


def method_options(key, problem, **options):
    """The method of a key of :data:`BENCH_METHODS`, its options with ``options`` on top, and the order in effect.

    Parameters
    ----------
    key : str
        A key of :data:`BENCH_METHODS`.
    problem : FunnelProblem
        The problem the options will solve (the default order of sampling SOS depends on it).
    **options
        Options by name, over the key's fixed ones.

    Returns
    -------
    method : str
        A method of :data:`edlfunnel.funnel.METHODS`.
    options : dict
        Its options by name.
    order : int or None
        The Taylor order the SOS methods use (None for the others).

    Examples
    --------
    >>> method_options("sampling_sos_clarabel", scenario("dubins", 4), seed=0)
    ('sampling_sos', {'solver': 'CLARABEL', 'progress': False, 'seed': 0}, 3)
    """
    method, fixed = BENCH_METHODS[key]
    kwargs = dict(fixed, **options)
    order = None
    if method in ("sampling_sos", "multiplier_sos"):
        settings = METHODS[method][1](**kwargs)
        order = (settings.resolved(problem) if method == "sampling_sos" else settings).order  # only it resolves
    return method, kwargs, order


def column_max(funnel, column):
    """Largest finite value of a diagnostics column, or None when the method has none."""
    values = funnel.diagnostics[column].to_numpy(float)
    values = values[np.isfinite(values)]
    return float(values.max()) if values.size else None


def as_int(value):
    """``int(value)``, None kept."""
    return None if value is None else int(value)


#: Integer columns that may be missing (a failed solve, a method without an SDP): nullable Int64.
_NULLABLE_INT = ("failed_knot", "gram_size", "rows", "blas_threads")


def frame(rows, columns):
    """A table with the given columns, its optional integer columns as nullable Int64 (printed without ".0")."""
    table = pd.DataFrame(rows, columns=columns)
    for column in _NULLABLE_INT:
        if column in table:
            table[column] = table[column].astype("Int64")
    return table


def blas_threads():
    """Threads of the BLAS pools loaded in this process (threadpoolctl), the largest."""
    from threadpoolctl import threadpool_info

    return max((pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"), default=None)


def _usable_cores():
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def machine():
    """The processor (or architecture) of this machine and its usable cores, for the record of a timing."""
    return f"{platform.processor() or platform.machine()}, {_usable_cores()} cores"


def environment():
    """What the timings were taken with: machine, cores, load, BLAS threads, package versions.

    Returns
    -------
    dict
        Name → value (strings and numbers).
    """
    from importlib.metadata import PackageNotFoundError, version

    info = dict(machine=platform.processor() or platform.machine(), system=platform.platform(),
                cores=os.cpu_count(), cores_usable=_usable_cores(),
                load_average=" ".join(f"{v:.2f}" for v in os.getloadavg()) if hasattr(os, "getloadavg") else "n/a",
                OPENBLAS_NUM_THREADS=os.environ.get("OPENBLAS_NUM_THREADS", "unset"),
                blas_threads=blas_threads(), python=platform.python_version())
    for package in ("edlfunnel", "numpy", "scipy", "cvxpy", "clarabel", "pandas", "threadpoolctl", "dask",
                    "distributed"):
        try:
            info[package] = version(package)
        except PackageNotFoundError:
            info[package] = "not installed"
    return info
