"""Funnel solvers, their options, problem and result types, and the independent checks.

Use :class:`FunnelProblem` to state a problem (system, reference, P_k, K_k, initial set,
disturbance set), then call a solver; each returns a :class:`Funnel` (one contract:
levels, shapes, ``success``, ``guarantee``, ``certified``, per-step certificates, the same
diagnostics columns, options and seed):

* :func:`sampling_sos`: the paper's sampling quotient-ring SOS funnel, with checked
  certificates; by default certified for the exact RK4 step of the closed loop;
* :func:`multiplier_sos`: the S-procedure baseline (the paper's first-order condition);
* :func:`monte_carlo`: the envelope of simulated trajectories (an inner estimate);
* :func:`linear_ellipsoid`: the initial ellipsoid through the linearised closed loop;
* :func:`compute_funnel`: one front door to all four, by method name.

Then check what a funnel claims: :func:`verify` re-derives every step from the funnel's own
arrays on new samples and checks that its certificates are those of its data (a variant
made with :func:`dataclasses.replace` fails, naming the knot and what changed), and
:func:`falsify` searches every slice for counterexamples. Every funnel says what its slices
mean (``slice_meaning``: one-step invariant, or the trajectories from S₁ only) and which
disturbances it covers (``disturbance_model``). Read a funnel
with :func:`contact` and :func:`radius_ratio` (how tight it is against Monte Carlo) and
:func:`certified_output_bounds` (certified bounds of outputs such as the heat rate over
every slice).
"""

from . import diagnostics
from .falsifier import Falsification, falsify, finite_difference_gradient
from .linear import linear_ellipsoid, linear_stage_levels, linear_stage_ratios
from .methods import METHODS, compute_funnel
from .monte_carlo import monte_carlo, sampled_disturbances, worker_config
from .multiplier_sos import multiplier_sos
from .outputs import OutputBounds, certified_output_bounds
from .options import LinearEllipsoidOptions, MonteCarloOptions, MultiplierSOSOptions, SamplingSOSOptions
from .problem import FunnelProblem
from .claims import DISTURBANCE_MODELS, SLICE_MEANINGS
from .result import (DIAGNOSTIC_COLUMNS, GUARANTEES, TIMING_KEYS, CertificateError, Funnel, MultiplierCertificate,
                     StepCertificate)
from .sampling_sos import goal_level, sampling_sos
from .tightness import contact, levels_in, minimum_volume_ellipsoid, radius_ratio
from .verify import VERIFY_COLUMNS, Verification, verify

__all__ = [
    "FunnelProblem",
    "Funnel",
    "StepCertificate",
    "MultiplierCertificate",
    "CertificateError",
    "GUARANTEES",
    "DIAGNOSTIC_COLUMNS",
    "TIMING_KEYS",
    "SLICE_MEANINGS",
    "DISTURBANCE_MODELS",
    "SamplingSOSOptions",
    "MultiplierSOSOptions",
    "MonteCarloOptions",
    "LinearEllipsoidOptions",
    "sampling_sos",
    "multiplier_sos",
    "monte_carlo",
    "sampled_disturbances",
    "worker_config",
    "linear_ellipsoid",
    "compute_funnel",
    "METHODS",
    "linear_stage_ratios",
    "linear_stage_levels",
    "goal_level",
    "verify",
    "Verification",
    "VERIFY_COLUMNS",
    "contact",
    "radius_ratio",
    "levels_in",
    "minimum_volume_ellipsoid",
    "certified_output_bounds",
    "OutputBounds",
    "falsify",
    "Falsification",
    "finite_difference_gradient",
]
