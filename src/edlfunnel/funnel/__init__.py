"""Funnel solvers and their problem and result types.

Use :class:`FunnelProblem` to state a problem (system, reference, P_k, K_k, initial set,
disturbance set), then call a solver; each returns a :class:`Funnel`:

* :func:`sampling_sos`: the paper's sampling quotient-ring SOS funnel, a checked certificate;
* :func:`monte_carlo`: the envelope of simulated trajectories (an inner estimate);
* :func:`linear_ellipsoid`: the initial ellipsoid through the linearised closed loop.
"""

from .falsifier import Falsification, falsify
from .linear import linear_ellipsoid
from .monte_carlo import monte_carlo
from .multiplier_sos import multiplier_sos
from .problem import FunnelProblem
from .result import CertificateError, Funnel
from .sampling_sos import sampling_sos
from .varieties import SphereProduct, sphere_hilbert_function

__all__ = [
    "FunnelProblem",
    "Funnel",
    "CertificateError",
    "sampling_sos",
    "multiplier_sos",
    "monte_carlo",
    "falsify",
    "Falsification",
    "linear_ellipsoid",
    "SphereProduct",
    "sphere_hilbert_function",
]
