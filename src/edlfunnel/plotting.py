"""Figures: funnels (ρ versus time, 2-D shadows, the 3-D tube, a stage slice), regions of attraction, entries.

Every function takes ``ax=None`` (or ``axes=None``; a new figure is made) and returns
``(fig, ax)``. Styling is applied only inside :func:`plot_style`, never on import. The
functions draw; what they draw is computed by the library (:mod:`edlfunnel.roa`,
:func:`~edlfunnel.models.entry.slice_footprint`, :class:`~edlfunnel.ellipsoids.Ellipsoid`).
"""

from __future__ import annotations

import contextlib

import matplotlib.pyplot as plt
import numpy as np

from .ellipsoids import Ellipsoid
from .funnel.diagnostics import stage_derivative

__all__ = ["plot_style", "plot_rho", "plot_shadows", "plot_tube", "plot_stage_slice",
           "plot_region_of_attraction", "plot_entry_profile", "plot_footprint", "plot_entry_bounds",
           "plot_certificate_error", "describe_certificate_error", "state_labels"]

_LABELS = {
    "sampling_sos": "sampling SOS",
    "monte_carlo": "Monte Carlo",
    "linear_ellipsoid": "linear ellipsoid",
}


@contextlib.contextmanager
def plot_style():
    """A context manager with the book's figure style (sizes, grid, fonts)."""
    # A book page: 7 x 4 inches at 110 dpi, 10 pt text, a light grid.
    with plt.rc_context(
        {
            "figure.figsize": (7.0, 4.0),
            "figure.dpi": 110,
            "axes.grid": True,
            "grid.alpha": 0.3,
            "axes.spines.top": False,
            "axes.spines.right": False,
            "font.size": 10,
            "legend.frameon": False,
        }
    ):
        yield


def _axes(ax, projection=None):
    if ax is not None:
        return ax.figure, ax
    fig = plt.figure()
    return fig, fig.add_subplot(projection=projection)


def state_labels(source, dims, units=None):
    """Axis labels of state coordinates, from the system's own state symbols: "$x$ (m)".

    Parameters
    ----------
    source : Funnel, FunnelProblem or System
        Whose system's ``state`` symbols name the coordinates (``x_i`` when a funnel has
        no problem attached).
    dims : sequence of int
        State coordinates.
    units : sequence of str or None, optional
        Units to append in parentheses, one per coordinate (None or "" for none).

    Returns
    -------
    list of str

    Examples
    --------
    >>> import edlfunnel as ef
    >>> funnel = ef.linear_ellipsoid(ef.scenarios.dubins(n_knots=5))
    >>> print(*state_labels(funnel, (0, 2), units=("m", "rad")))
    $x$ (m) $\\theta$ (rad)
    """
    import sympy as sp

    system = getattr(source, "system", None) or getattr(getattr(source, "problem", None), "system", None) or source
    state = getattr(system, "state", None)
    units = [None] * len(dims) if units is None else list(units)
    if len(units) != len(dims):
        raise ValueError(f"units must give one unit per coordinate of dims {list(dims)}, got {units!r}")
    labels = []
    for d, unit in zip(dims, units):
        name = f"${sp.latex(state[d])}$" if state is not None else f"$x_{{{d}}}$"
        labels.append(f"{name} ({unit})" if unit else name)
    return labels


def plot_rho(funnels, ax=None, labels=None, log=False, time_scale=1.0, time_label="time t (s)"):
    """ρ_k versus time for one or several funnels on the same problem.

    Parameters
    ----------
    funnels : Funnel or sequence of Funnel
    ax : matplotlib Axes, optional
    labels : sequence of str, optional
        Legend entries (default: the method names).
    log : bool
        Logarithmic ρ axis.
    time_scale : float
        Multiplies the funnels' times for the axis, e.g. ``EntryScaling.time`` (956.4 s)
        to show a scaled entry problem in seconds.
    time_label : str
        Label of the time axis.

    Returns
    -------
    fig, ax
    """
    funnels = [funnels] if hasattr(funnels, "rho") else list(funnels)
    fig, ax = _axes(ax)
    labels = labels or [_LABELS.get(f.method, f.method) for f in funnels]
    styles = {"sampling_sos": "-", "monte_carlo": "--", "linear_ellipsoid": ":"}
    for funnel, label in zip(funnels, labels):
        ax.plot(time_scale * np.asarray(funnel.t), funnel.rho, styles.get(funnel.method, "-"), label=label, lw=1.8)
    if log:
        ax.set_yscale("log")
    ax.set_xlabel(time_label)
    ax.set_ylabel(r"level $\rho_k$ of $\frac{1}{2}\bar{x}^T P_k \bar{x} \leq \rho_k$")
    ax.legend()
    return fig, ax


def plot_shadows(funnel, dims=(0, 1), trajectories=None, ax=None, every=1, max_trajectories=200,
                 color="C0", label="funnel slices", units=None):
    """Shadows (orthogonal projections) of the slices F_k on two state coordinates.

    The axes are labelled with the system's state names (:func:`state_labels`) and
    ``units``; the legend names the slices, the trajectories and the reference.

    Parameters
    ----------
    funnel : Funnel
    dims : pair of int
        State coordinates to project on.
    trajectories : ndarray, shape (N, S, n), optional
        Sample trajectories to overlay (e.g. ``monte_carlo(...).trajectories``).
    ax : matplotlib Axes, optional
        Axes to draw on (default: a new figure).
    every : int
        Draw every ``every``-th slice.
    max_trajectories : int
        Overlay at most this many trajectories.
    color : matplotlib color, optional
        Colour of the slice outlines (default ``"C0"``).
    label : str or None, optional
        Legend entry of the slices (given to the first outline only; default
        ``"funnel slices"``, None for no legend).
    units : pair of str, optional
        Units of the two coordinates, for the axis labels (e.g. ``("m", "m")``).

    Returns
    -------
    fig, ax
    """
    fig, ax = _axes(ax)
    dims = list(dims)
    if len(dims) != 2:
        raise ValueError(f"dims must name two state coordinates, got {dims}")
    if trajectories is not None:
        shown = trajectories[:, :max_trajectories, :]
        ax.plot(shown[:, :, dims[0]], shown[:, :, dims[1]], color="0.55", lw=0.4, alpha=0.5)
        ax.plot([], [], color="0.55", lw=0.8, label=f"{shown.shape[1]} simulated trajectories")
    for k in range(0, funnel.n_knots, every):
        outline = funnel.slice(k).project(dims).outline()
        ax.plot(outline[:, 0], outline[:, 1], color=color, lw=0.8, alpha=0.8,
                label=label if k == 0 else None)
    ax.plot(funnel.reference.x[:, dims[0]], funnel.reference.x[:, dims[1]], "k", lw=1.5, label="reference")
    ax.set_aspect("equal", adjustable="datalim")
    xlabel, ylabel = state_labels(funnel, dims, units)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if label is not None:
        ax.legend()
    return fig, ax


def plot_tube(funnel, dims=(0, 1, 2), trajectories=None, ax=None, every=3, max_trajectories=100,
              resolution=16, color="C0", units=None, label="funnel slices"):
    """The funnel as a tube of ellipsoidal slices in three state coordinates.

    Each drawn slice is the 3-D shadow of F_k on ``dims``; the reference and optional
    sample trajectories run through it. The axes are labelled with the system's state
    names (:func:`state_labels`) and ``units``, and a legend names what is drawn.

    Parameters
    ----------
    funnel : Funnel
    dims : triple of int
        State coordinates to project on.
    trajectories : ndarray, shape (N, S, n), optional
        Sample trajectories to overlay (e.g. ``monte_carlo(...).trajectories``).
    ax : matplotlib 3-D Axes, optional
        Axes to draw on (default: a new figure with a 3-D Axes).
    every : int
        Draw every ``every``-th slice.
    max_trajectories : int
        Overlay at most this many trajectories.
    resolution : int
        Number of azimuth samples of each slice's surface (half as many in elevation).
    color : matplotlib color, optional
        Colour of the slice surfaces (default ``"C0"``).
    units : triple of str, optional
        Units of the three coordinates, for the axis labels.
    label : str or None, optional
        Legend entry of the slices (None: no legend).

    Returns
    -------
    fig, ax
        ``ax`` is a 3-D Axes.
    """
    fig, ax = _axes(ax, projection="3d")
    dims = list(dims)
    if len(dims) != 3:
        raise ValueError(f"dims must name three state coordinates, got {dims}")
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, resolution), np.linspace(0, np.pi, resolution // 2 + 1))
    sphere = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)], axis=-1)
    for k in range(0, funnel.n_knots, every):
        shadow = funnel.slice(k).project(dims)
        surface = shadow.from_unit_sphere(sphere)
        ax.plot_surface(surface[..., 0], surface[..., 1], surface[..., 2], color=color, alpha=0.15,
                        linewidth=0, shade=False)
    if trajectories is not None:
        shown = trajectories[:, :max_trajectories, :]
        for s in range(shown.shape[1]):
            ax.plot(shown[:, s, dims[0]], shown[:, s, dims[1]], shown[:, s, dims[2]], color="0.4", lw=0.4, alpha=0.5,
                    label=f"{shown.shape[1]} simulated trajectories" if s == 0 else None)
    ref = funnel.reference.x
    ax.plot(ref[:, dims[0]], ref[:, dims[1]], ref[:, dims[2]], "k", lw=2, label="reference")
    for axis, text in zip((ax.set_xlabel, ax.set_ylabel, ax.set_zlabel), state_labels(funnel, dims, units)):
        axis(text)
    if label is not None:
        from matplotlib.patches import Patch

        handles, names = ax.get_legend_handles_labels()
        ax.legend([Patch(color=color, alpha=0.3)] + handles, [label] + names, loc="upper left")
    return fig, ax


def plot_stage_slice(problem, funnel, k, dims=(0, 3), units=(1.0, 1.0), labels=None, n_samples=40,
                     n_grid=201, seed=0, ax=None):
    """A 2-D slice of B_k with its samples, over the 0-sublevel set of V̇_k (the paper's Figure 4).

    The plane through x*_k spanned by the state coordinates ``dims`` cuts the boundary
    B_k = {V_k = ρ_k} in an ellipse (its matrix: the principal submatrix of P_k / ρ_k),
    and V̇_k (:func:`~edlfunnel.funnel.diagnostics.stage_derivative`) is evaluated on a grid of the plane. The outline
    and the samples are images of evenly spaced and of uniform points of the unit circle
    under the ellipse's whitening (:meth:`~edlfunnel.ellipsoids.Ellipsoid.from_unit_sphere`):
    the paper's rescaling of random points onto B_k, applied to whitened Gaussian points,
    which spreads them evenly along the very elongated ellipse of the scaled state. They
    illustrate, in two dimensions, how the samples of the certificate lie on B_k; the
    certificate's own samples lie on the whole n-dimensional boundary (× the disturbance
    set), and almost none of them in this plane. The legend sits below the axes, off
    the data.

    Parameters
    ----------
    problem : FunnelProblem
    funnel : Funnel
        Gives ρ_k.
    k : int
        Knot.
    dims : pair of int
        State coordinates spanning the plane.
    units : pair of float
        Divide the coordinates by these for the axes (e.g. to show km, m/s).
    labels : pair of str, optional
        Axis labels.
    n_samples, n_grid : int
        Samples of the slice of B_k; grid points per axis for V̇_k.
    seed : int or numpy.random.Generator
    ax : matplotlib Axes, optional

    Returns
    -------
    fig, ax
    """
    fig, ax = _axes(ax)
    dims, units = list(dims), np.asarray(units, dtype=float)
    n = problem.system.n
    ellipse = Ellipsoid(problem.P[k][np.ix_(dims, dims)] / funnel.rho[k])
    # The grid extends 30 % beyond the ellipse's bounding box, √(2 (M⁻¹)_ii).
    extent = 1.3 * np.sqrt(2.0 * np.diag(np.linalg.inv(ellipse.matrix)))
    a, b = np.meshgrid(np.linspace(-extent[0], extent[0], n_grid), np.linspace(-extent[1], extent[1], n_grid))
    xbar = np.zeros((a.size, n))
    xbar[:, dims[0]], xbar[:, dims[1]] = a.ravel(), b.ravel()
    vdot = stage_derivative(problem, k, xbar).reshape(a.shape)
    ax.contourf(a / units[0], b / units[1], vdot, levels=[vdot.min(), 0.0], colors=["C2"], alpha=0.25)
    ax.contour(a / units[0], b / units[1], vdot, levels=[0.0], colors=["C2"], linewidths=1.0)
    # 400 outline points: smooth at print size even for a very elongated ellipse (whitened spacing).
    for points, style in ((ellipse.outline(400), "-"), (ellipse.sample_boundary(n_samples, seed), "o")):
        ax.plot(points[:, 0] / units[0], points[:, 1] / units[1], style, color="C0", ms=4,
                lw=1.5, label=r"$B_k$ in this plane" if style == "-" else "samples of this 2-D section (illustration)")
    ax.plot([], [], color="C2", lw=6, alpha=0.25, label=r"$\dot V_k \leq 0$")
    if labels is None:
        labels = [f"{name} deviation" for name in state_labels(problem, dims)]
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=3, fontsize=8, frameon=False)
    return fig, ax


def plot_region_of_attraction(system, regions, samples=None, trajectories=None, orbit=None, ax=None,
                              extent=3.0, labels=None):
    """The certified ellipses, the curve V̇ = 0, samples on it, trajectories and the true boundary.

    Parameters
    ----------
    system : System
        Autonomous, n = 2.
    regions : sequence of RegionOfAttraction
        Certified sets {xᵀ S x ≤ ρ}, all drawn as outlines; the curve V̇ = 0 is that of
        the first region's S.
    samples : ndarray, shape (M, 2), optional
        Points of {V̇ = 0} (e.g. :func:`~edlfunnel.roa.vdot_zero_points`).
    trajectories : sequence of ndarray, shape (T, 2), optional
        Simulated trajectories, drawn with their starting point.
    orbit : ndarray, shape (M, 2), optional
        The true boundary of the region of attraction (e.g. :func:`~edlfunnel.roa.limit_cycle`).
    ax : matplotlib Axes, optional
    extent : float
        Half width of the square window.
    labels : sequence of str, optional
        Legend entries of the regions (default their method names and levels).

    Returns
    -------
    fig, ax
    """
    from .roa import lyapunov_derivative

    if ax is None:
        fig, ax = plt.subplots(figsize=(6.0, 6.0))
    else:
        fig = ax.figure
    grid = np.linspace(-extent, extent, 401)  # 401² points: a smooth V̇ = 0 contour at print size
    X1, X2 = np.meshgrid(grid, grid)
    flat = np.stack([X1.ravel(), X2.ravel()], axis=1)
    ax.contour(X1, X2, lyapunov_derivative(system, regions[0].S, flat).reshape(X1.shape), levels=[0.0],
               colors="0.45", linestyles="dotted", linewidths=1.2)
    ax.plot([], [], color="0.45", linestyle="dotted", label=r"$\dot V = 0$")
    if orbit is not None:
        ax.plot(orbit[:, 0], orbit[:, 1], color="k", linewidth=1.6, label="true boundary (limit cycle)")
    styles = ["-", "--", "-."]
    for i, region in enumerate(regions):
        outline = region.ellipsoid.outline()
        label = labels[i] if labels is not None else f"{region.method} SOS, $\\rho$ = {region.rho:.4f}"
        ax.plot(outline[:, 0], outline[:, 1], linestyle=styles[i % 3], linewidth=2.0, label=label)
    if samples is not None:
        ax.scatter(samples[:, 0], samples[:, 1], s=14, color="C3", zorder=3, label=r"samples of $\dot V = 0$")
    for j, path in enumerate(trajectories or []):
        ax.plot(path[:, 0], path[:, 1], color="C2", linewidth=0.8, alpha=0.8,
                label="trajectories (reversed time)" if j == 0 else None)
        ax.plot(path[0, 0], path[0, 1], "o", color="C2", markersize=3)
    ax.set_xlim(-extent, extent)
    ax.set_ylim(-extent, extent)
    ax.set_aspect("equal")
    ax.set_xlabel("$x_1$")
    ax.set_ylabel("$x_2$")
    ax.legend(loc="upper left", fontsize=8)
    return fig, ax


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


def plot_footprint(funnels, trajectories=None, model=None, knot=-1, ax=None, labels=None, n_boundary=20_000,
                   seed=0, n_outline=400):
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
    n_boundary : int
        Unused (kept for compatibility: the outline no longer samples the boundary).
    seed : int or numpy.random.Generator
        Unused (the outline is deterministic).
    n_outline : int
        Points of each outline.

    Returns
    -------
    fig, ax
    """
    from .models.entry import EntryModel, downrange_crossrange

    model = EntryModel() if model is None else model
    funnels = [funnels] if hasattr(funnels, "rho") else list(funnels)
    if ax is None:
        fig, ax = plt.subplots()
    else:
        fig = ax.figure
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
        One long table of :func:`~edlfunnel.scenarios.msl.entry_bounds` or
        :func:`~edlfunnel.scenarios.msl.entry_envelope` (columns time_s, quantity, unit,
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


#: What to try for a step that did not certify, by the words of its reason (first match wins).
_REMEDIES = (
    (("remainder", "order-r model", "domain of the dynamics", "domain of output"),
     "smaller initial or disturbance sets, a higher Taylor order (order=...), or shorter steps "
     "(more knots, or substeps=...)"),
    (("not verified", "fresh-sample", "fresh samples", "residual"),
     "more samples (sample_factor=...), another seed, or the other basis (basis='monomial')"),
    (("grows without bound", "no level certified to reach"),
     "a larger goal set, or a shorter backward segment"),
    (("max_level",), "a larger max_level, or smaller sets"),
    (("singular", "not positive definite", "max-det"),
     "fixed shapes (shapes='fixed'), or another number of knots per wrapper (wrap_steps=...)"),
    (("SDP failed", "status"), "another solver (solver=...), or smaller sets"),
)


def describe_certificate_error(error, problem=None, time_scale=1.0, time_unit="s"):
    """The failure of a funnel computation in words: which step, why, what was certified, what to try.

    Parameters
    ----------
    error : CertificateError
        As raised by :func:`~edlfunnel.funnel.sampling_sos` (its ``knot`` and ``funnel``).
    problem : FunnelProblem, optional
        Gives the time of the failed step (default the partial funnel's problem).
    time_scale : float
        Multiplies the problem's times (e.g. ``EntryScaling.time`` for seconds).
    time_unit : str
        Unit of the scaled times.

    Returns
    -------
    str

    Examples
    --------
    >>> from edlfunnel.funnel import CertificateError
    >>> print(describe_certificate_error(CertificateError("step 3 -> 4: the SDP failed (status x)", knot=3)))
    The funnel is not certified: step 3 → 4 failed: the SDP failed (status x). No step was certified before it. What to try: another solver (solver=...), or smaller sets.
    """
    message = str(error)
    reason = message.split(": ", 1)[1] if message.startswith("step ") and ": " in message else message
    knot = getattr(error, "knot", None)
    partial = getattr(error, "funnel", None)
    problem = problem if problem is not None else getattr(partial, "problem", None)
    if knot is None:
        where = "the computation failed"
    else:
        when = ""
        if problem is not None and knot + 1 < len(problem.t):
            when = f" (t = {time_scale * problem.t[knot]:.3g} to {time_scale * problem.t[knot + 1]:.3g} {time_unit})"
        where = f"step {knot} → {knot + 1}{when} failed"
    if partial is None:
        done = "No step was certified before it."
    else:
        done = (f"The {partial.n_knots - 1} steps before it hold (guarantee \"{partial.guarantee}\" for that "
                "segment); the figure shows their levels.")
    remedy = next((text for words, text in _REMEDIES if any(w in reason for w in words)),
                  "smaller sets, or a finer grid")
    return f"The funnel is not certified: {where}: {reason.rstrip('.')}. {done} What to try: {remedy}."


def plot_certificate_error(error, problem=None, ax=None, log=True, time_scale=1.0, time_label="time t (s)",
                           label="certified steps"):
    """Draw what a failed funnel computation certified: the partial funnel's levels and the failed step.

    Parameters
    ----------
    error : CertificateError
        With ``funnel`` (the steps that certified) and ``knot`` (the step that did not).
    problem : FunnelProblem, optional
        The full problem, for the time axis up to its last knot.
    ax : matplotlib Axes, optional
    log : bool
        Logarithmic ρ axis.
    time_scale : float
        Multiplies the times for the axis.
    time_label : str
    label : str
        Legend entry of the partial funnel.

    Returns
    -------
    fig, ax
    """
    new_axes = ax is None
    fig, ax = _axes(ax)
    partial = getattr(error, "funnel", None)
    knot = getattr(error, "knot", None)
    if partial is not None:
        plot_rho(partial, ax=ax, labels=[label], log=log, time_scale=time_scale, time_label=time_label)
    problem = problem if problem is not None else getattr(partial, "problem", None)
    if knot is not None and problem is not None and knot + 1 < len(problem.t):
        ax.axvspan(time_scale * problem.t[knot], time_scale * problem.t[knot + 1], color="C3", alpha=0.3,
                   label=f"step {knot} → {knot + 1}: not certified")
        ax.set_xlim(time_scale * problem.t[0], time_scale * problem.t[-1])
    if new_axes:  # on given axes, keep their labels (e.g. plot_rho's)
        ax.set_xlabel(time_label)
        ax.set_ylabel(r"level $\rho_k$")
    ax.legend()
    return fig, ax
