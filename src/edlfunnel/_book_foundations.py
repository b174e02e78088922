"""Helpers of the book's foundation chapters (SOS programming, regions of attraction, stage constraint).

The chapters *Sum-of-squares programming*, *Lyapunov functions, regions of attraction and
funnels* and *The stage constraint* call these functions so that their cells stay short.
They are small teaching tools, not part of the funnel toolbox:

* :func:`sos_gram` finds a Gram matrix of a polynomial given as a sympy expression, the
  SOS ⇔ SDP equivalence of the paper (eq. sos-sdp), and returns a
  :class:`GramCertificate` whose SOS decomposition can be inspected and checked;
* :func:`van_der_pol`, :func:`vdot_zero_points`, :func:`roa_level_brute_force`,
  :func:`periodic_orbit` and :func:`plot_region_of_attraction` support the region of
  attraction of the reversed-time Van der Pol oscillator;
* :func:`linear_system`, :func:`random_linear_problem`, :func:`linear_closed_form_rho`,
  :func:`whiten` and :func:`stage_brute_force` check the paper's stage condition against
  a closed form and against brute force.

Every function returns data or ``(fig, ax)``; nothing here changes global state.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import cvxpy as cp
import matplotlib.pyplot as plt
import numpy as np
import sympy as sp
from scipy.integrate import solve_ivp
from scipy.linalg import eigh

from ._checks import as_generator, as_positive_definite
from .ellipsoids import Ellipsoid, sample_unit_sphere
from .funnel.problem import FunnelProblem
from .funnel.stage import PaperStage
from .funnel.varieties import SphereProduct
from .systems import System
from .trajectory import Trajectory

__all__ = [
    "GramCertificate",
    "sos_gram",
    "van_der_pol",
    "vdot_zero_points",
    "roa_level_brute_force",
    "periodic_orbit",
    "plot_region_of_attraction",
    "linear_system",
    "random_linear_problem",
    "linear_closed_form_rho",
    "whiten",
    "stage_brute_force",
]


# ---------------------------------------------------------------------------------------
# Sum-of-squares polynomials and their Gram matrices
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GramCertificate:
    """The outcome of :func:`sos_gram`: p(x) = z(x)ᵀ Q z(x), Q ⪰ 0, or a failure.

    Attributes
    ----------
    polynomial : sympy.Expr
        The polynomial p that was tested.
    variables : tuple of sympy.Symbol
        Its variables x, length n.
    exponents : ndarray of int, shape (G, n)
        Exponents of the monomial vector z(x), one row per monomial.
    status : str
        The solver status (``"optimal"`` when a Gram matrix was found).
    gram : ndarray, shape (G, G), or None
        The Gram matrix Q (None when infeasible).
    """

    polynomial: sp.Expr
    variables: tuple
    exponents: np.ndarray
    status: str
    gram: np.ndarray = None

    @property
    def feasible(self):
        """Whether a Gram matrix was found, i.e. p was certified SOS."""
        return self.gram is not None

    @property
    def monomials(self):
        """z(x) as a list of sympy monomials, length G."""
        return [sp.Mul(*[v**int(e) for v, e in zip(self.variables, row)]) for row in self.exponents]

    @property
    def eigenvalues(self):
        """Eigenvalues of Q in increasing order, shape (G,)."""
        if not self.feasible:
            raise ValueError(f"no Gram matrix: the solver reported {self.status!r}")
        return np.linalg.eigvalsh(self.gram)

    def decomposition(self, rtol=1e-8):
        """The SOS decomposition p = Σ_i λ_i q_i(x)² read off Q = Σ_i λ_i v_i v_iᵀ.

        Parameters
        ----------
        rtol : float
            Eigenvalues below ``rtol`` times the largest are dropped (solver round-off).

        Returns
        -------
        list of (float, sympy.Expr)
            Pairs (λ_i, q_i) with λ_i > 0 and q_i = v_iᵀ z(x), largest λ first.
        """
        if not self.feasible:
            raise ValueError(f"no Gram matrix: the solver reported {self.status!r}")
        values, vectors = np.linalg.eigh(self.gram)
        z = self.monomials
        keep = np.flatnonzero(values > rtol * values.max())[::-1]
        return [(float(values[i]), sp.Add(*[float(c) * m for c, m in zip(vectors[:, i], z)])) for i in keep]

    def max_error(self, points, rtol=1e-8):
        """Largest |p(x) − Σ λ_i q_i(x)²| over points x, shape (M, n); a check of the decomposition."""
        points = np.atleast_2d(np.asarray(points, dtype=float))
        p = sp.lambdify(self.variables, self.polynomial, "numpy")
        terms = [(w, sp.lambdify(self.variables, q, "numpy")) for w, q in self.decomposition(rtol)]
        columns = points.T
        exact = np.broadcast_to(p(*columns), points.shape[:1])
        sos = sum(w * np.broadcast_to(q(*columns), points.shape[:1]) ** 2 for w, q in terms)
        return float(np.max(np.abs(exact - sos)))


def _exponents(n, low, high):
    """Exponent rows of the monomials of total degree low … high in n variables, graded lex."""
    rows = [e for d in range(low, high + 1) for e in itertools.product(range(d, -1, -1), repeat=n) if sum(e) == d]
    return np.array(sorted(set(rows), key=lambda e: (sum(e), tuple(-a for a in e))), dtype=int).reshape(-1, n)


def sos_gram(polynomial, variables, *, solver="CLARABEL", solver_options=None):
    """Look for a Gram matrix Q ⪰ 0 with p(x) = z(x)ᵀ Q z(x) (the paper's eq. sos-sdp).

    z(x) holds the monomials of degree d when p is homogeneous of degree 2d, and of degree
    0 … d otherwise. The coefficients of both sides are matched monomial by monomial, a
    linear equality on Q, and the SDP is solved as a feasibility problem.

    Parameters
    ----------
    polynomial : sympy.Expr
        p, a polynomial in ``variables`` with real coefficients.
    variables : sequence of sympy.Symbol, length n
    solver : str
        cvxpy solver name.
    solver_options : dict, optional

    Returns
    -------
    GramCertificate
        ``status`` is the solver's (``"optimal"`` or ``"infeasible"``), or ``"odd degree"``
        without a solve.

    Raises
    ------
    ValueError
        If ``polynomial`` is not a polynomial in ``variables``.

    References
    ----------
    Parrilo2000

    Examples
    --------
    >>> x, y = sp.symbols("x y")
    >>> sos_gram(x**2 - 2*x*y + 2*y**2, [x, y]).feasible
    True
    """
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
    exponents = _exponents(n, half if poly.is_homogeneous else 0, half)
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
    problem = cp.Problem(cp.Minimize(0), constraints)
    try:
        problem.solve(solver=solver, **dict(solver_options or {}))
        status = problem.status
    except cp.error.SolverError as err:
        status = f"solver_error: {err}"
    found = status == "optimal" and gram.value is not None
    return GramCertificate(expression, variables, exponents, status, np.array(gram.value) if found else None)


# ---------------------------------------------------------------------------------------
# Regions of attraction
# ---------------------------------------------------------------------------------------


def van_der_pol(mu=1.0, reversed_time=True):
    """The Van der Pol oscillator as an autonomous :class:`System`, state (x1, x2).

    Forward time: ẋ1 = x2, ẋ2 = −x1 + μ (1 − x1²) x2 (an unstable origin inside a stable
    limit cycle). Reversed time (the default) negates the vector field: the origin is then
    asymptotically stable and its region of attraction is bounded by the limit cycle.

    Parameters
    ----------
    mu : float
        μ > 0.
    reversed_time : bool

    Returns
    -------
    System
    """
    if not mu > 0:
        raise ValueError(f"mu must be positive, got {mu}")
    x1, x2 = sp.symbols("x1 x2")
    forward = [x2, -x1 + mu * (1 - x1**2) * x2]
    sign = -1 if reversed_time else 1
    name = "van der pol (reversed time)" if reversed_time else "van der pol"
    return System.from_sympy([x1, x2], [], [sign * e for e in forward], name=name)


def _vdot(system, S, x):
    """V̇(x) = 2 xᵀ S f(x) for V = xᵀ S x, x of shape (M, n)."""
    return 2.0 * np.einsum("mi,ij,mj->m", x, S, system.f(x))


def vdot_zero_points(system, S, directions, degree=None):
    """Nonzero real points of the variety {V̇ = 0} on lines τ ↦ τ u through the origin.

    V̇(τ u) is a polynomial in τ of degree deg f + 1; its coefficients are recovered exactly
    from deg f + 2 evaluations, and its nonzero real roots give the points τ u.

    Parameters
    ----------
    system : System
        Autonomous and polynomial, f(0) = 0.
    S : ndarray, shape (n, n)
        V(x) = xᵀ S x.
    directions : ndarray, shape (M, n)
        Directions u of the lines (need not be unit vectors).
    degree : int, optional
        deg V̇ (default: found from the system's sympy expressions).

    Returns
    -------
    ndarray, shape (K, n)
        Points of {V̇ = 0} \\ {0}, in the order of the directions.
    """
    S = as_positive_definite(S, "S", system.n)
    directions = np.atleast_2d(np.asarray(directions, dtype=float))
    if degree is None:
        degree = 1 + max(1, max(sp.Poly(e, *system.state).total_degree() for e in system.dynamics))
    taus = np.linspace(-1.0, 1.0, degree + 1)
    vandermonde = np.vander(taus, degree + 1)
    values = np.stack([_vdot(system, S, tau * directions) for tau in taus])  # (degree + 1, M)
    coefficients = np.linalg.solve(vandermonde, values).T  # (M, degree + 1), highest power first
    points = []
    for u, c in zip(directions, coefficients):
        scale = np.abs(c).max()
        nonzero = np.flatnonzero(np.abs(c) > 1e-10 * scale)
        if nonzero.size < 2:
            continue
        roots = np.roots(c[nonzero[0] : nonzero[-1] + 1])  # trailing zeros: the root τ = 0
        real = roots[np.abs(roots.imag) <= 1e-9 * np.maximum(1.0, np.abs(roots))].real
        points.extend(tau * u for tau in real[np.abs(real) > 1e-9])
    return np.array(points).reshape(-1, system.n)


def roa_level_brute_force(system, S, n_directions=20_001, seed=0):
    """min V over {V̇ = 0} \\ {0} by dense line search: the level the SOS programs certify.

    Parameters
    ----------
    system : System
        Autonomous and polynomial, f(0) = 0.
    S : ndarray, shape (n, n)
    n_directions : int
        Lines through the origin (evenly spaced angles in 2-D, random otherwise).
    seed : int or numpy.random.Generator
        For the random directions (n > 2).

    Returns
    -------
    float
        The smallest V(x) = xᵀ S x found on the variety (an upper bound on ρ*, exact in
        the limit of many directions).
    """
    if system.n == 2:
        angle = np.linspace(0.0, np.pi, int(n_directions), endpoint=False)
        directions = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    else:
        directions = sample_unit_sphere(int(n_directions), system.n, as_generator(seed))
    points = vdot_zero_points(system, S, directions)
    if points.shape[0] == 0:
        return math.inf
    return float(np.min(np.einsum("mi,ij,mj->m", points, np.asarray(S, float), points)))


def periodic_orbit(system, x0, reverse=False, t_settle=30.0, rtol=1e-9):
    """One period of the attracting periodic orbit reached from x0 (2-D systems).

    The system is integrated for ``t_settle`` seconds (in reversed time when ``reverse``),
    then until two more upward crossings of x2 = 0, and the last full period is returned.

    Parameters
    ----------
    system : System
        Autonomous, n = 2.
    x0 : array_like, shape (2,)
    reverse : bool
        Integrate ẋ = −f(x) (the forward-time Van der Pol from its reversed-time model).
    t_settle : float
        Transient duration (s).
    rtol : float
        Integrator tolerance.

    Returns
    -------
    t : ndarray, shape (M,)
        Times since the start of the period (s); t[-1] is the period.
    x : ndarray, shape (M, 2)
        The orbit.
    """
    sign = -1.0 if reverse else 1.0

    def rhs(_, x):
        return sign * system.f(x)

    settled = solve_ivp(rhs, (0.0, t_settle), np.asarray(x0, float), rtol=rtol, atol=rtol * 1e-3).y[:, -1]

    def crossing(_, x):
        return x[1]

    crossing.direction = 1.0
    crossing.terminal = 2  # stop at the second upward crossing
    run = solve_ivp(rhs, (0.0, 10.0 * t_settle), settled, rtol=rtol, atol=rtol * 1e-3, events=crossing,
                    dense_output=True)
    events = run.t_events[0]
    if events.size < 2:
        raise ValueError("no periodic orbit reached: fewer than two crossings of x2 = 0")
    t = np.linspace(events[0], events[1], 400)
    return t - t[0], run.sol(t).T


def plot_region_of_attraction(system, regions, samples=None, trajectories=None, orbit=None, ax=None,
                              extent=3.0, labels=None):
    """The certified ellipses, the curve V̇ = 0, samples on it, trajectories and the true boundary.

    Parameters
    ----------
    system : System
        Autonomous, n = 2.
    regions : sequence of RegionOfAttraction
        Certified sets {xᵀ S x ≤ ρ}, all drawn as outlines.
    samples : ndarray, shape (M, 2), optional
        Points of {V̇ = 0} (with the first region's S).
    trajectories : sequence of ndarray, shape (T, 2), optional
        Simulated trajectories, drawn with their starting point.
    orbit : ndarray, shape (M, 2), optional
        The true boundary of the region of attraction.
    ax : matplotlib Axes, optional
    extent : float
        Half width of the square window.
    labels : sequence of str, optional
        Legend entries of the regions (default their method names).

    Returns
    -------
    fig, ax
    """
    if ax is None:
        fig, ax = plt.subplots(figsize=(6.0, 6.0))
    else:
        fig = ax.figure
    S = regions[0].V_shape
    grid = np.linspace(-extent, extent, 401)
    X1, X2 = np.meshgrid(grid, grid)
    flat = np.stack([X1.ravel(), X2.ravel()], axis=1)
    ax.contour(X1, X2, _vdot(system, S, flat).reshape(X1.shape), levels=[0.0], colors="0.45",
               linestyles="dotted", linewidths=1.2)
    ax.plot([], [], color="0.45", linestyle="dotted", label=r"$\dot V = 0$")
    if orbit is not None:
        ax.plot(orbit[:, 0], orbit[:, 1], color="k", linewidth=1.6, label="true boundary (limit cycle)")
    styles = ["-", "--", "-."]
    for i, region in enumerate(regions):
        outline = Ellipsoid(2.0 * region.V_shape / region.rho).outline()
        label = labels[i] if labels is not None else f"{region.method} SOS, $\\rho$ = {region.rho:.4f}"
        ax.plot(outline[:, 0], outline[:, 1], linestyle=styles[i % 3], linewidth=2.0, label=label)
    if samples is not None:
        ax.scatter(samples[:, 0], samples[:, 1], s=14, color="C3", zorder=3, label=r"samples of $\dot V = 0$")
    for j, path in enumerate(trajectories or []):
        ax.plot(path[:, 0], path[:, 1], color="C2", linewidth=0.8, alpha=0.8,
                label="trajectories (reversed time)" if j == 0 else None)
        ax.plot(path[0, 0], path[0, 1], "o", color="C2", markersize=3)
    ax.set_xlim(-extent, extent)
    ax.set_ylim(-extent, extent)
    ax.set_aspect("equal")
    ax.set_xlabel("$x_1$")
    ax.set_ylabel("$x_2$")
    ax.legend(loc="upper left", fontsize=8)
    return fig, ax


# ---------------------------------------------------------------------------------------
# The stage constraint
# ---------------------------------------------------------------------------------------


def linear_system(A, B):
    """ẋ = A x + B u as a :class:`System` (states x0…, controls u0…).

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, m)

    Returns
    -------
    System
    """
    A, B = np.asarray(A, float), np.asarray(B, float)
    n, m = B.shape
    if A.shape != (n, n):
        raise ValueError(f"A must have shape ({n}, {n}), got {A.shape}")
    x, u = sp.symbols(f"x0:{n}"), sp.symbols(f"u0:{m}")
    rhs = sp.Matrix(A) * sp.Matrix(x) + sp.Matrix(B) * sp.Matrix(u)
    return System.from_sympy(x, u, list(rhs), name="linear")


def _random_spd(rng, n):
    G = rng.standard_normal((n, n))
    return G @ G.T + n * np.eye(n)


def random_linear_problem(seed=0, n=3, n_knots=12, dt=0.02):
    """A random linear funnel problem: ẋ = A x + B u, x* = 0, random P_k ≻ 0, K_k and M_1.

    Parameters
    ----------
    seed : int or numpy.random.Generator
    n : int
        State dimension (one control).
    n_knots : int
    dt : float
        Knot spacing (s).

    Returns
    -------
    problem : FunnelProblem
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, 1)
    """
    rng = as_generator(seed)
    A = rng.standard_normal((n, n))
    B = rng.standard_normal((n, 1))
    reference = Trajectory(dt * np.arange(n_knots), np.zeros((n_knots, n)), np.zeros((n_knots, 1)))
    P = np.stack([_random_spd(rng, n) for _ in range(n_knots)])
    K = rng.standard_normal((n_knots, 1, n))
    return FunnelProblem(linear_system(A, B), reference, P, K, Ellipsoid(_random_spd(rng, n))), A, B


def linear_closed_form_rho(problem, A, B):
    """The exact levels of the paper's stage condition for ẋ = A x + B u.

    ρ_1 = λ_max(P_1, M_1) and ρ_{k+1} = ρ_k λ_max(P_{k+1} + Δt (A_clᵀ P_k + P_k A_cl), P_k),
    A_cl = A − B K_k: on B_k the stage function is the quadratic form ½ x̄ᵀ(…)x̄, whose
    largest value on {½ x̄ᵀ P_k x̄ = ρ_k} is ρ_k times the largest generalised eigenvalue.

    Parameters
    ----------
    problem : FunnelProblem
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, m)

    Returns
    -------
    ndarray, shape (N,)
    """
    rho = [eigh(problem.P[0], problem.initial_set.shape, eigvals_only=True)[-1]]
    for k in range(problem.n_knots - 1):
        closed = A - B @ problem.K[k]
        dt = problem.t[k + 1] - problem.t[k]
        M = problem.P[k + 1] + dt * (closed.T @ problem.P[k] + problem.P[k] @ closed)
        rho.append(rho[-1] * eigh(M, problem.P[k], eigvals_only=True)[-1])
    return np.array(rho)


def whiten(P, rho, z):
    """x̄ = √(2ρ) C⁻ᵀ z with P = C Cᵀ: maps the unit sphere onto B = {½ x̄ᵀ P x̄ = ρ}.

    Parameters
    ----------
    P : ndarray, shape (n, n)
    rho : float
    z : ndarray, shape (M, n)

    Returns
    -------
    ndarray, shape (M, n)
    """
    chol = np.linalg.cholesky(as_positive_definite(P, "P"))
    return math.sqrt(2.0 * rho) * np.linalg.solve(chol.T, np.atleast_2d(z).T).T


def stage_brute_force(problem, funnel, n_samples=20_000, order=3, seed=0):
    """max of the paper's stage function g_k over random points of B_k × W, every step.

    The same Taylor polynomial of the closed loop as :func:`~edlfunnel.sampling_sos` with
    ``stage="paper"`` is evaluated at ``n_samples`` uniform points of the whitened variety
    (S^{n−1}, times the lifted ball S^p when there are disturbances) at the funnel's own
    levels ρ_k. The result is a lower bound on the true maximum, which a certified
    ρ_{k+1} must not be below.

    Parameters
    ----------
    problem : FunnelProblem
    funnel : Funnel
        Supplies ρ_k.
    n_samples : int
    order : int
        Taylor order r.
    seed : int or numpy.random.Generator

    Returns
    -------
    ndarray, shape (N − 1,)
        max g_k for k = 0 … N − 2, in units of ρ (compare with ρ_{k+1}).
    """
    rng = as_generator(seed)
    n, p = problem.system.n, problem.system.p
    variety = SphereProduct((n,) + ((p + 1,) if p else ()))
    best = np.empty(problem.n_knots - 1)
    for k in range(problem.n_knots - 1):
        stage = PaperStage(problem, k, order)
        best[k] = funnel.rho[k] * float(np.max(stage.values(variety.sample(n_samples, rng), funnel.rho[k])))
    return best
