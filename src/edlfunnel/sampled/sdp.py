"""The sampled Gram SDP, built once and re-solved at every knot.

At one knot the sampled quotient-ring certificate (paper opt:reduced_problem) reads

.. math::
    \\min_{\\beta, Q \\succeq 0} \\ \\sigma\\beta \\quad \\text{s.t.}\\quad
    \\sigma(\\beta - \\hat g(y_i)) = b(y_i)^T Q\\, b(y_i), \\quad i = 1, \\dots, M,

with σ = +1 for an upper bound (forward funnels) and σ = −1 for a lower bound. In whitened
coordinates the samples y_i and the basis b are the same at every knot, so the matrix of
the equalities is fixed and only the right-hand side ĝ(y_i) changes. This module therefore

1. compresses the M sampled rows to r = rank orthonormal combinations of them (more
   samples than the Hilbert function value make the rows dependent, which interior-point
   solvers do not tolerate; the rank is the library's one rank rule,
   :func:`independent_rows`, and orthonormal rows keep badly scaled samples, such as the
   far points of a region-of-attraction variety, well conditioned), and
2. builds one cvxpy problem whose only parameter is the compressed right-hand side, so
   that cvxpy canonicalises it once and each knot costs one solver call.

The Gram matrix may be block diagonal (one PSD variable per block), as the slack
symmetry of a lifted ball allows.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from .varieties import independent_columns

__all__ = ["GramSDP", "GramSolution", "timed_solve", "independent_rows"]

_ACCEPTED = ("optimal", "optimal_inaccurate")


def timed_solve(problem, solver, solver_options):
    """Solve a cvxpy problem; return its status (or the solver's error) and the wall time (s)."""
    import cvxpy as cp  # on first use: importing cvxpy takes seconds
    start = time.perf_counter()
    try:
        problem.solve(solver=solver, **solver_options)
        status = problem.status
    except cp.error.SolverError as err:
        status = f"solver_error: {err}"
    return status, time.perf_counter() - start


def independent_rows(blocks):
    """Indices of samples whose constraint rows are linearly independent.

    Parameters
    ----------
    blocks : sequence of ndarray, shape (M, G_b)
        The basis blocks at M samples; row i is (1, vech(b_i b_iᵀ) of every block).

    Returns
    -------
    ndarray of int
        Rank-many indices, chosen by column-pivoted QR (a well-conditioned choice, with the
        library's one rank threshold :data:`~.varieties.RANK_RTOL`).
    """
    columns = [np.ones((blocks[0].shape[0], 1))]
    for values in blocks:
        upper = np.triu_indices(values.shape[1])
        columns.append(values[:, upper[0]] * values[:, upper[1]])
    rows = np.concatenate(columns, axis=1)
    # Row scaling leaves the rank alone but not its numerical detection: samples far from
    # the origin (a region-of-attraction variety) would swamp the others.
    rows /= np.linalg.norm(rows, axis=1, keepdims=True)
    return independent_columns(rows.T)


@dataclass(frozen=True)
class GramSolution:
    """One solve: the bound β, the Gram blocks Q_b, the solver status and time (s).

    ``point`` is the structured solver's final iterate (its own scaled units), with which
    the next solve of the same program can start (:meth:`~.ipm.RankOneSDP.solve`).
    """

    beta: float
    gram: tuple
    status: str
    solve_time: float
    point: Any = None


class GramSDP:
    """Sampled Gram SDP with a fixed constraint matrix (the generic cvxpy formulation).

    Parameters
    ----------
    blocks : ndarray, shape (M, G), or sequence of them, shapes (M, G_b)
        The Gram basis (blocks) evaluated at the M samples.
    sense : {"upper", "lower"}
        Whether β bounds ĝ from above (minimise β) or from below (maximise β).
    solver : str
        A cvxpy solver name (default Clarabel).
    solver_options : mapping, optional
        Passed to the solver.
    """

    def __init__(self, blocks, sense="upper", solver="CLARABEL", solver_options=None):
        import cvxpy as cp  # on first use: importing cvxpy takes seconds
        if sense not in ("upper", "lower"):
            raise ValueError(f"sense must be 'upper' or 'lower', got {sense!r}")
        blocks = [np.asarray(b, dtype=float) for b in ([blocks] if isinstance(blocks, np.ndarray) else blocks)]
        self.sign = 1.0 if sense == "upper" else -1.0
        self.rank, self.n_samples = independent_rows(blocks).size, blocks[0].shape[0]
        self.sizes = [b.shape[1] for b in blocks]
        self.gram_size = sum(self.sizes)
        # Row i: sign*beta - sum_b <Q_b, b_i b_i^T> = sign*g_i, compressed by the leading
        # left singular vectors of the equality matrix.
        products = [np.einsum("mi,mj->mij", values, values).reshape(self.n_samples, -1) for values in blocks]
        system = np.concatenate([np.full((self.n_samples, 1), self.sign)] + [-p for p in products], axis=1)
        left, _, _ = np.linalg.svd(system, full_matrices=False)
        self.projector = left[:, : self.rank].T  # (r, M), orthonormal rows
        compressed = self.projector @ system
        self._beta = cp.Variable()
        self._gram = [cp.Variable((size, size), PSD=True) for size in self.sizes]
        self._rhs = cp.Parameter(self.rank)
        form, column = compressed[:, 0] * self._beta, 1
        for size, gram in zip(self.sizes, self._gram):
            form = form + compressed[:, column : column + size * size] @ cp.vec(gram, order="F")
            column += size * size
        constraints = [form == self._rhs]
        self._problem = cp.Problem(cp.Minimize(self.sign * self._beta), constraints)
        self.solver = solver
        self.solver_options = dict(solver_options or {})

    def solve(self, g_values):
        """Solve for one right-hand side.

        Parameters
        ----------
        g_values : ndarray, shape (M,)
            ĝ at the samples.

        Returns
        -------
        GramSolution
            ``status`` is the cvxpy status; β is NaN and the blocks empty unless it is accepted.
        """
        self._rhs.value = self.projector @ (self.sign * np.asarray(g_values, dtype=float))
        status, elapsed = timed_solve(self._problem, self.solver, self.solver_options)
        if status not in _ACCEPTED or self._beta.value is None:
            return GramSolution(np.nan, (), status, elapsed)
        gram = tuple(0.5 * (np.asarray(g.value) + np.asarray(g.value).T) for g in self._gram)
        return GramSolution(float(self._beta.value), gram, status, elapsed)
