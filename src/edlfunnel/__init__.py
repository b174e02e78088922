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

:func:`verify` re-derives a funnel's every step from its own arrays on new samples, and checks
that its certificates are those of its data.
:func:`sos_gram` decides whether a polynomial is a sum of squares (the paper's eq.
sos-sdp), :func:`region_of_attraction` is the time-invariant special case of a funnel
(with its brute-force checks in :mod:`edlfunnel.roa`), and
the benchmark suite beside the library, ``benchmarks/`` in the repository, measures the solvers
(``python -m benchmarks``); matplotlib is not imported until :mod:`edlfunnel.plotting` is used.
"""

from . import funnel, models, roa, sampled, scenarios, sos, trajopt
from .ellipsoids import Ellipsoid
from .funnel import (
    CertificateError,
    Funnel,
    FunnelProblem,
    MonteCarloOptions,
    MultiplierSOSOptions,
    SamplingSOSOptions,
    compute_funnel,
    falsify,
    linear_ellipsoid,
    monte_carlo,
    multiplier_sos,
    sampling_sos,
    verify,
)
from .lqr import TVLQRResult, tvlqr
from .polynomials import PolynomialMap, evaluate_basis, monomial_exponents
from .roa import RegionOfAttraction, region_of_attraction
from .sos import GramCertificate, sos_gram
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
    "SamplingSOSOptions",
    "MultiplierSOSOptions",
    "MonteCarloOptions",
    "compute_funnel",
    "sampling_sos",
    "multiplier_sos",
    "monte_carlo",
    "linear_ellipsoid",
    "verify",
    "falsify",
    "region_of_attraction",
    "RegionOfAttraction",
    "sos_gram",
    "GramCertificate",
    "solve_trajopt",
    "TrajOptProblem",
    "TrajOptOptions",
    "TrajOptResult",
    "PathConstraint",
    "ConvergenceReport",
    "funnel",
    "models",
    "plotting",
    "roa",
    "scenarios",
    "sos",
    "trajopt",
]


def __getattr__(name):
    # plotting (matplotlib) loads on first use, so `import edlfunnel` stays light.
    if name == "plotting":
        import importlib

        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
