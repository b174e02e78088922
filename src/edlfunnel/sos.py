"""Is this polynomial a sum of squares? The Gram-matrix SDP of the paper's eq. (sos-sdp).

A polynomial p of degree 2k is a sum of squares (SOS) exactly when

.. math:: p(x) = z(x)^T Q\\, z(x), \\qquad Q \\succeq 0,

for the vector z(x) of monomials of degree at most k (Parrilo 2000). Matching the
coefficients of both sides monomial by monomial is a linear equality on Q, so the search
for a Gram matrix is a semidefinite feasibility problem. :func:`sos_gram` sets it up for
a sympy polynomial and returns a :class:`GramCertificate` whose decomposition
p = Σ λ_i q_i² can be inspected and checked at any points.

This is the global, coefficient-matching form, for teaching and for small known-answer
checks. The funnel solvers of :mod:`edlfunnel.funnel` certify polynomials on varieties by
sampling instead (:class:`~edlfunnel.sampled.SampleSet`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import sympy as sp

from .sampled.sdp import timed_solve
from .polynomials import monomial_exponents

__all__ = ["GramCertificate", "sos_gram", "EIGENVALUE_RTOL"]

#: Eigenvalues of a Gram matrix below this fraction of the largest are dropped from the
#: decomposition: an interior-point solver (Clarabel, default tolerances about 1e-8) leaves
#: the zero eigenvalues of a rank-deficient Q at that level, and they carry no square.
EIGENVALUE_RTOL = 1e-8


@dataclass(frozen=True)
class GramCertificate:
    """The outcome of :func:`sos_gram`: p(x) = z(x)ᵀ Q z(x) with Q ⪰ 0, or a failure.

    Attributes
    ----------
    polynomial : sympy.Expr
        The polynomial p that was tested (expanded).
    variables : tuple of sympy.Symbol
        Its variables x, length n.
    exponents : ndarray of int, shape (G, n)
        Exponents of the monomial vector z(x), one row per monomial, graded.
    status : str
        The solver status (``"optimal"`` when a Gram matrix was found, ``"infeasible"``
        when the solver proved there is none), or ``"odd degree"`` without a solve.
    gram : ndarray, shape (G, G), or None
        The Gram matrix Q (None unless one was found: ``success``).

    Examples
    --------
    >>> x = sp.Symbol("x")
    >>> certificate = sos_gram(x**2 + 2 * x + 2, [x])
    >>> certificate.success, [str(m) for m in certificate.monomials]
    (True, ['1', 'x'])
    """

    polynomial: sp.Expr
    variables: tuple
    exponents: np.ndarray
    status: str
    gram: np.ndarray = None

    @property
    def success(self):
        """Whether a Gram matrix was found, i.e. p was certified SOS."""
        return self.gram is not None

    @property
    def monomials(self):
        """z(x) as a list of sympy monomials, length G."""
        return [sp.Mul(*[v**int(e) for v, e in zip(self.variables, row)]) for row in self.exponents]

    @property
    def eigenvalues(self):
        """Eigenvalues of Q in increasing order, shape (G,).

        Raises
        ------
        ValueError
            If no Gram matrix was found.
        """
        return np.linalg.eigvalsh(self._gram())

    def _gram(self):
        if not self.success:
            raise ValueError(f"no Gram matrix: the solver reported {self.status!r}")
        return self.gram

    def decomposition(self, rtol=EIGENVALUE_RTOL):
        """The SOS decomposition p = Σ_i λ_i q_i(x)² read off Q = Σ_i λ_i v_i v_iᵀ.

        Parameters
        ----------
        rtol : float
            Eigenvalues below ``rtol`` times the largest are dropped (solver round-off,
            see :data:`EIGENVALUE_RTOL`).

        Returns
        -------
        list of (float, sympy.Expr)
            Pairs (λ_i, q_i) with λ_i > 0 and q_i = v_iᵀ z(x), largest λ first.

        Raises
        ------
        ValueError
            If no Gram matrix was found.
        """
        values, vectors = np.linalg.eigh(self._gram())
        z = self.monomials
        keep = np.flatnonzero(values > rtol * values.max())[::-1]
        return [(float(values[i]), sp.Add(*[float(c) * m for c, m in zip(vectors[:, i], z)])) for i in keep]

    def max_error(self, points, rtol=EIGENVALUE_RTOL):
        """Largest |p(x) − Σ λ_i q_i(x)²| over points x: a check of the decomposition.

        Parameters
        ----------
        points : ndarray, shape (M, n)
        rtol : float
            As in :meth:`decomposition`.

        Returns
        -------
        float
        """
        points = np.atleast_2d(np.asarray(points, dtype=float))
        p = sp.lambdify(self.variables, self.polynomial, "numpy")
        terms = [(w, sp.lambdify(self.variables, q, "numpy")) for w, q in self.decomposition(rtol)]
        columns = points.T
        count = points.shape[:1]
        exact = np.broadcast_to(p(*columns), count)
        sos = sum(w * np.broadcast_to(q(*columns), count) ** 2 for w, q in terms)
        return float(np.max(np.abs(exact - sos)))


def sos_gram(polynomial, variables, *, solver="CLARABEL", solver_options=None):
    """Look for a Gram matrix Q ⪰ 0 with p(x) = z(x)ᵀ Q z(x) (the paper's eq. sos-sdp).

    z(x) holds the monomials of degree d when p is homogeneous of degree 2d, and of degree
    0 … d otherwise (the Newton polytope of p allows no others for a homogeneous p). The
    coefficients of both sides are matched monomial by monomial, a linear equality on Q,
    and the SDP is solved as a feasibility problem.

    Parameters
    ----------
    polynomial : sympy.Expr
        p, a polynomial in ``variables`` with real coefficients.
    variables : sequence of sympy.Symbol, length n
    solver : str
        cvxpy solver name.
    solver_options : dict, optional
        Passed to the solver.

    Returns
    -------
    GramCertificate
        ``status`` is the solver's (``"optimal"`` or ``"infeasible"``), ``"infeasible"``
        without a solve when p has a term no z(x)ᵀQz(x) can produce, or ``"odd degree"``.

    Raises
    ------
    ValueError
        If ``polynomial`` is not a polynomial in ``variables``.

    Notes
    -----
    The paper's eq. (sos-sdp):

    .. math:: p \\in \\Sigma_{2k}[x] \\iff \\exists\\, Q \\succeq 0 : p(x) = Z(x)^T Q\\, Z(x).

    References
    ----------
    Parrilo2000, Derollez2021

    Examples
    --------
    >>> x, y = sp.symbols("x y")
    >>> sos_gram(x**2 - 2*x*y + 2*y**2, [x, y]).success
    True
    >>> sos_gram(x**2 - y**2, [x, y]).status
    'infeasible'
    """
    import cvxpy as cp  # on first use: importing cvxpy takes seconds
    variables = tuple(variables)
    expression = sp.expand(polynomial)
    try:
        poly = sp.Poly(expression, *variables)
    except (sp.PolificationFailed, sp.PolynomialError) as err:
        raise ValueError(f"polynomial must be a polynomial in {variables}: {err}") from None
    if not poly.free_symbols <= set(variables):
        raise ValueError(f"polynomial has symbols other than {variables}: {poly.free_symbols - set(variables)}")
    n, degree = len(variables), poly.total_degree()
    half = degree // 2
    exponents = monomial_exponents(n, half, min_degree=half if poly.is_homogeneous else 0)
    if degree % 2:
        return GramCertificate(expression, variables, exponents, "odd degree")
    G = exponents.shape[0]
    gram = cp.Variable((G, G), PSD=True)
    pairs = {}
    for i, j in itertools.product(range(G), repeat=2):
        pairs.setdefault(tuple(exponents[i] + exponents[j]), []).append((i, j))
    coefficients = {monom: float(c) for monom, c in zip(poly.monoms(), poly.coeffs())}
    if any(monom not in pairs for monom in coefficients):  # a term z(x)ᵀQz(x) cannot produce
        return GramCertificate(expression, variables, exponents, "infeasible")
    constraints = [sum(gram[i, j] for i, j in entries) == coefficients.get(monom, 0.0)
                   for monom, entries in pairs.items()]
    status, _ = timed_solve(cp.Problem(cp.Minimize(0), constraints), solver, dict(solver_options or {}))
    found = status == "optimal" and gram.value is not None
    return GramCertificate(expression, variables, exponents, status, np.array(gram.value) if found else None)
