"""Figures: funnels (ρ versus time, 2-D shadows, the 3-D tube, a stage slice), regions of attraction, failures.

Every function takes ``ax=None`` (or ``axes=None``; a new figure is made) and returns
``(fig, ax)``. Styling is applied only inside :func:`plot_style`, never on import. The
functions draw; what they draw is computed by the library (:mod:`edlfunnel.roa`,
:class:`~edlfunnel.ellipsoids.Ellipsoid`). The entry's own figures are in
:mod:`edlfunnel.entry_plotting`.
"""

from __future__ import annotations

import contextlib

import matplotlib.pyplot as plt
import numpy as np

from .ellipsoids import Ellipsoid
from .funnel.diagnostics import stage_derivative

__all__ = ["plot_style", "plot_rho", "plot_equivalent_radius", "plot_shadows", "plot_tube", "plot_stage_slice",
           "plot_region_of_attraction", "plot_certificate_error", "describe_certificate_error", "state_labels"]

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
    """ρ_k versus time for one or several funnels with the same shapes P_k (the paper's figure).

    Levels of different shapes are different quantities: funnels whose P_k differ (fixed
    against optimised shapes, say) are compared by :func:`plot_equivalent_radius`.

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

    Raises
    ------
    ValueError
        If the funnels' shapes differ.
    """
    funnels = [funnels] if hasattr(funnels, "rho") else list(funnels)
    first = funnels[0].P
    for funnel in funnels[1:]:
        if funnel.P.shape != first.shape or not np.allclose(funnel.P, first, rtol=1e-9, atol=0.0):
            raise ValueError("plot_rho compares levels of the same shapes P_k; these funnels have different shapes "
                             "(compare them with plot_equivalent_radius)")
    return _plot_per_knot(funnels, lambda f: f.rho, r"level $\rho_k$ of $\frac{1}{2}\bar{x}^T P_k \bar{x} \leq \rho_k$",
                          ax, labels, log, time_scale, time_label)


def plot_equivalent_radius(funnels, ax=None, labels=None, log=False, time_scale=1.0, time_label="time t (s)"):
    """The radius of the ball with each slice's volume versus time, for funnels of any shapes.

    :meth:`~edlfunnel.funnel.Funnel.equivalent_radius`: (vol F_k / vol Bⁿ)^{1/n}, in the
    geometric mean of the state units; the parameters and return value are those of
    :func:`plot_rho`.

    Parameters
    ----------
    funnels : Funnel or sequence of Funnel
    ax : matplotlib Axes, optional
    labels : sequence of str, optional
    log : bool
    time_scale : float
    time_label : str

    Returns
    -------
    fig, ax
    """
    funnels = [funnels] if hasattr(funnels, "rho") else list(funnels)
    return _plot_per_knot(funnels, lambda f: f.equivalent_radius(), r"equivalent radius $(\mathrm{vol}\,F_k / "
                          r"\mathrm{vol}\,B^n)^{1/n}$", ax, labels, log, time_scale, time_label)


def _plot_per_knot(funnels, values_of, ylabel, ax, labels, log, time_scale, time_label):
    fig, ax = _axes(ax)
    labels = labels or [_LABELS.get(f.method, f.method) for f in funnels]
    styles = {"sampling_sos": "-", "monte_carlo": "--", "linear_ellipsoid": ":"}
    for funnel, label in zip(funnels, labels):
        ax.plot(time_scale * np.asarray(funnel.t), values_of(funnel), styles.get(funnel.method, "-"), label=label,
                lw=1.8)
    if log:
        ax.set_yscale("log")
    ax.set_xlabel(time_label)
    ax.set_ylabel(ylabel)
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


def plot_stage_slice(problem, funnel, k, dims=(0, 3), units=(1.0, 1.0), labels=None, n_points=40,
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
    n_points, n_grid : int
        Points drawn on the boundary of the slice of B_k; grid points per axis for V̇_k.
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
    for points, style in ((ellipse.outline(400), "-"), (ellipse.sample_boundary(n_points, seed), "o")):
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
                           label="certified steps", size="rho"):
    """Draw what a failed funnel computation certified: the partial funnel's sizes and the failed step.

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
    size : {"rho", "equivalent radius"}
        What is drawn per knot: the levels (:func:`plot_rho`), or the shape-independent
        :func:`plot_equivalent_radius`, to draw beside funnels of other shapes.

    Returns
    -------
    fig, ax
    """
    plots = {"rho": (plot_rho, r"level $\rho_k$"), "equivalent radius": (plot_equivalent_radius, "equivalent radius")}
    if size not in plots:
        raise ValueError(f"size must be one of {sorted(plots)}, got {size!r}")
    plot, ylabel = plots[size]
    new_axes = ax is None
    fig, ax = _axes(ax)
    partial = getattr(error, "funnel", None)
    knot = getattr(error, "knot", None)
    if partial is not None:
        plot(partial, ax=ax, labels=[label], log=log, time_scale=time_scale, time_label=time_label)
    problem = problem if problem is not None else getattr(partial, "problem", None)
    if knot is not None and problem is not None and knot + 1 < len(problem.t):
        ax.axvspan(time_scale * problem.t[knot], time_scale * problem.t[knot + 1], color="C3", alpha=0.3,
                   label=f"step {knot} → {knot + 1}: not certified")
        ax.set_xlim(time_scale * problem.t[0], time_scale * problem.t[-1])
    if new_axes:  # on given axes, keep their labels (e.g. plot_rho's)
        ax.set_xlabel(time_label)
        ax.set_ylabel(ylabel)
    ax.legend()
    return fig, ax
