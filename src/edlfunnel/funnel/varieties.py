"""Sampling the algebraic varieties of the funnel certificates, and counting how many samples suffice.

In whitened coordinates every variety the solvers need is a product of unit spheres:

* the slice boundary B_k is S^{n−1} in z (x̄ = √(2ρ_k) C_k⁻ᵀ z, P_k = C_k C_kᵀ);
* the lifted disturbance ball {(v, s) : vᵀv + s² = 1} is S^p, whose projection on v is
  the whole unit ball W.

A polynomial identity of degree ≤ m holds on the variety V as soon as it holds at
HF_V(m) generic points, where HF_V is the Hilbert function (Cifuentes & Parrilo 2017):
the dimension of the polynomials of degree ≤ m restricted to V. It is the rank of the
evaluation matrix of the monomials at enough random points of V; for one sphere
S^{n−1} ⊂ R^n it is C(n + m, m) − C(n + m − 2, m − 2).

The quadrics z_1² + … − 1 of the factors have coprime leading monomials, so they form a
Gröbner basis for a graded order, and the *standard monomials* (exponent of the first
coordinate of every factor at most 1) are a basis of the restrictions: their count is
HF_V, a closed form to check the numerical rank against. The solvers pick a basis of
independent monomials numerically instead (pivoted QR), which works on any variety
whose coordinates are bounded by 1, such as the paper's union of ∂W and the Newton roots;
every such monomial is bounded by 1 in absolute value on V, which gives the rigorous
residual bound used to round certified levels up (see :mod:`edlfunnel.funnel.sampling_sos`).
"""

from __future__ import annotations

from dataclasses import dataclass
from math import comb

import numpy as np

from .._checks import as_generator
from ..ellipsoids import sample_unit_sphere
from ..polynomials import evaluate_basis, monomial_exponents

__all__ = ["SphereProduct", "sphere_hilbert_function"]


def sphere_hilbert_function(n, m):
    """Closed-form Hilbert function of the sphere S^{n−1} ⊂ R^n at degree m.

    Examples
    --------
    >>> sphere_hilbert_function(6, 4)
    182
    """
    if m < 0:
        return 0
    return comb(n + m, m) - (comb(n + m - 2, m - 2) if m >= 2 else 0)


@dataclass(frozen=True)
class SphereProduct:
    """The variety S^{d_1 − 1} × … × S^{d_r − 1} ⊂ R^{d_1 + … + d_r}.

    Parameters
    ----------
    dims : tuple of int
        The ambient dimension d_i of every sphere factor (d_i ≥ 1; d_i = 1 gives the two
        points ±1).
    """

    dims: tuple

    def __post_init__(self):
        dims = tuple(int(d) for d in self.dims)
        if not dims or any(d < 1 for d in dims):
            raise ValueError(f"dims must be positive integers, got {self.dims}")
        object.__setattr__(self, "dims", dims)

    @property
    def n_coords(self):
        """Number of ambient coordinates."""
        return sum(self.dims)

    def sample(self, count, seed=None):
        """Uniform samples on each factor, shape (count, n_coords)."""
        rng = as_generator(seed)
        return np.concatenate([sample_unit_sphere(count, d, rng) for d in self.dims], axis=1)

    def standard_exponents(self, degree):
        """Exponents of the standard monomials of degree ≤ ``degree``, shape (HF, n_coords)."""
        exponents = monomial_exponents(self.n_coords, degree)
        firsts = np.cumsum((0,) + self.dims[:-1])
        keep = np.all(exponents[:, firsts] <= 1, axis=1)
        return exponents[keep]

    def hilbert_function(self, degree, seed=0):
        """HF_V(degree) computed numerically: the rank of the monomial evaluation matrix.

        The monomials of degree ≤ ``degree`` are evaluated at twice as many random points
        of V as there are monomials, in a Hermite basis for conditioning, and the rank is
        read off the singular values.
        """
        exponents = monomial_exponents(self.n_coords, degree)
        points = self.sample(2 * exponents.shape[0], seed)
        singular = np.linalg.svd(evaluate_basis(points, exponents, "hermite"), compute_uv=False)
        return int(np.sum(singular > singular[0] * 1e-9))
