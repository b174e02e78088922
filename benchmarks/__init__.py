"""Benchmark suite of edlfunnel: the funnel solvers timed side by side, how tight their funnels are, and the project's performance goals.

It lives beside the library, not in it (nothing in ``src/`` imports it). Run it from the
repository root::

    OPENBLAS_NUM_THREADS=1 python -m benchmarks [--quick] [--out DIR] [--only SECTIONS]

Every section is printed as a table and written as ``DIR/<section>.csv``
(default ``benchmarks/results``); ``--only shapes,threads`` runs a subset. One module per
section:

``methods`` (:func:`~benchmarks.methods.method_table`)
    The Dubins car (with and without wind) and the reduced entry problem
    (:func:`~edlfunnel.scenarios.msl_entry_funnel`), solved by sampling SOS with the
    structured interior-point method, sampling SOS in the generic cvxpy/Clarabel
    formulation, multiplier SOS, Monte Carlo and the linear ellipsoid: wall time, per-knot
    time, solver share, SDP size, final level, ρ / ρ_MC at the last knot, ``certified``
    and ``guarantee`` of the :class:`~edlfunnel.funnel.Funnel` contract. The SDP size of
    every step goes to ``per_step.csv`` (:func:`~benchmarks.methods.per_step_table`).
``shapes`` (:func:`~benchmarks.shapes.shapes_table`)
    Fixed against optimised shapes on the Dubins car, the reduced entry and the MSL-size
    entry (:func:`~edlfunnel.scenarios.msl_entry`), measured against kept Monte Carlo
    trajectories: contact and radius ratio (:mod:`edlfunnel.funnel.tightness`),
    log-volume, condition number of the shapes.
``threads`` (:func:`~benchmarks.threads.threads_table`)
    The fixed-shape entry funnel timed in fresh processes, with and without
    ``OPENBLAS_NUM_THREADS=1``, and serially (``workers=1``): the same levels each time,
    and its Taylor-model evaluations per knot.
``per_knot`` (:func:`~benchmarks.per_knot.per_knot_table`)
    The fixed Dubins funnel's time per knot, split into SDP solves and the rest, beside
    the figure of an independent pydrake multiplier-SOS funnel on the same problem, read
    with its date from ``benchmarks/results/pydrake_reference.csv``, which
    ``benchmarks/pydrake_reference.py`` writes.
``monte_carlo`` (:func:`~benchmarks.monte_carlo.monte_carlo_table`)
    10⁶ entry trajectories in-process and on a two-worker Dask ``LocalCluster``.
``scaling`` (:func:`~benchmarks.scaling.scaling_table`)
    The three SOS variants on :func:`~edlfunnel.scenarios.chain` as the state dimension grows.
``verify`` (:func:`~benchmarks.verify.verify_table`)
    :func:`~edlfunnel.verify` timed against the solve on the default funnels (the Dubins
    car with fixed and optimised shapes, the book's entry funnel), and what each funnel
    claims (slice meaning, disturbance model); beside them the restartable mode of
    optimised shapes, ``wrap_steps=1``.
``ipm`` (:func:`~benchmarks.ipm.ipm_table`)
    The structured interior-point method's time per iteration on the entry's SDPs
    against its dense kernels alone, and its iterations per SDP.
``waits`` (:func:`~benchmarks.waits.waits_table`)
    What a user waits for besides a funnel: the entry's certified bounds, and a sweep
    point that does not certify against one that does.
``targets`` (:func:`~benchmarks.targets.targets_table`)
    The project's performance goals (:data:`~benchmarks.targets.GOALS`, each with its
    unit and meaning) beside the measurements: MET, NOT MET, or NOT MEASURED when the
    section behind a goal was not run.

How the times are taken
-----------------------
The problems are those of :mod:`edlfunnel.scenarios` (:data:`~benchmarks.common.SCENARIOS`
names them) and every solve goes through :func:`edlfunnel.funnel.compute_funnel`
(:func:`~benchmarks.common.timed_solve`). Every solve is preceded by a warm-up on a
:data:`~benchmarks.common.WARM_UP_KNOTS`-knot slice of the same problem
(:meth:`~edlfunnel.FunnelProblem.segment`), so that the one-off compilation of the Taylor
expansions (sympy → numpy, cached on the :class:`~edlfunnel.systems.System`) is not
counted. The wall time of a solve that returned is the solver's own ``timing["total"]``
(s), so every figure of a row can be recomputed from the funnel it came from; a solve
that raised :class:`~edlfunnel.funnel.CertificateError` is timed by the wall clock up to
the failure and recorded with the failing knot (``CertificateError.knot``). Timings
depend on the machine and on the BLAS threads: the environment is printed first
(:func:`~benchmarks.common.environment`).
"""

from .cli import SECTIONS, main
from .common import BENCH_METHODS, LABELS, SCENARIOS, WIND, Run, environment, scenario, timed_solve
from .ipm import ipm_table
from .methods import benchmark_problem, method_table, per_step_table
from .monte_carlo import monte_carlo_table
from .per_knot import per_knot_table, read_pydrake_reference
from .scaling import scaling_table
from .shapes import shapes_rows, shapes_table
from .targets import GOALS, targets_table
from .threads import threads_table
from .verify import verify_table
from .waits import waits_table

__all__ = [
    "SECTIONS",
    "SCENARIOS",
    "BENCH_METHODS",
    "LABELS",
    "WIND",
    "GOALS",
    "Run",
    "scenario",
    "timed_solve",
    "environment",
    "benchmark_problem",
    "method_table",
    "per_step_table",
    "shapes_rows",
    "shapes_table",
    "threads_table",
    "per_knot_table",
    "read_pydrake_reference",
    "monte_carlo_table",
    "scaling_table",
    "verify_table",
    "ipm_table",
    "waits_table",
    "targets_table",
    "main",
]
