"""The Dubins car: a unicycle at constant speed steered by its turn rate (paper Figure 2).

State x = (x, y, θ) in m, m, rad; control u = ω, the turn rate in rad/s; speed v in m/s:

.. math:: \\dot x = v\\cos\\theta, \\quad \\dot y = v\\sin\\theta, \\quad \\dot\\theta = \\omega.
"""

from __future__ import annotations

import sympy as sp

from ..systems import System

__all__ = ["dubins_car"]


def dubins_car(speed=1.0):
    """The Dubins car as a :class:`~edlfunnel.systems.System`.

    Parameters
    ----------
    speed : float
        Forward speed v (m/s), positive.

    Returns
    -------
    System
        n = 3 (x, y in m, θ in rad), m = 1 (ω in rad/s), no disturbance.

    Examples
    --------
    >>> import numpy as np
    >>> dubins_car(2.0).f(np.array([0.0, 0.0, 0.0]), np.array([0.5]))
    array([2. , 0. , 0.5])
    """
    if not speed > 0:
        raise ValueError(f"speed must be positive, got {speed}")
    x, y, theta, omega = sp.symbols("x y theta omega")
    v = sp.Float(speed)
    return System.from_sympy([x, y, theta], [omega], [v * sp.cos(theta), v * sp.sin(theta), omega], name="dubins")
