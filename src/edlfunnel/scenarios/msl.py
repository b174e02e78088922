r"""The MSL entry scenario of the paper's "Simulation Results": the funnel problems and their sets.

When to use what
----------------
* :func:`msl_entry` is what the funnel chapters call: it loads the cached optimised
  reference (:func:`~edlfunnel.scenarios.msl_reference.load_msl_reference`, in
  milliseconds), computes TVLQR along it and returns a
  :class:`~edlfunnel.funnel.FunnelProblem` in the **scaled** coordinates of
  :class:`~edlfunnel.models.entry.EntryScaling`, with the MSL-size sets.
* :func:`msl_entry_funnel` is the reduced problem of the book's fixed-shape entry funnel.
* :func:`parachute_goal` is a goal set at parachute deploy, for backward funnels.
* :data:`MSL_DISPERSIONS`, :data:`MSL_CERTIFIED_DENSITY` and :data:`ENTRY_LIMITS` are
  the sets and limits the chapters quote.

The reference and its optimisation are in :mod:`~edlfunnel.scenarios.msl_reference`; the
tables that read a funnel in physical units in :mod:`~edlfunnel.scenarios.msl_analysis`.

TVLQR and sets (scaled coordinates)
-----------------------------------
Bryson weights Q = diag(1/δx²) with δx = (5 km, 5 km, 5 km, 50 m/s, 2°, 2°)
(positions as arc lengths), R = 1/(10°)², Q_f = Q, all converted to the scaled
units. (Tighter tolerances or Q_f = 10 Q give gains above 10⁴ rad per scaled unit near
the parachute point, where the along-track position at fixed time is barely
controllable, and the linear feedback then leaves its domain of validity; with these
weights a 2 km / 0.1° / 5 m/s entry error ends within 1 km of the target instead of 29 km
open loop.) Initial set: axis-aligned ellipsoid with semi-axes 1 km (radius and both
horizontal directions: ≈ 1.7 km in the worst corner), 3 m/s, 0.05° in γ and ψ. Disturbance
set W over w = (w_ρ, w_V): semi-axes 0.2 (±20 % density) and 0.2 m/s² of along-track
specific force (unmodelled winds/drag, ≈ 5 % of Mars surface gravity), scaled.
"""

from __future__ import annotations

import math

import numpy as np

from ..ellipsoids import Ellipsoid
from ..funnel.problem import FunnelProblem
from ..lqr import tvlqr
from ..models.entry import EntryModel, entry_system
from .msl_reference import MSLEntrySpec, load_msl_reference

__all__ = [
    "msl_entry",
    "msl_entry_funnel",
    "MSL_DISPERSIONS",
    "MSL_CERTIFIED_DENSITY",
    "ENTRY_LIMITS",
    "parachute_goal",
]

#: MSL-size entry-interface dispersions (semi-axes: m, m, m, m/s, rad, rad), the defaults of
#: :func:`msl_entry`.
MSL_DISPERSIONS = (1e3, 1e3, 1e3, 3.0, math.radians(0.05), math.radians(0.05))

#: The largest relative density range (semi-axis of w_ρ) of our runs with which the
#: shape-optimised funnel (order 2, windows of 30 knots) from the MSL-size dispersions and
#: 0.2 m/s² along track certifies from entry interface to parachute deploy: measured on
#: 2026-12-20, ±5 %, ±6 % and ±7 % certify (±7 %: 29 s on two cores in the bench), ±8 %
#: stops at step 118, ±10 % at 56, ±12 % at 50, ±15 % at 47 and the MSL-size ±20 % at 43–44
#: (where the warm-started solver's path decides). The entry chapter certifies it and reruns
#: the wider ranges.
MSL_CERTIFIED_DENSITY = 0.07

#: The design limits of the study's reference (:class:`MSLEntrySpec`), SI: W/m² and Earth g.
ENTRY_LIMITS = {"heat_rate": MSLEntrySpec.heat_rate_max, "g_load": MSLEntrySpec.g_load_max}


def msl_entry(
    reference=None,
    state_tolerance=(5e3, 5e3, 5e3, 50.0, math.radians(2.0), math.radians(2.0)),
    bank_tolerance=math.radians(10.0),
    final_weight=1.0,
    initial_deviation=MSL_DISPERSIONS,
    disturbance_bounds=(0.2, 0.2),
    model=None,
):
    """The Mars entry funnel problem of the paper (MSL reference, TVLQR, uncertainty sets).

    Parameters
    ----------
    reference : Trajectory, optional
        Reference in scaled coordinates (default the cached optimised one).
    state_tolerance : tuple of 6 float
        Bryson tolerances δx (m for r and for the arc lengths R·θ, R·φ; m/s; rad, rad):
        Q = diag(1/δx²) in scaled units.
    bank_tolerance : float
        rad; R = 1/δσ².
    final_weight : float
        Q_f = final_weight · Q.
    initial_deviation : tuple of 6 float
        Semi-axes of the initial ellipsoid (same units as ``state_tolerance``).
    disturbance_bounds : tuple of 2 float
        Semi-axes of W: relative density error, along-track specific force (m/s²).
    model : EntryModel, optional
        Default the model the cached reference was computed with.

    Returns
    -------
    FunnelProblem
        System, reference, P and K in scaled coordinates (see
        :class:`~edlfunnel.models.entry.EntryScaling`).

    Raises
    ------
    ValueError
        If a tolerance or semi-axis is not positive and finite.

    Examples
    --------
    >>> problem = msl_entry()
    >>> problem.P.shape, problem.K.shape, problem.disturbance_set.dim
    ((121, 6, 6), (121, 1, 6), 2)
    """
    model = EntryModel() if model is None else model
    scale = model.scaling
    arrays = {}
    for name, value, size in (("state_tolerance", state_tolerance, 6), ("initial_deviation", initial_deviation, 6),
                              ("disturbance_bounds", disturbance_bounds, 2)):
        a = np.asarray(value, float)
        if a.shape != (size,) or not np.all(np.isfinite(a)) or np.any(a <= 0):
            raise ValueError(f"{name} must be {size} positive finite numbers, got {value}")
        arrays[name] = a
    for name, value in (("bank_tolerance", bank_tolerance), ("final_weight", final_weight)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be positive and finite, got {value}")
    if reference is None:
        reference, _ = load_msl_reference()
    system = entry_system(model)
    # Tolerances to scaled units: r by R, arc lengths R·θ and R·φ to angles, V by √(μ/R).
    to_scaled = np.array([1 / scale.length, 1 / model.planet.radius, 1 / model.planet.radius,
                          1 / scale.speed, 1.0, 1.0])
    dx = arrays["state_tolerance"] * to_scaled
    Q = np.diag(1.0 / dx**2)
    R = np.array([[1.0 / bank_tolerance**2]])
    P, K = tvlqr(system, reference, Q, R, final_weight * Q)
    semi = arrays["initial_deviation"] * to_scaled
    # Semi-axes a_i of {½ xᵀ M x ≤ 1} give M = diag(2 / a_i²) (the ½ of the slices).
    initial_set = Ellipsoid(np.diag(2.0 / semi**2))
    w_semi = scale.disturbance_to_scaled(arrays["disturbance_bounds"])
    disturbance_set = Ellipsoid(np.diag(2.0 / w_semi**2))
    return FunnelProblem(system, reference, P, K, initial_set, disturbance_set)


def msl_entry_funnel(dispersion_scale=0.1, disturbance_bounds=(0.02, 0.02)):
    """The reduced entry problem of the book's fixed-shape entry funnel (the paper's Figure 3).

    :func:`msl_entry` with the initial set scaled to ``dispersion_scale`` × MSL_DISPERSIONS
    and the disturbance set W of semi-axes ``disturbance_bounds`` (±2 % density, 0.02 m/s²).
    With the paper's fixed TVLQR shapes, ``sampling_sos(problem, order=2)`` certifies the
    exact RK4 step from entry interface to parachute deploy at these sets; measured on
    larger ones, the rigorous Taylor remainder of the order-2 model grows past the slices
    near peak deceleration (0.2× dispersions fail at step 53, 0.15× end 3.1× above the
    Taylor-model-only levels, 0.1× end 1.5× above). The MSL-size sets of
    :func:`msl_entry` need the shape-optimised funnel (``shapes="optimized"``).

    Parameters
    ----------
    dispersion_scale : float
        Fraction of the MSL-size dispersions.
    disturbance_bounds : tuple of 2 float
        Relative density error and along-track specific force (m/s²).

    Returns
    -------
    FunnelProblem
    """
    if not (np.isfinite(dispersion_scale) and dispersion_scale > 0):
        raise ValueError(f"dispersion_scale must be positive, got {dispersion_scale}")
    deviation = tuple(dispersion_scale * np.asarray(MSL_DISPERSIONS))
    return msl_entry(initial_deviation=deviation, disturbance_bounds=disturbance_bounds)



def parachute_goal(problem, downrange=5e3, crossrange=5e3, altitude=1e3, speed=50.0,
                   flight_path=math.radians(5.0), heading=math.radians(5.0), model=None):
    """A goal set of final deviations at parachute deploy, for a backward entry funnel.

    The ellipsoid Σ (yᵢ / aᵢ)² ≤ 1 in the local quantities y at the reference's last knot:
    altitude, downrange and crossrange (along and across the final heading ψ_N, from the
    longitude and latitude deviations: east = R cos φ δθ, north = R δφ, to first order in
    the deviation), speed, flight-path angle and heading.

    Parameters
    ----------
    problem : FunnelProblem
        An entry problem (:func:`msl_entry`, scaled coordinates).
    downrange, crossrange, altitude : float
        Semi-axes, m.
    speed : float
        m/s.
    flight_path, heading : float
        rad.
    model : EntryModel, optional

    Returns
    -------
    Ellipsoid
        Of deviations x̄ (scaled), centred at 0: the ``goal`` of ``sampling_sos(...,
        direction="backward")``.
    """
    model = EntryModel() if model is None else model
    semi = np.array([altitude, downrange, crossrange, speed, flight_path, heading], dtype=float)
    if not np.all(np.isfinite(semi)) or np.any(semi <= 0):
        raise ValueError(f"every semi-axis must be positive and finite, got {semi}")
    final = model.scaling.state_to_physical(problem.reference.x[-1])
    radius, latitude, psi = model.planet.radius, final[2], final[5]
    units = model.scaling.state_units
    # Rows: altitude, downrange, crossrange, speed, γ, ψ per unit of the scaled deviation.
    east, north = np.zeros(6), np.zeros(6)
    east[1], north[2] = radius * math.cos(latitude) * units[1], radius * units[2]
    local = np.zeros((6, 6))
    local[0, 0] = units[0]
    local[1] = math.cos(psi) * east + math.sin(psi) * north
    local[2] = -math.sin(psi) * east + math.cos(psi) * north
    local[3, 3], local[4, 4], local[5, 5] = units[3], units[4], units[5]
    weighted = local / semi[:, None]
    return Ellipsoid(2.0 * weighted.T @ weighted)
