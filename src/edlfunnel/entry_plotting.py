"""Figures of the Mars entry: its profile, the funnel's per-knot bounds, the footprint at parachute deploy.

The entry chapters' figures, in physical units (km, m/s, deg, W/cm², Earth g):

* :func:`plot_entry_profile`: six panels of a trajectory against time (altitude, speed,
  flight-path angle, bank, heat rate, g-load) with the design limits;
* :func:`plot_entry_bounds`: what funnels guarantee per knot beside a Monte Carlo
  envelope (the tables of :func:`~edlfunnel.scenarios.entry_bounds` and
  :func:`~edlfunnel.scenarios.entry_envelope`);
* :func:`plot_footprint`: the slice at parachute deploy in downrange and crossrange,
  around the Monte Carlo end points.

As in :mod:`edlfunnel.plotting`, whose helpers these use, every function takes
``ax=None`` or ``axes=None`` (a new figure is made) and returns the figure and its axes,
and styling is applied only inside :func:`~edlfunnel.plotting.plot_style`.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from .plotting import _axes

__all__ = ["plot_entry_profile", "plot_footprint", "plot_entry_bounds"]

_PANELS = (
    ("altitude_km", "altitude (km)", None),
    ("speed_kmps", "speed (km/s)", None),
    ("flight_path_deg", "flight-path angle (deg)", None),
    ("bank_deg", "bank angle (deg)", "bank"),
    ("heat_rate_W_cm2", "stagnation heat rate (W/cm²)", "heat"),
    ("g_load", "sensed deceleration (Earth g)", "g"),
)


def plot_entry_profile(profile, limits=None, axes=None, label=None, **line_kwargs):
    """Six panels of an entry profile versus time, with constraint lines.

    Parameters
    ----------
    profile : pandas.DataFrame
        From :func:`~edlfunnel.models.entry.entry_profile`.
    limits : dict, optional
        Keys ``heat`` (W/cm²), ``g`` (Earth g), ``bank`` (deg) and ``altitude`` (km,
        the target): drawn as dashed lines.
    axes : ndarray of matplotlib Axes, shape (2, 3), optional
        Draw into these (to overlay several profiles); new figure otherwise.
    label : str, optional
        Legend label of the profile's lines.
    **line_kwargs
        Passed to ``Axes.plot``.

    Returns
    -------
    fig : matplotlib.figure.Figure
    axes : ndarray of Axes, shape (2, 3)
    """
    if axes is None:
        fig, axes = plt.subplots(2, 3, figsize=(12, 6.5), sharex=True, layout="constrained")
    else:
        fig = axes.flat[0].figure
    limits = {} if limits is None else dict(limits)
    t = profile["time_s"].to_numpy()
    for ax, (column, ylabel, key) in zip(axes.flat, _PANELS):
        ax.plot(t, profile[column].to_numpy(), label=label, **line_kwargs)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        if key == "bank" and "bank" in limits:
            for sign in (-1, 1):
                ax.axhline(sign * limits["bank"], color="k", ls="--", lw=0.8)
        elif key in limits:
            ax.axhline(limits[key], color="k", ls="--", lw=0.8, label="limit" if label is None else None)
        if column == "altitude_km" and "altitude" in limits:
            ax.axhline(limits["altitude"], color="0.5", ls=":", lw=0.8)
    for ax in axes[-1]:
        ax.set_xlabel("time since entry interface (s)")
    if label is not None:
        axes.flat[0].legend()
    return fig, axes


def plot_footprint(funnels, trajectories=None, model=None, knot=-1, ax=None, labels=None, n_outline=400):
    """Landing footprint of funnel slices against Monte Carlo end points (km, about the reference).

    Each slice's outline is traced by its support points: for each of ``n_outline``
    directions d of the (downrange, crossrange) plane, the point of the slice's boundary
    that maximises d · J x̄, with J the Jacobian of
    :func:`~edlfunnel.models.entry.downrange_crossrange` at the slice's centre, mapped
    through the exact downrange and crossrange from the reference's entry interface. For
    a linear map that is the exact outline of the slice's image; here, where the map is
    nearly linear over a slice, a smooth curve on the image of the boundary (the convex
    hull of random boundary points, :func:`~edlfunnel.models.entry.slice_footprint`, is a
    polygon inside it).

    Parameters
    ----------
    funnels : Funnel or sequence of Funnel
        Funnels of an entry problem (scaled coordinates).
    trajectories : ndarray, shape (N, S, 6), optional
        Monte Carlo trajectories (``monte_carlo(...).trajectories``).
    model : EntryModel, optional
    knot : int
        Slice index (default the last knot, parachute deploy on the reference).
    ax : matplotlib Axes, optional
    labels : sequence of str, optional
        Legend entries of the funnels (default their method names).
    n_outline : int
        Points of each outline.

    Returns
    -------
    fig, ax
    """
    from .models.entry import EntryModel, downrange_crossrange

    model = EntryModel() if model is None else model
    funnels = [funnels] if hasattr(funnels, "rho") else list(funnels)
    fig, ax = _axes(ax)
    reference = funnels[0].reference
    origin = reference.x[0]
    center = np.array(downrange_crossrange(reference.x[knot], origin, model))
    if trajectories is not None:
        dr, cr = downrange_crossrange(trajectories[knot], origin, model)
        ax.plot((dr - center[0]) / 1e3, (cr - center[1]) / 1e3, ".", ms=1.5, color="0.5", label="Monte Carlo")
    labels = labels or [f.method.replace("_", " ") for f in funnels]
    for funnel, label in zip(funnels, labels):
        outline = _support_outline(funnel.slice(knot), lambda x: np.stack(downrange_crossrange(x, origin, model), -1),
                                   n_outline)
        outline = (outline - center) / 1e3  # km about the reference's end point
        ax.plot(outline[:, 0], outline[:, 1], lw=1.5, label=label)
    ax.plot([0], [0], "k+", ms=10, label="reference")
    ax.set_xlabel("downrange about the reference (km)")
    ax.set_ylabel("crossrange about the reference (km)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend()
    return fig, ax


def _support_outline(ellipsoid, mapping, count, step=1e-7):
    """Smooth outline of the image of an ellipsoid under a nearly linear map R^n → R^2.

    For every direction d of the plane, the boundary point of {½ x̄ᵀ M x̄ ≤ 1} maximising
    d · J x̄ is x̄ = √2 M⁻¹ Jᵀ d / √(dᵀ J M⁻¹ Jᵀ d), with J the map's Jacobian at the centre
    (central differences of ``step``); the outline is the map of those points.
    """
    center = ellipsoid.center
    n = center.size
    probes = center + step * np.concatenate([np.eye(n), -np.eye(n)])
    values = mapping(probes)
    jacobian = ((values[:n] - values[n:]) / (2 * step)).T  # (2, n)
    angle = np.linspace(0.0, 2.0 * np.pi, count)
    directions = np.stack([np.cos(angle), np.sin(angle)], axis=1)  # (count, 2)
    inverse = np.linalg.inv(ellipsoid.matrix)
    gradient = directions @ jacobian @ inverse  # rows: (M⁻¹ Jᵀ d)ᵀ
    scale = np.sqrt(2.0 / np.einsum("ci,ij,cj->c", directions @ jacobian, inverse, directions @ jacobian))
    return mapping(center + scale[:, None] * gradient)


def plot_entry_bounds(tables, quantities=("altitude", "downrange", "speed", "flight_path", "heat_rate", "g_load"),
                      limits=None, axes=None, relative=("altitude", "downrange", "crossrange", "speed", "flight_path")):
    """Per-knot bounds of entry quantities against time, several funnels (and an envelope) side by side.

    Parameters
    ----------
    tables : DataFrame, sequence of DataFrame, or mapping
        One long table of :func:`~edlfunnel.scenarios.entry_bounds` or
        :func:`~edlfunnel.scenarios.entry_envelope` (columns time_s, quantity, unit,
        nominal, lower, upper), several (labelled "table 1", "table 2", …), or a mapping
        label → table.
    quantities : sequence of str
        One panel each.
    limits : mapping, optional
        Quantity → a horizontal limit line in the table's unit (e.g. ``{"heat_rate": 70}``).
    axes : array of matplotlib Axes, optional
    relative : sequence of str
        Quantities drawn as the deviation from the first table's nominal (a ± band about
        zero, readable where the band is thin against the value itself).

    Returns
    -------
    fig, axes

    Raises
    ------
    TypeError
        If ``tables`` is not a table, a sequence of tables or a mapping of them.
    ValueError
        If a table lacks a column of the long format, or the first has no rows of a quantity.
    """
    import pandas as pd

    if isinstance(tables, pd.DataFrame):
        tables = {"bounds": tables}
    elif not hasattr(tables, "items"):
        if isinstance(tables, (str, bytes)) or not hasattr(tables, "__iter__"):
            raise TypeError(f"tables must be a DataFrame, a sequence of DataFrames or a mapping, got "
                            f"{type(tables).__name__}")
        tables = {f"table {i}": table for i, table in enumerate(tables, start=1)}
    if not tables:
        raise ValueError("tables is empty")
    needed = {"time_s", "quantity", "unit", "nominal", "lower", "upper"}
    for label, table in tables.items():
        if not isinstance(table, pd.DataFrame):
            raise TypeError(f"tables[{label!r}] must be a DataFrame (entry_bounds, entry_envelope), got "
                            f"{type(table).__name__}")
        if not needed <= set(table.columns):
            raise ValueError(f"tables[{label!r}] lacks the columns {sorted(needed - set(table.columns))} of "
                             "entry_bounds / entry_envelope")
    limits = dict(limits or {})
    if axes is None:
        columns = 2 if len(quantities) > 1 else 1
        rows = -(-len(quantities) // columns)
        fig, axes = plt.subplots(rows, columns, figsize=(7, 2.0 * rows + 0.6), sharex=True, squeeze=False)
    else:
        axes = np.atleast_1d(axes).reshape(-1, 1) if np.ndim(axes) < 2 else axes
        fig = axes.flat[0].figure
    first = next(iter(tables.values()))
    for ax, quantity in zip(axes.flat, quantities):
        base = first[first.quantity == quantity]
        if base.empty:
            raise ValueError(f"no rows for quantity {quantity!r} in the first table")
        nominal = base.set_index("time_s")["nominal"] if quantity in relative else None
        for i, (label, table) in enumerate(tables.items()):
            rows = table[table.quantity == quantity]
            if rows.empty:
                continue
            shift = nominal.reindex(rows.time_s).to_numpy() if nominal is not None else 0.0
            ax.fill_between(rows.time_s, rows.lower - shift, rows.upper - shift, color=f"C{i}", alpha=0.25, lw=0)
            ax.plot(rows.time_s, rows.upper - shift, color=f"C{i}", lw=1, label=label)
            ax.plot(rows.time_s, rows.lower - shift, color=f"C{i}", lw=1)
        if quantity in limits:
            ax.axhline(limits[quantity], color="k", ls="--", lw=1, label="limit")
        unit = base.unit.iloc[0]
        ax.set_ylabel(f"{'Δ ' if nominal is not None else ''}{quantity.replace('_', ' ')} ({unit})")
    for ax in axes.flat[len(quantities):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("time since entry interface (s)")
    axes.flat[0].legend(fontsize=8)
    fig.tight_layout()
    return fig, axes
