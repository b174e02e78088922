"""Polynomials: bases, vectorised evaluation, and Taylor polynomial maps.

Two representations are used, each where it is natural.

* A **basis** is a list of exponent vectors (one row per basis element) together with a
  family: ``"monomial"`` (``z**alpha``) or ``"hermite"`` (products of probabilists' Hermite
  polynomials :math:`\\mathrm{He}_{\\alpha_1}(z_1)\\cdots\\mathrm{He}_{\\alpha_q}(z_q)`). Both
  families of the same exponent set span the same space; Hermite products are better
  conditioned, which is why the paper uses them for the Gram basis.
* A :class:`PolynomialMap` stores a vector polynomial :math:`p : \\mathbb{R}^q \\to
  \\mathbb{R}^{n}` by its symmetric derivative tensors at the origin,
  :math:`p(y) = \\sum_j \\frac{1}{j!} D_j[y, \\dots, y]`. A Taylor expansion is exactly
  this, and a linear change of variables ``y = T z`` (closing the loop ``u = -K x``,
  whitening ``x = L z``) is a contraction of every tensor index with ``T``.

All evaluations take a stack of points with shape (M, q) and are vectorised over M.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "monomial_exponents",
    "evaluate_basis",
    "PolynomialMap",
]

BASIS_FAMILIES = ("monomial", "hermite")


def monomial_exponents(n_vars, max_degree, min_degree=0):
    """All exponent vectors of total degree in ``[min_degree, max_degree]``, graded.

    Parameters
    ----------
    n_vars : int
        Number of variables q.
    max_degree, min_degree : int
        Degree range (inclusive).

    Returns
    -------
    exponents : ndarray of int, shape (T, n_vars)
        Rows sorted by degree, then lexicographically (largest power of the first
        variable first). ``T = C(q + max_degree, q) - C(q + min_degree - 1, q)``.

    Examples
    --------
    >>> monomial_exponents(2, 2).tolist()
    [[0, 0], [1, 0], [0, 1], [2, 0], [1, 1], [0, 2]]
    """
    if n_vars < 0 or max_degree < 0 or min_degree < 0:
        raise ValueError("n_vars, max_degree and min_degree must be non-negative")
    rows = []
    for degree in range(min_degree, max_degree + 1):
        for combo in itertools.combinations_with_replacement(range(n_vars), degree):
            alpha = np.zeros(n_vars, dtype=int)
            for i in combo:
                alpha[i] += 1
            rows.append(alpha)
    if not rows:
        return np.zeros((0, n_vars), dtype=int)
    return np.array(rows, dtype=int)


def _univariate_table(points, max_degree, family):
    """Values of the univariate basis polynomials, shape (M, q, max_degree + 1)."""
    table = np.empty(points.shape + (max_degree + 1,))
    table[..., 0] = 1.0
    if max_degree >= 1:
        table[..., 1] = points
    for j in range(1, max_degree):
        if family == "monomial":
            table[..., j + 1] = table[..., j] * points
        else:  # probabilists' Hermite recurrence He_{j+1} = x He_j - j He_{j-1}
            table[..., j + 1] = points * table[..., j] - j * table[..., j - 1]
    return table


def evaluate_basis(points, exponents, family="monomial"):
    """Evaluate a product basis at many points.

    Parameters
    ----------
    points : ndarray, shape (M, q)
        Evaluation points.
    exponents : ndarray of int, shape (T, q)
        One exponent vector per basis element.
    family : {"monomial", "hermite"}
        ``"monomial"``: :math:`\\prod_i y_i^{\\alpha_i}`; ``"hermite"``:
        :math:`\\prod_i \\mathrm{He}_{\\alpha_i}(y_i)` (probabilists' Hermite).

    Returns
    -------
    values : ndarray, shape (M, T)

    Examples
    --------
    >>> evaluate_basis(np.array([[2.0, 3.0]]), np.array([[2, 1]]), "hermite")
    array([[9.]])
    """
    if family not in BASIS_FAMILIES:
        raise ValueError(f"family must be one of {BASIS_FAMILIES}, got {family!r}")
    points = np.atleast_2d(np.asarray(points, dtype=float))
    exponents = np.asarray(exponents, dtype=int)
    if points.shape[1] != exponents.shape[1]:
        raise ValueError(
            f"points have {points.shape[1]} coordinates but exponents have {exponents.shape[1]}"
        )
    max_degree = int(exponents.max()) if exponents.size else 0
    table = _univariate_table(points, max_degree, family)
    values = np.ones((points.shape[0], exponents.shape[0]))
    for i in range(points.shape[1]):
        values *= table[:, i, exponents[:, i]]
    return values


@dataclass(frozen=True)
class PolynomialMap:
    """A vector polynomial stored by its symmetric derivative tensors at the origin.

    .. math:: p(y) = \\sum_{j=0}^{r} \\frac{1}{j!} D_j[y, \\dots, y]

    Parameters
    ----------
    tensors : tuple of ndarray
        ``tensors[j]`` has shape ``(n_out,) + (q,) * j`` and is symmetric in its last j
        indices (the j-th derivative of p at 0).

    Examples
    --------
    The map p(y) = (y0 y1,) has D_2 = [[0, 1], [1, 0]]:

    >>> p = PolynomialMap((np.zeros(1), np.zeros((1, 2)), np.array([[[0., 1.], [1., 0.]]])))
    >>> p(np.array([[2.0, 3.0]]))
    array([[6.]])
    """

    tensors: tuple

    def __post_init__(self):
        tensors = tuple(np.asarray(t, dtype=float) for t in self.tensors)
        if not tensors:
            raise ValueError("tensors must contain at least the constant term")
        n_out = tensors[0].shape[0] if tensors[0].ndim else 1
        q = tensors[1].shape[1] if len(tensors) > 1 else 0
        for j, tensor in enumerate(tensors):
            if tensor.shape != (n_out,) + (q,) * j:
                raise ValueError(
                    f"tensors[{j}] must have shape {(n_out,) + (q,) * j}, got {tensor.shape}"
                )
        object.__setattr__(self, "tensors", tensors)

    @property
    def n_out(self):
        """Number of output components."""
        return self.tensors[0].shape[0]

    @property
    def n_vars(self):
        """Number of variables q."""
        return self.tensors[1].shape[1] if self.degree >= 1 else 0

    @property
    def degree(self):
        """Largest degree stored (the Taylor order)."""
        return len(self.tensors) - 1

    def __call__(self, points):
        """Evaluate at points of shape (M, q); returns shape (M, n_out)."""
        points = np.atleast_2d(np.asarray(points, dtype=float))
        if self.degree >= 1 and points.shape[1] != self.n_vars:
            raise ValueError(f"points must have {self.n_vars} columns, got {points.shape[1]}")
        total = np.broadcast_to(self.tensors[0], (points.shape[0], self.n_out)).copy()
        for j in range(1, self.degree + 1):
            # Contract one index at a time: (M, n_out, q, ..., q) shrinks by one axis per step.
            partial = np.einsum("...i,mi->m...", self.tensors[j], points)
            for _ in range(j - 1):
                partial = np.einsum("m...i,mi->m...", partial, points)
            total += partial / math.factorial(j)
        return total

    def substitute(self, transform):
        """Return ``z -> p(transform @ z)``, a polynomial in the new variables.

        Parameters
        ----------
        transform : ndarray, shape (q, q_new)

        Returns
        -------
        PolynomialMap
            With ``n_vars == q_new``.
        """
        transform = np.asarray(transform, dtype=float)
        if transform.ndim != 2 or transform.shape[0] != self.n_vars:
            raise ValueError(f"transform must have shape ({self.n_vars}, q_new), got {transform.shape}")
        new = [self.tensors[0]]
        for j in range(1, self.degree + 1):
            tensor = self.tensors[j]
            for axis in range(1, j + 1):
                tensor = np.moveaxis(np.tensordot(tensor, transform, axes=([axis], [0])), -1, axis)
            new.append(tensor)
        return PolynomialMap(tuple(new))

    def without_constant(self):
        """The same polynomial with its constant term removed, p(y) - p(0)."""
        return PolynomialMap((np.zeros_like(self.tensors[0]),) + self.tensors[1:])

    def jacobian(self, points):
        """Derivative of p at many points, shape (M, n_out, q)."""
        points = np.atleast_2d(np.asarray(points, dtype=float))
        jac = np.zeros((points.shape[0], self.n_out, self.n_vars))
        for j in range(1, self.degree + 1):
            # d/dy of D_j[y,...,y]/j! is D_j[., y, ..., y]/(j-1)! by symmetry.
            partial = np.broadcast_to(self.tensors[j], (points.shape[0],) + self.tensors[j].shape)
            if j >= 2:
                partial = np.einsum("...i,mi->m...", self.tensors[j], points)
            for _ in range(j - 2):
                partial = np.einsum("m...i,mi->m...", partial, points)
            jac += partial / math.factorial(j - 1)
        return jac

    def to_monomials(self):
        """Monomial coefficients of the map.

        Returns
        -------
        exponents : ndarray of int, shape (T, q)
            Graded exponents, as :func:`monomial_exponents` ``(q, degree)``.
        coefficients : ndarray, shape (n_out, T)
            ``p(y) = coefficients @ [y**alpha for alpha in exponents]``.
        """
        exponents = monomial_exponents(self.n_vars, self.degree)
        coefficients = np.zeros((self.n_out, exponents.shape[0]))
        for col, alpha in enumerate(exponents):
            j = int(alpha.sum())
            index = tuple(np.repeat(np.arange(self.n_vars), alpha))
            factor = np.prod([math.factorial(a) for a in alpha])
            coefficients[:, col] = self.tensors[j][(slice(None),) + index] / factor
        return exponents, coefficients
