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
(``python -m benchmarks``).

Every name below, and every submodule (:mod:`edlfunnel.plotting`, :mod:`edlfunnel.sweep`,
:mod:`edlfunnel.sampled`, ...), is imported on first access (a module ``__getattr__``,
PEP 562), so ``import edlfunnel`` loads none of sympy, pandas, scipy or matplotlib, and
``from edlfunnel import *`` leaves matplotlib out.
"""

#: Where each public name is defined, by the module it is imported from on first access.
_EXPORTS = {
    ".systems": ("System",),
    ".trajectory": ("Trajectory", "rollout", "simulate_closed_loop"),
    ".ellipsoids": ("Ellipsoid",),
    ".lqr": ("tvlqr", "TVLQRResult"),
    ".polynomials": ("PolynomialMap", "evaluate_basis", "monomial_exponents"),
    ".funnel": ("FunnelProblem", "Funnel", "CertificateError", "SamplingSOSOptions", "MultiplierSOSOptions",
                "MonteCarloOptions", "compute_funnel", "sampling_sos", "multiplier_sos", "monte_carlo",
                "linear_ellipsoid", "verify", "falsify"),
    ".roa": ("region_of_attraction", "RegionOfAttraction"),
    ".sos": ("sos_gram", "GramCertificate"),
    ".trajopt": ("solve_trajopt", "TrajOptProblem", "TrajOptOptions", "TrajOptResult", "PathConstraint",
                 "ConvergenceReport"),
}
_ORIGIN = {name: module for module, names in _EXPORTS.items() for name in names}

# plotting is an attribute like every public submodule, but not in __all__: `import *`
# would load matplotlib for it.
__all__ = [*_ORIGIN, "funnel", "models", "roa", "sampled", "scenarios", "sos", "sweep", "trajopt"]


def __getattr__(name):
    import importlib

    if name in _ORIGIN:
        value = getattr(importlib.import_module(_ORIGIN[name], __name__), name)
    elif name in _submodules():
        value = importlib.import_module(f".{name}", __name__)
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value  # the next access is a plain lookup
    return value


def __dir__():
    return sorted({*globals(), *_ORIGIN, *_submodules()})


def _submodules():
    """The public submodules (no leading underscore), found on disk without importing them."""
    import pkgutil

    return {info.name for info in pkgutil.iter_modules(__path__) if not info.name.startswith("_")}
