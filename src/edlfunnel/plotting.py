"""Figures of funnels: ρ versus time, 2-D shadows of the slices, and the 3-D tube.

Every function takes ``ax=None`` (a new figure is made) and returns ``(fig, ax)``.
Styling is applied only inside :func:`plot_style`, never on import.
"""

from __future__ import annotations

import contextlib

import matplotlib.pyplot as plt
import numpy as np

from ._entry_plots import plot_entry_profile

__all__ = ["plot_style", "plot_rho", "plot_shadows", "plot_tube", "plot_entry_profile"]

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
