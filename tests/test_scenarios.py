"""The ready problems of edlfunnel.scenarios against what their docstrings promise."""

import dataclasses

import numpy as np

from edlfunnel import System
import pytest
import sympy as sp

import edlfunnel as ef
from edlfunnel.funnel import falsify, finite_difference_gradient, linear_stage_levels, linear_stage_ratios
from edlfunnel.funnel.disturbances import paper_disturbance_samples
from edlfunnel.funnel.stage import PaperStage
from edlfunnel.scenarios import chain, drag_cart, dubins, random_linear, van_der_pol


def test_the_package_exports_every_scenario():
    for name in ("dubins", "msl_entry", "msl_entry_funnel", "MSL_DISPERSIONS", "compute_msl_reference",
                 "load_msl_reference", "save_msl_reference", "msl_comparison_table", "MSLEntrySpec", "MSL_AS_FLOWN",
                 "van_der_pol", "random_linear", "drag_cart", "chain"):
        assert name in ef.scenarios.__all__ and hasattr(ef.scenarios, name)
    assert callable(ef.scenarios.dubins)  # the function, not its module


def test_linear_system_is_ax_plus_bu(rng):
    A, B = rng.standard_normal((3, 3)), rng.standard_normal((3, 2))
    system = System.linear(A, B)
    x, u = rng.standard_normal((10, 3)), rng.standard_normal((10, 2))
    np.testing.assert_allclose(system.f(x, u), x @ A.T + u @ B.T, rtol=1e-12)
    with pytest.raises(ValueError, match="A must have shape"):
        System.linear(np.eye(2), B)


def test_van_der_pol_in_both_directions_of_time(rng):
    x = rng.standard_normal((10, 2))
    forward = np.stack([x[:, 1], -x[:, 0] + 0.5 * (1 - x[:, 0] ** 2) * x[:, 1]], axis=1)
    np.testing.assert_allclose(van_der_pol(0.5, reversed_time=False).f(x), forward, rtol=1e-12)
    np.testing.assert_allclose(van_der_pol(0.5).f(x), -forward, rtol=1e-12)
    with pytest.raises(ValueError, match="mu"):
        van_der_pol(mu=0.0)


def test_random_linear_is_reproducible_and_has_its_closed_form():
    problem = random_linear(seed=4, n=3, n_knots=5)
    again = random_linear(seed=np.random.default_rng(4), n=3, n_knots=5)
    np.testing.assert_array_equal(problem.P, again.P)
    A, B, _ = problem.system.jacobians(np.zeros(3), np.zeros(1))
    np.testing.assert_allclose(problem.system.f(np.ones(3), np.ones(1)), A @ np.ones(3) + B @ np.ones(1))
    # The paper-stage levels: ρ_1 = λ_max(P_1, M_1), ρ_{k+1} = ρ_k λ_max(P_{k+1} + Δt(A_clᵀP_k + P_kA_cl), P_k).
    from scipy.linalg import eigh

    rho = [eigh(problem.P[0], problem.initial_set.matrix, eigvals_only=True)[-1]]
    for k in range(4):
        closed = A - B @ problem.K[k]
        form = problem.P[k + 1] + 0.02 * (closed.T @ problem.P[k] + problem.P[k] @ closed)
        rho.append(rho[-1] * eigh(form, problem.P[k], eigvals_only=True)[-1])
    np.testing.assert_allclose(linear_stage_levels(problem, stage="paper"), rho, rtol=1e-12)
    with pytest.raises(ValueError, match="n_knots"):
        random_linear(n_knots=1)


def test_drag_cart_critical_points_are_w_equal_v():
    problem = drag_cart(n_knots=11)
    k, rho = 3, problem.initial_rho()
    stage = PaperStage(problem, k, 3)
    n = stage.n
    points, report = paper_disturbance_samples(stage, rho, 40, np.random.default_rng(1))
    assert not report.affine and report.inside > 0
    roots = points[40:]
    xbar, w = stage.physical(roots[:, :n], roots[:, n:], rho)
    # Analytic truth: dg/dw = 2 c dt (v - w) (P_k xbar)_2 / rho vanishes at w = v* + vbar.
    np.testing.assert_allclose(w[:, 0], problem.reference.x[k, 1] + xbar[:, 1], atol=1e-8)
    gradient = finite_difference_gradient(lambda y: stage.values(y[:, :n], y[:, n:], rho), roots, [n])
    assert np.max(np.abs(gradient)) < 1e-6


def test_drag_cart_reference_holds_its_cruise_speed_on_average():
    cart = drag_cart(n_knots=41)
    speed = cart.reference.x[:, 1]
    assert speed[0] == 0.3 and speed.max() > 0.3 > speed[-1] > 0  # faster, then slower, never backwards
    assert cart.disturbance_set.contains(np.array([[0.4]])) and not cart.disturbance_set.contains(np.array([[0.41]]))


def test_chain_has_the_documented_shape_and_dynamics():
    problem = chain(3, n_knots=4)
    assert problem.P.shape == (4, 3, 3) and problem.system.name == "chain-3"
    np.testing.assert_allclose(problem.reference.x[0], 0.2)
    x = np.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(problem.system.f(x, np.array([0.5])), [2 - 1 + 0.3 * 2, 3 - 2 + 0.3 * 6, 0.5 - 3 + 0.3])
    with pytest.raises(ValueError, match="n must be"):
        chain(1)


def test_dubins_initial_set_has_the_stated_semi_axes():
    problem = dubins(n_knots=5, initial_deviation=(0.1, 0.2, 0.3))
    corners = np.diag([0.1, 0.2, 0.3])
    np.testing.assert_allclose(problem.initial_set.value(corners), 1.0)


def test_random_linear_closed_form_against_brute_force_and_sampling_sos():
    """The promise of random_linear: its paper-stage levels are exact, by SOS and by brute force."""
    problem = random_linear(seed=1, n=3)
    exact = linear_stage_levels(problem, stage="paper")
    funnel = ef.sampling_sos(problem, stage="paper", order=1, seed=1)
    np.testing.assert_allclose(funnel.rho, exact, rtol=1e-4)
    # Brute force of the quadratic stage function over the slices at the exact levels: the
    # falsifier's random pool without ascent (half of it on the boundaries, where the max is).
    exact_funnel = dataclasses.replace(funnel, rho=exact, method="closed form", guarantee="none")
    brute = falsify(problem, exact_funnel, condition="first-order condition", dynamics="taylor", order=1, iterations=0,
                    pool=100_000, n_starts=1, seed=2)
    assert brute.max_margin <= 1e-10
    np.testing.assert_allclose(brute.frame["worst"], exact[1:], rtol=1e-2)


def test_linear_stage_ratios_are_the_level_ratios_of_sampling_sos():
    q, v, u = sp.symbols("q v u")
    system = ef.System.from_sympy([q, v], [u], [v, u - 0.3 * v])
    t = np.linspace(0, 2, 11)
    reference = ef.rollout(system, np.array([0.0, 1.0]), t, np.zeros((11, 1)))
    P, K = ef.tvlqr(system, reference, np.eye(2), np.eye(1), np.eye(2))
    problem = ef.FunnelProblem(system, reference, P, K, ef.Ellipsoid(200 * np.eye(2)))
    for stage in ("paper", "discrete"):
        beta, directions = linear_stage_ratios(problem, stage)
        funnel = ef.sampling_sos(problem, stage=stage, order=1, seed=0)
        np.testing.assert_allclose(funnel.rho[1:] / funnel.rho[:-1], beta, rtol=1e-6)
        np.testing.assert_allclose(0.5 * np.einsum("ki,kij,kj->k", directions, P[:-1], directions), 1.0)


def test_dubins_paper_levels_dominate_brute_force():
    problem = dubins(n_knots=11)
    funnel = ef.sampling_sos(problem, stage="paper")
    brute = falsify(problem, funnel, condition="first-order condition", dynamics="taylor", iterations=0, pool=40_000,
                    n_starts=1)
    assert brute.max_margin <= 1e-9
    np.testing.assert_allclose(brute.frame["worst"], funnel.rho[1:], rtol=1e-3)
