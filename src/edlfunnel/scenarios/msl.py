r"""The MSL entry scenario of the paper's "Simulation Results": reference, TVLQR, sets.

When to use what
----------------
* :func:`msl_entry` is what the funnel chapters call: it loads the cached optimised
  reference (``data/msl_reference.npz``, loads in milliseconds), computes TVLQR along
  it and returns a :class:`~edlfunnel.funnel.FunnelProblem` in the **scaled**
  coordinates of :class:`~edlfunnel.models.entry.EntryScaling`.
* :func:`compute_msl_reference` re-runs the trajectory optimisation (≈ 10-30 s) from an
  :class:`MSLEntrySpec`; :func:`save_msl_reference` writes the cache.
* :func:`msl_comparison_table` sets a trajectory's key numbers beside MSL as flown.

The reference
-------------
Entry interface at 125 km altitude, planet-relative V = 5.845 km/s, γ = −15.474°,
heading east from (0°, 0°). Parachute deploy at 10 km altitude, 632 km downrange and
8 km crossrange (north). Free final time (SCvx time dilation on a fixed 121-knot grid,
one RK4 step per interval). Control: bank angle σ with |σ| ≤ 150° and bank rate
|σ̇| ≤ 20°/s (of the order of MSL's bank-reversal rate). Path constraints at every knot:
stagnation-point heat rate (Sutton–Graves, r_n = 1.1 m) ≤ 70 W/cm² and sensed
deceleration ≤ 13 Earth g; both are stated design limits of this study (MSL's
aeroheating margins were set at the shoulder, well above the stagnation-point value;
13 g keeps the load inside MSL's 10-15 g flown range). With these limits neither path
constraint is active on the reference (peaks 59.6 W/cm² and 12.4 g); a 58 W/cm² limit is
active and met (tested). Cost (eq. (trajopt_cost)):
:math:`\tfrac12\sum_k (\Delta\sigma_k/5°)^2 + \tfrac12\sum_k (\sigma_k / 90°)^2`, i.e.
a smooth bank profile that flies as much lift up as the range target allows.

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

import contextlib
import dataclasses
import json
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from ..ellipsoids import Ellipsoid
from ..funnel.problem import FunnelProblem
from ..lqr import tvlqr
from ..models.entry import (EntryModel, downrange_crossrange, entry_expressions, entry_outputs, entry_profile,
                            entry_state, entry_system, longitude_latitude)
from ..trajectory import Trajectory, rollout
from ..trajopt import PathConstraint, TrajOptOptions, TrajOptProblem, solve_trajopt

__all__ = [
    "MSLEntrySpec",
    "MSL_AS_FLOWN",
    "msl_entry",
    "msl_entry_funnel",
    "MSL_DISPERSIONS",
    "MSL_CERTIFIED_DENSITY",
    "compute_msl_reference",
    "load_msl_reference",
    "save_msl_reference",
    "msl_comparison_table",
    "ENTRY_QUANTITIES",
    "ENTRY_LIMITS",
    "entry_bounds",
    "entry_output_bounds",
    "entry_envelope",
    "parachute_goal",
]

_DATA_FILE = "msl_reference.npz"  # in the package's data directory (package data of edlfunnel)

#: Duration of the constant-bank flights of the initial guess, in scaled time units (one
#: unit is EntryScaling.time, 956 s on Mars): MSL-class entries reach 10 km after 250-350 s,
#: so a flight that has not reached the target altitude by then never will.
_GUESS_HORIZON = 1.0

#: RK4 steps of those flights over the horizon (about 1 s each on Mars, well inside RK4's
#: accuracy for the entry dynamics; the guess only has to be roughly right).
_GUESS_STEPS = 1000

#: Bisection steps on the bank magnitude and on the reversal time: 2^-20 of the bracket
#: (about 1.4e-4 deg of bank, 3e-4 s of reversal time) is far below what the optimiser
#: then corrects.
_BISECTION_STEPS = 20

#: The bank reversal of the final guess is flown at this fraction of the bank-rate limit,
#: so that the guess is strictly inside the optimiser's rate constraint
#: |σ_{k+1} − σ_k| ≤ σ̇_max Δt_k on the knot grid, with room for the free final time (the
#: time dilation) to shorten Δt_k by up to 10 % without making the guess infeasible.
_GUESS_RATE_MARGIN = 0.9

#: MSL as flown (Way et al., AAS 13-420, 2013; cite Way2013): entry-to-parachute time,
#: peak sensed deceleration, speed at parachute deploy.
MSL_AS_FLOWN = {
    "entry_to_parachute_s": (260.0, 290.0),
    "peak_deceleration_g": (10.0, 15.0),
    "parachute_speed_mps": (300.0, 500.0),
}


@dataclass(frozen=True)
class MSLEntrySpec:
    """Entry interface, parachute target, limits and transcription of the MSL reference.

    All quantities SI (m, m/s, rad, W/m², s). See the module docstring for sources.

    Parameters
    ----------
    entry_altitude : float
        Altitude of the entry interface, m (default 125 km).
    entry_speed : float
        Planet-relative speed at the entry interface, m/s.
    entry_flight_path : float
        Flight-path angle γ at the entry interface, rad (negative: descending).
    entry_heading : float
        Heading ψ at the entry interface, rad (0: east).
    target_altitude : float
        Altitude of the parachute target, m; below ``entry_altitude``.
    target_downrange, target_crossrange : float
        Position of the parachute target along and across the entry great circle, m
        (crossrange positive to the north).
    heat_rate_max : float
        Stagnation-point heat-rate limit (Sutton–Graves), W/m² (default 70 W/cm²).
    g_load_max : float
        Sensed-deceleration limit, Earth g (9.80665 m/s²).
    bank_max : float
        Bank-angle bound |σ| ≤ ``bank_max``, rad.
    bank_rate_max : float
        Bank-rate bound |σ̇| ≤ ``bank_rate_max``, rad/s.
    num_knots : int
        Knots of the transcription grid, ≥ 3.
    bank_rate_weight : float
        Weight of ½ (Δσ_k)² in the cost, rad⁻² (default 1 / (5°)²).
    bank_weight : float
        Weight of ½ σ_k² in the cost, rad⁻² (default 1 / (90°)²).
    model : EntryModel
        Planet, vehicle and atmosphere; must be scaled.

    Raises
    ------
    ValueError
        If a limit or an entry quantity is negative or not finite, the target is not
        below the entry interface, ``num_knots`` < 3, or ``model`` is not scaled.
    """

    entry_altitude: float = 125e3
    entry_speed: float = 5845.0
    entry_flight_path: float = math.radians(-15.474)
    entry_heading: float = 0.0
    target_altitude: float = 10e3
    target_downrange: float = 632e3
    target_crossrange: float = 8e3
    heat_rate_max: float = 70e4
    g_load_max: float = 13.0
    bank_max: float = math.radians(150.0)
    bank_rate_max: float = math.radians(20.0)
    num_knots: int = 121
    bank_rate_weight: float = 1.0 / math.radians(5.0) ** 2
    bank_weight: float = 1.0 / math.radians(90.0) ** 2
    model: EntryModel = field(default_factory=EntryModel)

    def __post_init__(self):
        for name in ("entry_altitude", "entry_speed", "target_altitude", "heat_rate_max", "g_load_max",
                     "bank_max", "bank_rate_max"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and non-negative, got {value}")
        for name in ("entry_flight_path", "entry_heading", "target_downrange", "target_crossrange"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite")
        if self.target_altitude >= self.entry_altitude:
            raise ValueError("target_altitude must be below entry_altitude")
        if int(self.num_knots) != self.num_knots or self.num_knots < 3:
            raise ValueError(f"num_knots must be an integer >= 3, got {self.num_knots}")
        if not self.model.scaled:
            raise ValueError("model must be scaled (the optimiser and the funnels work in scaled units)")

    def initial_state(self):
        """Entry-interface state in scaled coordinates, shape (6,)."""
        return entry_state(self.entry_altitude, self.entry_speed, self.entry_flight_path,
                           self.entry_heading, model=self.model)

    def target_state(self):
        """(r, θ, φ) of the parachute target, scaled, shape (3,).

        The point at ``target_downrange`` and ``target_crossrange`` along the great circle
        of the entry interface and its heading
        (:func:`~edlfunnel.models.entry.longitude_latitude`, the inverse of
        :func:`~edlfunnel.models.entry.downrange_crossrange`), at ``target_altitude``.
        """
        theta, phi = longitude_latitude(self.target_downrange, self.target_crossrange, self.initial_state(),
                                        model=self.model)
        r = (self.model.planet.radius + self.target_altitude) / self.model.scaling.length
        return np.array([r, float(theta), float(phi)])


def _banked_controls(bank, reversal, t, rate):
    """|σ| = bank with one rate-limited reversal from −sign to +sign at ``reversal`` (scaled time)."""
    ramp = np.clip((t - reversal) * rate / (2 * abs(bank)) + 0.5, 0.0, 1.0) if bank else np.zeros_like(t)
    return bank * (1.0 - 2.0 * ramp)


def _fly(spec, system, x0, bank, reversal=np.inf):
    """Fly a bank profile to the target altitude: (trajectory, downrange, crossrange) or None."""
    model = spec.model
    t = np.linspace(0.0, _GUESS_HORIZON, _GUESS_STEPS + 1)
    rate = spec.bank_rate_max * model.scaling.time
    u = _banked_controls(bank, reversal, t, rate)
    r_stop = (model.planet.radius + spec.target_altitude) / model.scaling.length
    traj = rollout(system, x0, t, u[:, None], stop=lambda x: x[0] - r_stop)
    # The event fired iff the flight ended early (or exactly at the horizon, below r_stop); the
    # interpolated end state itself may lie a little above r_stop.
    if traj.t[-1] == t[-1] and traj.x[-1, 0] > r_stop:
        return None
    prof = entry_profile(traj, model=model)
    return traj, prof.downrange_km.iloc[-1] * 1e3, prof.crossrange_km.iloc[-1] * 1e3


def _initial_guess(spec, system, x0):
    """Bank-magnitude bisection on downrange, then one reversal placed by bisection on crossrange."""
    sign = -1.0  # σ < 0 turns left (north when heading east), then reverse to σ > 0
    lift_up = _fly(spec, system, x0, 0.0)
    lift_down = _fly(spec, system, x0, spec.bank_max)
    if lift_up is None or lift_down is None:
        horizon_s = _GUESS_HORIZON * spec.model.scaling.time
        raise ValueError(f"target_altitude is not reached within {horizon_s:.0f} s of flight")
    if not lift_down[1] <= spec.target_downrange <= lift_up[1]:
        raise ValueError(
            f"target_downrange = {spec.target_downrange / 1e3:.1f} km is unreachable: constant-bank "
            f"flights reach {lift_down[1] / 1e3:.1f}-{lift_up[1] / 1e3:.1f} km"
        )
    lo, hi = 0.0, spec.bank_max
    for _ in range(_BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _fly(spec, system, x0, mid)[1] > spec.target_downrange else (lo, mid)
    bank = sign * 0.5 * (lo + hi)
    traj, _, cross_none = _fly(spec, system, x0, bank)
    tf = traj.t[-1]
    _, _, cross_all = _fly(spec, system, x0, bank, reversal=0.0)
    lo, hi = 0.0, tf  # reversal time: crossrange goes from cross_all (early) to cross_none (late)
    if (cross_all - spec.target_crossrange) * (cross_none - spec.target_crossrange) < 0:
        for _ in range(_BISECTION_STEPS):
            mid = 0.5 * (lo + hi)
            cross = _fly(spec, system, x0, bank, reversal=mid)[2]
            lo, hi = (mid, hi) if (cross - spec.target_crossrange) * (cross_all - spec.target_crossrange) > 0 else (lo, mid)
        reversal = 0.5 * (lo + hi)
    else:
        reversal = np.inf
    traj, _, _ = _fly(spec, system, x0, bank, reversal=reversal)
    tf = traj.t[-1]
    t = np.linspace(0.0, tf, spec.num_knots)
    u = _banked_controls(bank, reversal, t, _GUESS_RATE_MARGIN * spec.bank_rate_max * spec.model.scaling.time)
    return rollout(system, x0, t, u[:, None])


def _path_constraint(model, key, upper, name):
    def function(x):
        values, grads = entry_outputs(x, model=model, gradient=True)
        return values[key], grads[key]

    return PathConstraint(name=name, function=function, upper=upper)


def compute_msl_reference(spec=MSLEntrySpec(), options=None, verbose=False):
    """Optimise the MSL reference trajectory (SCvx, see :mod:`edlfunnel.trajopt`).

    Parameters
    ----------
    spec : MSLEntrySpec
    options : TrajOptOptions, optional
    verbose : bool
        Print one log line per SCvx iteration.

    Returns
    -------
    TrajOptResult
        Trajectory in scaled coordinates of ``spec.model``.

    Raises
    ------
    ValueError
        If the target downrange is outside what constant-bank flights reach
        (``target_downrange`` unreachable), or if the optimiser does not reach a feasible
        trajectory (terminal miss or constraint violation above tolerance).
    """
    model = spec.model
    system = entry_system(model)
    x0 = spec.initial_state()
    guess = _initial_guess(spec, system, x0)
    tf = guess.t[-1]
    scale = model.scaling
    km = 1e3 / scale.length
    # Normalisation of the SCvx variables and trust region: the size of a typical correction
    # per iteration (a few km of altitude, tens of km along the ground, 100 m/s, degrees of
    # flight-path angle and heading, 30 deg of bank, 5 % of the flight time). The final time
    # may move by half the guess's either way, far more than the optimiser needs.
    problem = TrajOptProblem(
        system=system,
        x0=x0,
        num_knots=spec.num_knots,
        final_time=tf,
        final_time_bounds=(0.5 * tf, 1.5 * tf),
        R=np.array([[spec.bank_weight]]),
        R_rate=np.array([[spec.bank_rate_weight]]),
        u_lower=np.array([-spec.bank_max]),
        u_upper=np.array([spec.bank_max]),
        rate_max=np.array([spec.bank_rate_max * scale.time]),
        terminal_indices=(0, 1, 2),
        terminal_values=spec.target_state(),
        path_constraints=(
            _path_constraint(model, "heat_rate", spec.heat_rate_max, "heat_rate"),
            _path_constraint(model, "g_load", spec.g_load_max, "g_load"),
        ),
        state_scale=np.array([5 * km, 50 * km, 50 * km, 100.0 / scale.speed, math.radians(1.0), math.radians(3.0)]),
        final_time_scale=0.05 * tf,
        control_scale=np.array([math.radians(30.0)]),
    )
    # A unit trust radius in the normalised variables above; an L1 penalty of 1e3 on the
    # normalised defects outweighs the cost (of order one) so the iterates become feasible;
    # 1e-6 relative decrease and normalised violation are far below what the funnels resolve.
    options = options or TrajOptOptions(trust_radius=1.0, penalty=1e3, max_iterations=100, verbose=verbose,
                                        tolerance=1e-6, feasibility_tolerance=1e-6)
    if verbose and not options.verbose:
        options = dataclasses.replace(options, verbose=True)
    result = solve_trajopt(problem, guess, options)
    # A normalised violation of 1e-3 is 5 m of altitude or 50 m along the ground at the target
    # (state_scale above), or 0.1 % of a path limit: beyond that the target or a limit is missed.
    if result.report.constraint_violation > 1e-3:
        raise ValueError(
            f"the MSL target is unreachable under the stated limits or the optimiser failed: "
            f"normalised violation {result.report.constraint_violation:.3g} ({result.report.status})"
        )
    return result


def _data_path():
    return resources.files("edlfunnel").joinpath("data").joinpath(_DATA_FILE)


def save_msl_reference(result, spec=MSLEntrySpec(), path=None):
    """Write a :func:`compute_msl_reference` result to ``path`` (default the package cache).

    Parameters
    ----------
    result : TrajOptResult
        From :func:`compute_msl_reference`; its trajectory and report are stored.
    spec : MSLEntrySpec, optional
        The spec the result was computed from, stored as metadata (default
        ``MSLEntrySpec()``).
    path : str or pathlib.Path, optional
        Destination ``.npz`` file (default the package cache).

    Returns
    -------
    pathlib.Path
        Where the file was written.
    """
    path = Path(str(_data_path())) if path is None else Path(path)
    report = result.report
    meta = {
        "spec": {k: v for k, v in dataclasses.asdict(spec).items() if k != "model"},
        "model": repr(spec.model),
        "method": report.method,
        "status": report.status,
        "iterations": report.iterations,
        "cost": report.cost,
        "constraint_violation": report.constraint_violation,
        "time_s": report.time_s,
    }
    traj = result.trajectory
    np.savez_compressed(path, t=traj.t, x=traj.x, u=traj.u, meta=json.dumps(meta))
    return path


def load_msl_reference(path=None):
    """The cached MSL reference: (Trajectory in scaled coordinates, metadata dict).

    Parameters
    ----------
    path : str or pathlib.Path, optional
        An ``.npz`` file written by :func:`save_msl_reference` (default the package
        cache ``data/msl_reference.npz``).

    Returns
    -------
    trajectory : Trajectory
        Scaled coordinates of the cached spec's model.
    meta : dict
        The spec (SI), the model's repr, and the optimiser's method, status, iterations,
        cost, constraint violation and run time.

    Examples
    --------
    >>> ref, meta = load_msl_reference()
    >>> ref.n_knots, meta["spec"]["target_downrange"]
    (121, 632000.0)
    """
    source = _data_path() if path is None else Path(path)
    with resources.as_file(source) if path is None else contextlib.nullcontext(source) as file:
        with np.load(file) as data:
            traj = Trajectory(data["t"], data["x"], data["u"])
            meta = json.loads(str(data["meta"]))
    return traj, meta


def msl_entry(
    reference=None,
    state_tolerance=(5e3, 5e3, 5e3, 50.0, math.radians(2.0), math.radians(2.0)),
    bank_tolerance=math.radians(10.0),
    final_weight=1.0,
    initial_deviation=(1e3, 1e3, 1e3, 3.0, math.radians(0.05), math.radians(0.05)),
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


def msl_comparison_table(profile):
    """Key numbers of an entry profile beside MSL as flown (Way et al. 2013).

    Parameters
    ----------
    profile : pandas.DataFrame
        From :func:`~edlfunnel.models.entry.entry_profile`.

    Returns
    -------
    pandas.DataFrame
        Rows: entry-to-parachute time (s), peak deceleration (Earth g), parachute-deploy
        speed (m/s), peak heat rate (W/cm²), heat load (J/cm²), downrange and crossrange
        (km); columns ``this reference`` and ``MSL as flown (Way et al. 2013)``.

    References
    ----------
    Way2013
    """
    flown = MSL_AS_FLOWN
    rows = [
        ("entry to parachute (s)", profile.time_s.iloc[-1] - profile.time_s.iloc[0],
         "%g-%g" % flown["entry_to_parachute_s"]),
        ("peak deceleration (Earth g)", profile.g_load.max(), "%g-%g" % flown["peak_deceleration_g"]),
        ("speed at 10 km (m/s)", 1e3 * profile.speed_kmps.iloc[-1], "a few hundred"),
        ("peak stagnation heat rate (W/cm²)", profile.heat_rate_W_cm2.max(), "-"),
        ("heat load (J/cm²)", profile.heat_load_J_cm2.iloc[-1], "-"),
        ("downrange (km)", profile.downrange_km.iloc[-1], "-"),
        ("crossrange (km)", profile.crossrange_km.iloc[-1], "-"),
    ]
    return pd.DataFrame(
        # Two decimals: the table is read by people, and the flown values have fewer.
        {"this reference": [round(float(r[1]), 2) for r in rows],
         "MSL as flown (Way et al. 2013)": [r[2] for r in rows]},
        index=[r[0] for r in rows],
    )


#: What an EDL engineer reads off a funnel, per knot: the name, its unit, and the factor
#: from SI to that unit.
ENTRY_QUANTITIES = {
    "altitude": ("km", 1e-3),
    "downrange": ("km", 1e-3),
    "crossrange": ("km", 1e-3),
    "speed": ("m/s", 1.0),
    "flight_path": ("deg", 180.0 / math.pi),
    "heat_rate": ("W/cm²", 1e-4),
    "g_load": ("g", 1.0),
    "dynamic_pressure": ("kPa", 1e-3),
}

#: The design limits of the study's reference (:class:`MSLEntrySpec`), SI: W/m² and Earth g.
ENTRY_LIMITS = {"heat_rate": MSLEntrySpec.heat_rate_max, "g_load": MSLEntrySpec.g_load_max}


def _entry_state_quantities(x, origin, model):
    """Altitude, downrange, crossrange (m), speed (m/s) and flight-path angle (rad) of scaled states (..., 6)."""
    physical = model.scaling.state_to_physical(x)
    downrange, crossrange = downrange_crossrange(x, origin, model)
    return {"altitude": physical[..., 0] - model.planet.radius, "downrange": downrange, "crossrange": crossrange,
            "speed": physical[..., 3], "flight_path": physical[..., 4]}


#: Quantities of :func:`entry_bounds` whose extents are linearised at the reference
#: (arc lengths), not rigorous bounds.
LINEARISED_QUANTITIES = ("downrange", "crossrange")


def _entry_state_bounds(funnel, model, origin):
    """Per-knot ± extents of a funnel's slices in physical units: altitude, downrange, crossrange, speed, γ.

    The extents of :func:`entry_bounds`; ``model`` an EntryModel, ``origin`` the scaled
    state defining downrange and crossrange. Returns the long table of :func:`entry_bounds`
    without loads.
    """
    reference = funnel.reference
    nominal = _entry_state_quantities(reference.x, origin, model)
    step = 1e-7  # scaled units: central differences of arc lengths, ~1e-9 relative round-off
    gradients = {}
    for name in nominal:
        columns = []
        for i in range(6):
            e = np.zeros(6)
            e[i] = step
            plus = _entry_state_quantities(reference.x + e, origin, model)[name]
            minus = _entry_state_quantities(reference.x - e, origin, model)[name]
            columns.append((plus - minus) / (2 * step))
        gradients[name] = np.stack(columns, axis=1)  # (N, 6)
    time_s = model.scaling.time_to_physical(reference.t)
    rows = []
    for name, value in nominal.items():
        unit, factor = ENTRY_QUANTITIES[name]
        extent = funnel.extent(gradients[name])
        rows.append(pd.DataFrame({"time_s": time_s, "quantity": name, "unit": unit, "nominal": value * factor,
                                  "lower": (value - extent) * factor, "upper": (value + extent) * factor}))
    return pd.concat(rows, ignore_index=True)


def entry_bounds(funnel, model=None, origin=None, loads=True, knots=None, progress=None, **options):
    """What a funnel guarantees, per knot, in physical units: states ± the slice's extent, and certified loads.

    * Altitude, speed and flight-path angle are coordinates of the state: their extent over
      the slice {½ x̄ᵀ P x̄ ≤ ρ} is exactly ±√(2ρ eᵢᵀP⁻¹eᵢ). Downrange and crossrange
      (arc lengths along the entry's great circle) use their linearisation at the
      reference, with an error of the order of extent² / R_Mars (metres for kilometre-size
      slices).
    * Heat rate, g-load and dynamic pressure are bounded above and below over the slice
      × W by :func:`entry_output_bounds` (certified: Taylor models with rigorous remainders
      and a checked SOS certificate).

    Parameters
    ----------
    funnel : Funnel
        Of an entry problem (the six scaled states r, θ, φ, V, γ, ψ of ``model``), with its
        problem attached.
    model : EntryModel, optional
        Default the cached reference's model.
    origin : ndarray, shape (6,), optional
        The state defining downrange and crossrange (default the reference's first knot).
    loads : bool
        Include the certified loads. They are the costly part: two small SDPs (upper and
        lower bound) per knot and load, about 55 ms per knot on two cores (7 s for the 121
        knots of the book's entry funnel, measured by ``python -m benchmarks --only
        waits``; the state extents take milliseconds).
        ``knots`` bounds fewer.
    knots : sequence of int, optional
        Knots of the load bounds (default all; the state extents are always at every knot).
    progress : bool or None
        A progress bar over the load bounds (see :func:`edlfunnel.progress.progress_enabled`:
        by default shown when a person runs it, never in the book build or CI).
    **options
        Passed to :func:`entry_output_bounds` (``order``, ``seed``).

    Returns
    -------
    pandas.DataFrame
        One row per knot and quantity: ``time_s``, ``quantity``, ``unit``, ``nominal``,
        ``lower``, ``upper`` (in the units of :data:`ENTRY_QUANTITIES`), and ``checked``: the
        range is a rigorous bound over the slice (the exact extent of a state coordinate,
        or a load whose certificate passed its fresh-sample check); false for downrange and
        crossrange, whose extents are linearised.

    Raises
    ------
    TypeError
        If ``funnel`` is not a funnel.
    ValueError
        If the funnel is not one of an entry problem (its system does not have the entry's
        six states and two disturbances, e.g. a Dubins funnel), or on bad options.
    """
    from ..progress import progress_bar

    if not (hasattr(funnel, "reference") and hasattr(funnel, "slice")):
        raise TypeError(f"funnel must be a Funnel of an entry problem, got {type(funnel).__name__}")
    system = getattr(getattr(funnel, "problem", None), "system", None)
    states = tuple(str(s) for s in system.state) if system is not None else ()
    expected = tuple(str(s) for s in entry_expressions(EntryModel())["state"])
    if states != expected or system.p != 2:
        found = (f"system {system.name!r} with states {states} and {system.p} disturbances" if system is not None
                 else f"no problem attached (a reference of dimension {np.shape(funnel.reference.x)[-1]})")
        raise ValueError(f"entry_bounds needs a funnel of an entry problem (states {expected}, disturbances "
                         f"w_rho, w_V: ef.scenarios.msl_entry_funnel() or msl_entry()), got a funnel of {found}")
    if "sense" in options:
        raise ValueError("entry_bounds computes both senses; do not pass sense")
    model = EntryModel() if model is None else model
    origin = funnel.reference.x[0] if origin is None else np.asarray(origin, float)
    frame = _entry_state_bounds(funnel, model, origin)
    frame["checked"] = ~frame["quantity"].isin(LINEARISED_QUANTITIES)
    if not loads:
        return frame
    names = ("heat_rate", "g_load", "dynamic_pressure")
    selected = np.arange(funnel.n_knots) if knots is None else np.asarray(knots)
    # In chunks of knots, for the progress bar. Every chunk draws the same samples from the
    # same integer seed, so the bounds are those of one call over all knots.
    seed = options.pop("seed", 0)
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool):
        seed = int(np.random.default_rng(seed).integers(2**32))
    chunks = [selected[i:i + 10] for i in range(0, selected.size, 10)] if selected.ndim == 1 else [selected]
    bar = progress_bar(total=2 * len(chunks), description="entry_bounds: certified loads", progress=progress)
    upper, lower = [], []
    try:
        for chunk in chunks:
            for sense, out in (("upper", upper), ("lower", lower)):
                out.append(entry_output_bounds(funnel, names, model, knots=chunk, sense=sense, seed=seed,
                                               **options).frame)
                bar.update()
    finally:
        bar.close()
    upper, lower = pd.concat(upper, ignore_index=True), pd.concat(lower, ignore_index=True)
    time_s = model.scaling.time_to_physical(funnel.t)
    rows = []
    for name in names:
        unit, factor = ENTRY_QUANTITIES[name]
        up, low = upper[upper.output == name], lower[lower.output == name]
        rows.append(pd.DataFrame({"time_s": time_s[up.knot.to_numpy()], "quantity": name, "unit": unit,
                                  "nominal": up.nominal.to_numpy() * factor, "lower": low.bound.to_numpy() * factor,
                                  "upper": up.bound.to_numpy() * factor,
                                  "checked": up.checked.to_numpy() & low.checked.to_numpy()}))
    return pd.concat([frame] + rows, ignore_index=True)


def entry_output_bounds(funnel, outputs=("heat_rate", "g_load", "dynamic_pressure"), model=None, **options):
    """Certified bounds of the entry's loads over every slice × W (:func:`~edlfunnel.funnel.certified_output_bounds`).

    Upper bounds by default (``sense="lower"`` for lower ones).

    Parameters
    ----------
    funnel : Funnel
        Of an entry problem (with its problem attached).
    outputs : sequence of str
        Keys of :func:`~edlfunnel.models.entry.entry_expressions`: ``heat_rate`` (W/m²),
        ``g_load`` (Earth g), ``dynamic_pressure`` (Pa), ``density``, ``drag``, ``lift``.
    model : EntryModel, optional
        The model the funnel's system was built from (default the cached reference's).
    **options
        Passed on (``knots``, ``order``, ``seed``, ``sense``, …).

    Returns
    -------
    OutputBounds
        In SI units; ``summary(ENTRY_LIMITS, ...)`` states whether the limits hold.

    Examples
    --------
    The bound at the entry interface is above the nominal value:

    >>> problem = msl_entry_funnel()
    >>> from edlfunnel.funnel import linear_ellipsoid
    >>> bounds = entry_output_bounds(linear_ellipsoid(problem), outputs=("g_load",), knots=[40])
    >>> row = bounds.frame.iloc[0]
    >>> bool(row.bound > row.nominal), bool(row.checked)
    (True, True)
    """
    from ..funnel.outputs import certified_output_bounds

    expressions = entry_expressions(EntryModel() if model is None else model)
    unknown = sorted(set(outputs) - set(expressions) - {"state", "control", "disturbance", "dynamics"})
    if unknown or not outputs:
        raise ValueError(f"outputs must be among heat_rate, g_load, dynamic_pressure, density, drag, lift; "
                         f"got {list(outputs)}")
    variables = tuple(expressions["state"]) + tuple(expressions["disturbance"])
    return certified_output_bounds(funnel, variables, {name: expressions[name] for name in outputs}, **options)


def entry_envelope(trajectories, reference, w=None, model=None, origin=None):
    """Per-knot range of the same quantities over sample trajectories (a Monte Carlo envelope).

    Parameters
    ----------
    trajectories : ndarray, shape (N, S, 6)
        Scaled states at the knots (``monte_carlo(...).trajectories``).
    reference : Trajectory
        The reference the samples follow (its knot times, and its first state as the
        default ``origin``).
    w : ndarray, shape (S, 2) or (N − 1, S, 2), optional
        The disturbance of each trajectory, for the loads: held over the flight, or per
        knot interval as :func:`~edlfunnel.funnel.sampled_disturbances` gives it (the
        loads at knot k then use the w of the interval starting there, and the last knot
        that of the last interval). Default zero: the nominal atmosphere.
    model : EntryModel, optional
    origin : ndarray, shape (6,), optional
        The state defining downrange and crossrange (default ``reference.x[0]``, as in
        :func:`entry_bounds`).

    Returns
    -------
    pandas.DataFrame
        Columns as :func:`entry_bounds` (``nominal`` is the sample mean, ``lower`` and
        ``upper`` the samples' range; no ``checked``).
    """
    model = EntryModel() if model is None else model
    trajectories = np.asarray(trajectories, float)
    if trajectories.ndim != 3 or trajectories.shape[0] != reference.n_knots or trajectories.shape[2] != 6:
        raise ValueError(f"trajectories must have shape ({reference.n_knots}, S, 6), got {trajectories.shape}")
    origin = reference.x[0] if origin is None else np.asarray(origin, float)
    values = _entry_state_quantities(trajectories, origin, model)
    if w is not None:
        w = np.asarray(w, float)
        S = trajectories.shape[1]
        if w.shape == (S, 2):
            w = w[None]
        elif w.shape == (reference.n_knots - 1, S, 2):
            w = np.concatenate([w, w[-1:]])  # the last knot feels the last interval's w
        else:
            raise ValueError(f"w must have shape ({S}, 2) or ({reference.n_knots - 1}, {S}, 2), got {w.shape}")
    loads = entry_outputs(trajectories, w, model=model)
    values.update({name: loads[name] for name in ("heat_rate", "g_load", "dynamic_pressure")})
    time_s = model.scaling.time_to_physical(reference.t)
    rows = []
    for name, value in values.items():
        unit, factor = ENTRY_QUANTITIES[name]
        rows.append(pd.DataFrame({"time_s": time_s, "quantity": name, "unit": unit,
                                  "nominal": value.mean(axis=1) * factor, "lower": value.min(axis=1) * factor,
                                  "upper": value.max(axis=1) * factor}))
    return pd.concat(rows, ignore_index=True)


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
