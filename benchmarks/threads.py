"""The ``threads`` section: the fixed-shape funnel timed in fresh processes, with and without BLAS threads."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from edlfunnel.funnel.workers import default_workers

from .common import blas_threads, frame, scenario, timed_solve
from .methods import ENTRY_ORDER

__all__ = ["THREADS_COLUMNS", "threads_table"]

THREADS_COLUMNS = ["problem", "knots", "OPENBLAS_NUM_THREADS", "workers", "blas_threads", "wall_s", "solver_s",
                   "process_s", "certified", "failed_knot", "taylor_models_per_knot", "rho_final", "levels_identical",
                   "rho_max_rel_diff"]
"""Columns of the threads table, one row per child: ``OPENBLAS_NUM_THREADS=1``, unset, and unset with
``workers=1`` (the serial run); blas_threads what threadpoolctl reported in the child before the solve,
workers the processes that shared the solve, wall_s and solver_s the funnel's timing, process_s the
whole child (import, warm-up, solve), taylor_models_per_knot the mean diagnostics ``taylor_models``;
levels_identical and rho_max_rel_diff against the serial run."""

#: The directory that holds the ``benchmarks`` package: the children import it from there.
_ROOT = Path(__file__).resolve().parent.parent


def _timing_child(spec):
    """Run in a child process by :func:`threads_table`: time one fixed-shape solve, print one JSON line."""
    spec = json.loads(spec)
    problem = scenario(spec["scenario"], spec["n_knots"])
    threads = blas_threads()
    run = timed_solve("sampling_sos", problem, progress=False, **spec["options"])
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
    env["PYTHONPATH"] = os.pathsep.join(filter(None, (str(_ROOT), os.environ.get("PYTHONPATH"))))
    code = "import sys; from benchmarks.threads import _timing_child; _timing_child(sys.argv[1])"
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
        A key of :data:`~benchmarks.common.SCENARIOS`.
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
    return frame(rows, THREADS_COLUMNS)
