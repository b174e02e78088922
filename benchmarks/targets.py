"""The ``targets`` section: the project's performance goals beside the measurements of the other sections."""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
from edlfunnel.scenarios import MSL_CERTIFIED_DENSITY

from .verify import DEFAULT_FUNNEL_CASES

__all__ = ["Goal", "GOALS_CSV", "read_goals", "GOALS", "TARGET_COLUMNS", "targets_table"]


@dataclasses.dataclass(frozen=True)
class Goal:
    """One of the project's performance goals.

    Attributes
    ----------
    value : float
        The threshold.
    unit : str
        Its unit (``"1"`` for a ratio of like quantities).
    meaning : str
        What is measured against it, and on which side it is met.
    """

    value: float
    unit: str
    meaning: str


GOALS_CSV = Path(__file__).resolve().parent / "goals.csv"
"""The data table of the goals: columns name, value, unit, meaning (one goal a row)."""


def read_goals(path=GOALS_CSV):
    """The goals of a data table like :data:`GOALS_CSV`, by name.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict
        Name → :class:`Goal`.

    Examples
    --------
    >>> goal = read_goals()["entry_fixed_s"]
    >>> goal.value, goal.unit
    (10.0, 's')
    """
    with open(path, newline="", encoding="utf-8") as file:
        return {row["name"]: Goal(float(row["value"]), row["unit"], row["meaning"]) for row in csv.DictReader(file)}


GOALS = read_goals()
"""The project's performance goals by name (:class:`Goal`: value, unit, meaning), from :data:`GOALS_CSV`."""

TARGET_COLUMNS = ["target", "threshold", "measured", "verdict", "source"]
"""Columns of the targets table; verdict is MET, NOT MET or NOT MEASURED."""


def _at_most(name):
    return f"<= {GOALS[name].value:g}"


def _verdict(ok):
    return "MET" if ok else "NOT MET"


def _unmeasured(target, threshold, source):
    return dict(target=target, threshold=threshold, measured=None, verdict="NOT MEASURED", source=source)


def _entry_time_targets(threads):
    rows = []
    sel = threads[threads["OPENBLAS_NUM_THREADS"] == "unset"] if threads is not None else ()
    goal = GOALS["entry_fixed_before_s"].value
    target, threshold = "entry fixed funnel, no slower than before the exact-remainder change (s)", \
        f"{_at_most('entry_fixed_before_s')}, certified"
    if len(sel) == 0:
        rows.append(_unmeasured(target, threshold, "threads"))
    else:
        row = sel.iloc[0]
        rows.append(dict(target=target, threshold=threshold, measured=row["wall_s"],
                         verdict=_verdict(row["wall_s"] <= goal and bool(row["certified"])),
                         source=f"threads: {row['problem']}, {row['knots']} knots"))
    for variable in ("1", "unset"):
        target = f"entry fixed funnel, OPENBLAS_NUM_THREADS={variable} (s)"
        threshold = f"< {GOALS['entry_fixed_s'].value:g}, certified"
        sel = threads[threads["OPENBLAS_NUM_THREADS"] == variable] if threads is not None else ()
        if len(sel) == 0:
            rows.append(_unmeasured(target, threshold, "threads"))
            continue
        row = sel.iloc[0]
        rows.append(dict(target=target, threshold=threshold, measured=row["wall_s"],
                         verdict=_verdict(row["wall_s"] < GOALS["entry_fixed_s"].value and bool(row["certified"])),
                         source=f"threads: {row['problem']}, {row['knots']} knots"
                                + ("" if row["certified"] else f", failed at knot {row['failed_knot']}")))
    parallel = threads[threads["workers"] > 1] if threads is not None and "workers" in threads else ()
    models = GOALS["taylor_models_per_knot"].value
    checks = (("entry fixed funnel with a worker: levels bit-identical to the serial run", "True",
               lambda r: bool(r["levels_identical"]), "levels_identical"),
              ("entry fixed funnel: Taylor-model evaluations per knot", _at_most("taylor_models_per_knot"),
               lambda r: r["taylor_models_per_knot"] <= models, "taylor_models_per_knot"))
    for target, threshold, ok, column in checks:
        if len(parallel) == 0:
            rows.append(_unmeasured(target, threshold, "threads"))
            continue
        row = parallel.iloc[-1]
        rows.append(dict(target=target, threshold=threshold, measured=row[column], verdict=_verdict(ok(row)),
                         source=f"threads: {row['problem']}, workers={row['workers']}"))
    return rows


def _per_knot_target(per_knot):
    target = "Dubins fixed funnel per knot (ms)"
    measured = per_knot[per_knot["source"] == "measured"] if per_knot is not None else ()
    if len(measured) == 0:
        return [_unmeasured(target, "<= pydrake", "per_knot")]
    ours, reference = measured.iloc[0], per_knot[per_knot["source"] != "measured"].iloc[0]
    if not np.isfinite(reference["per_knot_ms"]):
        return [_unmeasured(target, "<= pydrake", f"per_knot: pydrake {reference['source']}")]
    limit = GOALS["per_knot_vs_pydrake"].value * reference["per_knot_ms"]
    return [dict(target=target,
                 threshold=f"<= {limit:g} (pydrake, measured {reference['measured_on']})",
                 measured=ours["per_knot_ms"], verdict=_verdict(ours["per_knot_ms"] <= limit),
                 source=f"per_knot: {ours['knots']} knots")]


def _cluster_target(mc):
    target = "Monte Carlo 10^6 entry, cluster / in-process wall"
    threshold = f"{_at_most('cluster_ratio')}, identical levels"
    cluster = mc[mc["where"] != "in-process"] if mc is not None else ()
    if len(cluster) == 0:
        return [_unmeasured(target, threshold, "monte_carlo")]
    row = cluster.iloc[0]
    return [dict(target=target, threshold=threshold, measured=row["ratio"],
                 verdict=_verdict(row["ratio"] <= GOALS["cluster_ratio"].value and bool(row["identical"])),
                 source=f"monte_carlo: {row['n_trajectories']} trajectories, identical={bool(row['identical'])}")]


def _shape_targets(shapes):
    def pick(problem):
        sel = shapes[(shapes["problem"] == problem) & (shapes["shapes"] == "optimized")] if shapes is not None else ()
        return sel.iloc[0] if len(sel) else None

    contact, radius, wall = (GOALS[name].value for name in ("contact_min", "radius_ratio_max", "msl_optimized_s"))
    family = f"shape-optimised MSL-size dispersions, ±{100 * MSL_CERTIFIED_DENSITY:g} % density"
    checks = [
        ("dubins", "shape-optimised Dubins: certified", "certified", lambda r: bool(r["certified"]), "True"),
        ("dubins", "shape-optimised Dubins: min contact over the knots", "contact_min",
         lambda r: r["contact_min"] >= contact, f">= {contact:g}"),
        ("dubins", "shape-optimised Dubins: max radius ratio over the knots", "radius_ratio_max",
         lambda r: r["radius_ratio_max"] <= radius, _at_most("radius_ratio_max")),
        ("msl_entry", "shape-optimised MSL-size entry (±20 % density): certified", "certified",
         lambda r: bool(r["certified"]), "True"),
        ("msl_family", f"{family}: certified", "certified", lambda r: bool(r["certified"]), "True"),
        ("msl_family", f"{family}: wall (s)", "wall_s", lambda r: r["wall_s"] <= wall and bool(r["certified"]),
         f"{_at_most('msl_optimized_s')}, certified"),
        ("msl_family", "... its min contact over the knots (own disturbance model)", "contact_min",
         lambda r: r["contact_min"] >= contact, f">= {contact:g}"),
        ("msl_family", "... its max radius ratio (own disturbance model)", "radius_ratio_max",
         lambda r: r["radius_ratio_max"] <= radius, _at_most("radius_ratio_max")),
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


def _verify_target(table):
    target, threshold = "verify / solve wall, default funnels", f"{_at_most('verify_ratio')}, passed"
    defaults = table[table["case"].isin(DEFAULT_FUNNEL_CASES)] if table is not None and len(table) else ()
    if not len(defaults):
        return [_unmeasured(target, threshold, "verify")]
    worst = float(defaults["ratio"].max())
    ok = bool(np.all(defaults["ratio"] <= GOALS["verify_ratio"].value) and defaults["success"].eq(True).all())
    return [dict(target=target, threshold=threshold, measured=worst, verdict=_verdict(ok),
                 source=f"verify: {', '.join(defaults['case'])}")]


def _ipm_target(ipm):
    target = "structured IPM: time per iteration / its LAPACK kernels"
    threshold = _at_most("ipm_overhead")
    if ipm is None or len(ipm) == 0:
        return [_unmeasured(target, threshold, "ipm")]
    row = ipm.iloc[0]
    return [dict(target=target, threshold=threshold, measured=row["ratio"],
                 verdict=_verdict(row["ratio"] <= GOALS["ipm_overhead"].value),
                 source=f"ipm: {row['problem']}, {row['sdps']} SDPs, {row['iterations_per_sdp']:.1f} iterations each")]


def _waits_targets(waits):
    rows = []
    checks = (("entry_bounds on the book's entry funnel (s)", "entry_bounds_s"),
              ("sweep: a failing point / a certifying one (wall)", "failing_point_ratio"))
    for target, column in checks:
        if waits is None or len(waits) == 0:
            rows.append(_unmeasured(target, _at_most(column), "waits"))
            continue
        row = waits.iloc[0]
        rows.append(dict(target=target, threshold=_at_most(column), measured=row[column],
                         verdict=_verdict(row[column] <= GOALS[column].value), source=f"waits: {row['note']}"))
    return rows


def targets_table(tables):
    """The project's performance goals (:data:`GOALS`) beside the measurements: MET, NOT MET, or NOT MEASURED.

    Parameters
    ----------
    tables : mapping
        Section name → table, as returned by :func:`~benchmarks.cli.main` (any subset of
        ``threads``, ``per_knot``, ``monte_carlo``, ``shapes``, ``verify``, ``ipm``, ``waits``).

    Returns
    -------
    pandas.DataFrame
        Columns :data:`TARGET_COLUMNS`.

    Examples
    --------
    >>> per_knot = pd.DataFrame([dict(per_knot_ms=4.0, knots=61, source="measured", measured_on="2026-12-20"),
    ...                          dict(per_knot_ms=3.0, knots=61, source="quoted", measured_on="2026-12-16")])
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
