"""The multiplier (S-procedure) SOS funnel: the traditional baseline of the sampling method.

This is the funnel of Tobenkin, Manchester & Tedrake (2011) and Majumdar & Tedrake
(2017), computed forward and greedily knot by knot like
:func:`~edlfunnel.funnel.sampling_sos.sampling_sos`, and in the *same* whitened
coordinates and the same stage function, so that both solvers certify the same stage
condition (paper eq. stage_constraint_2):

* x̄ = √(2ρ_k) C_k⁻ᵀ z with P_k = C_k C_kᵀ, so the slice boundary B_k is the unit sphere
  zᵀz = 1;
* w = √2 C_U⁻ᵀ v with U the shape of the disturbance set W, so W is the unit ball vᵀv ≤ 1;
* ĝ_k(z, v) = g_k / ρ_k, the paper's stage function (Appendix A), exactly the polynomial
  :class:`~edlfunnel.funnel.stage.PaperStage` evaluates for the sampling solver.

At every knot it solves

.. math::
    \\min \\beta \\quad\\text{s.t.}\\quad
    \\beta - \\hat g_k(z, v) - \\lambda(z, v)\\,(z^T z - 1) - \\mu(z, v)\\,(1 - v^T v)
    = m(z, v)^T Q\\, m(z, v), \\quad Q \\succeq 0,

with λ a free polynomial of degree 2t − 2, μ = m'ᵀ M m' an SOS multiplier of degree
2t − 2 (M ⪰ 0; present only with disturbances), m the monomials of degree ≤ t and
t = ⌈(r + 1)/2⌉ for Taylor order r; then ρ_{k+1} = β ρ_k. The identity is imposed by
matching the coefficients of all monomials of degree ≤ 2t in (z, v), so the program has
C(n + p + 2t, 2t) equalities. Only ĝ_k's coefficients change from knot to knot; they are
a cvxpy Parameter, so the program is canonicalised once (DPP) and each knot costs one
solver call.

With the boundary *equality* multiplier λ free, this is the same certificate as the
sampling solver's quotient-ring identity on S^{n−1} (× the lifted S^p, where the slack
s contributes exactly the SOS multiplier μ of 1 − vᵀv): the two methods give the same
level in exact arithmetic, and differ only in the size of the program and in rounding.

Rounding. Write e for the coefficient vector of the identity's residual
β − ĝ − λ(zᵀz − 1) − μ(1 − vᵀv) − mᵀQm at the solver's point. On the sphere × ball every
monomial is bounded by 1 in absolute value, so |e| ≤ ‖e‖₁ there; and
mᵀQm ≥ λ_min(Q) ‖m‖² with ‖m‖² ≤ Σ_{j ≤ t} (zᵀz + vᵀv)^j ≤ Σ_{j ≤ t} 2^j (t + 1 without
disturbances), likewise for μ. Hence

.. math::
    \\max_{B_k \\times W} \\hat g_k \\le \\beta + \\|e\\|_1 + [\\lambda_{\\min}(Q)]_-\\,\\|m\\|^2_{\\max}
        + [\\lambda_{\\min}(M)]_-\\,\\|m'\\|^2_{\\max},

and that raised level is the one reported. A knot is certified only when the solver
reports ``optimal`` and ‖e‖₁ is below the tolerance.
"""

from __future__ import annotations

import math
import time
from math import comb

import numpy as np
import pandas as pd
import scipy.sparse as sparse

from ..polynomials import monomial_exponents, monomial_index, polynomial_product
from .claims import describe_claim, expected_claim, seal
from .options import MultiplierSOSOptions, with_overrides
from .result import CertificateError, Funnel, MultiplierCertificate, empty_record, funnel_timing, last_record
from ..sampled.sdp import timed_solve
from .stage import build_stages

__all__ = ["multiplier_sos"]


def _unit_exponents(q, count):
    """Exponents of the linear monomials y_0 … y_{count−1} among q variables, shape (count, q)."""
    return np.eye(q, dtype=int)[:count]


class _IdentityMaps:
    """The linear maps of the coefficient identity of one knot (no solver): shared by the program and the check.

    Parameters
    ----------
    n, p : int
        State and disturbance dimensions (variables z ∈ R^n, v ∈ R^p).
    degree : int
        Gram basis degree t (identity degree 2t).

    Attributes
    ----------
    exponents : ndarray of int
        Monomials of degree ≤ 2t in (z, v): the rows of the identity.
    A_gram, A_lam, A_mu : scipy.sparse matrices
        Coefficients of mᵀQm (of vec Q, column-major), λ(zᵀz − 1) and μ(1 − vᵀv) (of vec M).
    e0 : ndarray
        The constant monomial's row (where β enters).
    gram_norm, mu_norm : float
        sup of ‖m‖² and ‖m'‖² on {zᵀz = 1, vᵀv ≤ 1}.
    """

    def __init__(self, n, p, degree):
        q, t = n + p, degree
        self.n, self.p, self.degree = n, p, t
        self.exponents = monomial_exponents(q, 2 * t)  # rows of the coefficient identity
        rows = self.exponents.shape[0]
        self.n_coefficients = rows
        unit = np.eye(q, dtype=int)

        # m(z, v)ᵀ Q m(z, v): Q_ij contributes to the monomial m_i m_j (cvxpy vec is column-major).
        gram_exponents = monomial_exponents(q, t)
        G = self.gram_size = gram_exponents.shape[0]
        target = monomial_index(self.exponents, gram_exponents[:, None, :] + gram_exponents[None, :, :])
        self.A_gram = sparse.csr_matrix(
            (np.ones(G * G), (target.ravel(order="F"), np.arange(G * G))), shape=(rows, G * G)
        )

        # λ(z, v)(zᵀz − 1), λ free of degree 2t − 2.
        lam_exponents = monomial_exponents(q, 2 * t - 2)
        L = self.multiplier_length = lam_exponents.shape[0]
        row_index = [monomial_index(self.exponents, lam_exponents)]
        values = [-np.ones(L)]
        for i in range(n):
            row_index.append(monomial_index(self.exponents, lam_exponents + 2 * unit[i]))
            values.append(np.ones(L))
        cols = np.tile(np.arange(L), n + 1)
        self.A_lam = sparse.csr_matrix((np.concatenate(values), (np.concatenate(row_index), cols)), shape=(rows, L))

        # μ(z, v)(1 − vᵀv), μ = m'ᵀ M m' with m' the monomials of degree ≤ t − 1.
        self.multiplier_size = 0
        self.A_mu = None
        if p:
            mu_exponents = monomial_exponents(q, t - 1)
            H = self.multiplier_size = mu_exponents.shape[0]
            pair = (mu_exponents[:, None, :] + mu_exponents[None, :, :]).reshape(H * H, q, order="F")
            row_index = [monomial_index(self.exponents, pair)]
            values = [np.ones(H * H)]
            for j in range(p):
                row_index.append(monomial_index(self.exponents, pair + 2 * unit[n + j]))
                values.append(-np.ones(H * H))
            cols = np.tile(np.arange(H * H), p + 1)
            self.A_mu = sparse.csr_matrix(
                (np.concatenate(values), (np.concatenate(row_index), cols)), shape=(rows, H * H)
            )

        # Constant monomial: β enters its equation only (graded order puts it first).
        self.constant_row = int(monomial_index(self.exponents, np.zeros((1, q), dtype=int))[0])
        self.e0 = np.zeros(rows)
        self.e0[self.constant_row] = 1.0
        # sup of ‖m‖² and ‖m'‖² on {zᵀz = 1, vᵀv ≤ 1}: Σ_{|α| = j} y^{2α} ≤ (yᵀy)^j.
        radius = 2.0 if p else 1.0
        self.gram_norm = min(G, sum(radius**j for j in range(t + 1)))
        self.mu_norm = min(self.multiplier_size, sum(radius**j for j in range(t))) if p else 0.0

    def bound(self, g_coefficients, beta, gram, lam, mu):
        """The rigorous margin of a solution: β + margin ≥ max ĝ on the sphere × ball (module docstring).

        Parameters
        ----------
        g_coefficients : ndarray, shape (n_coefficients,)
            ĝ's coefficients on ``exponents``.
        beta : float
        gram : ndarray, shape (G, G)
        lam : ndarray, shape (L,)
        mu : ndarray, shape (H, H) or None

        Returns
        -------
        residual : float
            ‖e‖₁ of the identity's coefficient residual.
        margin : float
            ‖e‖₁ plus the PSD deficits of Q and M times sup ‖m‖², sup ‖m'‖².
        """
        gram = 0.5 * (gram + gram.T)
        lhs = self.A_gram @ gram.ravel(order="F") + self.A_lam @ np.asarray(lam, dtype=float) - self.e0 * beta
        margin = max(0.0, -float(np.linalg.eigvalsh(gram)[0])) * self.gram_norm
        if self.p:
            mu = 0.5 * (mu + mu.T)
            lhs = lhs + self.A_mu @ mu.ravel(order="F")
            margin += max(0.0, -float(np.linalg.eigvalsh(mu)[0])) * self.mu_norm
        # e = β − ĝ − λ(zᵀz − 1) − μ(1 − vᵀv) − mᵀQm, coefficient-wise: −(lhs − rhs), rhs = −ĝ.
        residual = float(np.sum(np.abs(-np.asarray(g_coefficients, dtype=float) - lhs)))
        return residual, margin + residual


class _MultiplierProgram(_IdentityMaps):
    """The coefficient-matching SDP of one knot, built once for all knots.

    Parameters
    ----------
    n, p : int
        State and disturbance dimensions (variables z ∈ R^n, v ∈ R^p).
    degree : int
        Gram basis degree t (identity degree 2t).
    solver : str
    solver_options : dict
    """

    def __init__(self, n, p, degree, solver, solver_options):
        import cvxpy as cp  # on first use: importing cvxpy takes seconds

        super().__init__(n, p, degree)
        G, L, H = self.gram_size, self.multiplier_length, self.multiplier_size
        self._beta = cp.Variable()
        self._gram = cp.Variable((G, G), PSD=True)
        self._lam = cp.Variable(L)
        self._rhs = cp.Parameter(self.n_coefficients)  # −ĝ's coefficients
        lhs = self.A_gram @ cp.vec(self._gram, order="F") + self.A_lam @ self._lam - self.e0 * self._beta
        self._mu = None
        if p:
            self._mu = cp.Variable((H, H), PSD=True)
            lhs = lhs + self.A_mu @ cp.vec(self._mu, order="F")
        self._problem = cp.Problem(cp.Minimize(self._beta), [lhs == self._rhs])
        self.solver = solver
        self.solver_options = dict(solver_options or {})

    def solve(self, g_coefficients):
        """Solve one knot.

        Parameters
        ----------
        g_coefficients : ndarray, shape (n_coefficients,)
            Monomial coefficients of ĝ_k in the order of ``self.exponents``.

        Returns
        -------
        beta, residual, margin, status, solve_time, solution : float, float, float, str, float, tuple
            The solver's β; ‖e‖₁ of the identity residual; the total rigorous margin to add
            to β (NaN values when the solve failed); and (Q, λ, M) (M None without
            disturbances; an empty tuple when the solve failed).
        """
        self._rhs.value = -np.asarray(g_coefficients, dtype=float)
        status, elapsed = timed_solve(self._problem, self.solver, self.solver_options)
        if self._beta.value is None or status not in ("optimal", "optimal_inaccurate"):
            return np.nan, np.inf, np.inf, status, elapsed, ()
        beta = float(self._beta.value)
        gram = np.asarray(self._gram.value)
        lam = np.asarray(self._lam.value)
        mu = np.asarray(self._mu.value) if self.p else None
        residual, margin = self.bound(g_coefficients, beta, gram, lam, mu)
        return beta, residual, margin, status, elapsed, (gram, lam, mu)


def _stage_coefficients(stage, rho, exponents):
    """Monomial coefficients in (z, v) of the whitened stage function ĝ_k of a :class:`PaperStage`.

    With x̄ = √(2ρ_k) C⁻ᵀ z, w = L v and D̃(z, v) = D(x̄, w) the whitened closed-loop
    deviation dynamics, ĝ = [½ x̄ᵀ P_{k+1} x̄ + Δt D(x̄, w)ᵀ P_k x̄] / ρ_k becomes

    ĝ(z, v) = zᵀ P̃ z + Δt √(2/ρ_k) D̃(z, v)ᵀ C z = Σ_j z_j [(P̃ z)_j + Δt √(2/ρ_k) (Cᵀ D̃)_j],

    with P̃ = C⁻¹ P_{k+1} C⁻ᵀ, exactly the polynomial that ``stage.values`` evaluates.

    Returns
    -------
    ndarray, shape (len(exponents),)
    """
    n, p = stage.n, stage.p
    q = n + p
    transform = np.zeros((q, q))
    transform[:n, :n] = math.sqrt(2.0 * rho) * stage.chol_inv_t
    transform[n:, n:] = stage.disturbance_whitening
    dyn_exponents, dyn_coefficients = stage.dynamics.substitute(transform).to_monomials()  # (T, q), (n, T)
    factor = stage.dt * math.sqrt(2.0 / rho) * stage.chol.T @ dyn_coefficients
    linear = monomial_index(dyn_exponents, _unit_exponents(q, n))
    factor[:, linear] += stage.chol_inv_t.T @ stage.P_next @ stage.chol_inv_t
    return polynomial_product((_unit_exponents(q, n), np.eye(n)), (dyn_exponents, factor), exponents)[1]


def multiplier_sos(problem, options=None, **overrides):
    """Forward multiplier-SOS funnel (S-procedure with coefficient matching), the baseline.

    It certifies the paper's first-order stage condition for the Taylor model (like
    ``sampling_sos(problem, stage="paper")``), so its ``guarantee`` is
    ``"first-order condition"`` and it is never ``certified`` in the sense of
    :data:`~.result.GUARANTEES`.

    Parameters
    ----------
    problem : FunnelProblem
    options : MultiplierSOSOptions, optional
        See :class:`~.options.MultiplierSOSOptions` (order, multiplier degree, solver,
        size limit, tolerance, failure mode).
    **overrides
        Options given by name.

    Returns
    -------
    Funnel
        ``method="multiplier_sos"``; ``diagnostics`` has, per knot, gram_size (Gram plus
        multiplier blocks), rows (coefficient equalities), beta (solver value),
        residual_max (‖e‖₁ of the identity), residual_bound (the margin added to β),
        status, solve_time (s), checked. One :class:`~.result.MultiplierCertificate` per step
        (Q, λ, M), which :func:`~.verify.verify` re-checks.

    Raises
    ------
    ValueError
        On invalid options, or if the Gram matrix would exceed ``max_gram_size``.
    CertificateError
        If a knot's solve fails or its identity residual exceeds the tolerance
        (``on_failure="raise"``), or a level is non-positive, naming the knot; its
        ``funnel`` holds the steps that did certify (None when the first step failed).

    Notes
    -----
    See the module docstring for the program and the rounding. The levels are
    ρ_1 = λ_max(P_1, M_1) and ρ_{k+1} = ρ_k (β_k + margin_k).

    References
    ----------
    tobenkin2011, majumdar2017funnel

    Examples
    --------
    >>> from edlfunnel.scenarios import dubins
    >>> funnel = multiplier_sos(dubins(n_knots=3))
    >>> funnel.guarantee, int(funnel.diagnostics["gram_size"].iloc[0])
    ('first-order condition', 10)
    """
    options = with_overrides(MultiplierSOSOptions, options, overrides)
    start = time.perf_counter()
    system, N = problem.system, problem.n_knots
    n, p = system.n, system.p
    degree = options.multiplier_degree_used // 2 + 1
    gram_size = comb(n + p + degree, degree)
    if gram_size > options.max_gram_size:
        raise ValueError(
            f"too large to solve: Gram size {gram_size} > max_gram_size {options.max_gram_size} "
            f"(n + p = {n + p} variables, basis degree t = {degree}, "
            f"{comb(n + p + 2 * degree, 2 * degree)} coefficient equalities)"
        )
    program = _MultiplierProgram(n, p, degree, options.solver, options.solver_options)
    setup_time = time.perf_counter() - start

    taylor_start = time.perf_counter()
    # The paper's stage (Appendix A), the same objects the sampling solver evaluates.
    stages = build_stages(problem, "paper", options.order)
    taylor_time = time.perf_counter() - taylor_start

    rho = np.empty(N)
    rho[0] = problem.initial_rho()
    records, failed, certificates = [], [], []
    solver_time = 0.0

    def assemble(until, failed):
        """The Funnel of the knots 0 … until (the whole problem, or the steps that certified)."""
        part = problem if until == N - 1 else problem.segment(0, until + 1)
        message = (f"{until} steps certified for the paper's first-order condition only (not a bound on the step)"
                   if not failed else f"{len(failed)} step(s) failed their check: {failed[0][1]}")
        message += "; " + describe_claim(*expected_claim("multiplier_sos", "first-order condition", options, part,
                                                         until + 1))
        timing = funnel_timing(time.perf_counter() - start, solver_time)
        return Funnel(
            t=part.t, rho=rho[: until + 1], P=part.P, reference=part.reference, method="multiplier_sos",
            certified=False, guarantee="first-order condition", success=not failed, message=message,
            records=records[:until] + [last_record("last knot")],
            certificates=seal(certificates[:until], part, part.P, rho[: until + 1], options),
            options=options, timing=timing, problem=part,
        )

    def refuse(message, k):
        # Hand back what did certify: the steps before the failing one.
        raise CertificateError(message, knot=k, funnel=assemble(k, failed) if k > 0 else None)

    for k in range(N - 1):
        g_coefficients = _stage_coefficients(stages[k], rho[k], program.exponents)
        beta, residual, margin, status, elapsed, solution = program.solve(g_coefficients)
        solver_time += elapsed
        ok = status == "optimal" and residual <= options.tol * max(1.0, abs(beta))
        if not ok:
            message = (f"step {k} -> {k + 1}: multiplier certificate not verified (status {status}, "
                       f"identity residual {residual:.3g}, tol {options.tol:g})")
            if options.on_failure == "raise" or not np.isfinite(beta):
                refuse(message, k)
            failed.append((k, message))
        level = beta + (margin if ok else 0.0)
        if not level > 0:
            refuse(f"step {k} -> {k + 1}: non-positive level beta = {level:.3g}", k)
        rho[k + 1] = level * rho[k]
        gram, lam, mu = solution
        certificates.append(MultiplierCertificate(
            knot=k, level_from=float(rho[k]), level_to=float(rho[k + 1]), beta=beta, residual=residual,
            margin=margin if ok else math.nan, gram=gram, multiplier=lam, sos_multiplier=mu, degree=degree,
            status=status, solve_time=elapsed, checked=bool(ok)))
        row = empty_record()
        row.update(status=status, checked=bool(ok), beta=beta, residual_max=residual, residual_bound=margin,
                   gram_size=program.gram_size + program.multiplier_size, rows=program.n_coefficients,
                   solve_time=elapsed, sdp_solves=1, rounds=0, variety="boundary")
        records.append(row)
    return assemble(N - 1, failed)
