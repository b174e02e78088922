"""Taylor models: polynomials with a rigorous remainder, for bounding what a Taylor expansion leaves out.

A Taylor model of a function φ on a domain D (the box [−1, 1]^q, or a product of unit
balls) is a pair (p, ε): a polynomial p of degree ≤ R and a number ε ≥ 0 with
|φ(y) − p(y)| ≤ ε for every y in D (Makino & Berz 2003). Arithmetic on Taylor models keeps
that invariant:

* a sum adds polynomials and remainders;
* a product keeps the terms of degree ≤ R of p₁p₂ and moves everything else into the
  remainder: the dropped terms Σ_{i+j>R} a_i b_j (bounded by the products of bounds of
  the factors' homogeneous parts a_i, b_j on D, see :meth:`TaylorModelSpace.degree_norms`)
  and the cross terms |p₁| ε₂ + |p₂| ε₁ + ε₁ε₂;
* an analytic function f of a model a = a₀ + t is its Taylor polynomial at a₀ of degree
  R, evaluated in the model arithmetic by Horner's scheme, plus the Lagrange remainder
  sup_ξ |f^{(R+1)}(ξ)| B^{R+1}/(R+1)! over the argument's range [a₀ − B, a₀ + B], B ≥ |t|.

Symbolic remainders
-------------------
A remainder kept as one number per model forgets where its error came from: the same
error, say the Lagrange remainder of the density's exponential, reaches the speed, the
flight-path angle and the heading, and a bound per component then pays every sign
combination of them at once. Mapped into a thin slice's whitened frame, that box is what
over-counts (Houska, Villanueva & Chachuat 2015 prove that interval remainders diverge
this way on stable systems, where affine ones do not). Models that share an
:class:`ErrorSymbols` table therefore keep their remainder as

.. math:: \\varphi(y) - p(y) = \\sum_s g_s\\, u_s(y) + \\delta(y), \\qquad u_s(y) \\in [-1, 1],
    \\ |\\delta(y)| \\le \\varepsilon,

an affine form in error symbols u_s (de Figueiredo & Stolfi 2004): every new error (the
dropped terms and cross terms of one product, the Lagrange remainder of one function)
becomes its own symbol, linear operations combine the g_s exactly (so x − x has no
remainder), and a product a·b propagates them through the factors' centres,
a₀ g^b + b₀ g^a, leaving only the rest to its new symbol. A vector of such models is a
polynomial plus a zonotope G u + δ, which a linear map M sends exactly to M G u + M δ:
:func:`linear_image_bound` bounds it in any frame. :func:`compact_symbols` keeps the table
small over long compositions (Girard's reduction: the generators whose box costs least
are merged into the intervals).

Models come in batches (coefficients of shape (T, B)), so that one evaluation computes,
say, the step maps of all the knots of a funnel at once. Evaluated on models of the
variables, the polynomial part of the result is exactly the
Taylor polynomial of degree R of the composed function at the centre of D, whatever
linear coordinates D is written in, and the remainder is a rigorous bound of the rest
over all of D. This is how edlfunnel computes every Taylor expansion of the dynamics
(:meth:`~edlfunnel.systems.System.taylor`, the stage polynomials of
:mod:`edlfunnel.funnel.stage`) and how it bounds the Taylor remainder of the exact RK4
step in a funnel certificate.

The functions are those of :data:`FUNCTIONS`, plus powers and division; the sympy
expressions of a :class:`~edlfunnel.systems.System` are compiled into this arithmetic once
(:func:`compile_expressions`). Bounds are rigorous in exact arithmetic; the floating-point
rounding of the coefficients is of the order of 1e-16 relative and is not tracked.

References
----------
Makino2003 : K. Makino and M. Berz, "Taylor models and other validated functional
inclusion methods", International Journal of Pure and Applied Mathematics 4(4), 2003.
Houska2015 : B. Houska, M. E. Villanueva and B. Chachuat, "Stable set-valued integration
of nonlinear dynamic systems using affine set-parameterizations", SIAM Journal on
Numerical Analysis 53(5), 2015.
deFigueiredo2004 : L. H. de Figueiredo and J. Stolfi, "Affine arithmetic: concepts and
applications", Numerical Algorithms 37, 2004.
Girard2005 : A. Girard, "Reachability of uncertain linear systems using zonotopes",
Hybrid Systems: Computation and Control, LNCS 3414, 2005.

Examples
--------
exp on [−0.1, 0.1] to degree 2: the remainder bounds the cubic term.

>>> space = TaylorModelSpace(1, 2)
>>> y = space.variable(0) * 0.1
>>> model = exp(y)
>>> model.coefficients[:, 0].round(6).tolist(), model.remainder.round(8).tolist()
([1.0, 0.1, 0.005], [0.0001842])
>>> bool(abs(np.exp(0.1) - model(np.array([[1.0]]))[0, 0]) <= model.remainder[0])
True
"""

from __future__ import annotations

import functools
import math

import numpy as np
import sympy as sp

from .polynomials import TruncatedAlgebra, evaluate_basis

__all__ = ["TaylorModelSpace", "TaylorModel", "ModelVector", "ErrorSymbols", "model_space", "bombieri_bound", "ball_groups",
           "compile_expressions", "compact_symbols", "linear_image_bound", "FUNCTIONS", "exp", "log", "sin", "cos",
           "tan", "sqrt", "sinh", "cosh", "tanh", "reciprocal"]


class ErrorSymbols:
    """The table of error symbols u_s ∈ [−1, 1] of one Taylor-model computation (module docstring).

    Models that share a table keep their remainders as affine forms in its symbols; each
    new error takes the next symbol, until ``capacity`` symbols exist, after which new
    errors go into the models' interval parts (still rigorous, without correlations).
    One table per computation: models of different tables combine with their symbols
    folded into intervals.

    Parameters
    ----------
    capacity : int
        Largest number of symbols.
    """

    __slots__ = ("count", "capacity")

    def __init__(self, capacity=4096):
        if int(capacity) != capacity or capacity < 0:
            raise ValueError(f"capacity must be a non-negative integer, got {capacity}")
        self.count, self.capacity = 0, int(capacity)

    def new(self):
        """The index of a new symbol, or None when the table is full."""
        if self.count >= self.capacity:
            return None
        self.count += 1
        return self.count - 1

    def __repr__(self):
        return f"ErrorSymbols(count={self.count}, capacity={self.capacity})"


@functools.lru_cache(maxsize=32)
def model_space(n_vars, order, remainders=True, balls=None):
    """The (cached) :class:`TaylorModelSpace` of q variables and degree R on a box or a product of balls.

    Parameters
    ----------
    n_vars : int
        q.
    order : int
        R ≥ 1.
    remainders : bool, optional
        Track remainders (default True); see :class:`TaylorModelSpace`.
    balls : tuple of int, optional
        Sizes of the consecutive groups of variables each in a unit ball (default: the
        box [−1, 1]^q). A tuple, so that the call can be cached.

    Returns
    -------
    TaylorModelSpace
        The same object for the same arguments.
    """
    return TaylorModelSpace(n_vars, order, remainders, balls)


def ball_groups(exponents, balls):
    """Group the monomials by their degree in every ball, with their Bombieri weights.

    Returns the column order (by total degree, then group), the start of every group and
    of every total degree among the groups in that order, and the weights
    √(Π_f α_f! / a_f!) (α_f the exponents in ball f, a_f their sum).

    Parameters
    ----------
    exponents : ndarray of int, shape (T, q)
        Exponents of the monomials.
    balls : tuple of int
        Sizes of the consecutive groups of variables, each in a unit ball; they add up to q.

    Returns
    -------
    order : ndarray of int, shape (T,)
        Permutation of the monomials, by total degree, then by multi-degree (a_1, …, a_F).
    group_starts : ndarray of int
        Start of every multi-degree group in ``order``.
    degree_starts : ndarray of int, shape (R + 1,)
        Start of every total degree among the groups.
    weights : ndarray, shape (T,)
        The Bombieri weights, in the original order of ``exponents``.
    """
    lgamma = np.vectorize(math.lgamma)
    keys, log_weight, start = [], np.zeros(exponents.shape[0]), 0
    for size in balls:
        block = exponents[:, start : start + size]
        keys.append(block.sum(axis=1))
        log_weight += 0.5 * (lgamma(block + 1.0).sum(axis=1) - lgamma(block.sum(axis=1) + 1.0))
        start += size
    keys = np.stack(keys, axis=1)
    degrees = keys.sum(axis=1)
    order = np.lexsort(tuple(keys[:, ::-1].T) + (degrees,))
    sorted_keys = keys[order]
    new_group = np.ones(order.size, dtype=bool)
    new_group[1:] = np.any(sorted_keys[1:] != sorted_keys[:-1], axis=1)
    group_starts = np.flatnonzero(new_group)
    group_degrees = degrees[order][group_starts]
    degree_starts = np.searchsorted(group_degrees, np.arange(group_degrees.max() + 1))
    return order, group_starts, degree_starts, np.exp(log_weight)


def bombieri_bound(coefficients, exponents, balls, groups=None):
    """Bound of |p(y)| for y in a product of unit balls: Σ over multi-degrees of the Bombieri norms.

    Parameters
    ----------
    coefficients : ndarray, shape (T,)
        Monomial coefficients of p.
    exponents : ndarray of int, shape (T, q)
    balls : tuple of int
        Sizes of the consecutive groups of variables, each in a unit ball (or on its sphere).

    groups : tuple, optional
        ``ball_groups(exponents, balls)``, when the same exponents are bounded many times.

    Returns
    -------
    float
        Σ_{(a_1, …, a_F)} ‖c̃‖₂ with c̃_α = c_α √(Π_f α_f!/a_f!) (see
        :meth:`TaylorModelSpace.degree_norms`); never above Σ |c_α|.
    """
    order, group_starts, _, weights = groups or ball_groups(np.asarray(exponents, dtype=int), tuple(balls))
    weighted = np.asarray(coefficients, dtype=float)[order] * weights[order]
    return float(np.sum(np.sqrt(np.add.reduceat(weighted * weighted, group_starts))))


class TaylorModelSpace:
    """Polynomials of degree ≤ R in q variables on the box [−1, 1]^q, with remainders.

    Parameters
    ----------
    n_vars : int
        q.
    order : int
        R ≥ 1.
    remainders : bool
        Track remainders (default). Without, the arithmetic computes Taylor polynomials
        only (truncated power series), and the remainders are NaN: what
        :meth:`~edlfunnel.systems.System.taylor` needs, at no extra cost and with no
        domain conditions away from the centre.
    balls : tuple of int, optional
        The domain: by default the box [−1, 1]^q; with ``balls`` the product of unit balls
        of consecutive groups of variables of these sizes (e.g. ``(n, p)`` for a slice and
        a disturbance set in whitened coordinates). Range bounds are then Bombieri norms
        (see :meth:`degree_norms`), exact for linear forms, where the box's ℓ1 bounds
        would overcount a form spread over n coordinates by up to √n per degree.

    Notes
    -----
    Models come in batches: the coefficients have shape (T, B) (monomials first, so that
    the gathers of a product read contiguous rows) and the remainders (B,), and numbers
    combined with a model may be scalars or arrays of shape (B,). One evaluation of an
    expression then computes B models at once, for instance the step maps of every knot
    of a funnel.
    """

    def __init__(self, n_vars, order, remainders=True, balls=None):
        if int(order) != order or order < 1:
            raise ValueError(f"order must be an integer >= 1, got {order}")
        self.algebra = TruncatedAlgebra(n_vars, order)
        self.n_vars, self.order = int(n_vars), int(order)
        self.remainders = bool(remainders)
        if balls is not None and sum(balls) != self.n_vars:
            raise ValueError(f"balls {balls} must add up to the number of variables {self.n_vars}")
        self.balls = None if balls is None else tuple(int(b) for b in balls)
        self.degrees = self.algebra.exponents.sum(axis=1)
        if self.balls is not None:
            self._order, self._group_starts, self._degree_starts, weights = ball_groups(self.exponents, self.balls)
            self._group_sizes = np.diff(np.append(self._group_starts, self.size))
            self._sorted_weights = weights[self._order]
        # Graded exponents: the monomials of degree j are contiguous, starting here.
        self._starts = np.searchsorted(self.degrees, np.arange(self.order + 1))
        d = np.arange(self.order + 1)
        self._dropped = (d[:, None] + d[None, :] > self.order).astype(float)
        self._pair_tables = {}

    @property
    def exponents(self):
        """Exponents of the monomials, graded, shape (T, q)."""
        return self.algebra.exponents

    @property
    def size(self):
        """Number of coefficients T."""
        return self.algebra.size

    def constant(self, value, batch=1):
        """The model of a constant (a number, or an array of shape (B,)).

        Parameters
        ----------
        value : float or ndarray, shape (B,)
            The constant, one per batch member.
        batch : int, optional
            Batch size B for a scalar ``value`` (default 1; an array sets its own).

        Returns
        -------
        TaylorModel
            With zero remainders.
        """
        value = np.asarray(value, dtype=float)
        coefficients = np.zeros((self.size, max(batch, value.size if value.ndim else 1)))
        coefficients[0] = value
        return TaylorModel(self, coefficients, np.zeros(coefficients.shape[1]))

    def variable(self, i):
        """The model of the coordinate y_i (a batch of one).

        Parameters
        ----------
        i : int
            Variable index, 0 ≤ i < q.

        Returns
        -------
        TaylorModel
        """
        return TaylorModel(self, self.algebra.variable(i)[:, None], np.zeros(1))

    def affine(self, offset, matrix, symbols=None):
        """Models of the affine map y ↦ offset + matrix @ y.

        Parameters
        ----------
        offset : ndarray, shape (k,) or (B, k)
        matrix : ndarray, shape (k, q) or (B, k, q)
        symbols : ErrorSymbols, optional
            The symbol table of the computation: everything computed from these models
            keeps its remainder as an affine form in its symbols (module docstring).
            Default: interval remainders.

        Returns
        -------
        list of TaylorModel, length k
            Each a batch of B models (B = 1 for unbatched input).
        """
        offset = np.atleast_2d(np.asarray(offset, dtype=float))
        matrix = np.asarray(matrix, dtype=float)
        matrix = matrix[None] if matrix.ndim == 2 else matrix
        batch = max(offset.shape[0], matrix.shape[0])
        models = []
        for i in range(offset.shape[1]):
            coefficients = np.zeros((self.size, batch))
            coefficients[0] = offset[:, i]
            coefficients[1 : 1 + self.n_vars] = matrix[:, i, :].T
            models.append(TaylorModel(self, coefficients, np.zeros(batch), symbols=symbols))
        return models

    def degree_norms(self, coefficients):
        """Bounds of the homogeneous parts on the domain, shape (R + 1, B), from coefficients (T, B).

        On the box: the ℓ1 norm of the part's coefficients (every monomial is at most 1).
        On a product of balls: the sum over the part's multi-degrees (a_1, …, a_F) of the
        Bombieri norms ‖c̃‖₂, c̃_α = c_α √(Π_f α_f!/a_f!): writing the part as c̃ · m(y) with
        m_α = Π_f √(a_f!/α_f!) y_f^{α_f}, the multinomial theorem gives
        ‖m‖ = Π_f ‖y_f‖^{a_f} ≤ 1, so Cauchy–Schwarz bounds it by ‖c̃‖₂.

        Parameters
        ----------
        coefficients : ndarray, shape (T, B)
            Monomial coefficients over :attr:`exponents`, one column per batch member.

        Returns
        -------
        ndarray, shape (R + 1, B)
            Row j bounds |p_j(y)| over the domain, p_j the part of degree j.
        """
        if self.balls is None:
            return np.add.reduceat(np.abs(coefficients), self._starts, axis=0)
        weighted = np.abs(coefficients[self._order] * self._sorted_weights[:, None])
        # Every group scaled by its own largest entry before squaring (a scaled 2-norm):
        # outputs such as ρ₀e^{−h/H} carry factors near 1e160 in front of tiny
        # exponentials, whose squares would overflow, and one scale for all groups would
        # flush the small groups to zero instead.
        # A non-finite coefficient (a model outside its domain) makes its part unbounded.
        with np.errstate(invalid="ignore", over="ignore"):
            scale = np.maximum.reduceat(weighted, self._group_starts, axis=0)
            safe = np.where((scale > 0) & np.isfinite(scale), scale, 1.0)
            ratios = weighted / np.repeat(safe, self._group_sizes, axis=0)
            groups = np.sqrt(np.add.reduceat(ratios * ratios, self._group_starts, axis=0)) * scale
        groups = np.where(np.isfinite(groups), groups, np.inf)
        return np.add.reduceat(groups, self._degree_starts, axis=0)

    def multiply(self, a, b):
        """Truncated product of coefficient arrays (T, B) (the algebra's, on the monomial axis).

        Parameters
        ----------
        a, b : ndarray, shape (T, B)
            Monomial coefficients, one column per batch member.

        Returns
        -------
        ndarray, shape (T, B)
            The terms of degree ≤ R of a · b (no remainder: see :class:`TaylorModel`).
        """
        algebra = self.algebra
        return np.add.reduceat(a[algebra._left] * b[algebra._right], algebra._starts, axis=0)

    def multiply_graded(self, a, b, low_a, low_b):
        """:meth:`multiply` for factors whose terms below degrees ``low_a`` and ``low_b`` vanish.

        Only the monomial pairs that can be non-zero are multiplied: for the powers s^i of a
        model without constant term (degree ≥ i), a fraction of the full table.

        Parameters
        ----------
        a, b : ndarray, shape (T, B)
            Monomial coefficients, zero below degrees ``low_a`` and ``low_b``.
        low_a, low_b : int
            The lowest degrees the factors may have.

        Returns
        -------
        ndarray, shape (T, B)
            The terms of degree ≤ R of a · b.
        """
        key = (int(low_a), int(low_b))
        if key not in self._pair_tables:
            algebra = self.algebra
            target = np.repeat(np.arange(self.size), np.diff(np.append(algebra._starts, algebra._left.size)))
            keep = (self.degrees[algebra._left] >= key[0]) & (self.degrees[algebra._right] >= key[1])
            target = target[keep]
            present = np.flatnonzero(np.bincount(target, minlength=self.size))
            self._pair_tables[key] = (algebra._left[keep], algebra._right[keep], present,
                                      np.searchsorted(target, present))
        left, right, present, starts = self._pair_tables[key]
        out = np.zeros((self.size, max(a.shape[1], b.shape[1])))
        if present.size:
            out[present] = np.add.reduceat(a[left] * b[right], starts, axis=0)
        return out


def _scale(factor):
    """A number or (B,) array as something that multiplies (T, B) coefficients batch by batch."""
    return np.asarray(factor, dtype=float)


class TaylorModel:
    """A batch of polynomials of degree ≤ R on [−1, 1]^q with remainders (module docstring).

    Parameters
    ----------
    space : TaylorModelSpace
    coefficients : ndarray, shape (T, B)
        On the space's graded monomials.
    remainder : ndarray, shape (B,)
        ε, the bound of the interval part δ of the remainder (``inf`` where no bound
        exists: the argument left a function's domain).
    generators : ndarray, shape (S, B), optional
        g_s, the coefficients of the error symbols u_0 … u_{S−1} of ``symbols`` (default
        none: the whole remainder is the interval part).
    symbols : ErrorSymbols, optional
        The symbol table the generators refer to.
    """

    __slots__ = ("space", "coefficients", "remainder", "generators", "symbols", "_norms", "_powers")
    __array_ufunc__ = None  # numpy scalars then defer to the model's reflected operators

    def __init__(self, space, coefficients, remainder, generators=None, symbols=None):
        self.space = space
        self.coefficients = coefficients
        self.remainder = remainder
        self.symbols = symbols
        self.generators = np.zeros((0, coefficients.shape[1])) if generators is None else generators
        # Models are not changed after they are made, so what is derived from them is kept.
        self._norms = self._powers = None

    def degree_norms(self):
        """The bounds of the polynomial's homogeneous parts on the domain, shape (R + 1, B) (kept)."""
        if self._norms is None:
            self._norms = self.space.degree_norms(self.coefficients)
        return self._norms

    def powers(self):
        """[s, s², …, s^R] of the shift s = φ − φ(0) (kept: sin and cos of one argument share them)."""
        if self._powers is None:
            shift = self - self.center
            powers = [shift]
            for i in range(2, self.space.order + 1):
                powers.append(powers[-1]._times(shift, i - 1, 1))
            self._powers = powers
        return self._powers

    # -- ranges ---------------------------------------------------------------------
    @property
    def center(self):
        """The constant terms (the values at y = 0), shape (B,)."""
        return self.coefficients[0]

    def remainder_bound(self):
        """Bound of |φ(y) − p(y)| over the domain, shape (B,): Σ_s |g_s| + ε."""
        if not self.generators.shape[0]:
            return self.remainder
        return np.abs(self.generators).sum(axis=0) + self.remainder

    def deviation_bound(self):
        """B ≥ |φ(y) − φ(0)| over the domain, shape (B,): the bounds of the non-constant parts plus the remainder."""
        return self.degree_norms()[1:].sum(axis=0) + self.remainder_bound()

    def bound(self):
        """Bound of |φ| over the domain, shape (B,)."""
        return np.abs(self.center) + self.deviation_bound()

    def interval(self):
        """(lo, hi), each shape (B,), enclosing the range of φ over the domain."""
        radius = self.deviation_bound()
        return self.center - radius, self.center + radius

    def __call__(self, points):
        """The polynomial parts at points (M, q), shape (M, B)."""
        return evaluate_basis(points, self.space.exponents) @ self.coefficients

    def __repr__(self):
        return (f"TaylorModel(batch={self.coefficients.shape[1]}, degree={self.space.order}, "
                f"center={np.array2string(self.center, precision=4)}, "
                f"remainder={np.array2string(self.remainder_bound(), precision=3)}, "
                f"symbols={self.generators.shape[0]})")

    # -- arithmetic -----------------------------------------------------------------
    def _lift(self, other):
        if isinstance(other, TaylorModel):
            if other.space is not self.space:
                raise ValueError("Taylor models of different spaces cannot be combined")
            return other
        return None

    def _with_error(self, coefficients, generators, symbols, error):
        """A model whose remainder is ``generators`` plus a new error (B,): a new symbol when one is free."""
        error = _unbounded_if_nan(error, self.space)
        if symbols is not None and np.all(np.isfinite(error)) and np.any(error > 0):
            index = symbols.new()
            if index is not None:
                batch = max(coefficients.shape[1], generators.shape[1], np.size(error))
                rows = np.zeros((index + 1, batch))
                rows[: generators.shape[0]] = generators
                rows[index] = error
                return TaylorModel(self.space, coefficients, np.zeros(batch), rows, symbols)
        return TaylorModel(self.space, coefficients, error, generators, symbols)

    def _aligned(self, other):
        """The symbol table and generators of self and other on common rows, and their interval parts.

        Models of different tables cannot share symbols: each one's are folded into its
        interval part.
        """
        a, b, ea, eb = self.generators, other.generators, self.remainder, other.remainder
        symbols = self.symbols if self.symbols is not None else other.symbols
        if self.symbols is not None and other.symbols is not None and self.symbols is not other.symbols:
            ea, eb, symbols = self.remainder_bound(), other.remainder_bound(), None
            a = b = np.zeros((0, 1))
        rows = max(a.shape[0], b.shape[0])
        if a.shape[0] != rows:
            a = np.concatenate([a, np.zeros((rows - a.shape[0], a.shape[1]))])
        if b.shape[0] != rows:
            b = np.concatenate([b, np.zeros((rows - b.shape[0], b.shape[1]))])
        return symbols, a, b, ea, eb

    def __add__(self, other):
        model = self._lift(other)
        if model is None:
            coefficients = np.array(self.coefficients)
            coefficients[0] += np.asarray(other, dtype=float)
            return TaylorModel(self.space, coefficients, self.remainder, self.generators, self.symbols)
        symbols, a, b, ea, eb = self._aligned(model)
        return TaylorModel(self.space, self.coefficients + model.coefficients, ea + eb, a + b, symbols)

    __radd__ = __add__

    def __neg__(self):
        return TaylorModel(self.space, -self.coefficients, self.remainder, -self.generators, self.symbols)

    def __pos__(self):
        return self

    def __sub__(self, other):
        return self + (-other)

    def __rsub__(self, other):
        return (-self) + other

    def __mul__(self, other):
        model = self._lift(other)
        if model is None:
            factor = _scale(other)
            with np.errstate(over="ignore", invalid="ignore"):
                remainder = self.remainder * np.abs(np.asarray(other, dtype=float))
                generators = self.generators * factor
            return TaylorModel(self.space, self.coefficients * factor, _unbounded_if_nan(remainder, self.space),
                               generators, self.symbols)
        return self._times(model)

    __rmul__ = __mul__

    def _times(self, model, low_self=0, low_model=0):
        """The product with another model whose polynomial parts vanish below the given degrees."""
        space = self.space
        if low_self or low_model:
            coefficients = space.multiply_graded(self.coefficients, model.coefficients, low_self, low_model)
        else:
            coefficients = space.multiply(self.coefficients, model.coefficients)
        if not space.remainders:
            return TaylorModel(space, coefficients, self.remainder)
        symbols, ga, gb, ea, eb = self._aligned(model)
        norms_a, norms_b = self.degree_norms(), model.degree_norms()
        center_a, center_b = self.coefficients[0], model.coefficients[0]
        # An infinite remainder (a slice outside a factor's domain) stays infinite; inf · 0
        # must not turn it into NaN, and the overflow it causes is expected, not a warning.
        with np.errstate(over="ignore", invalid="ignore"):
            dropped = np.einsum("ib,ij,jb->b", norms_a, space._dropped, norms_b)
            if not ga.shape[0]:
                error = dropped + norms_a.sum(axis=0) * eb + norms_b.sum(axis=0) * ea + ea * eb
                return self._with_error(coefficients, ga, symbols, error)
            # (a₀ + a' + Σ gᵃu + δᵃ)(b₀ + b' + Σ gᵇu + δᵇ): the symbols go on through the
            # centres, a₀ gᵇ + b₀ gᵃ; the rest (a' Σ gᵇu, the products of remainders, …)
            # is one new error.
            sum_a, sum_b = np.abs(ga).sum(axis=0), np.abs(gb).sum(axis=0)
            deviation_a, deviation_b = norms_a[1:].sum(axis=0), norms_b[1:].sum(axis=0)
            error = (dropped + deviation_a * sum_b + deviation_b * sum_a + norms_a.sum(axis=0) * eb
                     + norms_b.sum(axis=0) * ea + (sum_a + ea) * (sum_b + eb))
            generators = center_a * gb + center_b * ga
        return self._with_error(coefficients, generators, symbols, error)

    def __truediv__(self, other):
        if self._lift(other) is None:
            return self * (1.0 / np.asarray(other, dtype=float))
        return self * reciprocal(other)

    def __rtruediv__(self, other):
        return reciprocal(self) * other

    def __pow__(self, exponent):
        if isinstance(exponent, TaylorModel):
            return exp(log(self) * exponent)
        exponent = float(exponent)
        if exponent.is_integer():
            power = int(exponent)
            if power < 0:
                return reciprocal(self ** (-power))
            result, base = None, self
            while power:  # binary powering: fewer truncations than repeated products
                if power & 1:
                    result = base if result is None else result * base
                power >>= 1
                if power:
                    base = base * base
            return self.space.constant(1.0, self.coefficients.shape[1]) if result is None else result
        return _power(self, exponent)

    def __rpow__(self, base):
        return exp(self * math.log(float(base)))


class ModelVector:
    """n components (Taylor models of one batch, or (B,) arrays) that add and scale like a (B, n) array.

    What lets the state of a step in Taylor-model arithmetic run through the same RK4 as an
    array of states (:func:`~edlfunnel.trajectory.rk4_stages`): a number scales every
    component, and a (B, 1) column, as it would a (B, n) array, scales batch b of every
    component by its row b.

    Parameters
    ----------
    components : sequence of TaylorModel or ndarray, length n
    """

    __array_ufunc__ = None  # an array factor defers to __rmul__

    def __init__(self, components):
        self.components = list(components)

    def __iter__(self):
        return iter(self.components)

    def __len__(self):
        return len(self.components)

    def __getitem__(self, j):
        return self.components[j]

    def __add__(self, other):
        return ModelVector(a + b for a, b in zip(self.components, other))

    def __rmul__(self, factor):
        if np.ndim(factor) == 2:
            factor = np.asarray(factor)[:, 0]
        return ModelVector(factor * a for a in self.components)


def linear_image_bound(matrix, generators, intervals):
    """Bound of ‖M e‖₂ over the remainder e = G u + δ of a vector of models, u ∈ [−1, 1]^S, |δ| ≤ ε.

    The smaller of the triangle inequality over the zonotope's generators,
    Σ_s ‖M g_s‖₂ + ‖ |M| ε ‖₂, and the box of the image in M's own frame,
    ‖ |M G| 1 + |M| ε ‖₂. Both are exact for one generator; the interval form
    ‖ |M| (|G| 1 + ε) ‖₂ is never smaller than the second.

    Parameters
    ----------
    matrix : ndarray, shape (k, n)
        M (for instance C_{k+1}ᵀ, into the next slice's whitened frame).
    generators : ndarray, shape (n, S)
        G: one row per component model, one column per symbol.
    intervals : ndarray, shape (n,)
        ε, the interval parts.

    Returns
    -------
    float
        ``inf`` if any part is unbounded.

    Examples
    --------
    Two components carrying the same error, e₁ = e₂ = u, seen along (1, −1): it cancels,
    where the interval form pays 2.

    >>> linear_image_bound(np.array([[1.0, -1.0]]), np.array([[1.0], [1.0]]), np.zeros(2))
    0.0
    """
    matrix, generators, intervals = (np.asarray(a, dtype=float) for a in (matrix, generators, intervals))
    if not (np.all(np.isfinite(generators)) and np.all(np.isfinite(intervals))):
        return math.inf
    boxed = np.abs(matrix) @ intervals
    with np.errstate(over="ignore", invalid="ignore"):
        image = matrix @ generators
        triangle = float(np.linalg.norm(image, axis=0).sum() + np.linalg.norm(boxed))
        box = float(np.linalg.norm(np.abs(image).sum(axis=1) + boxed))
    bound = min(triangle, box)
    return bound if np.isfinite(bound) else math.inf


def compact_symbols(models, keep):
    """The same models with at most ``keep`` + len(models) symbols, in a new table (Girard's reduction).

    Per batch member, the ``keep`` generators g_s = (g_s^{(1)}, …, g_s^{(M)}) with the
    largest ‖g_s‖₁ − ‖g_s‖_∞ (what boxing them would cost) stay symbols; the others are
    added, in absolute value, to each model's interval part, and every model's interval
    part then becomes a symbol of its own, so that what follows propagates it linearly.
    The models must be all the live values of the computation that share the old table
    (for instance the state after one integration step): the old table is not used
    again.

    Parameters
    ----------
    models : sequence of TaylorModel or float
        Of one space and one symbol table; numbers pass through.
    keep : int
        Generators kept per batch member.

    Returns
    -------
    list
        Models over a new :class:`ErrorSymbols` of the old one's capacity (numbers as given).
    """
    indices = [i for i, m in enumerate(models) if isinstance(m, TaylorModel)]
    if not indices:
        return list(models)
    live = [models[i] for i in indices]
    tables = {id(m.symbols) for m in live if m.symbols is not None}
    if len(tables) > 1:
        raise ValueError("compact_symbols needs models of one symbol table")
    old = next((m.symbols for m in live if m.symbols is not None), None)
    if old is None:
        return list(models)
    space = live[0].space
    batch = max(m.coefficients.shape[1] for m in live)
    rows = max(m.generators.shape[0] for m in live)
    stacked = np.zeros((len(live), rows, batch))
    for i, m in enumerate(live):
        stacked[i, : m.generators.shape[0]] = m.generators
    intervals = np.stack([np.broadcast_to(m.remainder, (batch,)) for m in live])
    keep = int(min(max(keep, 0), rows))
    magnitude = np.abs(stacked)
    cost = magnitude.sum(axis=0) - magnitude.max(axis=0)  # (rows, batch)
    order = np.argsort(-cost, axis=0, kind="stable")
    kept, dropped = order[:keep], order[keep:]
    columns = np.arange(batch)[None, :]
    intervals = intervals + magnitude[:, dropped, columns].sum(axis=1)
    table = ErrorSymbols(old.capacity)
    table.count = keep + len(live)
    out = list(models)
    for i, (index, m) in enumerate(zip(indices, live)):
        generators = np.zeros((table.count, batch))
        generators[:keep] = stacked[i][kept, columns]
        finite = np.isfinite(intervals[i])
        generators[keep + i] = np.where(finite, intervals[i], 0.0)
        out[index] = TaylorModel(space, m.coefficients, np.where(finite, 0.0, np.inf), generators, table)
    return out


def _univariate(model, derivatives, derivative_bound, domain=None, name=""):
    """f(model) from f's Taylor coefficients at the centres and a bound of f^{(R+1)} on the ranges.

    Parameters
    ----------
    derivatives : callable
        ``derivatives(c, R)`` returns [f(c), f'(c), …, f^{(R)}(c)], arrays like c (B,).
    derivative_bound : callable
        ``derivative_bound(lo, hi, R + 1)`` bounds |f^{(R+1)}| on [lo, hi] (arrays (B,));
        only called where [lo, hi] lies in the domain.
    domain : callable, optional
        ``domain(lo, hi)`` is True where [lo, hi] lies in f's domain. Elsewhere the
        remainder is infinite (no bound exists); a centre outside the domain raises.
    """
    space = model.space
    order = space.order
    center = model.center
    if domain is not None and not np.all(domain(center, center)):
        bad = center[~domain(center, center)][0]
        raise ValueError(f"{name} is evaluated at {bad:.6g}, outside its domain")
    values = derivatives(center, order)
    taylor = [np.asarray(v, dtype=float) / math.factorial(i) for i, v in enumerate(values)]
    # f(c + s) = Σ f^{(i)}(c) s^i / i!: the powers of s are shared by every function of
    # the same argument, and s^i has no terms below degree i.
    powers = model.powers()
    result = powers[0] * taylor[1] + taylor[0]
    for coefficient, power in zip(taylor[2:], powers[1:]):
        result = result + power * coefficient
    if not space.remainders:
        return result
    radius = powers[0].deviation_bound()
    lo, hi = center - radius, center + radius
    inside = np.isfinite(radius) if domain is None else domain(lo, hi) & np.isfinite(radius)
    lagrange = np.full(center.size, np.inf)
    with np.errstate(over="ignore", invalid="ignore"):
        bound = derivative_bound(np.where(inside, lo, center), np.where(inside, hi, center), order + 1)
        lagrange[inside] = (bound * radius ** (order + 1) / math.factorial(order + 1))[inside]
    if result.symbols is None or not np.all(np.isfinite(lagrange)):
        return TaylorModel(space, result.coefficients, _unbounded_if_nan(result.remainder + lagrange, space),
                           result.generators, result.symbols)
    # The Lagrange remainder is an error of its own: a new symbol (the interval part, if
    # any, stays as it is).
    model = result._with_error(result.coefficients, result.generators, result.symbols, lagrange)
    return TaylorModel(space, model.coefficients, model.remainder + result.remainder, model.generators,
                       model.symbols)


def _unbounded_if_nan(remainder, space):
    """Remainders that came out NaN from inf · 0 are unbounded (without tracking, NaN is the value)."""
    return np.where(np.isnan(remainder), np.inf, remainder) if space.remainders else remainder


def _positive(lo, hi):
    return lo > 0


_ELEMENTARY_SECTIONS = """

    Parameters
    ----------
    model : TaylorModel, float or ndarray
        {argument}

    Returns
    -------
    TaylorModel, float or ndarray
        Of the same kind as ``model``{returns}.
    """


def _elementary(numeric, argument="", returns=""):
    """Make a function of Taylor models also take numbers, and complete its docstring.

    The decorated function computes f of a :class:`TaylorModel`; the result also passes a
    number or an array to ``numeric``, and its docstring is the decorated one's summary
    followed by the Parameters and Returns sections every such function shares.

    Parameters
    ----------
    numeric : callable
        The numpy function f, for numbers and arrays.
    argument : str, optional
        What the argument is, before "a number or array is passed to …" (e.g. its unit).
    returns : str, optional
        What the result is besides being of the argument's kind, after a semicolon.

    Returns
    -------
    callable
        A decorator.
    """
    passed = f"is passed to :func:`numpy.{numeric.__name__}`."
    argument = f"{argument}; a number or array {passed}" if argument else f"A number or array {passed}"
    returns = f"; {returns}" if returns else ""

    def decorate(taylor):
        @functools.wraps(taylor)
        def function(model):
            if not isinstance(model, TaylorModel):
                return numeric(model)
            return taylor(model)

        function.__doc__ = taylor.__doc__ + _ELEMENTARY_SECTIONS.format(argument=argument, returns=returns)
        return function

    return decorate


@_elementary(np.exp)
def exp(model):
    """exp of a Taylor model (or of a number)."""
    return _univariate(model, lambda c, r: [np.exp(c)] * (r + 1), lambda lo, hi, j: np.exp(hi))


@_elementary(np.log, returns="a model whose range reaches 0 gets an infinite remainder")
def log(model):
    """Natural log of a Taylor model (its range must be positive for a finite remainder)."""
    def derivatives(c, r):
        return [np.log(c)] + [(-1) ** (i - 1) * math.factorial(i - 1) / c**i for i in range(1, r + 1)]

    return _univariate(model, derivatives, lambda lo, hi, j: math.factorial(j - 1) / lo**j, _positive, "log")


def _trig(model, cosine):
    """sin (``cosine`` 0) or cos (``cosine`` 1) of a Taylor model: cos is sin a quarter period on."""
    def derivatives(c, r):
        # The derivatives of sin cycle through sin, cos, −sin, −cos; those of cos start one later.
        cycle = (np.sin(c), np.cos(c), -np.sin(c), -np.cos(c))
        return [cycle[(i + cosine) % 4] for i in range(r + 1)]

    return _univariate(model, derivatives, lambda lo, hi, j: _trig_bound(cosine, lo, hi, j))


def _trig_bound(cosine, lo, hi, j):
    # The j-th derivative of sin or cos is ±sin or ±cos; bound it by the value at the
    # centre plus the half-width (both have slope at most 1), capped at 1.
    center, radius = 0.5 * (lo + hi), 0.5 * (hi - lo)
    phase = np.cos if (j + cosine) % 2 else np.sin
    return np.minimum(1.0, np.abs(phase(center)) + radius)


@_elementary(np.sin, "Argument in rad")
def sin(model):
    """sin of a Taylor model."""
    return _trig(model, 0)


@_elementary(np.cos, "Argument in rad")
def cos(model):
    """cos of a Taylor model."""
    return _trig(model, 1)


@_elementary(np.tan, "Argument in rad")
def tan(model):
    """tan = sin / cos of a Taylor model."""
    return sin(model) * reciprocal(cos(model))


def reciprocal(model):
    """1 / model (the range must exclude 0 for a finite remainder).

    Parameters
    ----------
    model : TaylorModel

    Returns
    -------
    TaylorModel
        With an infinite remainder where the range of ``model`` contains 0.
    """
    return _univariate(model, lambda c, r: [(-1) ** i * math.factorial(i) / c ** (i + 1) for i in range(r + 1)],
                       lambda lo, hi, j: math.factorial(j) / np.minimum(np.abs(lo), np.abs(hi)) ** (j + 1),
                       lambda lo, hi: (lo > 0) | (hi < 0), "1/x")


def _power(model, exponent):
    """model ** exponent for a non-integer exponent (the range must be positive for a finite remainder)."""
    def falling(i):
        return math.prod(exponent - j for j in range(i))

    return _univariate(model, lambda c, r: [falling(i) * c ** (exponent - i) for i in range(r + 1)],
                       lambda lo, hi, j: abs(falling(j)) * np.maximum(lo ** (exponent - j), hi ** (exponent - j)),
                       _positive, f"x**{exponent:g}")


@_elementary(np.sqrt)
def sqrt(model):
    """Square root of a Taylor model (the range must be positive for a finite remainder)."""
    return _power(model, 0.5)


@_elementary(np.sinh)
def sinh(model):
    """sinh = (eˣ − e⁻ˣ) / 2 of a Taylor model."""
    return (exp(model) - exp(-model)) * 0.5


@_elementary(np.cosh)
def cosh(model):
    """cosh = (eˣ + e⁻ˣ) / 2 of a Taylor model."""
    return (exp(model) + exp(-model)) * 0.5


@_elementary(np.tanh)
def tanh(model):
    """tanh = sinh / cosh of a Taylor model."""
    return sinh(model) * reciprocal(cosh(model))


#: The functions the Taylor-model arithmetic evaluates, by sympy name.
FUNCTIONS = {"exp": exp, "log": log, "sin": sin, "cos": cos, "tan": tan, "sqrt": sqrt, "sinh": sinh,
             "cosh": cosh, "tanh": tanh}

_NAMESPACE = dict(FUNCTIONS, pi=math.pi, E=math.e)


@functools.lru_cache(maxsize=64)
def _compiled(variables, expressions):
    return sp.lambdify(variables, list(expressions), modules=[_NAMESPACE], cse=True)


def compile_expressions(variables, expressions):
    """A function evaluating sympy expressions on Taylor models (or numbers), compiled once.

    Parameters
    ----------
    variables : tuple of sympy.Symbol
    expressions : tuple of sympy.Expr
        Built from +, −, ×, /, powers and the functions of :data:`FUNCTIONS`.

    Returns
    -------
    callable
        ``function(*values)`` returns a list of models, one per expression.

    Raises
    ------
    ValueError
        If an expression uses a function without a Taylor model.
    """
    expressions = tuple(sp.sympify(e) for e in expressions)
    used = {type(f).__name__ for e in expressions for f in e.atoms(sp.Function)}
    unsupported = sorted(used - set(FUNCTIONS))
    if unsupported:
        raise ValueError(f"no Taylor model for {', '.join(unsupported)}: the dynamics may use +, -, *, /, powers "
                         f"and {', '.join(sorted(FUNCTIONS))}")
    return _compiled(tuple(variables), expressions)
