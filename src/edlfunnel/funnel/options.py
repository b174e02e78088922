"""Options of the funnel solvers: one frozen, validated dataclass per method.

Every solver takes its problem first and its options either as an options object or as
keyword overrides of the defaults (``sampling_sos(problem, order=2)`` is
``sampling_sos(problem, SamplingSOSOptions(order=2))``). The object is validated when it
is built, so a bad value fails with a message naming the option before any work starts,
and it is stored in the result (``Funnel.options``), so a run can be repeated and
compared.
"""

from __future__ import annotations

import dataclasses
import math
import types
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np

from .._checks import seed_record
from ..ellipsoids import Ellipsoid
from ..polynomials import BASIS_FAMILIES
from ..trajectory import CONTROLLERS

__all__ = [
    "SamplingSOSOptions",
    "MultiplierSOSOptions",
    "MonteCarloOptions",
    "LinearEllipsoidOptions",
    "with_overrides",
]

STAGES = ("discrete", "paper")

#: Shape-optimised funnels wrap once per this many knots by default. Measured on the Dubins
#: car (60 steps, order 4): wrapping at every knot ends in an explosion of the slices after
#: step 27; once per 15, 20 and 30 knots keeps the contact with 4 000 Monte Carlo
#: trajectories above 0.81, 0.49 and 0.78 and the radius ratio below 2.4, 2.8 and 2.0.
DEFAULT_WRAP_STEPS = 30

#: The discrete stage's default order is 3 when its degree-6 identity needs at most this
#: many samples (HF of the slice boundary × W at degree 6): an SDP of a few hundred rows
#: solves in milliseconds, while the entry's 3 000 would take minutes per step.
SMALL_PROGRAM_ROWS = 300
#: The largest exponent d of the paper's multiplier (x̄ᵀx̄)^d. On the whitened slice boundary
#: (zᵀz)^d ≡ 1, so d only raises the Gram basis degree by d, and the program grows
#: combinatorially with it: on the default Dubins car d = 5 spends minutes in the first rank
#: computation before any SDP (see the README for what d = 1, 2 cost and change).
MAX_D = 2

#: Largest number of monomials of the degree-2t identity (on the lifted ball × W, the largest
#: variety a step may need) that a solver builds: the sample set's rank computation factors a
#: matrix of twice as many rows, about 1 GB and minutes at this size.
MAX_IDENTITY_MONOMIALS = 10_000

#: cvxpy solvers that can solve the SDPs, and the Python package each needs.
SDP_SOLVERS = {"CLARABEL": "clarabel", "SCS": "scs", "MOSEK": "mosek", "CVXOPT": "cvxopt", "COPT": "coptpy",
               "SDPA": "sdpap"}

DIRECTIONS = ("forward", "backward")
SHAPES = ("fixed", "optimized")
INTERIOR = ("auto", "ball")
DISTURBANCE_SAMPLING = ("lifted", "paper")
FAILURE_MODES = ("raise", "flag")


def _choice(name, value, allowed):
    if value not in allowed:
        raise ValueError(f"{name} must be one of {allowed}, got {value!r}")


def _integer(name, value, minimum):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _positive(name, value, allow_none=False, upper=None):
    if value is None and allow_none:
        return None
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number, got {value!r}") from None
    if not (math.isfinite(number) and number > 0) or (upper is not None and number >= upper):
        limit = f" and below {upper}" if upper is not None else ""
        raise ValueError(f"{name} must be positive and finite{limit}, got {value!r}")
    return number


def check_sdp_solver(solver, name="solver", allow_ipm=True):
    """Refuse a solver name that cannot solve the SDPs, or whose package is not installed.

    Parameters
    ----------
    solver : str
        ``"ipm"`` (where allowed) or a cvxpy SDP solver name (:data:`SDP_SOLVERS`).
    name : str
        The argument's name, for the message.
    allow_ipm : bool
        Whether the structured interior-point method ``"ipm"`` is a choice here.

    Raises
    ------
    ValueError
        Naming the argument, the choices, and which of them are installed.
    """
    import importlib.util

    installed = [key for key, package in SDP_SOLVERS.items() if importlib.util.find_spec(package) is not None]
    choices = (["'ipm' (the structured interior-point method)"] if allow_ipm else []) + [repr(key) for key in installed]
    if isinstance(solver, str) and (solver == "ipm" and allow_ipm or solver in installed):
        return
    if isinstance(solver, str) and solver in SDP_SOLVERS:
        raise ValueError(f"{name}={solver!r} is not installed (its Python package {SDP_SOLVERS[solver]!r} is missing); "
                         f"installed: {', '.join(choices)}")
    hint = ""
    if isinstance(solver, str) and solver.upper() in SDP_SOLVERS:
        hint = f" (cvxpy names are upper case: {solver.upper()!r})"
    elif isinstance(solver, str) and solver.lower() == "ipm" and allow_ipm:
        hint = " (did you mean 'ipm'?)"
    listed = choices[0] if len(choices) == 1 else ", ".join(choices[:-1]) + " or " + choices[-1]
    raise ValueError(f"{name} must be {listed} (a solver of the semidefinite programs), got {solver!r}{hint}")


def _mapping(name, value):
    if value is None:
        return types.MappingProxyType({})
    if not hasattr(value, "keys"):
        raise ValueError(f"{name} must be a mapping (dict) or None, got {type(value).__name__}")
    return types.MappingProxyType(dict(value))


def with_overrides(options_type, options, overrides):
    """``options`` (default ``options_type()``) with keyword overrides, validated.

    Raises
    ------
    TypeError
        If ``options`` has the wrong type or an override is not an option of the method.
    """
    if options is None:
        options = options_type()
    elif not isinstance(options, options_type):
        raise TypeError(f"options must be a {options_type.__name__}, got {type(options).__name__}")
    if not overrides:
        return options
    names = {f.name for f in dataclasses.fields(options_type)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise TypeError(f"unknown option(s) {', '.join(unknown)} for {options_type.__name__}; "
                        f"the options are {', '.join(sorted(names))}")
    return dataclasses.replace(options, **overrides)


@dataclass(frozen=True)
class SamplingSOSOptions:
    """Options of :func:`~edlfunnel.funnel.sampling_sos.sampling_sos`.

    Parameters
    ----------
    direction : {"forward", "backward"}
        ``"forward"``: ρ_1 from the initial set (paper eq. initial_constraint), then the
        smallest certified ρ_{k+1} at every step. ``"backward"``: ρ_N from ``goal``, then
        the largest certified ρ_k whose slice reaches ρ_{k+1}.
    goal : Ellipsoid or float, optional
        Backward only (required there): the goal set of final deviations (ρ_N is then the
        largest level with F_N inside it), or ρ_N itself.
    initial_level : float, optional
        Forward only: ρ_1 itself instead of λ_max(P_1, M_1). Below that value the initial
        set is not inside F_1, and the funnel is not ``certified`` (it then covers initial
        states in F_1 only).
    stage : {"discrete", "paper"}
        ``"discrete"`` (default): V_{k+1} after one RK4 step of the tracking closed loop
        (:mod:`edlfunnel.funnel.stage`), a bound on the step. ``"paper"``: the paper's
        first-order condition (Appendix A), for reproduction; never ``certified``.
    order : int, optional
        Taylor order r of the step map (discrete) or of the closed loop (paper). Default
        (:meth:`resolved`): for the paper's stage 3 (a stage polynomial of degree 4); for
        the discrete stage the highest r ≤ 3 (≤ 4 with optimised shapes) whose degree-2r
        identity needs at most :data:`SMALL_PROGRAM_ROWS` samples (the Dubins car: 3, or 4),
        and 2 where even that is more (degree 4, e.g. the entry).
    shapes : {"fixed", "optimized"}
        ``"fixed"``: the slices keep the problem's P_k and only ρ_k is computed (the
        paper). ``"optimized"``: each next shape is the minimum-volume ellipsoid certified
        to contain the image of the slice (discrete stage, forward).
    wrap_steps : int, optional
        Shape-optimised funnels only: the slices at the next ``wrap_steps`` knots are all
        bounded from the image of one slice (a j-step certificate), so the wrapping loss
        (each slice is an ellipsoid around the image of an ellipsoid) is paid once per
        ``wrap_steps`` knots instead of at every knot. Default :data:`DEFAULT_WRAP_STEPS`.
        With disturbances, a j-step certificate covers a w ∈ W held over its window (the
        uncertain parameters of the paper's entry; :func:`~.monte_carlo.monte_carlo` holds
        w along a whole trajectory); ``wrap_steps=1`` covers a new w at every knot. The
        slices of a window are bounded from its first slice, so they contain the
        trajectories from S₁ only (``Funnel.slice_meaning``); ``wrap_steps=1`` is the
        restartable mode, whose slices are one-step invariant (on the default Dubins car it
        pays the wrapping loss at every knot and is refused at step 30). At most the
        problem's number of steps (:meth:`resolved` refuses more, and caps the default).
    substeps : int
        RK4 steps per knot interval of the closed loop the certificate covers (the
        discrete stage; use the same value in :func:`~.monte_carlo.monte_carlo` and
        :func:`~.falsifier.falsify` to test it).
    remainder : bool, optional
        Bound the Taylor remainder of the exact RK4 step rigorously and add it to every
        level (default: True for the discrete stage). Without it the levels hold for the
        Taylor model only. Not available for the paper's stage.
    interior : {"auto", "ball"}
        How the whole slice is covered. ``"auto"``: certify on the slice boundary where the
        model's step map is proved injective on the slice (then the boundary suffices), and
        on the ball lifted by a slack where it is not. ``"ball"``: always the lifted ball.
    disturbance_sampling : {"lifted", "paper"}
        How W enters: the ball lifted by a slack (default), or the paper's ∂W plus Newton
        roots of O(x̄) (needs ``stage="paper"``).
    d : int
        Exponent of the paper's multiplier (x̄ᵀx̄)^d, 0 … :data:`MAX_D`: raises the Gram
        basis degree by d (on the whitened boundary (zᵀz)^d ≡ 1, so d changes no level
        there; it can on the ball and with disturbances) and the program's size with it.
    basis : {"hermite", "monomial"}
        Family of the Gram basis ñ.
    n_samples : int, optional
        Samples per step; default ⌈sample_factor · HF⌉.
    sample_factor : float
        Multiple of the Hilbert function HF used as the sample count (≥ 1).
    seed : int, numpy.random.Generator, dict or None
        Seed of every random choice (a dict is a record from a previous result).
    solver : str
        ``"ipm"`` (the structured interior-point method) or an installed cvxpy SDP solver
        (``"CLARABEL"``, ``"SCS"``, :data:`SDP_SOLVERS`) for the generic formulation;
        anything else is refused when the options are built. Optimised shapes need ``"ipm"``.
    solver_options : mapping, optional
        Passed to the solver (for ``"ipm"``: ``tol``, ``max_iter``).
    tol : float
        Largest accepted fresh-sample residual, relative to max(1, β).
    max_rounds : int
        Re-solves with twice the samples when a check fails (≥ 0).
    on_failure : {"raise", "flag"}
        A step that never passes its check raises :class:`~.result.CertificateError`, or
        keeps its best-effort level and the funnel is returned with ``success=False``.
    backward_rtol : float
        Relative bracket width at which the backward bisection stops (in (0, 1)).
    max_level : float, optional
        Largest acceptable level (in units of ρ): a step whose certified ρ_{k+1} exceeds it
        fails like an unchecked step (the slice has left any domain where the result is
        meaningful). Default: no limit, but a step whose remainder bound exceeds its
        model level is always refused (the model no longer describes the slice).
    progress : bool, optional
        Show a progress bar (default: only in an interactive terminal or notebook, never
        under papermill or CI).
    time_limit : float, optional
        Wall-clock seconds after which the solver stops at the next step with a
        :class:`~edlfunnel.funnel.CertificateError` naming the step (its ``funnel`` the
        steps done); default none. For sweeps and scripts that must not wait on a point
        that will not certify.
    workers : int, optional
        Processes that share a forward funnel of the discrete stage with fixed shapes: with
        2, a forked process evaluates the Taylor models of the steps ahead while this one
        solves the SDPs (:mod:`~edlfunnel.funnel.workers`); with 1 this process does both.
        The levels are bit-identical either way. Default
        (:func:`~edlfunnel.funnel.workers.default_workers`): 2 where a second core and
        ``fork`` exist, else 1; more than 2 are not used.
    """

    direction: str = "forward"
    goal: Any = None
    initial_level: Optional[float] = None
    stage: str = "discrete"
    order: Optional[int] = None
    shapes: str = "fixed"
    wrap_steps: Optional[int] = None
    substeps: int = 1
    remainder: Optional[bool] = None
    interior: str = "auto"
    disturbance_sampling: str = "lifted"
    d: int = 0
    basis: str = "hermite"
    n_samples: Optional[int] = None
    sample_factor: float = 1.5
    seed: Any = 0
    solver: str = "ipm"
    solver_options: Any = None
    tol: float = 1e-6
    max_rounds: int = 2
    on_failure: str = "raise"
    backward_rtol: float = 1e-4
    max_level: Optional[float] = None
    progress: Optional[bool] = None
    time_limit: Optional[float] = None
    workers: Optional[int] = None

    def __post_init__(self):
        _choice("direction", self.direction, DIRECTIONS)
        object.__setattr__(self, "time_limit", _positive("time_limit", self.time_limit, allow_none=True))
        if self.workers is not None:
            object.__setattr__(self, "workers", _integer("workers", self.workers, 1))
        _choice("stage", self.stage, STAGES)
        _choice("shapes", self.shapes, SHAPES)
        _choice("interior", self.interior, INTERIOR)
        _choice("disturbance_sampling", self.disturbance_sampling, DISTURBANCE_SAMPLING)
        _choice("basis", self.basis, BASIS_FAMILIES)
        _choice("on_failure", self.on_failure, FAILURE_MODES)
        if self.order is not None:
            object.__setattr__(self, "order", _integer("order", self.order, 1))
        if isinstance(self.d, bool) or not isinstance(self.d, (int, np.integer)) or not 0 <= self.d <= MAX_D:
            raise ValueError(f"d must be an integer in 0 … {MAX_D}, got {self.d!r}: on the whitened slice boundary "
                             "(zᵀz)^d ≡ 1, so d only raises the Gram basis degree by d, and the program grows "
                             "combinatorially with it (on the default Dubins car, d = 5 spends minutes before its "
                             "first SDP); use d = 0, or a higher order for a tighter model")
        object.__setattr__(self, "d", int(self.d))
        object.__setattr__(self, "max_rounds", _integer("max_rounds", self.max_rounds, 0))
        object.__setattr__(self, "substeps", _integer("substeps", self.substeps, 1))
        if self.substeps > 1 and self.stage == "paper":
            raise ValueError("substeps applies to stage='discrete' (the paper's stage is a condition on f, not a step)")
        if self.wrap_steps is not None:
            object.__setattr__(self, "wrap_steps", _integer("wrap_steps", self.wrap_steps, 1))
            if self.shapes != "optimized":
                raise ValueError("wrap_steps applies to shapes='optimized' (fixed shapes certify step by step)")
        if self.n_samples is not None:
            object.__setattr__(self, "n_samples", _integer("n_samples", self.n_samples, 1))
        factor = _positive("sample_factor", self.sample_factor)
        if factor < 1.0:
            raise ValueError(f"sample_factor must be >= 1 (fewer samples than HF cannot certify), got {factor}")
        object.__setattr__(self, "sample_factor", factor)
        object.__setattr__(self, "tol", _positive("tol", self.tol))
        object.__setattr__(self, "backward_rtol", _positive("backward_rtol", self.backward_rtol, upper=1.0))
        object.__setattr__(self, "initial_level", _positive("initial_level", self.initial_level, allow_none=True))
        object.__setattr__(self, "max_level", _positive("max_level", self.max_level, allow_none=True))
        object.__setattr__(self, "solver_options", _mapping("solver_options", self.solver_options))
        check_sdp_solver(self.solver)
        if self.shapes == "optimized" and self.solver != "ipm":
            raise ValueError("shapes='optimized' is solved by the structured method (solver='ipm'); "
                             f"got solver={self.solver!r}")
        if self.solver == "ipm":
            unknown = sorted(set(self.solver_options) - {"tol", "max_iter"})
            if unknown:
                raise ValueError(f"solver_options for solver='ipm' are tol and max_iter, got {', '.join(unknown)}")
            if "tol" in self.solver_options:
                _positive("solver_options['tol']", self.solver_options["tol"])
            if "max_iter" in self.solver_options:
                _integer("solver_options['max_iter']", self.solver_options["max_iter"], 1)
        if self.remainder not in (None, True, False):
            raise ValueError(f"remainder must be True, False or None, got {self.remainder!r}")
        if self.progress not in (None, True, False):
            raise ValueError(f"progress must be True, False or None, got {self.progress!r}")
        seed_record(self.seed)  # validates the type
        if self.direction == "forward" and self.goal is not None:
            raise ValueError("goal is for direction='backward'; a forward funnel starts from the initial set "
                             "(or initial_level)")
        if self.direction == "backward":
            if self.initial_level is not None:
                raise ValueError("initial_level is for direction='forward'; a backward funnel starts from goal")
            if self.goal is None:
                raise ValueError("direction='backward' needs goal: an Ellipsoid of final deviations or a level")
            if not isinstance(self.goal, Ellipsoid):
                object.__setattr__(self, "goal", _positive("goal", self.goal))
        if self.stage == "paper":
            if self.remainder:
                raise ValueError("remainder bounds are for stage='discrete': the paper's first-order condition "
                                 "is not a bound on the step, whatever its remainder")
            if self.shapes == "optimized":
                raise ValueError("shapes='optimized' needs stage='discrete' (the image of the slice under the step)")
        elif self.disturbance_sampling == "paper":
            raise ValueError("disturbance_sampling='paper' needs stage='paper' (Appendix B differentiates that stage)")
        if self.shapes == "optimized" and self.direction == "backward":
            raise ValueError("shapes='optimized' is forward only (the next shape is the image of the current slice)")
        if self.shapes == "optimized" and self.initial_level is not None:
            raise ValueError("shapes='optimized' starts from the initial set itself; initial_level does not apply")

    def resolved(self, problem):
        """These options with the defaults that depend on ``problem`` chosen (``order``, ``wrap_steps``).

        Parameters
        ----------
        problem : FunnelProblem
            The problem to be solved; its state and disturbance dimensions decide the
            default ``order`` of the discrete stage.

        Returns
        -------
        SamplingSOSOptions
            A copy with ``order`` (and, for optimised shapes, ``wrap_steps``) set.
        """
        from ..sampled.varieties import FunnelVariety

        options, steps = self, problem.n_knots - 1
        if self.shapes == "optimized":
            if self.wrap_steps is None:
                # One window over the whole flight when it is shorter than the default.
                options = dataclasses.replace(options, wrap_steps=min(DEFAULT_WRAP_STEPS, steps))
            elif self.wrap_steps > steps:
                raise ValueError(f"wrap_steps={self.wrap_steps} exceeds the {steps} steps of this problem "
                                 f"({problem.n_knots} knots): a window cannot be longer than the funnel; use "
                                 f"wrap_steps <= {steps} ({steps}: one window, w held over the whole flight; "
                                 "1: restartable slices and a new w at every knot)")
        if self.order is None:
            if self.stage == "paper":
                order = 3
            else:
                boundary = FunnelVariety(problem.system.n, problem.system.p).sphere_product
                highest = 4 if self.shapes == "optimized" else 3
                order = 2
                for r in range(3, highest + 1):
                    if boundary.standard_exponents(2 * r).shape[0] <= SMALL_PROGRAM_ROWS:
                        order = r
            options = dataclasses.replace(options, order=order)
        # The identity's size, before anything is sampled: t = ⌈deg ĝ / 2⌉ + d (deg ĝ = 2r for
        # the discrete stage and optimised shapes, r + 1 for the paper's), on the largest
        # variety a step may use (the ball lifted by a slack, times the lifted W).
        n, p = problem.system.n, problem.system.p
        degree = math.ceil((options.order + 1 if options.stage == "paper" else 2 * options.order) / 2) + options.d
        coordinates = sum(FunnelVariety(n, p, interior=options.stage == "discrete").dims)
        monomials = math.comb(coordinates + 2 * degree, 2 * degree)
        if monomials > MAX_IDENTITY_MONOMIALS:
            raise ValueError(f"order={options.order} and d={options.d} make an identity of degree {2 * degree} in "
                             f"{coordinates} coordinates ({monomials} monomials > {MAX_IDENTITY_MONOMIALS}; n = {n}, "
                             f"p = {p}): too large to sample and solve; use a lower order or d = 0")
        return options

    @property
    def bounds_remainder(self):
        """Whether the Taylor remainder is bounded (resolving the default)."""
        return (self.stage == "discrete") if self.remainder is None else bool(self.remainder)


@dataclass(frozen=True)
class MultiplierSOSOptions:
    """Options of :func:`~edlfunnel.funnel.multiplier_sos.multiplier_sos`.

    Parameters
    ----------
    order : int
        Taylor order r of the closed-loop dynamics; ĝ_k has degree r + 1.
    multiplier_degree : int, optional
        Degree 2t − 2 of the multipliers λ and μ (even); default the smallest with which
        both sides of the identity have the same degree.
    solver : str
        An installed cvxpy SDP solver (default Clarabel; :data:`SDP_SOLVERS`), refused
        otherwise when the options are built.
    solver_options : mapping, optional
    max_gram_size : int
        Largest accepted Gram matrix side; larger programs are refused before anything is built.
    tol : float
        Largest accepted ‖e‖₁ of the coefficient-identity residual, relative to max(1, β).
    on_failure : {"raise", "flag"}
    """

    order: int = 3
    multiplier_degree: Optional[int] = None
    solver: str = "CLARABEL"
    solver_options: Any = None
    max_gram_size: int = 400
    tol: float = 1e-6
    on_failure: str = "raise"

    def __post_init__(self):
        object.__setattr__(self, "order", _integer("order", self.order, 1))
        minimum = 2 * math.ceil((self.order + 1) / 2) - 2
        if self.multiplier_degree is not None:
            degree = _integer("multiplier_degree", self.multiplier_degree, minimum)
            if degree % 2:
                raise ValueError(f"multiplier_degree must be an even integer >= {minimum} for order {self.order}, "
                                 f"got {self.multiplier_degree}")
            object.__setattr__(self, "multiplier_degree", degree)
        check_sdp_solver(self.solver, allow_ipm=False)
        object.__setattr__(self, "max_gram_size", _integer("max_gram_size", self.max_gram_size, 1))
        object.__setattr__(self, "tol", _positive("tol", self.tol))
        object.__setattr__(self, "solver_options", _mapping("solver_options", self.solver_options))
        _choice("on_failure", self.on_failure, FAILURE_MODES)

    @property
    def multiplier_degree_used(self):
        """The multiplier degree in effect (resolving the default)."""
        if self.multiplier_degree is not None:
            return self.multiplier_degree
        return 2 * math.ceil((self.order + 1) / 2) - 2


@dataclass(frozen=True)
class MonteCarloOptions:
    """Options of :func:`~edlfunnel.funnel.monte_carlo.monte_carlo`.

    Parameters
    ----------
    n_trajectories : int
        Number of simulated trajectories (≥ 2).
    seed : int, numpy.random.Generator, dict or None
    controller : {"tracking", "zoh"}
        The feedback law simulated (see :mod:`edlfunnel.trajectory`).
    substeps : int
        RK4 steps per knot interval (≥ 1).
    keep_trajectories : bool
        Keep the sample trajectories in ``Funnel.trajectories``.
    chunk_size : int, optional
        Trajectories per chunk (default: all at once in-process, 25 000 per task on a Dask
        client). The result does not depend on it.
    progress : bool, optional
        Show a progress bar (default: only interactively).
    disturbance_window : int, optional
        Knot intervals over which one draw of w is held: ``None`` (default) holds it over
        the whole flight (an uncertain parameter), 1 draws a new w for every interval,
        j draws one per window of j intervals starting at knots 0, j, 2j, … (the model of
        a shape-optimised funnel with ``wrap_steps=j``). Tightness is judged against the
        Monte Carlo of the funnel's own model.
    """

    n_trajectories: int = 10_000
    seed: Any = 0
    controller: str = "tracking"
    substeps: int = 1
    keep_trajectories: bool = True
    chunk_size: Optional[int] = None
    progress: Optional[bool] = None
    disturbance_window: Optional[int] = None

    def __post_init__(self):
        object.__setattr__(self, "n_trajectories", _integer("n_trajectories", self.n_trajectories, 2))
        object.__setattr__(self, "substeps", _integer("substeps", self.substeps, 1))
        if self.disturbance_window is not None:
            object.__setattr__(self, "disturbance_window", _integer("disturbance_window", self.disturbance_window, 1))
        _choice("controller", self.controller, CONTROLLERS)
        if self.chunk_size is not None:
            object.__setattr__(self, "chunk_size", _integer("chunk_size", self.chunk_size, 1))
        if self.progress not in (None, True, False):
            raise ValueError(f"progress must be True, False or None, got {self.progress!r}")
        seed_record(self.seed)


@dataclass(frozen=True)
class LinearEllipsoidOptions:
    """Options of :func:`~edlfunnel.funnel.linear.linear_ellipsoid` (it has none; kept for the common interface)."""
