"""Funnel solvers against closed forms, against each other, and against bad input."""

import numpy as np
import pytest

from edlfunnel import CertificateError, Ellipsoid, FunnelProblem, Trajectory, linear_ellipsoid, monte_carlo, sampling_sos
from edlfunnel._book_foundations import linear_closed_form_rho
from edlfunnel.funnel import SphereProduct, sphere_hilbert_function
from edlfunnel.scenarios import dubins
from test_lqr import linear_system


def random_spd(rng, n, scale=1.0):
    A = rng.standard_normal((n, n))
    return scale * (A @ A.T + n * np.eye(n))


def random_linear_problem(rng, n=3, N=12, dt=0.02):
    A = rng.standard_normal((n, n))
    B = rng.standard_normal((n, 1))
    system = linear_system(A, B)
    reference = Trajectory(dt * np.arange(N), np.zeros((N, n)), np.zeros((N, 1)))
    P = np.stack([random_spd(rng, n) for _ in range(N)])
    K = rng.standard_normal((N, 1, n))
    return FunnelProblem(system, reference, P, K, Ellipsoid(random_spd(rng, n))), A, B


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("order", [1, 3])
def test_sampling_sos_matches_the_linear_closed_form(seed, order):
    rng = np.random.default_rng(seed)
    problem, A, B = random_linear_problem(rng, n=3 + seed)
    funnel = sampling_sos(problem, order=order, seed=seed)
    assert funnel.certified
    np.testing.assert_allclose(funnel.rho, linear_closed_form_rho(problem, A, B), rtol=1e-4)
    # Rounded up, never below the exact level.
    assert np.all(funnel.rho >= linear_closed_form_rho(problem, A, B) * (1 - 1e-9))


def test_hermite_and_monomial_bases_give_the_same_funnel():
    problem = dubins(n_knots=21)
    hermite = sampling_sos(problem, basis="hermite")
    monomial = sampling_sos(problem, basis="monomial")
    np.testing.assert_allclose(hermite.rho, monomial.rho, rtol=1e-5)


def test_multiplier_d_does_not_change_the_whitened_funnel():
    problem = dubins(n_knots=11)
    np.testing.assert_allclose(sampling_sos(problem, d=1).rho, sampling_sos(problem, d=0).rho, rtol=1e-5)


def test_dubins_monte_carlo_stays_inside_the_sos_funnel():
    problem = dubins()
    sos = sampling_sos(problem)
    assert sos.certified
    for controller in ("tracking", "zoh"):
        mc = monte_carlo(problem, n_samples=4000, seed=1, controller=controller)
        assert np.all(mc.rho <= sos.rho), f"{controller}: worst ratio {np.max(mc.rho / sos.rho):.4f}"
        # And the check is not vacuous: the envelope touches the funnel at the start.
        assert mc.rho[0] > 0.99 * sos.rho[0]


def test_linear_ellipsoid_is_exact_for_a_linear_closed_loop(rng):
    problem, A, B = random_linear_problem(rng, n=3, N=8, dt=0.05)
    linear = linear_ellipsoid(problem)
    mc = monte_carlo(problem, n_samples=20_000, seed=3, substeps=20)
    # Monte Carlo approaches the exact image from inside; fine RK4 is close to expm.
    assert np.all(mc.rho <= linear.rho * (1 + 1e-6))
    np.testing.assert_allclose(mc.rho, linear.rho, rtol=0.05)


def test_hilbert_function_matches_the_sphere_closed_form():
    for n in (2, 3, 6):
        for m in (2, 3, 4):
            assert SphereProduct((n,)).hilbert_function(m) == sphere_hilbert_function(n, m)
    assert SphereProduct((6, 3)).hilbert_function(4) == 606  # S^5 x S^2, DESIGN.md


def test_too_few_samples_are_caught_by_the_fresh_sample_check():
    problem = dubins(n_knots=6)
    hilbert = 25  # S^2 at degree 4
    with pytest.raises(CertificateError, match="not verified") as info:
        sampling_sos(problem, n_samples=hilbert - 8, max_rounds=0)
    assert info.value.knot == 0
    flagged = sampling_sos(problem, n_samples=hilbert - 8, max_rounds=0, on_failure="flag")
    assert not flagged.certified
    assert not flagged.diagnostics["certified"].iloc[1:].any()
    # Re-solving with twice the samples repairs the first step, and the larger set is kept.
    repaired = sampling_sos(problem, n_samples=hilbert - 8, max_rounds=1)
    assert repaired.certified
    assert repaired.diagnostics["rounds"].tolist() == [0, 1, 0, 0, 0, 0]
    assert (repaired.diagnostics["samples"].iloc[1:] == 2 * (hilbert - 8)).all()


def test_results_are_deterministic_given_a_seed():
    problem = dubins(n_knots=11)
    np.testing.assert_array_equal(sampling_sos(problem, seed=4).rho, sampling_sos(problem, seed=4).rho)
    np.testing.assert_array_equal(monte_carlo(problem, 100, seed=4).rho, monte_carlo(problem, 100, seed=4).rho)


def test_funnel_result_api():
    problem = dubins(n_knots=11)
    funnel = sampling_sos(problem)
    frame = funnel.to_frame()
    assert list(frame["knot"]) == list(range(11)) and {"rho", "residual_max", "status"} <= set(frame.columns)
    k = 5
    inside = funnel.slice(k).sample_interior(50, 0)
    assert funnel.contains(k, inside).all()
    assert not funnel.contains(k, funnel.reference.x[k] + 10 * (inside - funnel.reference.x[k])).any()


def test_funnel_problem_rejects_bad_input():
    good = dubins(n_knots=6)
    P_bad = np.array(good.P)
    P_bad[3] = -P_bad[3]
    with pytest.raises(ValueError, match=r"P\[3\] must be positive definite"):
        FunnelProblem(good.system, good.reference, P_bad, good.K, good.initial_set)
    with pytest.raises(ValueError, match="K must have shape"):
        FunnelProblem(good.system, good.reference, good.P, good.K[:, :, :2], good.initial_set)
    with pytest.raises(ValueError, match="initial_set must have dimension 3"):
        FunnelProblem(good.system, good.reference, good.P, good.K, Ellipsoid(np.eye(2)))
    with pytest.raises(ValueError, match="centred"):
        FunnelProblem(good.system, good.reference, good.P, good.K, Ellipsoid(np.eye(3), np.ones(3)))
    P_nan = np.array(good.P)
    P_nan[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="P contains NaN"):
        FunnelProblem(good.system, good.reference, P_nan, good.K, good.initial_set)
    with pytest.raises(ValueError, match="basis"):
        sampling_sos(good, basis="legendre")


def test_a_non_positive_level_raises_with_the_knot():
    # x' = u, u = -50 x: over a 0.1 s step the first-order bound is rho_k (1 - 2 * 50 * 0.1) < 0.
    system = linear_system(np.zeros((1, 1)), np.ones((1, 1)))
    t = np.array([0.0, 0.001, 0.101, 0.102])
    reference = Trajectory(t, np.zeros((4, 1)), np.zeros((4, 1)))
    problem = FunnelProblem(system, reference, np.ones((4, 1, 1)), 50 * np.ones((4, 1, 1)), Ellipsoid(np.eye(1)))
    with pytest.raises(CertificateError, match="non-positive level") as info:
        sampling_sos(problem)
    assert info.value.knot == 1
