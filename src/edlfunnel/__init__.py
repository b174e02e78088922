"""edlfunnel: sampling-based sum-of-squares invariant funnels for entry vehicles.

A companion library to Derollez, Le Cleac'h & Manchester, "Robust Entry Vehicle Guidance
with Sampling-Based Invariant Funnels" (IEEE Aerospace 2021). The usual cycle is

1. a :class:`System` from sympy expressions (or a model from :mod:`edlfunnel.models`);
2. a reference :class:`Trajectory` and its :func:`tvlqr` gains;
3. a :class:`FunnelProblem` with the initial and disturbance :class:`Ellipsoid` sets
   (or a ready one from :mod:`edlfunnel.scenarios`);
4. a solver from :mod:`edlfunnel.funnel` (:func:`sampling_sos`, :func:`multiplier_sos`,
   :func:`monte_carlo`, :func:`linear_ellipsoid`), each returning a :class:`Funnel`;
5. :func:`falsify` to search every step of a funnel for counterexamples.

:func:`region_of_attraction` is the time-invariant special case, and
:mod:`edlfunnel.bench` measures the solvers (``python -m edlfunnel.bench``).
"""

from . import bench, funnel, models, plotting, scenarios, trajopt
from .ellipsoids import Ellipsoid
from .funnel import (
    CertificateError,
    Funnel,
    FunnelProblem,
    falsify,
    linear_ellipsoid,
    monte_carlo,
    multiplier_sos,
    sampling_sos,
)
from .lqr import TVLQRResult, tvlqr
from .polynomials import PolynomialMap, evaluate_basis, monomial_exponents
from .roa import RegionOfAttraction, region_of_attraction
from .systems import System
from .trajectory import Trajectory, rollout, simulate_closed_loop
from .trajopt import ConvergenceReport, PathConstraint, TrajOptOptions, TrajOptProblem, TrajOptResult, solve_trajopt

__all__ = [
    "System",
    "Trajectory",
    "rollout",
    "simulate_closed_loop",
    "Ellipsoid",
    "tvlqr",
    "TVLQRResult",
    "PolynomialMap",
    "evaluate_basis",
    "monomial_exponents",
    "FunnelProblem",
    "Funnel",
    "CertificateError",
    "sampling_sos",
    "multiplier_sos",
    "monte_carlo",
    "linear_ellipsoid",
    "falsify",
    "region_of_attraction",
    "RegionOfAttraction",
    "solve_trajopt",
    "TrajOptProblem",
    "TrajOptOptions",
    "TrajOptResult",
    "PathConstraint",
    "ConvergenceReport",
    "bench",
    "funnel",
    "models",
    "plotting",
    "scenarios",
    "trajopt",
]
