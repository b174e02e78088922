"""Entry analysis: a funnel, a Monte Carlo run or a reference in an EDL engineer's quantities.

The tables the entry chapters show, each in physical units (km, m/s, deg, W/cm², Earth g,
kPa, the units of :data:`ENTRY_QUANTITIES`):

* :func:`entry_bounds`: what a funnel guarantees per knot, the states ± the slice's
  extent and the certified loads (heat rate, g-load, dynamic pressure), from
  :func:`entry_output_bounds`;
* :func:`entry_envelope`: the same quantities' range over sample trajectories (a Monte
  Carlo envelope), to set beside :func:`entry_bounds`;
* :func:`msl_comparison_table`: a reference's key numbers beside MSL as flown
  (:data:`MSL_AS_FLOWN`).

The funnels come from an entry problem (:func:`~edlfunnel.scenarios.msl_entry`,
:func:`~edlfunnel.scenarios.msl_entry_funnel`); the limits to check them against are
:data:`~edlfunnel.scenarios.ENTRY_LIMITS`. Their figures are in
:mod:`edlfunnel.entry_plotting`.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from ..models.entry import EntryModel, downrange_crossrange, entry_expressions, entry_outputs

__all__ = [
    "MSL_AS_FLOWN",
    "msl_comparison_table",
    "ENTRY_QUANTITIES",
    "entry_bounds",
    "entry_output_bounds",
    "entry_envelope",
]

#: MSL as flown (Way et al., AAS 13-420, 2013; cite Way2013): entry-to-parachute time,
#: peak sensed deceleration, speed at parachute deploy.
MSL_AS_FLOWN = {
    "entry_to_parachute_s": (260.0, 290.0),
    "peak_deceleration_g": (10.0, 15.0),
    "parachute_speed_mps": (300.0, 500.0),
}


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


def _quantity_rows(name, time_s, nominal, lower, upper, **columns):
    """Rows of the long table of one quantity, from SI values to the unit of :data:`ENTRY_QUANTITIES`."""
    unit, factor = ENTRY_QUANTITIES[name]
    return pd.DataFrame({"time_s": time_s, "quantity": name, "unit": unit, "nominal": nominal * factor,
                         "lower": lower * factor, "upper": upper * factor, **columns})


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
        extent = funnel.extent(gradients[name])
        rows.append(_quantity_rows(name, time_s, value, value - extent, value + extent))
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
        up, low = upper[upper.output == name], lower[lower.output == name]
        rows.append(_quantity_rows(name, time_s[up.knot.to_numpy()], up.nominal.to_numpy(), low.bound.to_numpy(),
                                   up.bound.to_numpy(), checked=up.checked.to_numpy() & low.checked.to_numpy()))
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
        In SI units; ``summary(ENTRY_LIMITS, ...)`` states whether the limits hold
        (:data:`~edlfunnel.scenarios.ENTRY_LIMITS`).

    Examples
    --------
    The bound at the entry interface is above the nominal value:

    >>> from edlfunnel.scenarios import msl_entry_funnel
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
    rows = [_quantity_rows(name, time_s, value.mean(axis=1), value.min(axis=1), value.max(axis=1))
            for name, value in values.items()]
    return pd.concat(rows, ignore_index=True)
