"""The sampled Gram SDP, built once and re-solved at every knot.

At one knot the sampled quotient-ring certificate (paper opt:reduced_problem) reads

.. math::
    \\min_{\\beta, Q \\succeq 0} \\ \\sigma\\beta \\quad \\text{s.t.}\\quad
    \\sigma(\\beta - \\hat g(y_i)) = b(y_i)^T Q\\, b(y_i), \\quad i = 1, \\dots, M,

with σ = +1 for an upper bound (forward funnels) and σ = −1 for a lower bound. In whitened
coordinates the samples y_i and the basis b are the same at every knot, so the matrix of
the equalities is fixed and only the right-hand side ĝ(y_i) changes. This module therefore

1. compresses the M sampled rows to an orthonormal set of r = rank independent rows (an
   SVD of the evaluation matrix: more samples than the Hilbert function value make the
   rows dependent, which interior-point solvers do not tolerate), and
2. builds one cvxpy problem whose only parameter is the compressed right-hand side, so
   that cvxpy canonicalises it once and each knot costs one solver call.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

__all__ = ["GramSDP", "GramSolution", "timed_solve"]

_ACCEPTED = ("optimal", "optimal_inaccurate")


def timed_solve(problem, solver, solver_options):
    """Solve a cvxpy problem; return its status (or the solver's error) and the wall time (s)."""
    start = time.perf_counter()
    try:
        problem.solve(solver=solver, **solver_options)
        status = problem.status
    except cp.error.SolverError as err:
        status = f"solver_error: {err}"
    return status, time.perf_counter() - start


@dataclass(frozen=True)
class GramSolution:
    """One solve: the bound β, the Gram matrix Q, the solver status and time (s)."""

    beta: float
    gram: np.ndarray
    status: str
    solve_time: float


class GramSDP:
    """Sampled Gram SDP with a fixed constraint matrix.

    Parameters
    ----------
    basis_values : ndarray, shape (M, G)
        The Gram basis b evaluated at the M samples.
    sense : {"upper", "lower"}
        Whether β bounds ĝ from above (minimise β) or from below (maximise β).
    solver : str
        A cvxpy solver name (default Clarabel).
    solver_options : dict, optional
        Passed to the solver.
    """

    def __init__(self, basis_values, sense="upper", solver="CLARABEL", solver_options=None):
        if sense not in ("upper", "lower"):
            raise ValueError(f"sense must be 'upper' or 'lower', got {sense!r}")
        basis_values = np.asarray(basis_values, dtype=float)
        count, size = basis_values.shape
        self.sign = 1.0 if sense == "upper" else -1.0
        # Row i of the equalities: sign*beta - <Q, b_i b_i^T> = sign*g_i.
        products = np.einsum("mi,mj->mij", basis_values, basis_values).reshape(count, size * size)
        system = np.concatenate([np.full((count, 1), self.sign), -products], axis=1)
        left, singular, _ = np.linalg.svd(system, full_matrices=False)
        self.rank = int(np.sum(singular > singular[0] * 1e-10))
        self.projector = left[:, : self.rank].T  # (r, M), orthonormal rows
        compressed = self.projector @ system
        self.n_samples, self.gram_size = count, size
        self._beta = cp.Variable()
        self._gram = cp.Variable((size, size), PSD=True)
        self._rhs = cp.Parameter(self.rank)
        constraints = [
            compressed[:, 0] * self._beta + compressed[:, 1:] @ cp.vec(self._gram, order="F") == self._rhs
        ]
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
            ``status`` is the cvxpy status; β and Q are NaN-free only when it is accepted.
        """
        self._rhs.value = self.projector @ (self.sign * np.asarray(g_values, dtype=float))
        status, elapsed = timed_solve(self._problem, self.solver, self.solver_options)
        if status not in _ACCEPTED or self._beta.value is None:
            return GramSolution(np.nan, np.full((self.gram_size,) * 2, np.nan), status, elapsed)
        gram = np.asarray(self._gram.value)
        return GramSolution(float(self._beta.value), 0.5 * (gram + gram.T), status, elapsed)
