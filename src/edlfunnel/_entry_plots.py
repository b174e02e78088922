"""Figures of an entry profile (altitude, speed, flight-path angle, bank, heat rate, g-load).

Keeps plotting noise out of the notebooks: one call per figure, returning the figure and
axes; no global style changes.
"""

from __future__ import annotations


__all__ = ["plot_entry_profile"]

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
