"""The ``shapes`` section: fixed against optimised shapes, measured against kept Monte Carlo trajectories."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
from edlfunnel.funnel import contact, monte_carlo, radius_ratio
from edlfunnel.trajectory import Trajectory

from .common import column_max, frame, method_options, scenario, timed_solve

__all__ = ["SHAPES_COLUMNS", "RADIUS_KNOTS", "radius_every", "centred", "own_disturbance_window", "shapes_rows",
           "shapes_table"]

SHAPES_COLUMNS = ["problem", "shapes", "knots", "order", "certified", "failed_knot", "wall_s", "solver_ms_per_step",
                  "contact_min", "contact_last", "radius_ratio_max", "radius_ratio_max_constant_w", "radius_knots",
                  "disturbance_model", "log_volume_last", "condition_max", "n_monte_carlo", "note"]
"""Columns of the shapes table: solver_ms_per_step = 1000 timing["solver"] / (knots − 1); contact and
radius ratio against ``n_monte_carlo`` kept trajectories of the funnel's own ``disturbance_model``
(knot 0, the initial set itself, left out), the ratio at the knots ``radius_knots`` (start:stop:step),
and radius_ratio_max_constant_w against w held over the flight; log_volume_last =
``Funnel.log_volume()[-1]``; condition_max the largest diagnostics ``condition``; note says why a
radius ratio is missing."""

#: The radius ratio is evaluated at knots 0, e, 2e, …, N − 1 with at most this many strides
#: (:func:`radius_every`): its minimum-volume-ellipsoid fit takes 15–45 s per knot for 10⁴
#: samples on a 2-core machine, against milliseconds for the contact at every knot.
RADIUS_KNOTS = 3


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
               log_volume_last=float(funnel.log_volume()[-1]), condition_max=column_max(funnel, "condition"))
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
    >>> from edlfunnel import sampling_sos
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
        Options of :func:`~edlfunnel.sampling_sos` for both shapes (``order``,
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
    mc = monte_carlo(problem, n_trajectories=n_monte_carlo, seed=seed, keep_trajectories=True, progress=False)
    rows, funnels = [], {"monte_carlo": mc}
    for shapes in ("fixed", "optimized"):
        method, kwargs, order = method_options("sampling_sos", problem, **{**options, "shapes": shapes, "seed": seed})
        run = timed_solve(method, problem, **kwargs)
        own = mc
        window = own_disturbance_window(run.funnel) if run.funnel is not None and problem.system.p else None
        if window is not None:
            own = monte_carlo(problem, n_trajectories=n_monte_carlo, seed=seed, keep_trajectories=True, progress=False,
                              disturbance_window=window)
        rows.append(_shape_row(name, shapes, run, order, own.trajectories, mc.trajectories))
        if run.funnel is not None:
            funnels[shapes] = run.funnel
    return frame(rows, SHAPES_COLUMNS), funnels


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
