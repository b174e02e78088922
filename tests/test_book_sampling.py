"""Tests of the book helpers for the sampling, disturbance and discussion chapters."""

import math

import numpy as np
import pytest
import sympy as sp

import edlfunnel as ef
from edlfunnel import _book_sampling as bs
from edlfunnel.funnel.stage import PaperStage


def test_rescaling_and_whitening_land_on_the_boundary(rng):
    A = rng.normal(size=(4, 4))
    P, rho = A @ A.T + 4 * np.eye(4), 0.37
    x = bs.rescale_to_boundary(rng.normal(size=(50, 4)), P, rho)
    np.testing.assert_allclose(0.5 * np.einsum("mi,ij,mj->m", x, P, x), rho, rtol=1e-13)
    z = ef.funnel.SphereProduct((4,)).sample(50, rng)
    x = bs.whitened_to_boundary(z, P, rho)
    np.testing.assert_allclose(0.5 * np.einsum("mi,ij,mj->m", x, P, x), rho, rtol=1e-13)


def test_hilbert_table_matches_the_closed_form_and_standard_monomials():
    table = bs.hilbert_table([2, 3, 4], [2, 3, 4])
    assert (table["numeric"] == table["closed_form"]).all()
    # Independent count: standard monomials (first exponent at most 1) of degree <= m.
    for row in table.itertuples():
        assert row.numeric == ef.funnel.SphereProduct((row.n,)).standard_exponents(row.m).shape[0]
    # The circle: 2m + 1 trigonometric functions of degree <= m.
    assert table.query("n == 2")["numeric"].tolist() == [5, 7, 9]


def test_singular_values_show_the_rank_gap():
    variety = ef.funnel.SphereProduct((3,))
    singular = bs.evaluation_singular_values(variety, 4)
    assert singular.shape == (math.comb(7, 4),)
    assert np.sum(singular > 1e-9) == 25
    assert singular[24] > 1e-6 and singular[25] < 1e-11


def test_vanishing_polynomials_of_a_sphere_product():
    polys = bs.vanishing_polynomials(ef.funnel.SphereProduct((2, 2)), 2, names=["a", "b", "c", "d"])
    a, b, c, d = sp.symbols("a b c d")
    assert {sp.expand(p) for p in polys} == {a**2 + b**2 - 1, c**2 + d**2 - 1}


def test_gram_bound_needs_the_slack_for_a_ball():
    # g(v) = 4v - v^2: max over the ball |v| <= 1 is 3 (at v = 1), over R it is 4 (at v = 2).
    theta = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    samples = np.column_stack([np.cos(theta), np.sin(theta)])  # (v, s) on the circle
    g = 4 * samples[:, 0] - samples[:, 0] ** 2
    with_s, status = bs.gram_bound(g, samples, np.array([[0, 0], [1, 0], [0, 1]]))
    assert status == "optimal" and with_s == pytest.approx(3.0, abs=1e-5)
    without_s, _ = bs.gram_bound(g, samples, np.array([[0, 0], [1, 0]]))
    assert without_s == pytest.approx(4.0, abs=1e-5)
    # An affine g is unbounded on R: without s no finite beta is certified.
    beta, status = bs.gram_bound(samples[:, 0], samples, np.array([[0, 0], [1, 0]]))
    assert np.isnan(beta) and status != "optimal"


def test_drag_cart_critical_points_are_w_equal_v():
    problem = bs.drag_cart_problem(n_knots=11)
    k, rho = 3, problem.initial_rho()
    stage = PaperStage(problem, k, 3)
    points, report = ef.funnel.disturbances.paper_disturbance_samples(stage, rho, 40, np.random.default_rng(1))
    assert not report.affine and report.inside > 0
    roots = points[40:]
    xbar, w = stage.physical(roots, rho)
    # Analytic truth: dg/dw = 2 c dt (v - w) (P_k xbar)_2 / rho vanishes at w = v* + vbar.
    np.testing.assert_allclose(w[:, 0], problem.reference.x[k, 1] + xbar[:, 1], atol=1e-8)
    gradient = bs.finite_difference_gradient(lambda y: stage.values(y, rho), roots, [2])
    assert np.max(np.abs(gradient)) < 1e-6


def test_linear_step_contraction_matches_sampling_sos_on_a_linear_system():
    q, v, u = sp.symbols("q v u")
    system = ef.System.from_sympy([q, v], [u], [v, u - 0.3 * v])
    t = np.linspace(0, 2, 11)
    reference = ef.rollout(system, np.array([0.0, 1.0]), t, np.zeros((11, 1)))
    P, K = ef.tvlqr(system, reference, np.eye(2), np.eye(1), np.eye(2))
    problem = ef.FunnelProblem(system, reference, P, K, ef.Ellipsoid(200 * np.eye(2)))
    beta, directions = bs.linear_step_contraction(problem)
    funnel = ef.sampling_sos(problem, order=1, seed=0)
    np.testing.assert_allclose(funnel.rho[1:] / funnel.rho[:-1], beta, rtol=1e-6)
    np.testing.assert_allclose(0.5 * np.einsum("ki,kij,kj->k", directions, P[:-1], directions), 1.0)
