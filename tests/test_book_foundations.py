"""The foundation chapters' helpers against independent truth."""

from dataclasses import replace

import matplotlib.pyplot as plt
import numpy as np
import pytest
import sympy as sp
from scipy.linalg import solve_continuous_lyapunov

from edlfunnel import _book_foundations as bf
from edlfunnel import region_of_attraction, sampling_sos
from edlfunnel.scenarios import dubins

x, y = sp.symbols("x y")
MOTZKIN = x**4 * y**2 + x**2 * y**4 - 3 * x**2 * y**2 + 1


def test_gram_decomposition_reproduces_parrilos_polynomial(rng):
    p = 2 * x**4 + 2 * x**3 * y - x**2 * y**2 + 5 * y**4
    certificate = bf.sos_gram(p, [x, y])
    assert certificate.feasible and certificate.status == "optimal"
    assert certificate.monomials == [x**2, x * y, y**2]  # homogeneous: degree-2 monomials only
    assert certificate.eigenvalues.min() > -1e-9
    # z'Qz and the sum of squares both reproduce p, symbolically and at random points.
    z = sp.Matrix(certificate.monomials)
    gram_form = sp.expand((z.T * sp.Matrix(certificate.gram) * z)[0])
    difference = sp.Poly(sp.expand(gram_form - p), x, y)
    assert max(abs(float(c)) for c in difference.coeffs()) < 1e-7
    assert certificate.max_error(rng.standard_normal((200, 2))) < 1e-7 * 50


def test_motzkin_is_nonnegative_but_not_sos(rng):
    points = rng.uniform(-2, 2, (20_000, 2))
    values = sp.lambdify((x, y), MOTZKIN)(points[:, 0], points[:, 1])
    assert values.min() >= 0.0  # AM-GM: nonnegative everywhere, zero at |x| = |y| = 1
    motzkin = bf.sos_gram(MOTZKIN, [x, y])
    assert not motzkin.feasible and "infeasible" in motzkin.status
    with pytest.raises(ValueError, match="no Gram matrix"):
        motzkin.decomposition()
    # No constant shift helps either (a known property of the Motzkin polynomial).
    assert not bf.sos_gram(MOTZKIN + 100, [x, y]).feasible
    # ... but multiplied by x² + y² + 1 it is SOS.
    lifted = bf.sos_gram((x**2 + y**2 + 1) * MOTZKIN, [x, y])
    assert lifted.feasible
    assert lifted.max_error(rng.uniform(-1.5, 1.5, (200, 2))) < 1e-4


def test_sos_gram_simple_cases():
    assert bf.sos_gram((x - 2 * y) ** 2 + 1, [x, y]).feasible
    assert not bf.sos_gram(x**3 + y**4, [x, y]).feasible  # negative for x < 0, y = 0
    assert bf.sos_gram(x**3 + 1, [x, y]).status == "odd degree"
    assert not bf.sos_gram(x**2 - y**2, [x, y]).feasible
    with pytest.raises(ValueError):
        bf.sos_gram(sp.sin(x), [x])


@pytest.fixture(scope="module")
def vdp():
    system = bf.van_der_pol()
    S = solve_continuous_lyapunov(system.jacobians(np.zeros(2))[0].T, -np.eye(2))
    return system, S


def test_variety_points_and_brute_force_level(vdp):
    system, S = vdp
    points = bf.vdot_zero_points(system, S, np.random.default_rng(3).standard_normal((50, 2)))
    assert points.shape[0] > 0
    vdot = 2 * np.einsum("mi,ij,mj->m", points, S, system.f(points))
    scale = 1.0 + np.sum(points**2, axis=1) ** 2  # V̇ is a quartic: compare with |x|⁴
    assert np.max(np.abs(vdot) / scale) < 1e-10
    level = bf.roa_level_brute_force(system, S, n_directions=4001)
    multiplier = region_of_attraction(system, S, "multiplier")
    # The SOS level is a certified lower bound, tight here (about 2.3045).
    assert multiplier.rho <= level * (1 + 1e-7)
    np.testing.assert_allclose(multiplier.rho, level, rtol=1e-5)


def test_van_der_pol_period_and_orbit(vdp):
    system, _ = vdp
    t, orbit = bf.periodic_orbit(system, [2.0, 0.0], reverse=True)
    np.testing.assert_allclose(t[-1], 6.6632868593, rtol=1e-6)  # the known period for mu = 1
    np.testing.assert_allclose(np.abs(orbit[:, 0]).max(), 2.0086, atol=1e-3)
    np.testing.assert_allclose(orbit[0], orbit[-1], atol=1e-5)
    with pytest.raises(ValueError):
        bf.van_der_pol(mu=0.0)


def test_roa_plot_returns_figure_and_axes(vdp):
    system, S = vdp
    roa = region_of_attraction(system, S, "multiplier")
    fig, ax = bf.plot_region_of_attraction(system, [roa], samples=np.zeros((2, 2)), trajectories=[np.zeros((3, 2))])
    assert ax.figure is fig and len(ax.get_legend().get_texts()) >= 3
    plt.close(fig)


def test_linear_closed_form_against_brute_force_and_sampling_sos():
    problem, A, B = bf.random_linear_problem(seed=1, n=3)
    exact = bf.linear_closed_form_rho(problem, A, B)
    funnel = sampling_sos(problem, order=1, seed=1)
    np.testing.assert_allclose(funnel.rho, exact, rtol=1e-4)
    # Brute force of the quadratic stage function on B_k, at the exact levels.
    exact_funnel = replace(funnel, rho=exact, method="closed form")
    brute = bf.stage_brute_force(problem, exact_funnel, n_samples=50_000, order=1, seed=2)
    assert np.all(brute <= exact[1:] * (1 + 1e-10))
    np.testing.assert_allclose(brute, exact[1:], rtol=1e-2)


def test_whitening_maps_the_sphere_onto_the_boundary(rng):
    P = np.array([[4.0, 1.0], [1.0, 2.0]])
    z = rng.standard_normal((100, 2))
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    xbar = bf.whiten(P, 0.3, z)
    np.testing.assert_allclose(0.5 * np.einsum("mi,ij,mj->m", xbar, P, xbar), 0.3)


def test_dubins_certified_levels_dominate_brute_force():
    problem = dubins(n_knots=11)
    funnel = sampling_sos(problem)
    brute = bf.stage_brute_force(problem, funnel, n_samples=20_000)
    assert np.all(brute <= funnel.rho[1:] * (1 + 1e-9))
    np.testing.assert_allclose(brute, funnel.rho[1:], rtol=1e-3)
