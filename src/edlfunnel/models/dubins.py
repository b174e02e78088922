"""The Dubins car: a unicycle at constant speed steered by its turn rate (paper Figure 2).

State x = (x, y, θ) in m, m, rad; control u = ω, the turn rate in rad/s; speed v in m/s;
optionally an additive wind w = (w_x, w_y) in m/s:

.. math:: \\dot x = v\\cos\\theta + w_x, \\quad \\dot y = v\\sin\\theta + w_y, \\quad \\dot\\theta = \\omega.
"""

from __future__ import annotations

import sympy as sp

from ..systems import System

__all__ = ["dubins_car"]


def dubins_car(speed=1.0, wind=False):
    """The Dubins car as a :class:`~edlfunnel.systems.System`.

    Parameters
    ----------
    speed : float
        Forward speed v (m/s), positive.
    wind : bool
        Add the wind disturbance w = (w_x, w_y) (m/s).

    Returns
    -------
    System
        n = 3 (x, y in m, θ in rad), m = 1 (ω in rad/s), p = 2 with wind, else 0.

    Examples
    --------
    >>> import numpy as np
    >>> dubins_car(2.0).f(np.array([0.0, 0.0, 0.0]), np.array([0.5]))
    array([2. , 0. , 0.5])
    """
    if not speed > 0:
        raise ValueError(f"speed must be positive, got {speed}")
    x, y, theta, omega, wx, wy = sp.symbols("x y theta omega w_x w_y")
    v = sp.Float(speed)
    if not wind:
        return System.from_sympy([x, y, theta], [omega], [v * sp.cos(theta), v * sp.sin(theta), omega], name="dubins")
    dynamics = [v * sp.cos(theta) + wx, v * sp.sin(theta) + wy, omega]
    return System.from_sympy([x, y, theta], [omega], dynamics, disturbance=[wx, wy], name="dubins with wind")
