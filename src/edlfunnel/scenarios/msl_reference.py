r"""The optimised reference trajectory of the MSL entry: its specification, optimisation and cache.

When to use what
----------------
* :func:`load_msl_reference` reads the cached reference (``data/msl_reference.npz``, the
  package data of edlfunnel; loads in milliseconds). :func:`~edlfunnel.scenarios.msl_entry`
  builds its funnel problem on it.
* :func:`compute_msl_reference` re-runs the trajectory optimisation (≈ 10-30 s) from an
  :class:`MSLEntrySpec`; :func:`save_msl_reference` writes the cache.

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

from ..models.entry import EntryModel, entry_outputs, entry_profile, entry_state, entry_system, longitude_latitude
from ..trajectory import Trajectory, rollout
from ..trajopt import PathConstraint, TrajOptOptions, TrajOptProblem, solve_trajopt

__all__ = [
    "MSLEntrySpec",
    "compute_msl_reference",
    "load_msl_reference",
    "save_msl_reference",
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

