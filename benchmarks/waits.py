"""The ``waits`` section: what a user waits for besides a funnel (output bounds, and sweep points that fail)."""

from __future__ import annotations

import time

import numpy as np
import pandas as pd
from edlfunnel.funnel import sampling_sos
from edlfunnel.scenarios import dubins, entry_bounds
from edlfunnel.sweep import sweep

from .common import WIND, scenario

__all__ = ["WAITS_COLUMNS", "waits_table"]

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
