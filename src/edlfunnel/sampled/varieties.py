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

__all__ = ["SphereProduct", "FunnelVariety", "sphere_hilbert_function", "independent_columns", "RANK_RTOL"]

#: Relative threshold of every numerical rank in edlfunnel (pivoted QR, |R_jj| / |R_11|).
#: Measured on products of unit spheres up to degree 8, with Hermite and monomial
#: evaluation matrices at twice as many random points as columns: the independent part
#: stays above 5e-5 of the largest pivot and the dependent part below 1e-15, so 1e-9
#: sits about five decades from either side.
RANK_RTOL = 1e-9


def independent_columns(matrix, rtol=RANK_RTOL):
    """Indices of a well-conditioned set of linearly independent columns (pivoted QR).

    Parameters
    ----------
    matrix : ndarray, shape (M, T)
    rtol : float
        Columns whose pivot is below ``rtol`` times the largest are dependent.

    Returns
    -------
    ndarray of int
        The rank-many pivot columns, sorted.

    Examples
    --------
    >>> independent_columns(np.array([[1.0, 2.0, 0.0], [0.0, 0.0, 1.0]])).tolist()
    [1, 2]
    """
    from scipy.linalg import qr

    matrix = np.asarray(matrix, dtype=float)
    if matrix.size == 0:
        return np.zeros(0, dtype=int)
    _, r_factor, pivots = qr(matrix, mode="economic", pivoting=True)
    diagonal = np.abs(np.diag(r_factor))
    if diagonal[0] == 0:
        return np.zeros(0, dtype=int)
    return np.sort(pivots[: int(np.sum(diagonal > diagonal[0] * rtol))])


def sphere_hilbert_function(n, m):
    """Closed-form Hilbert function of the sphere S^{n−1} ⊂ R^n at degree m.

    Parameters
    ----------
    n : int
        Ambient dimension (the sphere is S^{n−1}).
    m : int
        Degree; negative degrees give 0.

    Returns
    -------
    int
        C(n + m, m) − C(n + m − 2, m − 2), the number of polynomials of degree ≤ m that
        are independent on the sphere.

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
        """Uniform samples on each factor, shape (count, n_coords).

        Parameters
        ----------
        count : int
            Number of points.
        seed : int, numpy.random.Generator or None, optional
            Randomness, through :func:`~edlfunnel._checks.as_generator`.

        Returns
        -------
        ndarray, shape (count, n_coords)
            Dimensionless points, a unit vector in each factor's block of coordinates.
        """
        rng = as_generator(seed)
        return np.concatenate([sample_unit_sphere(count, d, rng) for d in self.dims], axis=1)

    def standard_exponents(self, degree):
        """Exponents of the standard monomials of degree ≤ ``degree``, shape (HF, n_coords).

        Parameters
        ----------
        degree : int
            Largest total degree.

        Returns
        -------
        ndarray of int, shape (HF_V(degree), n_coords)
            The monomials of degree ≤ ``degree`` whose exponent of each factor's first
            coordinate is at most 1 (a basis of the quotient ring up to that degree).
        """
        exponents = monomial_exponents(self.n_coords, degree)
        firsts = np.cumsum((0,) + self.dims[:-1])
        keep = np.all(exponents[:, firsts] <= 1, axis=1)
        return exponents[keep]

    def hilbert_function(self, degree, seed=0):
        """HF_V(degree) computed numerically: the rank of the monomial evaluation matrix.

        The monomials of degree ≤ ``degree`` are evaluated at twice as many random points
        of V as there are monomials; the rank is that of :func:`independent_columns`.
        The result does not depend on the seed (generic points); the closed form is the
        number of :meth:`standard_exponents`.

        Parameters
        ----------
        degree : int
            Largest total degree of the monomials.
        seed : int, numpy.random.Generator or None, optional
            Randomness of the evaluation points (default 0).

        Returns
        -------
        int
        """
        exponents = monomial_exponents(self.n_coords, degree)
        points = self.sample(2 * exponents.shape[0], seed)
        return int(independent_columns(evaluate_basis(points, exponents, "monomial")).size)

    def singular_values(self, degree, family="hermite", seed=0):
        """Singular values of the evaluation matrix of all monomials of degree ≤ ``degree``.

        Evaluated at twice as many random points of the variety as there are monomials and
        divided by the largest; the number above round-off is HF_V(degree), the rest are
        the directions of polynomials that vanish on V.

        Parameters
        ----------
        degree : int
            Largest total degree of the monomials.
        family : {"hermite", "monomial"}, optional
            Polynomial family the exponents are evaluated in
            (:func:`~edlfunnel.polynomials.evaluate_basis`; default ``"hermite"``).
        seed : int, numpy.random.Generator or None, optional
            Randomness of the evaluation points (default 0).

        Returns
        -------
        ndarray, shape (number of monomials,)
            Decreasing.
        """
        exponents = monomial_exponents(self.n_coords, degree)
        points = self.sample(2 * exponents.shape[0], seed)
        singular = np.linalg.svd(evaluate_basis(points, exponents, family), compute_uv=False)
        return singular / singular[0]

    def vanishing_polynomials(self, degree, names=None, seed=0):
        """A basis of the polynomials of degree ≤ ``degree`` that vanish on V, as sympy expressions.

        The null space of the monomial evaluation matrix at random points, in reduced row
        echelon form with the highest-degree monomials as pivots (so zᵀz − 1 comes out as
        z₀² + z₁² + … − 1), coefficients rounded to rationals.

        Parameters
        ----------
        degree : int
        names : sequence of str, optional
            Coordinate names (default z0, z1, …).
        seed : int

        Returns
        -------
        list of sympy.Expr
        """
        import sympy as sp

        exponents = monomial_exponents(self.n_coords, degree)
        points = self.sample(2 * exponents.shape[0], seed)
        values = evaluate_basis(points, exponents, "monomial")
        rank = independent_columns(values).size
        _, _, right = np.linalg.svd(values)
        null = right[rank:]
        symbols = sp.symbols(list(names) if names else [f"z{i}" for i in range(self.n_coords)])
        monomials = [sp.Mul(*[s**int(e) for s, e in zip(symbols, row)]) for row in exponents]
        columns = np.argsort(-exponents.sum(axis=1), kind="stable")  # pivot on the highest degree first
        reduced, _ = sp.Matrix(np.round(null[:, columns], 12)).rref(iszerofunc=lambda x: abs(x) < 1e-9)
        polys = []
        for row in np.array(reduced.tolist(), dtype=float):
            if np.max(np.abs(row)) < 1e-9:
                continue
            polys.append(sp.nsimplify(sum(sp.Float(round(c, 6)) * monomials[i] for c, i in zip(row, columns)
                                          if abs(c) > 1e-6), rational=True))
        return polys


@dataclass(frozen=True)
class FunnelVariety:
    """Where a funnel step's certificate lives: the slice (boundary or ball) times the lifted W.

    Coordinates y = (z, [s_z], v, s): z on the unit sphere S^{n−1} (the boundary B_k), or
    (z, s_z) on S^n (the whole ball, lifted by the slack s_z); (v, s) on S^p (the ball W,
    lifted by s), present when p > 0.

    Parameters
    ----------
    n : int
        State dimension.
    p : int
        Disturbance dimension.
    interior : bool
        Certify the whole ball instead of its boundary.

    Examples
    --------
    >>> variety = FunnelVariety(3, 2, interior=True)
    >>> variety.dims, variety.slack_indices
    ((4, 3), (3, 6))
    """

    n: int
    p: int
    interior: bool = False

    @property
    def dims(self):
        """Ambient dimensions of the sphere factors."""
        return (self.n + int(self.interior),) + ((self.p + 1,) if self.p else ())

    @property
    def sphere_product(self):
        """The variety as a :class:`SphereProduct`."""
        return SphereProduct(self.dims)

    @property
    def slack_indices(self):
        """Coordinates of the slacks (the stage does not depend on them)."""
        slacks = [self.n] if self.interior else []
        if self.p:
            slacks.append(self.n + int(self.interior) + self.p)
        return tuple(slacks)

    def split(self, y):
        """(z, v) of points y (M, n_coords).

        Parameters
        ----------
        y : ndarray, shape (M, n_coords)
            Points of the variety (dimensionless).

        Returns
        -------
        z : ndarray, shape (M, n)
            The state coordinates (on the unit sphere, or in the unit ball if interior).
        v : ndarray, shape (M, p)
            The disturbance coordinates (in the unit ball).
        """
        start = self.n + int(self.interior)
        return y[:, : self.n], y[:, start : start + self.p]

    def sample(self, count, seed=None):
        """Uniform samples, shape (count, n_coords).

        Parameters
        ----------
        count : int
            Number of points.
        seed : int, numpy.random.Generator or None, optional
            Randomness, through :func:`~edlfunnel._checks.as_generator`.

        Returns
        -------
        ndarray, shape (count, n_coords)
            See :meth:`SphereProduct.sample`.
        """
        return self.sphere_product.sample(count, seed)
