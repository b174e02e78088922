"""Sampled sum-of-squares certificates on products of unit spheres: the machinery below every solver.

A sampled certificate proves that a polynomial stays below a bound on a variety V by an
SOS identity imposed only at well-chosen points of V (Cifuentes & Parrilo; Shen & Tedrake;
the paper's Section III). Its parts, one module each:

* :mod:`~edlfunnel.sampled.varieties`: the varieties (:class:`SphereProduct`,
  :class:`FunnelVariety`), their Hilbert functions and numerical rank;
* :mod:`~edlfunnel.sampled.certificate`: the sample sets and Gram bases
  (:class:`SampleSet`, :class:`GramBasis`), the solver of one certificate
  (:class:`StepCertifier`) and the rigorous check of its residual;
* :mod:`~edlfunnel.sampled.sdp`: the sampled SDP in cvxpy (:class:`GramSDP`);
* :mod:`~edlfunnel.sampled.ipm`: the structured interior-point methods (the rank-one SDP
  of a fixed shape, the max-det SDP of an optimised one).

:mod:`edlfunnel.funnel`, :mod:`edlfunnel.sos` and :mod:`edlfunnel.roa` build on it; it
imports none of them.
"""

from .certificate import GramBasis, SampleSet, StepCertifier
from .sdp import GramSDP
from .varieties import FunnelVariety, SphereProduct, independent_columns, sphere_hilbert_function

__all__ = ["GramBasis", "SampleSet", "StepCertifier", "GramSDP", "FunnelVariety", "SphereProduct",
           "independent_columns", "sphere_hilbert_function"]
