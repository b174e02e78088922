"""What every funnel solver returns: an immutable :class:`Funnel`, its per-step certificates, and the error raised when a step does not certify.

One contract for every method (in the way of :class:`scipy.optimize.OptimizeResult` and
python-control's ``TimeResponseData``):

* the levels ρ_k and shapes P_k of the slices F_k = {x̄ : ½ x̄ᵀ P_k x̄ ≤ ρ_k};
* ``success`` and ``message``: whether the solver ran to the end and what it did;
* ``guarantee``: what the levels promise, one of :data:`GUARANTEES`, and ``certified``,
  true only for the strongest promise, ``"exact step"``: no trajectory of the exact
  closed loop (the tracking law, one RK4 step per knot interval) leaves any slice, from
  any initial state in S₁ and under the disturbances of ``disturbance_model``;
* ``slice_meaning`` and ``disturbance_model`` (:mod:`~.claims`), derived from the method
  and options, never given: whether every slice is one-step invariant (restartable) or
  contains the trajectories from S₁ only (shape-optimised funnels with ``wrap_steps`` > 1,
  whose slices are images of their window's first slice), and whether w ∈ W is covered
  per step, held over windows of j knots, or constant over the flight;
* one certificate per step for the SOS solvers (:class:`StepCertificate`: Gram matrices,
  basis, sample set, residual and remainder bounds; :class:`MultiplierCertificate`: Gram
  matrices and multipliers), each stamped with fingerprints of the data it was computed
  for, which :func:`~edlfunnel.funnel.verify.verify` re-checks independently of the solver;
* the same diagnostics table for every method (:data:`DIAGNOSTIC_COLUMNS`; a column a
  method does not produce is present and empty);
* the options object, the seed record that repeats the run, wall times in seconds (the
  same keys for every method, :data:`TIMING_KEYS`), and the package version.

All arrays of a Funnel are read-only, and ``diagnostics`` is rebuilt from the stored
records on every access, so a result cannot be changed after the fact; use
:func:`dataclasses.replace` to make a variant. A variant whose data its certificates no
longer back (a changed level, shape, reference, problem, option, or certificate) is refused
unless it claims nothing (``guarantee="none"``, ``certified=False``): no Funnel says more
than its certificates show (:func:`~.claims.claim_problems`).
"""

from __future__ import annotations

import math
import time
import types
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np
import pandas as pd

from .._checks import frozen_array
from ..ellipsoids import Ellipsoid
from ..trajectory import Trajectory
from .claims import (DISTURBANCE_MODELS, SLICE_MEANINGS, check_disturbance_model, claim_problems,
                     containment_problem, expected_claim)

__all__ = ["Funnel", "StepCertificate", "MultiplierCertificate", "CertificateError", "GUARANTEES",
           "DIAGNOSTIC_COLUMNS", "TIMING_KEYS", "SLICE_MEANINGS", "DISTURBANCE_MODELS", "model_failure",
           "funnel_timing"]

#: What a funnel's levels promise, strongest first.
#:
#: ``"exact step"``
#:     every slice contains the exact closed loop's state at its knot (one RK4 step of the
#:     tracking law per interval), for every initial state in S₁ and disturbance in W: the
#:     Taylor remainder is bounded rigorously and whole slices are covered.
#: ``"Taylor model"``
#:     the same for the order-r Taylor polynomial of the step map (remainder not bounded).
#: ``"first-order condition"``
#:     the paper's stage condition (Appendix A) holds for the Taylor model: a first-order
#:     approximation in Δt, not a bound on any step.
#: ``"none"``
#:     an estimate (Monte Carlo from inside, linear propagation), never a bound.
GUARANTEES = ("exact step", "Taylor model", "first-order condition", "none")

#: Keys of :attr:`Funnel.timing`, the same for every method, each a wall time in seconds.
#: Every method fills all three (:func:`funnel_timing`); a part a method does not have is
#: 0.0 (it took no time), never missing. A Funnel built without ``timing`` has NaN for
#: every key (not measured). ``Funnel`` refuses any other keys.
TIMING_KEYS = {
    "total": "wall time of the whole call, from the options check to the returned Funnel (s)",
    "solver": "time inside the SDP solver, summed over every solve, re-solve and bisection (s); 0.0 for "
              "monte_carlo and linear_ellipsoid, which solve none",
    "stages": "total − solver (s): everything but the solver (the stages, samples, Taylor models, "
              "fresh-sample checks and remainder bounds of the SOS methods; the simulation of monte_carlo; "
              "the propagation of linear_ellipsoid)",
}


def funnel_timing(total, solver=0.0):
    """A Funnel's ``timing`` (:data:`TIMING_KEYS`) from a call's wall time and its time in the solver.

    Parameters
    ----------
    total : float
        Wall time of the whole call (s).
    solver : float
        Time inside the SDP solver, summed over the solves (s); 0.0 for a method that solves
        none.

    Returns
    -------
    dict
        ``{"total": total, "solver": solver, "stages": total - solver}``.

    Examples
    --------
    >>> funnel_timing(2.5, 2.0)
    {'total': 2.5, 'solver': 2.0, 'stages': 0.5}
    """
    total, solver = float(total), float(solver)
    return {"total": total, "solver": solver, "stages": total - solver}


def _untimed():
    """The ``timing`` of a Funnel built by hand: NaN for every key of :data:`TIMING_KEYS` (not measured)."""
    return dict.fromkeys(TIMING_KEYS, math.nan)


def _check_timing(timing):
    """``timing`` as a dict of floats with exactly the keys of :data:`TIMING_KEYS`, or a ValueError naming them."""
    try:
        timing = dict(timing)
    except (TypeError, ValueError):
        raise TypeError(f"timing must be a mapping with the keys {tuple(TIMING_KEYS)}, "
                        f"got {type(timing).__name__}") from None
    missing = [key for key in TIMING_KEYS if key not in timing]
    extra = [key for key in timing if key not in TIMING_KEYS]
    if missing or extra:
        found = "; ".join(part for part in (f"missing {missing}" if missing else "",
                                            f"extra {extra}" if extra else "") if part)
        raise ValueError(f"timing must have exactly the keys {tuple(TIMING_KEYS)} (seconds, TIMING_KEYS): {found}")
    checked = {}
    for key in TIMING_KEYS:
        value = timing[key]
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise TypeError(f"timing[{key!r}] must be a number of seconds, got {value!r}")
        checked[key] = float(value)
    return checked


#: Columns of :attr:`Funnel.diagnostics`, the same for every solver (one row per knot).
#: Row k holds knot k and the step k → k+1, in every funnel and either direction (as the
#: certificates, :func:`~.verify.verify` and :func:`~.falsifier.falsify` number steps);
#: the last row has no step, and says what ends the funnel ("last knot", or "goal").
DIAGNOSTIC_COLUMNS = {
    "knot": "knot index k",
    "t": "knot time (units of the system)",
    "rho": "level ρ_k",
    "status": "solver status of the step k → k+1; on the last row 'last knot' or 'goal'; for estimates how ρ_k was "
              "obtained ('initial set', 'sampled', 'linearised')",
    "checked": "the step's certificate passed its fresh-sample check (SOS solvers)",
    "beta": "the SDP's bound of the model, as a ratio ρ_{k+1} / ρ_k, before rounding",
    "residual_max": "largest fresh-sample residual of the identity",
    "residual_bound": "rigorous bound of the residual on the variety, added to beta",
    "remainder": "what the rigorous bound of the exact step's departure from its certified model adds to ρ_{k+1}",
    "remainder_share": "share of ρ_{k+1} due to the remainder bound",
    "injective": "the step map's model was proved injective on the slice (the boundary then covers it)",
    "variety": "where the identity was imposed ('boundary' or 'ball')",
    "samples": "samples of the variety used in the solve (SOS solvers)",
    "rows": "independent sampled equalities (SDP rows) or coefficient equalities",
    "gram_size": "side of the Gram matrix (sum of its blocks)",
    "solve_time": "time in the SDP solver for this step (s)",
    "sdp_solves": "SDPs solved for this step (re-solves, bisection)",
    "rounds": "re-solves with more samples after a failed check",
    "taylor_models": "Taylor models of the step's exact map computed (discrete stage, fixed shapes; about 1)",
    "condition": "condition number of P_k",
    "affine_in_w": "the stage is affine in w (paper disturbance sampling)",
    "newton_starts": "Newton runs for critical disturbances (paper disturbance sampling)",
    "roots_inside": "critical disturbances found inside W",
    "newton_failed": "Newton runs that did not converge",
    "trajectories": "simulated trajectories (Monte Carlo)",
    "argmax_trajectory": "index of the Monte Carlo trajectory attaining ρ_k",
}


class CertificateError(RuntimeError):
    """A solver could not certify a funnel step (infeasible, inaccurate, or failed its check).

    Parameters
    ----------
    message : str
        What failed, for the reader.
    knot : int or None, optional
        The knot k at which the step k → k+1 failed (default None: not tied to a knot).
    funnel : Funnel or None, optional
        What was certified before the failure (see Attributes).

    Attributes
    ----------
    knot : int or None
        The knot k at which the step k → k+1 failed.
    funnel : Funnel or None
        The funnel of the steps that did certify, on ``problem.segment(0, knot + 1)``
        (forward) or ``problem.segment(knot + 1)`` (backward); None when no step did. Its
        ``certified`` and ``guarantee`` describe that segment only.
    """

    def __init__(self, message, knot=None, funnel=None):
        super().__init__(message)
        self.knot = knot
        self.funnel = funnel


def check_time_limit(k, options, start):
    """Raise :class:`CertificateError` before step k once ``options.time_limit`` seconds have passed since ``start``.

    Parameters
    ----------
    k : int
        The step about to start.
    options : object
        With ``time_limit`` (s, or None for no limit).
    start : float
        ``time.perf_counter()`` when the solve began.
    """
    if options.time_limit is not None and time.perf_counter() - start > options.time_limit:
        raise CertificateError(f"step {k} -> {k + 1}: the time limit of {options.time_limit:g} s was reached "
                               "before this step (time_limit); the funnel holds the steps done", knot=k)


def model_failure(added, model_level, order, options):
    """Why a step whose remainder bound exceeds its model's level was refused, and what to try next.

    Parameters
    ----------
    added : float
        What the remainder bound adds to the level (units of the level).
    model_level : float
        The certified level of the Taylor model alone.
    order : int
        The Taylor order r of the step map.
    options : SamplingSOSOptions
        The options the step ran with (for the suggestions).

    Returns
    -------
    str
    """
    # Cheapest first; a higher order multiplies the program (on a car with wind, order 4
    # needs gigabytes), and it is the remedy only when the model, not the set, is the limit.
    tries = ["a smaller initial set or disturbance set W", "shorter steps (more knots)"]
    if getattr(options, "shapes", "fixed") == "fixed":
        tries.append("shape-optimised slices (shapes='optimized')")
    elif (getattr(options, "wrap_steps", 1) or 1) > 1:
        tries.append(f"shorter windows (wrap_steps < {options.wrap_steps})")
    if order < 4:
        tries.append(f"a higher order (order={order + 1}, a larger program)")
    return (f"the remainder bound adds {added:.3g} to the model's level {model_level:.3g}: the slice has left the "
            f"region where the order-{order} Taylor model describes the step; try " + ", ".join(tries[:-1])
            + f" or {tries[-1]}")


def shape_sdp_failure(status, order):
    """Why a shape-optimised step's max-det SDP gave no shape, and what to try next.

    Parameters
    ----------
    status : str
        The solver's status.
    order : int
        The Taylor order r of the step map.

    Returns
    -------
    str
    """
    if status == "infeasible_start":
        # The uniform dual start of the max-det SDP is outside its domain: the image forms
        # averaged over the samples are not positive definite, so the model's nonlinear
        # terms outweigh its linear part on the slice.
        return (f"the max-det SDP has no interior starting point (status infeasible_start): the order-{order} "
                "model's image of the slice is not close to an ellipsoid (its nonlinear terms outweigh its linear "
                "part there), so the slice or the step is too large for the model; try shorter steps (more knots) "
                "or a smaller initial set or disturbance set W")
    return f"the max-det SDP failed (status {status}); try more samples (sample_factor) or shorter steps (more knots)"


def _package_version():
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("edlfunnel")
    except PackageNotFoundError:
        return "unknown"


@dataclass(frozen=True, eq=False)
class StepCertificate:
    """The certificate of one funnel step k → k+1, as stored in a :class:`Funnel`.

    The identity β − ĝ_k(y) = b(y)ᵀ Q b(y), Q = diag(Q_b) ⪰ 0, was imposed on samples of
    the variety (whitened coordinates y = (z, [s_z], v, s) of a product of unit spheres,
    :mod:`edlfunnel.sampled.varieties`) and checked on fresh ones.

    Attributes
    ----------
    knot : int
        k.
    level_from, level_to : float
        The funnel's levels of the two slices the step links, in every funnel: ρ of the
        slice whose image is bounded (ρ_k; with optimised shapes ρ_a of the window's anchor
        a) and ρ_{k+1}, the level of the slice the image is certified to lie in (forward
        and backward alike).
    beta : float
        The SDP's β for the Taylor model, before rounding: a ratio to ρ_k with fixed
        shapes; with optimised shapes the identity is written at level 1 (β = 1) and the
        certified level of the image is ``image_level``.
    residual_bound : float
        Rigorous bound of |β − ĝ − bᵀQ₊b| on the variety (Q₊ the PSD part of Q).
    remainder : float
        What the rigorous bound of the exact step's departure from the certified model adds
        to ρ_{k+1} (units of ρ; :class:`~.stage.StepModel`): 0 where the model is exact,
        NaN where it was not bounded.
    gram : tuple of ndarray
        The Gram blocks Q_b, in the order of ``basis.blocks``.
    basis : GramBasis
    variety : tuple of int
        Ambient dimensions of the sphere factors (``n`` or ``n + 1`` for a ball lifted by a
        slack, ``p + 1`` for W).
    interior : bool
        The slice was certified as a ball (lifted by a slack) rather than on its boundary.
    injective : bool or None
        The model's step map was proved injective on the slice (then the boundary covers
        the whole slice); None where not examined.
    sample_digest : str
        Digest of the samples the identity was imposed on (identifies the sample set).
    residual_monomials : ndarray of int, shape (T, n_coords)
        The monomials, independent on the variety, on which the residual was expanded to
        bound it (‖c‖₁); :func:`~.verify.verify` expands on the same ones.
    samples, rows : int
        Sample count and independent equalities of the solve.
    status : str
    solve_time : float
        Seconds in the SDP solver.
    rounds : int
        Re-solves with more samples.
    shape : ndarray, shape (n, n), optional
        Shape-optimised steps: the certified P̃ in the coordinates of the step's
        linearisation (:mod:`~.shapes`); None for fixed shapes.
    anchor : int, optional
        The knot whose slice's image this certificate bounds, when it spans several steps
        (k + 1 − anchor of them); None means k (one step).
    image_level : float
        Shape-optimised steps: λ, the certified level of the image of the anchor's slice in
        ``shape`` (the slice k + 1 is that set, mapped back, at level 1); NaN for fixed
        shapes.
    checked : bool
        The certificate passed the solver's fresh-sample check (False for a step kept
        best-effort with ``on_failure="flag"``).
    computed_for : mapping
        Fingerprints of the data the certificate was computed for (dynamics, W, reference
        and gains over the step, shapes and levels, initial set or goal, options), by
        component; stamped by the solver (:func:`~.claims.seal`), read-only.
    """

    knot: int
    level_from: float
    level_to: float
    beta: float
    residual_bound: float
    remainder: float
    gram: tuple
    basis: GramBasis
    variety: tuple
    interior: bool
    injective: Optional[bool]
    sample_digest: str
    residual_monomials: np.ndarray
    samples: int
    rows: int
    status: str
    solve_time: float
    rounds: int = 0
    shape: Optional[np.ndarray] = None
    anchor: Optional[int] = None
    image_level: float = math.nan
    checked: bool = True
    computed_for: Any = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "shape", frozen_array(self.shape))
        object.__setattr__(self, "gram", tuple(frozen_array(g) for g in self.gram))
        object.__setattr__(self, "variety", tuple(int(d) for d in self.variety))
        object.__setattr__(self, "residual_monomials", frozen_array(self.residual_monomials, int))
        object.__setattr__(self, "computed_for", types.MappingProxyType(dict(self.computed_for)))


@dataclass(frozen=True, eq=False)
class MultiplierCertificate:
    """The certificate of one multiplier-SOS step k → k+1 (:mod:`~.multiplier_sos`), as stored in a :class:`Funnel`.

    The coefficient identity β − ĝ_k − λ(z, v)(zᵀz − 1) − μ(z, v)(1 − vᵀv) = m(z, v)ᵀ Q m(z, v),
    μ = m'ᵀ M m', in the whitened coordinates of the step, with m and m' the monomials of
    degree ≤ t and ≤ t − 1 in (z, v) (graded order of
    :func:`~edlfunnel.polynomials.monomial_exponents`).

    Attributes
    ----------
    knot : int
        k.
    level_from, level_to : float
        ρ_k and the certified ρ_{k+1}.
    beta : float
        The solver's β (a ratio to ρ_k), before rounding.
    residual : float
        ‖e‖₁ of the identity's coefficient residual at the solver's point.
    margin : float
        What was added to β: ‖e‖₁ plus the PSD deficits of Q and M times the largest
        ‖m‖², ‖m'‖² on the sphere × ball (NaN when the step was not verified).
    gram : ndarray, shape (G, G)
        Q.
    multiplier : ndarray, shape (L,)
        λ's coefficients on the monomials of degree ≤ 2t − 2.
    sos_multiplier : ndarray, shape (H, H), optional
        M (None without disturbances).
    degree : int
        t.
    status : str
    solve_time : float
        Seconds in the solver.
    checked : bool
        The identity residual was within the tolerance.
    computed_for : mapping
        As for :class:`StepCertificate`.
    """

    knot: int
    level_from: float
    level_to: float
    beta: float
    residual: float
    margin: float
    gram: np.ndarray
    multiplier: np.ndarray
    sos_multiplier: Optional[np.ndarray]
    degree: int
    status: str
    solve_time: float
    checked: bool = True
    computed_for: Any = field(default_factory=dict)

    def __post_init__(self):
        for name in ("gram", "multiplier", "sos_multiplier"):
            object.__setattr__(self, name, frozen_array(getattr(self, name)))
        object.__setattr__(self, "computed_for", types.MappingProxyType(dict(self.computed_for)))


@dataclass(frozen=True, eq=False)
class Funnel:
    """A funnel: the slices F_k = {x̄ : ½ x̄ᵀ P_k x̄ ≤ ρ_k} around a reference, and how they were obtained.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Knot times (units of the system: s for SI models, scaled time for the entry).
    rho : ndarray, shape (N,)
        Levels ρ_k.
    P : ndarray, shape (N, n, n)
        Slice shapes (the Lyapunov matrices, or optimised shapes).
    reference : Trajectory
        The nominal trajectory the slices are centred on.
    method : str
        ``"sampling_sos"``, ``"multiplier_sos"``, ``"monte_carlo"`` or ``"linear_ellipsoid"``.
    certified : bool
        The promise of :data:`GUARANTEES` ``"exact step"`` holds for this funnel: every step
        checked out, the remainder was bounded, and the initial set lies in the first slice
        (backward: the last slice in the goal). Refused unless the certificates back it.
    guarantee : str
        What the levels promise, one of :data:`GUARANTEES`. Any other than ``"none"`` is
        refused unless the funnel holds one certificate per step, of its own data
        (:func:`~.claims.claim_problems`).
    slice_meaning : str
        Derived, not given: ``"one-step invariant"`` (every state of a slice steps into the
        next one: restartable), ``"trajectories from S1"`` (the slices contain the
        trajectories from the initial set only: shape-optimised funnels with
        ``wrap_steps`` > 1), or ``"estimate"`` (guarantee ``"none"``); see
        :data:`SLICE_MEANINGS`.
    disturbance_model : str
        Derived, not given: the disturbances covered, ``"per step"`` (any w ∈ W at every
        knot interval), ``"held over windows of j knots"``, ``"constant over the flight"``,
        or ``"none"`` (no disturbance); see :data:`DISTURBANCE_MODELS`.
    success : bool
        The solver ran to the end and every step passed its own check.
    message : str
        One sentence on what was done or why it stopped short.
    records : tuple of dict
        The per-knot solver records behind :attr:`diagnostics` (read-only mappings).
    certificates : tuple of StepCertificate
        One per step, SOS solvers only (empty otherwise).
    options : object
        The options dataclass the solver ran with.
    seed : int, dict or None
        The seed record that repeats the run (see :func:`~edlfunnel._checks.seed_record`).
    timing : mapping
        Wall times in seconds, the keys of :data:`TIMING_KEYS` for every method
        (``"total"``, ``"solver"``, ``"stages"``; 0.0 for a part the method does not have,
        NaN for a Funnel built without timing). Any other keys are refused.
    problem : FunnelProblem, optional
        The problem solved (what :func:`~edlfunnel.funnel.verify.verify` re-checks against).
    trajectories : ndarray, shape (N, S, n), optional
        Monte Carlo sample trajectories (absolute states), when kept.
    version : str
        edlfunnel version that produced it.
    """

    t: np.ndarray
    rho: np.ndarray
    P: np.ndarray
    reference: Trajectory
    method: str
    certified: bool = False
    guarantee: str = "none"
    slice_meaning: str = field(init=False)
    disturbance_model: str = field(init=False)
    success: bool = True
    message: str = ""
    records: tuple = ()
    certificates: tuple = ()
    options: Any = None
    seed: Any = None
    timing: Any = field(default_factory=_untimed)
    problem: Any = None
    trajectories: Optional[np.ndarray] = None
    version: str = field(default_factory=_package_version)

    def __post_init__(self):
        t = frozen_array(self.t)
        rho = np.array(self.rho, dtype=float)
        if rho.shape != (t.size,):
            raise ValueError(f"rho must have shape ({t.size},), got {rho.shape}")
        if not np.all(np.isfinite(rho)) or np.any(rho <= 0):
            bad = int(np.argmax(~(np.isfinite(rho) & (rho > 0))))
            raise ValueError(f"rho must be finite and positive at every knot (rho[{bad}] = {rho[bad]})")
        if self.guarantee not in GUARANTEES:
            raise ValueError(f"guarantee must be one of {GUARANTEES}, got {self.guarantee!r}")
        if self.certified not in (True, False):
            raise TypeError(f"certified must be True or False, got {self.certified!r}")
        if self.certified and not (self.success and self.guarantee == "exact step"):
            raise ValueError("a funnel can be certified only with success=True and guarantee='exact step' "
                             f"(got success={self.success}, guarantee={self.guarantee!r})")
        object.__setattr__(self, "certified", bool(self.certified))
        rho.setflags(write=False)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "rho", rho)
        P = frozen_array(self.P)
        if not isinstance(self.reference, Trajectory):
            raise TypeError(f"reference must be an edlfunnel Trajectory, got {type(self.reference).__name__}")
        n = self.reference.n
        if P is None or P.shape != (t.size, n, n) or not np.all(np.isfinite(P)):
            raise ValueError(f"P must be finite with shape ({t.size}, {n}, {n}), got "
                             f"{None if P is None else P.shape}")
        object.__setattr__(self, "P", P)
        object.__setattr__(self, "trajectories", frozen_array(self.trajectories))
        records = tuple(types.MappingProxyType(dict(r)) for r in self.records)
        if records and len(records) != t.size:
            raise ValueError(f"records must have one entry per knot ({t.size}), got {len(records)}")
        object.__setattr__(self, "records", records)
        object.__setattr__(self, "certificates", tuple(self.certificates))
        object.__setattr__(self, "timing", types.MappingProxyType(_check_timing(self.timing)))
        meaning, disturbance = expected_claim(self.method, self.guarantee, self.options, self.problem, t.size)
        check_disturbance_model(disturbance)
        object.__setattr__(self, "slice_meaning", meaning)
        object.__setattr__(self, "disturbance_model", disturbance)
        self._refuse_unbacked_claims()

    def _refuse_unbacked_claims(self):
        """A guarantee other than "none", and certified=True, only where the certificates back them."""
        if self.guarantee == "none":
            return
        problems = claim_problems(self)
        if self.certified and not problems:
            contained = containment_problem(self)
            problems = [] if contained is None else [contained]
        if problems:
            claim = "certified=True" if self.certified else f"guarantee={self.guarantee!r}"
            shown = "; ".join(message for _, message in problems[:3])
            more = f" (and {len(problems) - 3} more)" if len(problems) > 3 else ""
            raise ValueError(f"{claim} is not backed by this funnel's certificates: {shown}{more}. A variant whose "
                             "data changed claims nothing: pass guarantee='none' and certified=False (and check it "
                             "with edlfunnel.verify), or solve the changed problem again")

    @property
    def n_knots(self):
        """Number of knots N."""
        return self.t.size

    @property
    def diagnostics(self):
        """One row per knot, the columns :data:`DIAGNOSTIC_COLUMNS` (a fresh DataFrame on every access)."""
        rows = self.records or [{} for _ in range(self.n_knots)]
        frame = pd.DataFrame([dict(r) for r in rows]).reindex(columns=list(DIAGNOSTIC_COLUMNS))
        frame["knot"] = np.arange(self.n_knots)
        frame["t"] = self.t
        frame["rho"] = self.rho
        return frame

    def slice(self, k):
        """The slice F_k as an Ellipsoid of absolute states, centred on x*_k.

        Parameters
        ----------
        k : int
            Knot index (0-based; negative counts from the end).

        Returns
        -------
        Ellipsoid
            ``Ellipsoid(P_k / rho_k, x*_k)``, in the units of the problem's states.
        """
        return Ellipsoid(self.P[k] / self.rho[k], self.reference.x[k])

    def value(self, k, x):
        """V_k(x − x*_k) = ½ (x − x*_k)ᵀ P_k (x − x*_k) for absolute states x of shape (..., n).

        Parameters
        ----------
        k : int
            Knot index (0-based; negative counts from the end).
        x : array_like, shape (..., n)
            Absolute states, in the units of the problem's states.

        Returns
        -------
        ndarray, shape (...)
            The Lyapunov value V_k (compare with ``rho[k]``).
        """
        k = self._knot(k)
        d = np.asarray(x, dtype=float) - self.reference.x[k]
        return 0.5 * np.einsum("...i,ij,...j->...", d, self.P[k], d)

    def contains(self, k, x, rtol=0.0):
        """Whether absolute states x (..., n) lie in the slice F_k.

        Parameters
        ----------
        k : int
            Knot index (0-based; negative counts from the end).
        x : ndarray, shape (..., n)
        rtol : float
            Relative slack on ρ_k.
        """
        k = self._knot(k)
        return self.value(k, x) <= self.rho[k] * (1.0 + rtol)

    def _knot(self, k):
        if int(k) != k or not -self.n_knots <= k < self.n_knots:
            raise IndexError(f"knot {k} out of range for {self.n_knots} knots")
        return int(k) % self.n_knots

    def log_volume(self):
        """log vol(F_k) up to the unit ball's volume, shape (N,): (n/2) log(2ρ_k) − ½ log det P_k.

        vol(F_k) = vol(unit ball) · (2ρ_k)^{n/2} det(P_k)^{−1/2}, so exp(2 · log_volume) summed
        over the knots is 2ⁿ times the paper's volume objective S = Σ_k ρ_k^n det(P_k)^{−1}.
        """
        n = self.P.shape[1]
        _, logdet = np.linalg.slogdet(self.P)
        return 0.5 * n * np.log(2.0 * self.rho) - 0.5 * logdet

    def equivalent_radius(self):
        """Radius of the ball with each slice's volume, shape (N,): (vol F_k / vol Bⁿ)^{1/n} = √(2ρ_k) det(P_k)^{−1/(2n)}.

        A size per knot that does not depend on how a funnel writes its slices as P_k and
        ρ_k, so it compares funnels of different shapes (fixed and optimised), where ρ
        cannot; in the geometric mean of the state units.

        Examples
        --------
        >>> from edlfunnel.scenarios import random_linear
        >>> from edlfunnel.funnel import linear_ellipsoid
        >>> funnel = linear_ellipsoid(random_linear(seed=1, n=2, n_knots=3))
        >>> semi_axes = np.sqrt(2 * funnel.rho[:, None] / np.linalg.eigvalsh(funnel.P))
        >>> bool(np.allclose(funnel.equivalent_radius(), np.sqrt(semi_axes.prod(axis=1))))
        True
        """
        return np.exp(self.log_volume() / self.P.shape[1])

    def extent(self, direction):
        """Half-width of every slice along a direction: max cᵀx̄ over F_k = √(2ρ_k cᵀP_k⁻¹c), shape (N,).

        Parameters
        ----------
        direction : ndarray, shape (n,) or (N, n)
            c, one for all knots or one per knot (a row of K_k gives the largest feedback
            correction over the slice), in the state's units.

        Examples
        --------
        >>> from edlfunnel.scenarios import random_linear
        >>> from edlfunnel.funnel import linear_ellipsoid
        >>> funnel = linear_ellipsoid(random_linear(seed=1, n=2, n_knots=3))
        >>> bool(np.allclose(funnel.extent(np.array([1.0, 0.0])) ** 2 / 2,
        ...                  funnel.rho * np.linalg.inv(funnel.P)[:, 0, 0]))
        True
        """
        n = self.P.shape[1]
        direction = np.asarray(direction, dtype=float)
        if direction.shape not in ((n,), (self.n_knots, n)) or not np.all(np.isfinite(direction)):
            raise ValueError(f"direction must be finite with shape ({n},) or ({self.n_knots}, {n}), "
                             f"got {direction.shape}")
        direction = np.broadcast_to(direction, (self.n_knots, n))
        return np.sqrt(2.0 * self.rho * np.einsum("ki,ki->k", direction, np.linalg.solve(self.P, direction[..., None])[..., 0]))

    def to_frame(self):
        """The diagnostics with the slice volume: one row per knot, :data:`DIAGNOSTIC_COLUMNS` plus ``log_volume``."""
        frame = self.diagnostics
        frame.insert(3, "log_volume", self.log_volume())
        return frame

    def __repr__(self):
        return (f"Funnel(method={self.method!r}, knots={self.n_knots}, guarantee={self.guarantee!r}, "
                f"certified={self.certified}, slices={self.slice_meaning!r}, disturbance={self.disturbance_model!r}, "
                f"success={self.success}, rho_final={self.rho[-1]:.4g})")


def last_record(status):
    """The record of a funnel's last knot, which no step leaves: ``status`` says what ends the funnel."""
    record = empty_record()
    record.update(status=status, checked=True)
    return record


def empty_record():
    """A record with every diagnostic column absent (NaN), for solvers to fill."""
    return {name: math.nan for name in DIAGNOSTIC_COLUMNS if name not in ("knot", "t", "rho")}
