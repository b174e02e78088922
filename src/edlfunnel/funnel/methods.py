"""One front door to every funnel solver: ``compute_funnel(problem, method=..., options=...)``.

In the way of :func:`scipy.optimize.minimize`, the method is named and its options are an
options object (or keyword overrides); every method returns a :class:`~.result.Funnel`.
The named solvers (:func:`~.sampling_sos.sampling_sos` and the others) remain the usual
way to call one method.
"""

from __future__ import annotations

from .linear import linear_ellipsoid
from .monte_carlo import monte_carlo
from .multiplier_sos import multiplier_sos
from .options import LinearEllipsoidOptions, MonteCarloOptions, MultiplierSOSOptions, SamplingSOSOptions
from .sampling_sos import sampling_sos

__all__ = ["compute_funnel", "METHODS"]

#: Method name → (solver, options class).
METHODS = {
    "sampling_sos": (sampling_sos, SamplingSOSOptions),
    "multiplier_sos": (multiplier_sos, MultiplierSOSOptions),
    "monte_carlo": (monte_carlo, MonteCarloOptions),
    "linear_ellipsoid": (linear_ellipsoid, LinearEllipsoidOptions),
}


def compute_funnel(problem, method="sampling_sos", options=None, **overrides):
    """Compute a funnel with the named method.

    Parameters
    ----------
    problem : FunnelProblem
    method : {"sampling_sos", "multiplier_sos", "monte_carlo", "linear_ellipsoid"}
    options : options object of the method, optional
        :class:`~.options.SamplingSOSOptions`, :class:`~.options.MultiplierSOSOptions`,
        :class:`~.options.MonteCarloOptions` or :class:`~.options.LinearEllipsoidOptions`.
    **overrides
        Options by name.

    Returns
    -------
    Funnel

    Raises
    ------
    ValueError
        For an unknown method.

    Examples
    --------
    >>> from edlfunnel.scenarios import dubins
    >>> compute_funnel(dubins(n_knots=5), "monte_carlo", n_trajectories=50).method
    'monte_carlo'
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {tuple(METHODS)}, got {method!r}")
    solver, _ = METHODS[method]
    return solver(problem, options, **overrides)
