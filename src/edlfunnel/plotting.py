"""Figures of funnels: ρ versus time, 2-D shadows of the slices, and the 3-D tube.

Every function takes ``ax=None`` (a new figure is made) and returns ``(fig, ax)``.
Styling is applied only inside :func:`plot_style`, never on import.
"""

from __future__ import annotations

import contextlib

import matplotlib.pyplot as plt
import numpy as np

from ._entry_plots import landing_footprint, plot_entry_profile, plot_footprint

__all__ = ["plot_style", "plot_rho", "plot_shadows", "plot_tube", "plot_stage_slice", "stage_derivative",
           "plot_entry_profile", "plot_footprint", "landing_footprint"]

_LABELS = {
    "sampling_sos": "sampling SOS",
    "monte_carlo": "Monte Carlo",
    "linear_ellipsoid": "linear ellipsoid",
}


@contextlib.contextmanager
def plot_style():
    """A context manager with the book's figure style (sizes, grid, fonts)."""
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


def plot_rho(funnels, ax=None, labels=None, log=False):
    """ρ_k versus time for one or several funnels on the same problem.

    Parameters
    ----------
    funnels : Funnel or sequence of Funnel
    ax : matplotlib Axes, optional
    labels : sequence of str, optional
        Legend entries (default: the method names).
    log : bool
        Logarithmic ρ axis.

    Returns
    -------
    fig, ax
    """
    funnels = [funnels] if hasattr(funnels, "rho") else list(funnels)
    fig, ax = _axes(ax)
    labels = labels or [_LABELS.get(f.method, f.method) for f in funnels]
    styles = {"sampling_sos": "-", "monte_carlo": "--", "linear_ellipsoid": ":"}
    for funnel, label in zip(funnels, labels):
        ax.plot(funnel.t, funnel.rho, styles.get(funnel.method, "-"), label=label, lw=1.8)
    if log:
        ax.set_yscale("log")
    ax.set_xlabel("time t")
    ax.set_ylabel(r"level $\rho_k$ of $\frac{1}{2}\bar{x}^T P_k \bar{x} \leq \rho_k$")
    ax.legend()
    return fig, ax


def plot_shadows(funnel, dims=(0, 1), trajectories=None, ax=None, every=1, max_trajectories=200,
                 color="C0", label=None):
    """Shadows (orthogonal projections) of the slices F_k on two state coordinates.

    Parameters
    ----------
    funnel : Funnel
    dims : pair of int
        State coordinates to project on.
    trajectories : ndarray, shape (N, S, n), optional
        Sample trajectories to overlay (e.g. ``monte_carlo(...).trajectories``).
    every : int
        Draw every ``every``-th slice.
    max_trajectories : int
        Overlay at most this many trajectories.

    Returns
    -------
    fig, ax
    """
    fig, ax = _axes(ax)
    dims = list(dims)
    if trajectories is not None:
        shown = trajectories[:, :max_trajectories, :]
        ax.plot(shown[:, :, dims[0]], shown[:, :, dims[1]], color="0.55", lw=0.4, alpha=0.5)
    for k in range(0, funnel.n_knots, every):
        outline = funnel.slice(k).project(dims).outline()
        ax.plot(outline[:, 0], outline[:, 1], color=color, lw=0.8, alpha=0.8,
                label=label if k == 0 else None)
    ax.plot(funnel.reference.x[:, dims[0]], funnel.reference.x[:, dims[1]], "k", lw=1.5, label="reference")
    ax.set_aspect("equal", adjustable="datalim")
    return fig, ax


def plot_tube(funnel, dims=(0, 1, 2), trajectories=None, ax=None, every=3, max_trajectories=100,
              resolution=16, color="C0"):
    """The funnel as a tube of ellipsoidal slices in three state coordinates.

    Each drawn slice is the 3-D shadow of F_k on ``dims``; the reference and optional
    sample trajectories run through it.

    Returns
    -------
    fig, ax
        ``ax`` is a 3-D Axes.
    """
    fig, ax = _axes(ax, projection="3d")
    dims = list(dims)
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, resolution), np.linspace(0, np.pi, resolution // 2 + 1))
    sphere = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)], axis=-1)
    for k in range(0, funnel.n_knots, every):
        shadow = funnel.slice(k).project(dims)
        surface = shadow.center + sphere @ shadow.whitening.T
        ax.plot_surface(surface[..., 0], surface[..., 1], surface[..., 2], color=color, alpha=0.15,
                        linewidth=0, shade=False)
    if trajectories is not None:
        shown = trajectories[:, :max_trajectories, :]
        for s in range(shown.shape[1]):
            ax.plot(shown[:, s, dims[0]], shown[:, s, dims[1]], shown[:, s, dims[2]], color="0.4", lw=0.4, alpha=0.5)
    ref = funnel.reference.x
    ax.plot(ref[:, dims[0]], ref[:, dims[1]], ref[:, dims[2]], "k", lw=2)
    return fig, ax


def stage_derivative(problem, k, xbar):
    """The paper's V̇_k at deviations x̄ (nominal w = 0), shape (M,).

    V̇_k(x̄) = ½ x̄ᵀ (P_{k+1} − P_k) x̄ / Δt + x̄ᵀ P_k [f_k(x*_k + x̄) − f_k(x*_k)], the time
    derivative of V along the closed loop with the finite-difference Ṗ of Appendix A.
    """
    system, ref = problem.system, problem.reference
    dt = ref.t[k + 1] - ref.t[k]
    u = ref.u[k] - xbar @ problem.K[k].T
    growth = system.f(ref.x[k] + xbar, u) - system.f(ref.x[k], ref.u[k])
    change = 0.5 * np.einsum("mi,ij,mj->m", xbar, problem.P[k + 1] - problem.P[k], xbar) / dt
    return change + np.einsum("mi,mi->m", growth, xbar @ problem.P[k])


def plot_stage_slice(problem, funnel, k, dims=(0, 3), units=(1.0, 1.0), labels=None, n_samples=40,
                     n_grid=201, seed=0, ax=None):
    """A 2-D slice of B_k with its samples, over the 0-sublevel set of V̇_k (the paper's Figure 4).

    The plane through x*_k spanned by the state coordinates ``dims`` cuts the boundary
    B_k = {V_k = ρ_k} in an ellipse (shape: the principal submatrix of P_k). Samples of
    this slice of the variety are drawn by the rescaling of the paper's eq.
    (sampling_x_bar), and V̇_k is evaluated on a grid of the plane.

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
    seed : int or numpy.random.Generator

    Returns
    -------
    fig, ax
    """
    from ._checks import as_generator

    fig, ax = _axes(ax)
    dims, units = list(dims), np.asarray(units, dtype=float)
    n = problem.system.n
    shape = problem.P[k][np.ix_(dims, dims)] / funnel.rho[k]
    extent = 1.3 * np.sqrt(2.0 * np.diag(np.linalg.inv(shape)))
    a, b = np.meshgrid(np.linspace(-extent[0], extent[0], n_grid), np.linspace(-extent[1], extent[1], n_grid))
    xbar = np.zeros((a.size, n))
    xbar[:, dims[0]], xbar[:, dims[1]] = a.ravel(), b.ravel()
    vdot = stage_derivative(problem, k, xbar).reshape(a.shape)
    ax.contourf(a / units[0], b / units[1], vdot, levels=[vdot.min(), 0.0], colors=["C2"], alpha=0.25)
    ax.contour(a / units[0], b / units[1], vdot, levels=[0.0], colors=["C2"], linewidths=1.0)
    angle = np.linspace(0.0, 2 * np.pi, 400)
    # Directions drawn in whitened coordinates (shape = C C'), so that both the outline and
    # the samples spread evenly along the very elongated ellipse of the scaled state.
    inverse_chol_t = np.linalg.inv(np.linalg.cholesky(shape)).T
    for directions, style in ((np.stack([np.cos(angle), np.sin(angle)], 1), "-"),
                              (as_generator(seed).standard_normal((n_samples, 2)), "o")):
        directions = directions @ inverse_chol_t.T
        # eq. (sampling_x_bar): a random point rescaled onto 1/2 x' (P/rho) x = 1.
        scale = np.sqrt(0.5 * np.einsum("mi,ij,mj->m", directions, shape, directions))
        points = directions / scale[:, None]
        ax.plot(points[:, 0] / units[0], points[:, 1] / units[1], style, color="C0", ms=4,
                lw=1.5, label=r"$B_k$ slice" if style == "-" else "samples")
    ax.plot([], [], color="C2", lw=6, alpha=0.25, label=r"$\dot V_k \leq 0$")
    if labels is not None:
        ax.set_xlabel(labels[0])
        ax.set_ylabel(labels[1])
    ax.legend(loc="upper right")
    return fig, ax
