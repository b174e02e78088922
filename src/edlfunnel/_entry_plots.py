"""Figures of an entry profile (altitude, speed, flight-path angle, bank, heat rate, g-load).

Keeps plotting noise out of the notebooks: one call per figure, returning the figure and
axes; no global style changes.
"""

from __future__ import annotations

import numpy as np


__all__ = ["plot_entry_profile", "plot_footprint", "landing_footprint"]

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
    import matplotlib.pyplot as plt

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


def landing_footprint(funnel, model=None, knot=-1, n_boundary=20_000, seed=0):
    """Downrange and crossrange (m) of a funnel slice, exact image of its boundary.

    The slice F_k is a 6-D ellipsoid of scaled states; its boundary is sampled uniformly
    (in whitened coordinates) and every sample is mapped through the exact
    :func:`~edlfunnel.models.entry.downrange_crossrange`, measured from the reference's
    entry interface. The convex hull of these points is the slice's footprint.

    Parameters
    ----------
    funnel : Funnel
        A funnel of the entry problem (scaled coordinates).
    model : EntryModel, optional
    knot : int
        Slice index (default the last knot, parachute deploy on the reference).
    n_boundary : int
        Boundary samples.
    seed : int or numpy.random.Generator

    Returns
    -------
    ndarray, shape (H, 2)
        Closed outline (downrange, crossrange) in m.
    """
    from scipy.spatial import ConvexHull

    from .models.entry import EntryModel, downrange_crossrange

    model = EntryModel() if model is None else model
    points = funnel.slice(knot).sample_boundary(n_boundary, seed)
    downrange, crossrange = downrange_crossrange(points, funnel.reference.x[0], model)
    planar = np.stack([downrange, crossrange], axis=1)
    hull = ConvexHull(planar)
    return planar[np.append(hull.vertices, hull.vertices[0])]


def plot_footprint(funnels, trajectories=None, model=None, knot=-1, ax=None, labels=None):
    """Landing footprint of funnel slices against Monte Carlo end points (km, about the reference).

    Parameters
    ----------
    funnels : Funnel or sequence of Funnel
    trajectories : ndarray, shape (N, S, 6), optional
        Monte Carlo trajectories (``monte_carlo(...).trajectories``).
    model : EntryModel, optional
    knot : int
    ax : matplotlib Axes, optional
    labels : sequence of str, optional

    Returns
    -------
    fig, ax
    """
    import matplotlib.pyplot as plt

    from .models.entry import EntryModel, downrange_crossrange

    model = EntryModel() if model is None else model
    funnels = [funnels] if hasattr(funnels, "rho") else list(funnels)
    if ax is None:
        fig, ax = plt.subplots()
    else:
        fig = ax.figure
    reference = funnels[0].reference
    center = np.array(downrange_crossrange(reference.x[knot], reference.x[0], model))
    if trajectories is not None:
        dr, cr = downrange_crossrange(trajectories[knot], reference.x[0], model)
        ax.plot((dr - center[0]) / 1e3, (cr - center[1]) / 1e3, ".", ms=1.5, color="0.5", label="Monte Carlo")
    labels = labels or [f.method.replace("_", " ") for f in funnels]
    for funnel, label in zip(funnels, labels):
        outline = (landing_footprint(funnel, model, knot) - center) / 1e3
        ax.plot(outline[:, 0], outline[:, 1], lw=1.5, label=label)
    ax.plot([0], [0], "k+", ms=10, label="reference")
    ax.set_xlabel("downrange about the reference (km)")
    ax.set_ylabel("crossrange about the reference (km)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend()
    return fig, ax
