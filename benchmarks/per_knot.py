"""The ``per_knot`` section: the fixed Dubins funnel's time per knot beside an independent pydrake funnel.

drake is not a dependency (it is large, and the library does not need it), so the peer's
figure is not measured here: ``benchmarks/pydrake_reference.py``, run in a separate
environment, writes it to :data:`PYDRAKE_CSV` with the date and the machine of its run,
and this section reads it (:func:`read_pydrake_reference`).
"""

from __future__ import annotations

import dataclasses
import datetime
from pathlib import Path

import numpy as np
import pandas as pd

from .common import LABELS

__all__ = ["PER_KNOT_COLUMNS", "PYDRAKE_CSV", "PYDRAKE_COLUMNS", "PeerFigure", "read_pydrake_reference",
           "per_knot_table"]

PER_KNOT_COLUMNS = ["implementation", "knots", "per_knot_ms", "sdp_ms", "rest_ms", "sdp_share", "sdp_median_ms",
                    "measured_on", "source"]
"""Columns of the per-knot table (ms per knot): sdp_ms from timing["solver"], rest_ms from timing["stages"]
(Taylor models, sampling, checks), sdp_median_ms the median diagnostics solve_time; measured_on the date
of the figure (today for the measured row, the date of the pydrake run for the peer's), source
"measured" or where the peer's figure comes from."""

PYDRAKE_CSV = Path(__file__).resolve().parent / "results" / "pydrake_reference.csv"
"""Where ``benchmarks/pydrake_reference.py`` writes its figures and this section reads them."""

PYDRAKE_COLUMNS = ["implementation", "problem", "knots", "rounding_check", "per_knot_ms", "sdp_ms", "date", "machine",
                   "drake", "source"]
"""Columns of :data:`PYDRAKE_CSV`, one row per pydrake funnel: rounding_check whether its levels add
the residual margin like the library's (False: level = β), per_knot_ms the whole funnel's wall time
/ steps (ms, median of the runs), sdp_ms the mean MathematicalProgram build + Solve per knot (ms,
empty where not recorded), date (ISO) and machine of the run, drake its version, source who wrote
the row."""


@dataclasses.dataclass(frozen=True)
class PeerFigure:
    """The pydrake funnel's time per knot, with when, where and by what it was measured.

    Attributes
    ----------
    implementation : str
    per_knot_ms : float
        Wall time per knot (ms).
    date : datetime.date
        Day of the run.
    machine : str
    drake : str
        drake's version.
    source : str
        Who wrote the figure.
    """

    implementation: str
    per_knot_ms: float
    date: datetime.date
    machine: str
    drake: str
    source: str


def read_pydrake_reference(path=PYDRAKE_CSV, problem="dubins"):
    """The pydrake funnel's figure on ``problem`` (level = β, no rounding check), or None when the file is missing.

    Parameters
    ----------
    path : str or Path
        A CSV with the columns :data:`PYDRAKE_COLUMNS` (default :data:`PYDRAKE_CSV`).
    problem : str
        The problem of the row.

    Returns
    -------
    PeerFigure or None

    Raises
    ------
    ValueError
        If the file lacks a column of :data:`PYDRAKE_COLUMNS` or the row of ``problem``.

    Examples
    --------
    >>> figure = read_pydrake_reference()
    >>> figure.per_knot_ms, figure.date.isoformat()
    (9.8, '2026-12-16')
    """
    path = Path(path)
    if not path.exists():
        return None
    table = pd.read_csv(path)
    missing = [column for column in PYDRAKE_COLUMNS if column not in table]
    if missing:
        raise ValueError(f"{path}: missing column(s) {', '.join(missing)}")
    rows = table[(table["problem"] == problem) & ~table["rounding_check"].astype(bool)]
    if rows.empty:
        raise ValueError(f"{path}: no row for problem {problem!r} without the rounding check")
    row = rows.iloc[-1]
    return PeerFigure(implementation=str(row["implementation"]), per_knot_ms=float(row["per_knot_ms"]),
                      date=datetime.date.fromisoformat(str(row["date"])), machine=str(row["machine"]),
                      drake=str(row["drake"]), source=str(row["source"]))


def per_knot_table(run, reference_csv=PYDRAKE_CSV):
    """Time per knot of a fixed-shape funnel, split into SDP solves and the rest, beside the pydrake figure.

    Parameters
    ----------
    run : Run
        A timed :func:`~edlfunnel.sampling_sos` solve that returned (the fixed Dubins funnel).
    reference_csv : str or Path
        The pydrake figures (:func:`read_pydrake_reference`); when the file is missing, the
        peer's row has no figure and its source says so.

    Returns
    -------
    pandas.DataFrame
        Columns :data:`PER_KNOT_COLUMNS`: the measured row, then the peer's.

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
                sdp_median_ms=1e3 * float(np.median(solve_times[np.isfinite(solve_times)])),
                measured_on=datetime.date.today().isoformat(), source="measured")
    peer = read_pydrake_reference(reference_csv)
    reference = dict(implementation="pydrake multiplier SOS", knots=run.knots, per_knot_ms=np.nan, sdp_ms=np.nan,
                     rest_ms=np.nan, sdp_share=np.nan, sdp_median_ms=np.nan, measured_on=pd.NA,
                     source=f"not measured: no {reference_csv} (benchmarks/pydrake_reference.py writes it)")
    if peer is not None:
        reference.update(implementation=peer.implementation, per_knot_ms=peer.per_knot_ms,
                         measured_on=peer.date.isoformat(),
                         source=f"{peer.source}; drake {peer.drake}, {peer.machine}")
    return pd.DataFrame([ours, reference], columns=PER_KNOT_COLUMNS)
