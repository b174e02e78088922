"""The command line of the suite: ``python -m benchmarks [--quick] [--out DIR] [--only SECTIONS] [--seed N]``."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import pandas as pd

from .common import environment, scenario, timed_solve
from .ipm import ipm_table
from .methods import method_table, per_step_summary, per_step_table
from .monte_carlo import monte_carlo_table
from .per_knot import per_knot_table
from .scaling import scaling_table
from .shapes import shapes_table
from .targets import targets_table
from .threads import threads_table
from .verify import verify_table
from .waits import waits_table

__all__ = ["SECTIONS", "main"]

SECTIONS = ("methods", "shapes", "threads", "per_knot", "monte_carlo", "scaling", "verify", "ipm", "waits",
            "targets")
"""The sections of a bench run, in the order they run (``--only`` takes a subset)."""

DESCRIPTION = ("Benchmark suite of edlfunnel: the funnel solvers timed side by side, how tight their funnels are, "
               "and the project's performance goals.")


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
        _print_table("per-step SDP size and time (per_step.csv has every step)", per_step_summary(per_step))
    if "shapes" in sections:
        done("shapes", shapes_table(quick=quick, seed=seed)[0], "fixed against optimised shapes")
    if "threads" in sections:
        done("threads", threads_table("entry", seed=seed), "BLAS threads: entry fixed funnel in two processes")
    if "per_knot" in sections:
        run = timed_solve("sampling_sos", scenario("dubins"), seed=seed, progress=False)
        done("per_knot", per_knot_table(run), "Dubins per knot against pydrake")
    if "monte_carlo" in sections:
        table, _ = monte_carlo_table("entry", n_trajectories=20_000 if quick else 1_000_000, seed=seed)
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
        done("targets", targets_table(tables), "the project's performance goals")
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
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=DESCRIPTION)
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
